"""The fleet hall: a 20 m x 14 m hall with pickup and drop stations and racks, up to 50 generic
mobile bases, its scenarios ``fleet_<N>`` and the database seeds that go with them (ROS-free).

The files under sim_worlds/ are generated from here, so the world, every scenario and every seed
agree on ids, names, start poses and approach poses:

    python -m tms_sim.fleet            # rewrite worlds/fleet_hall.yaml, and for 20 and 50
                                       # bases scenarios/, seeds/ and params/fleet_<N>.yaml
    python -m tms_sim.fleet 5 30       # also (or only) other fleet sizes
    python -m tms_sim.fleet --check    # exit 1 if a committed file differs from what it would be

Robots are ``base_01`` .. ``base_50`` with ids 2101 .. 2150 (tests/fleet.py uses the same).
Each station has four parking slots in front of it; robot i (0-based) has its approach pose at
station s in slot (i + s) mod 4, so robots share a slot only with every fourth robot.
"""
from __future__ import annotations

import argparse
import math
import sys
from typing import Any

import yaml

from tms_sim.spec import sim_worlds_dir

__all__ = [
    "CAPABILITIES", "FIRST_ID", "HALL", "MAX_ROBOTS", "RATES", "SLOTS", "approach_pose",
    "fleet_names", "params_data", "render_all", "scenario_data", "seed_data", "start_pose",
    "stations", "world_data",
]

HALL = (20.0, 14.0)  # inner floor [m], corner at (0, 0)
SPACE_ID, SPACE_NAME = 5002, "fleet_hall"
FIRST_ID = 2101
MAX_ROBOTS = 50
CAPABILITIES = [9001, 9006, 9007]  # move, random_move, sensing (no arm)
BASE_SIZE = (0.45, 0.45)
# Rates of the fleet scenarios (see sim_worlds/README.md): 20..50 bases on 2 cores need fewer
# messages per robot than the two-robot room (VICON 100 Hz, odometry 50 Hz, physics 240 Hz).
RATES = {"physics": 100.0, "vicon": 25.0, "odom": 25.0, "joint_state": 5.0, "objects": 1.0}
SIZES = (20, 50)

STATION_SIZE = (0.60, 2.80, 0.90)
STATION_Y = (2.00, 5.35, 8.65, 12.00)
SLOTS = 4
SLOT_SPACING = 0.70  # m between slot centres along a station
SLOT_STANDOFF = 0.65  # m from a station's face to its slots' centres (0.425 m free in front)
RACK_SIZE = (2.40, 0.90, 1.50)
RACK_X = (6.0, 10.0, 14.0)
RACK_Y = (4.60, 9.40)
START_ROWS = (1.80, 3.20, 7.00, 10.80, 12.20)  # y of the start grid's rows
START_X = (3.0, 17.0)  # first and last column


def fleet_names(n: int) -> list[tuple[int, str]]:
    """(id, name) of the first ``n`` bases: (2101, base_01), ..."""
    if not 1 <= n <= MAX_ROBOTS:
        raise ValueError(f"fleet size {n} must lie in 1..{MAX_ROBOTS}")
    return [(FIRST_ID + i, f"base_{i + 1:02d}") for i in range(n)]


def stations() -> list[dict[str, Any]]:
    """Pickup stations along the west wall, drop stations along the east wall: id, name, x, y,
    the yaw a robot faces them with, and the x of their slots."""
    out = []
    w = HALL[0]
    half = STATION_SIZE[0] / 2
    for k, y in enumerate(STATION_Y):
        out.append({"id": 6101 + k, "name": f"pickup_{k + 1}", "x": half, "y": y,
                    "face": math.pi, "slot_x": STATION_SIZE[0] + SLOT_STANDOFF})
        out.append({"id": 6111 + k, "name": f"drop_{k + 1}", "x": w - half, "y": y,
                    "face": 0.0, "slot_x": w - STATION_SIZE[0] - SLOT_STANDOFF})
    return sorted(out, key=lambda s: s["id"])


def approach_pose(station: dict[str, Any], index: int) -> tuple[float, float, float]:
    """The approach pose of the robot with 0-based ``index`` at ``station`` (one of
    :func:`stations`); TypeError/ValueError for anything else."""
    try:
        s = station["id"] % 10  # 1..4 along the wall
        slot = (index + s) % SLOTS
        y = station["y"] + (slot - (SLOTS - 1) / 2) * SLOT_SPACING
        return (round(station["slot_x"], 3), round(y, 3), station["face"])
    except (KeyError, IndexError) as exc:
        raise TypeError(f"approach_pose: not a station of stations(): no {exc}") from None
    except OverflowError as exc:
        raise ValueError(f"approach_pose: a number beyond float64: {exc}") from None


def start_pose(index: int, n: int) -> tuple[float, float, float]:
    """Start pose of robot ``index`` of ``n``: a grid over the hall's open rows."""
    for what, v, hi in (("n", n, MAX_ROBOTS), ("index", index, MAX_ROBOTS - 1)):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= hi:
            raise ValueError(f"start_pose: {what} {v!r} must be an integer 0..{hi}")
    rows = len(START_ROWS)
    cols = math.ceil(n / rows)
    col, row = divmod(index, rows)
    x0, x1 = START_X
    x = x0 if cols == 1 else x0 + col * (x1 - x0) / (cols - 1)
    return (round(x, 3), START_ROWS[row], 0.0)


def _angle(v: float) -> float | str:
    """pi written as ``pi`` in the files (readable), other angles as numbers."""
    return "pi" if abs(v - math.pi) < 1e-12 else v


def world_data() -> dict[str, Any]:
    """The world file sim_worlds/worlds/fleet_hall.yaml."""
    furniture = []
    for s in stations():
        furniture.append({"id": s["id"], "name": s["name"], "size": list(STATION_SIZE),
                          "x": s["x"], "y": s["y"], "yaw": 0.0,
                          "rgba": [0.85, 0.55, 0.15, 1.0] if s["name"].startswith("pickup")
                          else [0.20, 0.60, 0.35, 1.0], "surface": STATION_SIZE[2]})
    k = 0
    for y in RACK_Y:
        for x in RACK_X:
            k += 1
            furniture.append({"id": 6120 + k, "name": f"rack_{k}", "size": list(RACK_SIZE),
                              "x": x, "y": y, "yaw": 0.0, "rgba": [0.55, 0.57, 0.62, 1.0],
                              "surface": RACK_SIZE[2]})
    robots = [{"name": name, "id": rid, "urdf": "../robots/base.urdf", "drive": "differential",
               "max_linear": 0.6, "max_angular": 1.2} for rid, name in fleet_names(MAX_ROBOTS)]
    w, d = HALL
    return {
        "room": {"id": SPACE_ID, "name": SPACE_NAME, "size": [w, d], "wall_height": 1.0,
                 "wall_thickness": 0.10, "floor_rgba": [0.78, 0.78, 0.76, 1.0],
                 "wall_rgba": [0.93, 0.93, 0.90, 1.0]},
        "furniture": furniture,
        "robots": robots,
        "cameras": {
            "overview": {"eye": [w / 2, -8.0, 15.0], "target": [w / 2, d / 2, 0.0], "fov": 60,
                         "width": 800, "height": 600},
            "top": {"eye": [w / 2, d / 2, 26.0], "target": [w / 2, d / 2, 0.0],
                    "up": [0, 1, 0], "fov": 55, "width": 800, "height": 560},
        },
    }


def scenario_data(n: int) -> dict[str, Any]:
    """The scenario sim_worlds/scenarios/fleet_<n>.yaml."""
    names = fleet_names(n)
    return {
        "description": f"{n} generic mobile bases in the fleet hall (20 m x 14 m)",
        "world": "fleet_hall",
        "rates": dict(RATES),
        "robots": {name: [*start_pose(i, n)[:2], 0.0] for i, (_, name) in enumerate(names)},
    }


def _base_seed() -> dict[str, Any]:
    path = sim_worlds_dir().parent / "src" / "tms_db" / "config" / "seed.yaml"
    with open(path, encoding="utf-8") as fh:
        return yaml.safe_load(fh)


FLEET_TASKS = [
    {"id": 8010, "name": "go_to", "etcdata": "9001$pid +", "aliases": ["go to place"]},
    {"id": 8011, "name": "wander", "etcdata": "9006$rid 9007$rid |"},
]


def seed_data(n: int, base: dict[str, Any] | None = None) -> dict[str, Any]:
    """The database seed sim_worlds/seeds/fleet_<n>.yaml: the hall, its robots with their
    capabilities and start poses, the stations with every robot's approach pose, the racks;
    sensors, tasks and subtasks copied from tms_db's own seed, plus the fleet tasks."""
    if base is not None and not isinstance(base, dict):
        raise TypeError(f"seed_data: base must be a seed dict, got {type(base).__name__}")
    base = base if base is not None else _base_seed()
    names = fleet_names(n)
    robots = []
    for i, (rid, name) in enumerate(names):
        x, y, yaw = start_pose(i, n)
        robots.append({"id": rid, "name": name, "x": x, "y": y, "ry": yaw, "place": SPACE_ID,
                       "capabilities": list(CAPABILITIES)})
    furniture = []
    for s in stations():
        furniture.append({"id": s["id"], "name": s["name"], "x": s["x"], "y": s["y"],
                          "place": SPACE_ID,
                          "approach": {name: [p[0], p[1], _angle(p[2])] for i, (_, name)
                                       in enumerate(names)
                                       for p in [approach_pose(s, i)]}})
    for f in world_data()["furniture"]:
        if f["name"].startswith("rack_"):
            furniture.append({"id": f["id"], "name": f["name"], "x": f["x"], "y": f["y"],
                              "place": SPACE_ID})
    tasks = [t for t in base.get("task", []) if t["id"] not in {t2["id"] for t2 in FLEET_TASKS}]
    return {
        "space": [{"id": SPACE_ID, "name": SPACE_NAME, "x": HALL[0] / 2, "y": HALL[1] / 2,
                   "etcdata": f"size;{HALL[0]},{HALL[1]}"}],
        "sensor": list(base.get("sensor", [])),
        "robot": robots,
        "furniture": furniture,
        "task": tasks + [dict(t) for t in FLEET_TASKS],
        "subtask": list(base.get("subtask", [])),
    }


def params_data(n: int) -> dict[str, Any]:
    """ROS parameters of the fleet's nodes for fleet_<n> (sim_worlds/params/fleet_<n>.yaml,
    loaded by tms_fleet.launch): the VICON subjects tms_ss_vicon writes into the DB (every
    base; no odometry records: nothing reads them and they would double the messages)."""
    return {"tms_ss_vicon": {"subjects": {name: rid for rid, name in fleet_names(n)},
                             "odom_subjects": ""}}


# ---------------------------------------------------------------- writing the files

def _flow(item: Any) -> str:
    return yaml.safe_dump(item, default_flow_style=True, width=10000, sort_keys=False,
                          allow_unicode=True).strip()


def _dump(data: dict[str, Any], header: str, lists: tuple[str, ...]) -> str:
    """YAML with one flow-style line per list entry of the ``lists`` keys (readable, diffable)."""
    lines = [f"# {h}" if h else "#" for h in header.strip().splitlines()]
    for key, value in data.items():
        lines.append("")
        if key in lists and isinstance(value, list):
            lines.append(f"{key}:")
            lines += [f"  - {_flow(v)}" for v in value]
        elif isinstance(value, dict) and key in lists:
            lines.append(f"{key}:")
            lines += [f"  {k}: {_flow(v)}" for k, v in value.items()]
        else:  # block style at the top, flow style for the innermost lists and mappings
            style = None if isinstance(value, dict | list) else False
            lines.append(yaml.safe_dump({key: value}, default_flow_style=style, width=100,
                                        sort_keys=False).rstrip())
    return "\n".join(lines) + "\n"


_GENERATED = ("Generated by `python -m tms_sim.fleet` (src/tms_sim/src/tms_sim/fleet.py): "
              "edit that and\nrerun it, not this file.")


def render_all(sizes: tuple[int, ...] = SIZES) -> dict[str, str]:
    """Relative path under sim_worlds/ -> text, for the world and each fleet size."""
    out = {"worlds/fleet_hall.yaml": _dump(world_data(), f"""
The fleet hall (space {SPACE_ID}): {HALL[0]:g} m x {HALL[1]:g} m, pickup stations (6101..6104) on
the west wall, drop stations (6111..6114) on the east wall, six racks (6121..6126) in two rows.
Up to {MAX_ROBOTS} generic mobile bases (robots/base.urdf), base_01..base_{MAX_ROBOTS:02d} = ids
{FIRST_ID}..{FIRST_ID + MAX_ROBOTS - 1}; a scenario places the ones it uses. Format:
sim_worlds/README.md.
{_GENERATED}""", ("furniture", "robots", "cameras"))}
    base = _base_seed()
    for n in sizes:
        out[f"scenarios/fleet_{n}.yaml"] = _dump(scenario_data(n), f"""
{n} generic mobile bases in the fleet hall, on a grid of start poses over its open rows. The
rates are lower than the room's: {n} robots' VICON, odometry and controllers share 2 cores
(sim_worlds/README.md, "Fleet scenarios"). The database seed that goes with it:
seeds/fleet_{n}.yaml.
{_GENERATED}""", ("robots",))
        out[f"params/fleet_{n}.yaml"] = _dump(params_data(n), f"""
ROS parameters of the fleet's nodes for the scenario fleet_{n}, loaded by
src/tms_bringup/launch/tms_fleet.launch (rosparam load into the root namespace).
{_GENERATED}""", ())
        out[f"seeds/fleet_{n}.yaml"] = _dump(seed_data(n, base), f"""
Database seed of the scenario fleet_{n} (tms_db_manager ~seed_file; format: the header of
src/tms_db/config/seed.yaml): the hall, {n} bases (capabilities move, random_move, sensing),
the stations with every robot's approach pose (slot (i + station) mod {SLOTS} of its {SLOTS}),
the racks; sensors, tasks and subtasks of tms_db's own seed, plus 8010 go_to (9001$pid +: to
the place's approach pose) and 8011 wander (9006 random_move with 9007 sensing).
{_GENERATED}""", ("space", "sensor", "robot", "furniture", "task", "subtask"))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tms_sim.fleet", description=__doc__.split("\n")[0])
    p.add_argument("sizes", nargs="*", type=int, help=f"fleet sizes (default {SIZES})")
    p.add_argument("--check", action="store_true", help="only compare with the files on disk")
    args = p.parse_args(argv)
    try:
        files = render_all(tuple(args.sizes) or SIZES)
    except ValueError as exc:
        print(f"tms_sim.fleet: {exc}", file=sys.stderr)
        return 2
    root = sim_worlds_dir()
    stale = []
    for rel, text in files.items():
        path = root / rel
        old = path.read_text(encoding="utf-8") if path.is_file() else None
        if old == text:
            continue
        stale.append(rel)
        if not args.check:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path}")
    if args.check and stale:
        print(f"tms_sim.fleet: out of date: {', '.join(stale)} (run python -m tms_sim.fleet)",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
