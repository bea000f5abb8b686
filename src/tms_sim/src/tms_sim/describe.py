"""What a simulated room holds, as a plain dict: published latched on /tms_sim/world (JSON) so
that a run's bag carries the room it ran in (the report draws its map from it), and used by the
bringup to name the topics to record before the simulator starts."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from tms_sim.spec import ScenarioSpec, WorldSpec, load_scenario, load_world


def describe_spec(w: WorldSpec, sc: ScenarioSpec) -> dict[str, Any]:
    """World, scenario, room, furniture (as placed by the scenario), robots, person, objects and
    VICON subjects (robots, movable furniture, the person: the simulator's order)."""
    robots = {r.name: r for r in w.robots}
    furniture = []
    for f in w.furniture:
        x, y, yaw = sc.furniture.get(f.name, (f.x, f.y, f.yaw))
        furniture.append({"id": f.id, "name": f.name, "x": x, "y": y, "yaw": yaw,
                          "size": list(f.size), "rgba": list(f.rgba), "static": f.static})
    subjects = {name: robots[name].id for name in sc.robots}
    subjects.update({f.name: f.id for f in w.furniture if not f.static})
    person = None
    if w.person is not None and sc.person is not None:
        person = {"name": w.person.name, "id": w.person.id}
        subjects[w.person.name] = w.person.id
    return {
        "world": Path(w.path).stem, "scenario": sc.name, "description": sc.description,
        "room": {"id": w.room.id, "size": list(w.room.size)},
        "furniture": furniture,
        "robots": [{"name": n, "id": robots[n].id, "start": list(pose)}
                   for n, pose in sc.robots.items()],
        "person": person,
        "vicon_subjects": subjects,
        "objects": [{"id": o.id, "name": o.name} for o in w.objects],
    }


def describe_scenario(scenario: str = "default", world: str | None = None) -> dict[str, Any]:
    """describe_spec of a scenario by name or path (SpecError for unusable files)."""
    w = load_world(world) if world else None
    sc = load_scenario(scenario, w)
    if w is None or Path(w.path).resolve() != Path(sc.world).resolve():
        w = load_world(sc.world)
    return describe_spec(w, sc)


def describe(world) -> dict[str, Any]:
    """describe_spec of a built SimWorld."""
    return describe_spec(world.world, world.scenario)
