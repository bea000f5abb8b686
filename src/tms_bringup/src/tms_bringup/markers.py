"""What the RViz view of ROS-TMS draws, as plain data (ROS-free).

The ``tms_markers`` node turns these :class:`MarkerSpec` records into visualization_msgs/Marker:

* the room, from the JSON description the simulator publishes latched on ``/tms_sim/world``
  (``tms_sim.describe``): floor, walls, one box per furniture with its name, the objects and the
  person. Movable furniture (the wagon), the objects and the person are drawn where they were last
  seen (VICON / the intelligent cabinet), else where the description puts them.
* the task status, from ``tms_msg_ts/TaskStatus`` records: one text block per robot above its
  latest pose (the run it works on, its state, the active subtasks and done/total), and one block
  for runs that have no known robot yet (robot selection pending).

Frame: every pose is in ``world`` (the room's corner on the floor, z up). Units m, rad.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

SHAPES = ("cube", "sphere", "cylinder", "text")
ROOM_TOPIC = "/tms_viz/room"  # what tms_markers publishes (visualization_msgs/MarkerArray)
STATUS_TOPIC = "/tms_viz/task_status"
FRAME = "world"

# Not in the room description: the values of sim_worlds/worlds/tms_room.yaml (overridable there
# by room.wall_height / room.wall_thickness, should the description ever carry them).
WALL_HEIGHT = 1.0
WALL_THICKNESS = 0.10
FLOOR_RGBA = (0.50, 0.48, 0.44, 1.0)  # darker than the world's: white labels stay legible
WALL_RGBA = (0.93, 0.93, 0.90, 0.6)
PERSON_RADIUS = 0.20
PERSON_HEIGHT = 1.70
PERSON_RGBA = (0.95, 0.75, 0.60, 1.0)
OBJECT_RADIUS = 0.04  # objects are drawn as small cans: the description has no sizes
OBJECT_HEIGHT = 0.22
OBJECT_RGBA = (1.0, 0.45, 0.05, 1.0)
LABEL_RGBA = (1.0, 1.0, 1.0, 1.0)
LABEL_HEIGHT = 0.13  # m, furniture, person and object names
STATUS_TEXT_HEIGHT = 0.20  # m, per line
STATUS_Z = 1.9  # m: the text block's centre, above both robots (SmartPal V is 1.325 m tall)
STATUS_DY = 0.6  # m: and beside the robot along +y, so that a top-down view shows both
MESSAGE_CHARS = 48  # a long abort message is cut here
# before any room description: where tms.rviz looks (the middle of the paper's 8 x 4.5 m room)
NO_ROOM_STATUS_AT = (4.0, 2.25, 1.0)

STATE_RGBA = {
    "idle": (0.85, 0.85, 0.85, 1.0),
    "queued": (0.95, 0.80, 0.20, 1.0),
    "running": (0.35, 0.75, 1.00, 1.0),
    "succeeded": (0.35, 0.90, 0.35, 1.0),
    "aborted": (1.00, 0.30, 0.25, 1.0),
    "preempted": (1.00, 0.60, 0.15, 1.0),
}
UNKNOWN_STATE_RGBA = (0.7, 0.7, 0.7, 1.0)
FINAL_STATES = ("succeeded", "aborted", "preempted")


class WorldError(ValueError):
    """A room description that cannot be drawn; the message names the field."""


@dataclass(frozen=True)
class Pose:
    """A planar pose with height: x, y, z [m] and yaw [rad] in ``world``."""

    x: float
    y: float
    z: float = 0.0
    yaw: float = 0.0


@dataclass
class MarkerSpec:
    """One marker: ``shape`` in SHAPES; for a text, ``scale[2]`` is the line height."""

    ns: str
    id: int
    shape: str
    pose: Pose
    scale: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    text: str = ""


@dataclass(frozen=True)
class Furniture:
    id: int
    name: str
    pose: Pose  # on the floor at the centre of the box
    size: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    static: bool = True


@dataclass(frozen=True)
class Robot:
    name: str
    id: int
    start: Pose


@dataclass
class World:
    """The parts of a room description that are drawn."""

    name: str
    scenario: str
    size: tuple[float, float]
    furniture: list[Furniture]
    robots: list[Robot]
    person: tuple[str, int] | None  # (name, id)
    vicon_subjects: dict[str, int]
    objects: dict[str, int]  # name -> id
    wall_height: float = WALL_HEIGHT
    wall_thickness: float = WALL_THICKNESS

    def robot_by_id(self, ident: int) -> Robot | None:
        return next((r for r in self.robots if r.id == ident), None)


@dataclass(frozen=True)
class ObjectPose:
    """An object as last seen (``tms_sim/objects``): its centre in ``world``."""

    id: int
    name: str
    pose: Pose
    held_by: str = ""


# ---------------------------------------------------------------------------- the room


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise WorldError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _numbers(value: Any, n: int, where: str, positive: bool = False) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != n:
        raise WorldError(f"{where} must be a list of {n} numbers, got {value!r}")
    out = tuple(_number(v, f"{where}[{k}]") for k, v in enumerate(value))
    if positive and any(v <= 0 for v in out):
        raise WorldError(f"{where} must be positive, got {list(out)}")
    return out


def _int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise WorldError(f"{where} must be an integer, got {value!r}")
    return value


def _str(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value:
        raise WorldError(f"{where} must be a non-empty string, got {value!r}")
    return value


def _key(d: dict, key: str, where: str) -> Any:
    if key not in d:
        raise WorldError(f"{where}: missing key {key!r}")
    return d[key]


def world_from_dict(d: Any) -> World:
    """A World from a parsed room description (``tms_sim.describe`` format); WorldError names the
    first field that is missing or wrong."""
    if not isinstance(d, dict):
        raise WorldError(f"the room description must be a JSON object, got {type(d).__name__}")
    room = _key(d, "room", "description")
    if not isinstance(room, dict):
        raise WorldError(f"room must be an object, got {room!r}")
    size = _numbers(_key(room, "size", "room"), 2, "room.size", positive=True)
    wall_h = _number(room.get("wall_height", WALL_HEIGHT), "room.wall_height")
    wall_t = _number(room.get("wall_thickness", WALL_THICKNESS), "room.wall_thickness")
    furniture = []
    items = _key(d, "furniture", "description")
    if not isinstance(items, list):
        raise WorldError(f"furniture must be a list, got {items!r}")
    for k, f in enumerate(items):
        where = f"furniture[{k}]"
        if not isinstance(f, dict):
            raise WorldError(f"{where} must be an object, got {f!r}")
        name = _str(_key(f, "name", where), f"{where}.name")
        where = f"furniture[{k}] ({name})"
        rgba = f.get("rgba", [0.6, 0.6, 0.6, 1.0])
        furniture.append(Furniture(
            id=_int(_key(f, "id", where), f"{where}.id"), name=name,
            pose=Pose(_number(_key(f, "x", where), f"{where}.x"),
                      _number(_key(f, "y", where), f"{where}.y"), 0.0,
                      _number(f.get("yaw", 0.0), f"{where}.yaw")),
            size=_numbers(_key(f, "size", where), 3, f"{where}.size", positive=True),
            rgba=_numbers(rgba, 4, f"{where}.rgba"), static=bool(f.get("static", True))))
    robots = []
    items = d.get("robots", [])
    if not isinstance(items, list):
        raise WorldError(f"robots must be a list, got {items!r}")
    for k, r in enumerate(items):
        where = f"robots[{k}]"
        if not isinstance(r, dict):
            raise WorldError(f"{where} must be an object, got {r!r}")
        name = _str(_key(r, "name", where), f"{where}.name")
        where = f"robots[{k}] ({name})"
        x, y, yaw = _numbers(r.get("start", [0.0, 0.0, 0.0]), 3, f"{where}.start")
        robots.append(Robot(name, _int(_key(r, "id", where), f"{where}.id"), Pose(x, y, 0.0, yaw)))
    person = d.get("person")
    if person is not None:
        if not isinstance(person, dict):
            raise WorldError(f"person must be an object or null, got {person!r}")
        person = (_str(_key(person, "name", "person"), "person.name"),
                  _int(_key(person, "id", "person"), "person.id"))
    subjects = d.get("vicon_subjects", {})
    if not isinstance(subjects, dict):
        raise WorldError(f"vicon_subjects must be an object, got {subjects!r}")
    subjects = {_str(s, "vicon_subjects key"): _int(i, f"vicon_subjects[{s!r}]")
                for s, i in subjects.items()}
    objects = {}
    items = d.get("objects", [])
    if not isinstance(items, list):
        raise WorldError(f"objects must be a list, got {items!r}")
    for k, o in enumerate(items):
        if not isinstance(o, dict):
            raise WorldError(f"objects[{k}] must be an object, got {o!r}")
        objects[_str(_key(o, "name", f"objects[{k}]"), f"objects[{k}].name")] = _int(
            _key(o, "id", f"objects[{k}]"), f"objects[{k}].id")
    return World(name=str(d.get("world", "")), scenario=str(d.get("scenario", "")), size=size,
                 furniture=furniture, robots=robots, person=person, vicon_subjects=subjects,
                 objects=objects, wall_height=wall_h, wall_thickness=wall_t)


def parse_world(text: str | bytes) -> World:
    """A World from the JSON text of ``/tms_sim/world``; WorldError says what is wrong."""
    try:
        d = json.loads(text)
    except (ValueError, TypeError) as exc:  # JSONDecodeError and bad UTF-8 are ValueErrors
        raise WorldError(f"the room description is not JSON: {exc}") from None
    return world_from_dict(d)


def room_markers(world: World, tracked: dict[str, Pose] | None = None,
                 objects: list[ObjectPose] | None = None) -> list[MarkerSpec]:
    """Floor, walls, furniture with names, objects and the person.

    ``tracked``: the latest pose per VICON subject (movable furniture and the person are drawn
    there; the person's pose is the glasses marker at head height). The person is left out until
    tracked: the description does not say where they stand. ``objects``: the latest object poses.
    """
    tracked = tracked or {}
    sx, sy = world.size
    t, h = world.wall_thickness, world.wall_height
    out = [MarkerSpec("floor", 0, "cube", Pose(sx / 2, sy / 2, -0.005), (sx, sy, 0.01),
                      FLOOR_RGBA)]
    # walls stand outside the floor area; the long ones cover the corners
    walls = [(Pose(sx / 2, -t / 2, h / 2), (sx + 2 * t, t, h)),
             (Pose(sx / 2, sy + t / 2, h / 2), (sx + 2 * t, t, h)),
             (Pose(-t / 2, sy / 2, h / 2), (t, sy, h)),
             (Pose(sx + t / 2, sy / 2, h / 2), (t, sy, h))]
    out += [MarkerSpec("walls", k, "cube", p, s, WALL_RGBA) for k, (p, s) in enumerate(walls)]
    for f in world.furniture:
        p = f.pose
        if not f.static and f.name in tracked:
            p = tracked[f.name]
        out.append(MarkerSpec("furniture", f.id, "cube", Pose(p.x, p.y, f.size[2] / 2, p.yaw),
                              f.size, f.rgba))
        out.append(MarkerSpec("furniture_names", f.id, "text",
                              Pose(p.x, p.y, f.size[2] + 0.12), (0, 0, LABEL_HEIGHT), LABEL_RGBA,
                              f"{f.name} ({f.id})"))
    for o in objects or []:
        p = o.pose
        out.append(MarkerSpec("objects", o.id, "cylinder", Pose(p.x, p.y, p.z),
                              (2 * OBJECT_RADIUS, 2 * OBJECT_RADIUS, OBJECT_HEIGHT), OBJECT_RGBA))
        out.append(MarkerSpec("object_names", o.id, "text",
                              Pose(p.x, p.y, p.z + OBJECT_HEIGHT / 2 + 0.1),
                              (0, 0, LABEL_HEIGHT * 0.7), LABEL_RGBA, f"{o.name} ({o.id})"))
    if world.person is not None and world.person[0] in tracked:
        name, ident = world.person
        p = tracked[name]
        height = max(p.z + 0.10, 0.5) if p.z > 0 else PERSON_HEIGHT  # the marker is at eye level
        out.append(MarkerSpec("person", ident, "cylinder", Pose(p.x, p.y, height / 2, p.yaw),
                              (2 * PERSON_RADIUS, 2 * PERSON_RADIUS, height), PERSON_RGBA))
        out.append(MarkerSpec("person_names", ident, "text", Pose(p.x, p.y, height + 0.15),
                              (0, 0, LABEL_HEIGHT), LABEL_RGBA, f"{name} ({ident})"))
    return out


# ---------------------------------------------------------------------------- task status


@dataclass
class RunRecord:
    """The fields of one tms_msg_ts/TaskStatus that the view shows."""

    run_id: int
    task_id: int
    task_name: str
    robot_id: int
    state: str
    active: tuple[str, ...] = ()
    done: int = 0
    total: int = 0
    message: str = ""
    seq: int = 0  # order of arrival (set by the board): run ids restart with the scheduler


def record_from_msg(msg: Any) -> RunRecord:
    """A RunRecord from a TaskStatus (or anything with its field names); TypeError/ValueError
    for anything else."""
    try:
        return RunRecord(run_id=int(msg.run_id), task_id=int(msg.task_id),
                         task_name=str(msg.task_name), robot_id=int(msg.robot_id),
                         state=str(msg.state), active=tuple(str(a) for a in msg.active),
                         done=int(msg.done), total=int(msg.total), message=str(msg.message))
    except AttributeError as exc:
        raise TypeError(f"not a TaskStatus: {exc}") from None
    except OverflowError as exc:  # int(inf)
        raise ValueError(f"TaskStatus with a field out of range: {exc}") from None


@dataclass
class StatusBoard:
    """The latest status of every run, by run id; at most ``keep`` finished runs are kept."""

    keep: int = 50
    runs: dict[int, RunRecord] = field(default_factory=dict)
    _seq: int = 0

    def update(self, rec: RunRecord) -> bool:
        """Store ``rec`` (replacing its run's earlier status); True if anything shown changed."""
        old = self.runs.get(rec.run_id)
        self._seq += 1
        rec.seq = self._seq
        same = old is not None and (old.task_id, old.task_name, old.robot_id, old.state,
                                    old.active, old.done, old.total, old.message) == (
            rec.task_id, rec.task_name, rec.robot_id, rec.state, rec.active, rec.done,
            rec.total, rec.message)
        self.runs[rec.run_id] = rec
        finished = sorted((r for r in self.runs.values() if r.state in FINAL_STATES),
                          key=lambda r: r.seq)
        for r in finished[:max(0, len(finished) - self.keep)]:
            del self.runs[r.run_id]
        return not same

    def for_robot(self, robot_id: int) -> tuple[RunRecord | None, int]:
        """The run to show for a robot and how many more of its runs are waiting.

        The run shown: the earliest running one, else the earliest queued one, else the last
        that ended (None: the robot has had no run)."""
        mine = sorted((r for r in self.runs.values() if r.robot_id == robot_id),
                      key=lambda r: r.seq)
        running = [r for r in mine if r.state == "running"]
        queued = [r for r in mine if r.state == "queued"]
        others = [r for r in mine if r.state not in ("running", "queued")]
        if running:
            return running[0], len(running) - 1 + len(queued)
        if queued:
            return queued[0], len(queued) - 1
        return (others[-1] if others else None), 0

    def unassigned(self, known: set[int]) -> list[RunRecord]:
        """Runs not finished whose robot is not one of ``known`` (0 = still being chosen)."""
        return sorted((r for r in self.runs.values()
                       if r.robot_id not in known and r.state not in FINAL_STATES),
                      key=lambda r: r.run_id)


def _run_line(r: RunRecord) -> str:
    name = r.task_name or f"task {r.task_id}"
    return f"run {r.run_id} {name}: {r.state} {r.done}/{r.total}"


def _cut(text: str, n: int = MESSAGE_CHARS) -> str:
    text = " ".join(text.split())
    return text if len(text) <= n else text[:n - 3] + "..."


def status_text(robot: str, robot_id: int, current: RunRecord | None, waiting: int = 0) -> str:
    """The text block of one robot: name, its run and state, active subtasks or the message."""
    lines = [f"{robot} ({robot_id})"]
    if current is None:
        lines.append("idle")
        return "\n".join(lines)
    lines.append(_run_line(current))
    if current.state == "running" and current.active:
        lines.append("> " + ", ".join(current.active))
    elif current.state in ("aborted", "preempted") and current.message:
        lines.append(_cut(current.message))
    if waiting:
        lines.append(f"+{waiting} waiting")
    return "\n".join(lines)


def state_rgba(state: str) -> tuple[float, float, float, float]:
    return STATE_RGBA.get(state, UNKNOWN_STATE_RGBA)


def status_markers(world: World | None, board: StatusBoard,
                   poses: dict[str, Pose] | None = None) -> list[MarkerSpec]:
    """One text per robot of ``world`` above its pose in ``poses`` (else its start pose; shifted
    by STATUS_DY along +y so that a top-down view shows robot and text), and
    one for the runs without a known robot (in front of the room; before the room is known,
    every run, at NO_ROOM_STATUS_AT). Colour = the shown run's state."""
    poses = poses or {}
    out = []
    robots = world.robots if world is not None else []
    for k, r in enumerate(robots):
        p = poses.get(r.name, r.start)
        current, waiting = board.for_robot(r.id)
        text = status_text(r.name, r.id, current, waiting)
        lines = text.count("\n") + 1
        # the block grows upwards so that its first line stays clear of the robot
        z = STATUS_Z + (lines - 2) * STATUS_TEXT_HEIGHT / 2
        out.append(MarkerSpec("task_status", k, "text", Pose(p.x, p.y + STATUS_DY, z),
                              (0, 0, STATUS_TEXT_HEIGHT),
                              state_rgba(current.state if current else "idle"), text))
    pending = board.unassigned({r.id for r in robots})
    if pending:
        lines = ["runs without a robot:" if world is not None else "task runs:"]
        for r in pending[:6]:
            who = f" robot {r.robot_id}" if r.robot_id else ""
            lines.append(_run_line(r) + who)
        if len(pending) > 6:
            lines.append(f"... {len(pending) - 6} more")
        at = Pose(world.size[0] / 2, -0.8, 0.3) if world is not None else Pose(
            *NO_ROOM_STATUS_AT)
        out.append(MarkerSpec("task_status_unassigned", 0, "text", at,
                              (0, 0, STATUS_TEXT_HEIGHT), state_rgba(pending[0].state),
                              "\n".join(lines)))
    return out


# ---------------------------------------------------------------------------- helpers


def yaw_of(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw [rad] of a quaternion (rotation about z of its x axis)."""
    try:
        return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    except OverflowError:  # an int component beyond float64
        raise ValueError("quaternion component beyond float64's range") from None


def moved(a: Pose | None, b: Pose, dist: float, angle: float) -> bool:
    """True if ``b`` is farther than ``dist`` [m] or ``angle`` [rad] from ``a`` (or a is None)."""
    if a is None:
        return True
    try:
        dyaw = abs(math.atan2(math.sin(b.yaw - a.yaw), math.cos(b.yaw - a.yaw)))
        return math.hypot(b.x - a.x, b.y - a.y) > dist or abs(b.z - a.z) > dist or dyaw > angle
    except OverflowError:  # an int coordinate beyond float64
        raise ValueError("pose coordinate beyond float64's range") from None
