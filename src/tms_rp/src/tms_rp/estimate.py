"""What subtasks would cost a robot, without moving it (ROS-free; service /tms_rp/estimate).

From the robot's current VICON pose in the DB, each subtask in order is resolved the way its
execution resolves it and planned on the same grid with the same A* (other robots, people and
the wagon where they are now), each one starting where the previous one ends:

* 9001 move: the goal of SPEC §4 (:func:`tms_rp.goals.resolve_move`), the route to it;
* 9002 grasp: the route to the approach pose of the furniture holding the object (nothing if
  the robot is already there), plus the profile's ``grasp_time`` for the arm;
* 9003 give: the route to the pose in front of the person, plus ``give_time`` for the arm;
* 9006 random_move: the profile's nominal ``random_move_distance`` (the end pose is taken to be
  the start pose: the real one is random);
* 9007 sensing: 0 m, ``sensing_time``.

Time of a route: each step is one RC motion timed with the controller's own speed law
(:class:`tms_rp.robots.DriveModel`: limits, gains, tolerances; a holonomic base translates and
turns at once) plus RP's settle wait after it, plus the final approach. The arm's inverse
kinematics are not solved (too slow for an estimate), so a grasp the arm cannot reach is only
found when it runs.

Holding is followed along the list: a grasp while holding something, or a give with nothing
in the hand (now or after the earlier subtasks), is infeasible. When only the other robots, where
they stand now, make a goal unreachable, the estimate is made through them (they move) and the
message says so. Nothing is moved, nothing is written.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from tms_db.store import DbError
from tms_rp.goals import GoalError, approach_of, entity_id, label, object_furniture, resolve_move
from tms_rp.grid_map import MapError, raises
from tms_rp.interfaces import DbUnavailableError
from tms_rp.planner import PlanError, Waypoint, path_length, wrap
from tms_rp.robots import (
    GIVE,
    GRASP,
    MOVE,
    RANDOM_MOVE,
    SENSING,
    SUBTASK_NAMES,
    RobotProfile,
    UnknownRobot,
    profile,
)

if TYPE_CHECKING:
    from tms_rp.commands import RobotPlanning, Scene, _Robot

Pose = tuple[float, float, float]

AT_POSE = (0.05, math.radians(5.0))  # a robot this close to an approach pose is there already


class EstimateError(ValueError):
    """A subtask the robot cannot do from where it would be; the message says why."""


@dataclass(frozen=True)
class Estimate:
    """What rp_estimate answers."""

    result: int  # 1 feasible, 0 not
    path_length: float = 0.0  # m
    duration: float = 0.0  # s
    durations: list[float] = field(default_factory=list)  # s per subtask
    message: str = ""


@raises(EstimateError)
def route_duration(route: Sequence[Waypoint], prof: RobotProfile) -> float:
    """Seconds of the robots' clock that following ``route`` takes (see the module doc)."""
    drive = prof.drive
    total = 0.0
    for a, b in zip(route, route[1:], strict=False):
        dist = math.hypot(b.x - a.x, b.y - a.y)
        turn = abs(wrap(b.yaw - a.yaw))
        if prof.holonomic:
            t = max(drive.translate_time(dist), drive.turn_time(turn))
        elif b.kind == "turn":
            t = drive.turn_time(turn)
        else:
            t = drive.translate_time(dist)
        total += t + drive.step_overhead
    return total + (drive.arrive_overhead if len(route) > 1 else 0.0)


@raises(EstimateError)
def nominal_random_route(pose: Pose, distance: float, prof: RobotProfile) -> list[Waypoint]:
    """A typical 9006 route: ``distance`` to the side with an eighth of a turn (a differential
    base turns to face the way there, drives, and turns to the new heading)."""
    x, y, th = pose
    side = th + math.pi / 2
    gx, gy, gth = x + distance * math.cos(side), y + distance * math.sin(side), th + math.pi / 8
    if prof.holonomic:
        return [Waypoint(*pose), Waypoint(gx, gy, gth)]
    return [Waypoint(*pose), Waypoint(x, y, side, "turn"), Waypoint(gx, gy, side),
            Waypoint(gx, gy, gth, "turn")]


@raises(EstimateError)
def describe(command: int, args: Sequence[float]) -> str:
    """``9001 move 7001`` for messages."""
    name = SUBTASK_NAMES.get(command, "unknown")
    vals = " ".join(str(int(a)) if float(a).is_integer() else f"{a:g}" for a in args)
    return f"{command} {name}" + (f" {vals}" if vals else "")


class Estimator:
    """Estimates over a :class:`~tms_rp.commands.RobotPlanning` (its DB, grids and planner)."""

    def __init__(self, rp: RobotPlanning) -> None:
        self.rp = rp

    def estimate(self, robot_id: int, subtasks: Sequence[tuple[int, Sequence[float]]]
                 ) -> Estimate:
        """Cost of ``subtasks`` (command, args) in order for ``robot_id``; never raises."""
        try:
            prof = self.rp._profiles.get(robot_id) or profile(robot_id)
        except UnknownRobot as exc:
            return Estimate(0, message=str(exc))
        robot = self.rp._robots.get(prof.id)
        if robot is None:
            return Estimate(0, message=f"robot {prof.name} ({prof.id}) is not managed by this "
                                       f"planner")
        if not subtasks:
            return Estimate(0, message="no subtasks to estimate")
        try:
            pose = self.rp.robot_pose(robot)
            holding = self._holding(robot)
            scene = self.rp.scene(robot)  # "as now" for the whole list: read once
        except Exception as exc:  # no pose / DB down: nothing can be estimated
            return Estimate(0, message=f"robot {prof.name} ({prof.id}): {exc}")
        total_len, durations, notes = 0.0, [], []
        for i, (command, args) in enumerate(subtasks):
            what = f"subtask {i} ({describe(command, args)})"
            try:
                length, secs, pose, holding, note = self._one(
                    robot, int(command), [float(a) for a in args], pose, holding, scene)
            except (EstimateError, GoalError, PlanError, MapError, DbError, DbUnavailableError,
                    ValueError, TypeError) as exc:
                return Estimate(0, message=f"{what}: {exc}")
            except Exception as exc:  # a bug must still answer
                return Estimate(0, message=f"{what}: internal error {type(exc).__name__}: {exc}")
            total_len += length
            durations.append(secs)
            if note:
                notes.append(f"{what}: {note}")
        return Estimate(1, total_len, sum(durations), durations, "; ".join(notes))

    # ----------------------------------------------------------------- per subtask

    def _holding(self, robot: _Robot) -> int | None:
        if robot.held is not None:
            return robot.held
        for rec in self.rp._safe_by_type("object"):
            if int(rec.get("place", 0)) == robot.profile.id and int(rec.get("state", 0)) == 2:
                return int(rec["id"])
        return None

    def _route(self, robot: _Robot, start: Pose, goal: Pose, what: str, scene: Scene
               ) -> tuple[float, float, str]:
        """(metres, seconds, note) of the route from ``start`` to ``goal``."""
        try:
            route, _, through = self.rp.route_for(robot, start, goal, through_robots=True,
                                                  scene=scene)
        except PlanError as exc:
            raise EstimateError(f"cannot reach the {what}: {exc}") from None
        note = ""
        if through:
            names = ", ".join(r.name or str(r.id) for r in through)
            note = f"the way to the {what} is through where {names} stands now"
        return path_length(route), route_duration(route, robot.profile), note

    def _one(self, robot: _Robot, command: int, args: list[float], pose: Pose,
             holding: int | None, scene: Scene) -> tuple[float, float, Pose, int | None, str]:
        """(metres, seconds, end pose, object held after it, note) of one subtask."""
        prof, rp = robot.profile, self.rp
        name = SUBTASK_NAMES.get(command)
        if name is None:
            known = ", ".join(f"{k} {v}" for k, v in SUBTASK_NAMES.items())
            raise EstimateError(f"unknown command {command} (known: {known})")
        if not prof.can(command):
            raise EstimateError(f"{name} ({command}) is not supported by robot {prof.name} "
                                f"({prof.id})")
        if command == SENSING:
            for k, a in enumerate(args):
                eid = entity_id(a, k, "9007")
                if rp.db.definition(eid) is None:
                    raise EstimateError(f"unknown id {eid}: not in the DB's ID table")
            return 0.0, prof.sensing_time, pose, holding, ""
        if command == RANDOM_MOVE:
            d = prof.random_move_distance
            return d, route_duration(nominal_random_route(pose, d, prof), prof), pose, \
                holding, ""
        if command == MOVE:
            grid = rp.grid_for(robot, scene=scene)
            goal = resolve_move(args, prof, rp.db, rp.stand_free(robot, grid))
            length, secs, note = self._route(robot, pose, goal.pose, goal.what, scene)
            return length, secs, goal.pose, holding, note
        if command == GRASP:
            oid = self._one_id(args, "9002 grasp", 7, "an object")
            if holding is not None:
                raise EstimateError(f"{prof.name} would already hold object {holding}")
            fid, _ = object_furniture(rp.db, oid)
            approach, fdefn = approach_of(rp.db, fid, prof)
            length, secs, note = 0.0, 0.0, ""
            if math.dist(pose[:2], approach[:2]) > AT_POSE[0] or \
                    abs(wrap(pose[2] - approach[2])) > AT_POSE[1]:
                length, secs, note = self._route(
                    robot, pose, approach, f"approach pose of furniture {label(fdefn, fid)}",
                    scene)
                pose = approach
            return length, secs + prof.grasp_time, pose, oid, note
        if command == GIVE:
            uid = self._one_id(args, "9003 give", 1, "a person")
            if rp.db.definition(uid) is None:
                raise EstimateError(f"unknown person id {uid}: not in the DB's ID table")
            if holding is None:
                raise EstimateError(f"{prof.name} would hold no object to give")
            grid = rp.grid_for(robot, scene=scene)
            goal = resolve_move([uid], prof, rp.db, rp.stand_free(robot, grid))
            length, secs, note = self._route(robot, pose, goal.pose, goal.what, scene)
            return length, secs + prof.give_time, goal.pose, None, note
        raise EstimateError(f"{name} ({command}) cannot be estimated")

    @staticmethod
    def _one_id(args: list[float], command: str, kind: int, what: str) -> int:
        if len(args) != 1:
            raise EstimateError(f"{command}: expected one {what} id, got {len(args)} arguments")
        eid = entity_id(args[0], 0, command)
        if eid // 1000 != kind:
            raise EstimateError(f"{command}: {eid} is not {what} id ({kind}xxx)")
        return eid
