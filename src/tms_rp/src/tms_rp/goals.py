"""Resolve the argument of 9001 move into a goal pose from DB records (SPEC §4; ROS-free).

* ``[-1, x, y, th]``: the explicit pose;
* a furniture or robot id: that entity's approach pose for the moving robot, from the
  ``etcdata`` of its ID-table row (``name;x,y,yaw;name2;x,y,yaw``); the moving robot's own id
  means "stay where you are";
* an object id: the approach pose of the furniture the object is on (its current ``place``);
* a person id: a pose ~0.8 m in front of the person, facing them, free on the grid (else the
  nearest free pose around that one).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from tms_db.store import DbError, approach_poses
from tms_rp.grid_map import raises
from tms_rp.handover import STAND_DISTANCE, facing_candidates
from tms_rp.interfaces import VICON, Db, Record
from tms_rp.robots import RobotProfile

Pose = tuple[float, float, float]


class GoalError(ValueError):
    """The goal cannot be resolved; the message names the argument, id or field."""


@dataclass(frozen=True)
class Goal:
    """A resolved goal pose and what it is, for messages."""

    x: float
    y: float
    yaw: float
    what: str

    @property
    def pose(self) -> Pose:
        return (self.x, self.y, self.yaw)


@raises(GoalError)
def entity_id(value: float, position: int, command: str = "9001") -> int:
    """An argument that must be an entity id (an integral number 1000..9999)."""
    if not math.isfinite(value) or value != math.floor(value):
        raise GoalError(f"{command}: argument {position} = {value!r} is not an entity id")
    eid = int(value)
    if not 1000 <= eid <= 9999:
        raise GoalError(f"{command}: argument {position} = {eid} is not an entity id "
                        f"(1000..9999)")
    return eid


@raises(GoalError)
def label(record: Record | None, eid: int) -> str:
    """``6010 (shelf)`` for messages."""
    name = (record or {}).get("name") or ""
    return f"{eid} ({name})" if name else str(eid)


def pose_of(db: Db, eid: int, what: str) -> tuple[Pose, Record]:
    """Latest pose of an entity: its VICON data if any, else its latest data of any sensor."""
    rec = db.current(eid, VICON) or db.current(eid)
    if rec is None:
        raise GoalError(f"no pose of {what} {label(db.definition(eid), eid)} in the DB")
    return (float(rec["x"]), float(rec["y"]), float(rec["ry"])), rec


def approach_of(db: Db, eid: int, robot: RobotProfile) -> tuple[Pose, Record]:
    """The approach pose of furniture/robot ``eid`` for ``robot`` from its ID-table etcdata."""
    defn = db.definition(eid)
    if defn is None:
        raise GoalError(f"unknown id {eid}: not in the DB's ID table")
    try:
        poses = approach_poses(defn.get("etcdata", ""))
    except DbError as exc:
        raise GoalError(f"{defn.get('type') or 'entity'} {label(defn, eid)}: bad approach poses "
                        f"in etcdata: {exc}") from None
    if robot.name not in poses:
        have = ", ".join(sorted(poses)) or "none"
        raise GoalError(f"{defn.get('type') or 'entity'} {label(defn, eid)} has no approach pose "
                        f"for robot {robot.name} (approach poses for: {have})")
    return poses[robot.name], defn


def object_furniture(db: Db, oid: int) -> tuple[int, Record]:
    """The furniture id an object is on, from its current data; GoalError if not placed."""
    defn = db.definition(oid)
    if defn is None:
        raise GoalError(f"unknown object id {oid}: not in the DB's ID table")
    rec = db.current(oid)
    if rec is None:
        raise GoalError(f"object {label(defn, oid)} has no current data in the DB (never seen)")
    place, state = int(rec.get("place", 0)), int(rec.get("state", 0))
    if state == 2 or 1000 <= place < 3000:
        holder = db.definition(place) if 1000 <= place <= 9999 else None
        raise GoalError(f"object {label(defn, oid)} is not placed: it is held by "
                        f"{label(holder, place)} (state {state})")
    if place == 0:
        raise GoalError(f"object {label(defn, oid)} is not placed on anything (place 0)")
    if not 6000 <= place < 7000:
        raise GoalError(f"object {label(defn, oid)} is not on furniture (place {place})")
    return place, rec


@raises(GoalError)
def facing_goal(person: Pose, is_free: Callable[[Pose], bool] | None,
                distance: float = STAND_DISTANCE, what: str = "person") -> Pose:
    """A pose ``distance`` in front of ``person`` facing them; if that is not free, the first
    free one of :func:`facing_candidates` (nearest to it first)."""
    for pose in facing_candidates(person, distance):
        if is_free is None or is_free(pose):
            return pose
    raise GoalError(f"no free pose in front of {what} at ({person[0]:.2f}, {person[1]:.2f}) "
                    f"within reach of a hand-over")


@raises(GoalError)
def resolve_move(args: Sequence[float], robot: RobotProfile, db: Db,
                 is_free: Callable[[Pose], bool] | None = None) -> Goal:
    """The goal of 9001 for ``robot`` from its arguments (see the module doc)."""
    if len(args) == 0:
        raise GoalError("9001 move: no argument (expected an entity id, or -1 x y th)")
    first = float(args[0])
    if first == -1:
        if len(args) != 4:
            raise GoalError(f"9001 move: an explicit goal is -1 followed by x, y, th; got "
                            f"{len(args) - 1} value(s) after -1")
        x, y, th = (float(v) for v in args[1:])
        for name, v in (("x", x), ("y", y), ("th", th)):
            if not math.isfinite(v):
                raise GoalError(f"9001 move: explicit goal {name} = {v!r} is not finite")
        return Goal(x, y, th, f"pose ({x:.3f}, {y:.3f}, {th:.3f})")
    if len(args) != 1:
        raise GoalError(f"9001 move: expected one entity id (or -1 x y th), got {len(args)} "
                        f"arguments")
    eid = entity_id(first, 0)
    kind = eid // 1000
    if kind == 6:
        (x, y, th), defn = approach_of(db, eid, robot)
        return Goal(x, y, th, f"approach pose of furniture {label(defn, eid)} for {robot.name}")
    if kind == 2:
        if eid == robot.id:
            (x, y, th), _ = pose_of(db, eid, "robot")
            return Goal(x, y, th, f"its own pose (robot {eid})")
        (x, y, th), defn = approach_of(db, eid, robot)
        return Goal(x, y, th, f"approach pose of robot {label(defn, eid)} for {robot.name}")
    if kind == 7:
        fid, _ = object_furniture(db, eid)
        (x, y, th), fdefn = approach_of(db, fid, robot)
        odefn = db.definition(eid)
        return Goal(x, y, th, f"approach pose of furniture {label(fdefn, fid)} holding object "
                              f"{label(odefn, eid)} for {robot.name}")
    if kind == 1:
        defn = db.definition(eid)
        if defn is None:
            raise GoalError(f"unknown person id {eid}: not in the DB's ID table")
        person, _ = pose_of(db, eid, "person")
        x, y, th = facing_goal(person, is_free, what=f"person {label(defn, eid)}")
        return Goal(x, y, th, f"pose in front of person {label(defn, eid)}")
    defn = db.definition(eid)
    if defn is None:
        raise GoalError(f"unknown id {eid}: not in the DB's ID table")
    raise GoalError(f"9001 move: cannot move to {defn.get('type') or 'entity'} {label(defn, eid)}"
                    f" (use a furniture, robot, object or person id, or -1 x y th)")
