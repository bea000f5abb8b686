"""The subtasks of rp_cmd as plain logic over injected interfaces (ROS-free).

:class:`RobotPlanning` executes one command for one robot: 9001 move, 9002 grasp, 9003 give,
9006 random_move, 9007 sensing (9004 open / 9005 close: no robot here supports them). Everything
it knows about the room comes from the DB (poses, definitions, where objects are) and the world
file's static map; it acts only through a :class:`~tms_rp.interfaces.Controller` per robot and
the simulator's attach/detach. Every failure is an :class:`Outcome` with result 0 and a message
naming what failed, and the robot is stopped. Commands for different robots may run at the same
time (one lock per robot); a second command for a busy robot is refused at once.

Besides: :meth:`RobotPlanning.stop` interrupts a robot's running command at once (a per-robot
stop flag every motion checks, and an RC stop right away); :meth:`RobotPlanning.estimate` says
what a list of subtasks would cost a robot without moving it (:mod:`tms_rp.estimate`). While a
robot follows a route, a watcher checks the way ahead against the other robots' current poses
(:mod:`tms_rp.traffic`): when one is in the way the robot stops, waits or replans, and gives up
after ``block_timeout``. Deadlock rule: of two robots in each other's way the one with the
higher id yields (replans around the other at once); the lower id waits ``yield_wait`` for the
way to clear before it replans too. A give picks its hand-over spot with the other robots in view
(:func:`tms_rp.handover.choose_spot`: away from where they stand and where their moves are
heading, the spot claimed as it is chosen), so two robots giving to one person stand side by
side instead of waiting for each other.
"""
from __future__ import annotations

import math
import random
import threading
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from tms_db.store import DbError
from tms_rp.estimate import Estimate, Estimator
from tms_rp.goals import (
    Goal,
    GoalError,
    entity_id,
    label,
    object_furniture,
    pose_of,
    resolve_move,
)
from tms_rp.grid_map import Disc, GridMap, MapError, Rect, Room, Shape
from tms_rp.handover import (
    HANDOVER_GAP,
    WAY_CLEAR,
    WAY_NONE,
    WAY_WAIT,
    choose_spot,
    handover_candidates,
)
from tms_rp.ik import ArmIk, IkError, IkSolution, to_base, to_world
from tms_rp.interfaces import (
    VICON,
    Clock,
    Controller,
    Db,
    DbPoses,
    DbUnavailableError,
    Poses,
    RcError,
    Record,
    Sim,
    SimError,
)
from tms_rp.planner import Footprint, PlanError, Waypoint, path_length, plan_route, wrap
from tms_rp.robots import (
    GIVE,
    GRASP,
    MOVE,
    PROFILES,
    RANDOM_MOVE,
    SENSING,
    SUBTASK_NAMES,
    RobotProfile,
    UnknownRobot,
    profile,
)
from tms_rp.traffic import Blocker, find_blocker, route_clearance

__all__ = ["Outcome", "RobotPlanning", "RpConfig", "RpError", "StopOutcome"]

Route = list[Waypoint]
PlanHook = Callable[[RobotProfile, Sequence[Waypoint]], None]


class RpError(RuntimeError):
    """A subtask failed; the message says why."""


class Stopped(Exception):
    """The robot's command was interrupted by a stop request (not an error of the command)."""


@dataclass(frozen=True)
class Scene:
    """The things that move, at one moment: the other robots' footprints (as they are) and the
    rest (people, movable furniture, robots RP does not drive)."""

    robots: tuple[Rect, ...]
    others: tuple[Shape, ...]


class RobotsInTheWay(PlanError):
    """No path now, but there would be one without the other robots where they stand."""

    def __init__(self, message: str, robots: list[Rect]) -> None:
        super().__init__(message)
        self.robots = robots

    @property
    def names(self) -> str:
        return ", ".join(r.name or str(r.id) for r in self.robots) or "another robot"


@dataclass(frozen=True)
class Outcome:
    """What rp_cmd answers."""

    result: int  # 1 ok, 0 failed
    val: list[float] = field(default_factory=list)
    message: str = ""


@dataclass(frozen=True)
class StopOutcome:
    """What rp_stop answers."""

    result: int  # 1 stopped (or was idle), 0 failed
    message: str
    interrupted: int  # 1 if a running command was interrupted


@dataclass
class RpConfig:
    """Tolerances and motion parameters (m, rad, s of the robots' clock)."""

    pos_tol: float = 0.02
    yaw_tol: float = math.radians(3.0)
    max_corrections: int = 6  # final-approach corrections before giving up
    settle: float = 0.25  # wait after a motion before reading the DB pose
    settle_step: float = 0.15  # between two reads that must agree
    settle_timeout: float = 3.0  # give up waiting for the DB pose to stand still
    pregrasp_back: float = 0.12  # pre-grasp point this far back from the object, along the
    # hand's approach
    line_step: float = 0.04  # straight hand motions are cut into IK points this far apart
    lift: float = 0.05  # lift the object this much after closing the hand
    attach_distance: float = 0.06  # the sim attaches if the object is this close to the hand
    backoff: float = 0.30  # a differential robot backs off this much to fix a lateral error
    random_radius: tuple[float, float] = (0.3, 0.6)  # random_move distance range
    random_tries: int = 60
    seed: int = 0
    # other robots on the way (tms_rp.traffic); times in s of the robots' clock
    watch: bool = True  # check the way ahead while a route step runs
    watch_period: float = 0.05  # between two checks
    lookahead: float = 1.0  # m of the route ahead that are checked
    block_margin: float = 0.05  # m: a robot nearer than this to the way ahead blocks it
    robot_gap: float = 0.10  # m kept from other robots when planning (if there is room)
    yield_wait: float = 2.0  # the robot with the lower id waits this long for the way to clear
    replan_every: float = 0.5  # while no way around the robots in the way exists
    block_timeout: float = 30.0  # blocked this long: the move fails
    # give (tms_rp.handover.choose_spot)
    handover_gap: float = HANDOVER_GAP  # m a hand-over spot keeps from other robots and goals
    reach_points: int = 12  # hand-over points tried per spot when checking the arm's reach


@dataclass
class _Robot:
    """Per-robot state: profile, controller, its maps and IK, the command lock."""

    profile: RobotProfile
    controller: Controller | None
    lock: threading.Lock = field(default_factory=threading.Lock)
    busy_with: str = ""
    ik: ArmIk | None = None
    held: int | None = None  # object id held, as far as RP knows
    rng: random.Random = field(default_factory=random.Random)
    # stop requests: set by stop() while a command runs, cleared when the next one starts
    state: threading.Lock = field(default_factory=threading.Lock)
    stop_event: threading.Event = field(default_factory=threading.Event)
    stop_reason: str = ""

    def check_stop(self) -> None:
        """Raise Stopped if a stop request interrupted the running command."""
        if self.stop_event.is_set():
            raise Stopped(self.stop_reason)


class _Guarded:
    """A robot's controller as its running command uses it: each call first checks the stop
    flag, and a call that a stop request interrupted ends the command as stopped."""

    def __init__(self, robot: _Robot) -> None:
        self._robot = robot

    def __getattr__(self, name: str) -> Callable[..., None]:
        robot = self._robot
        fn = getattr(robot.controller, name)

        def call(*args: object) -> None:
            robot.check_stop()
            try:
                fn(*args)
            except RcError:
                robot.check_stop()  # the RC motion ended because of the stop request
                raise

        return call


class RobotPlanning:
    """rp_cmd's logic. Thread-safe: one command per robot at a time, robots in parallel."""

    def __init__(self, room: Room, db: Db, controllers: Mapping[int, Controller], sim: Sim,
                 clock: Clock, ik_factory: Callable[[RobotProfile], ArmIk] | None = None,
                 config: RpConfig | None = None, profiles: Mapping[int, RobotProfile] | None = None,
                 log: Callable[[str], None] | None = None, poses: Poses | None = None,
                 on_plan: PlanHook | None = None) -> None:
        """``poses``: the robots' freshest poses for the traffic watch (default: the DB's VICON
        records); ``on_plan(profile, route)`` is called whenever a move is planned or replanned."""
        self.room, self.db, self.sim, self.clock = room, db, sim, clock
        self.config = config or RpConfig()
        self.ik_factory = ik_factory
        self.log = log or (lambda msg: None)
        self.poses: Poses = poses or DbPoses(db)
        self.on_plan = on_plan
        self._profiles = dict(profiles or PROFILES)
        self._robots: dict[int, _Robot] = {}
        self._init_lock = threading.Lock()
        self._base: GridMap | None = None
        self._grids: dict[tuple, GridMap] = {}  # per robot and obstacles (a few recent ones)
        self._routes: dict[tuple, Route | PlanError] = {}  # per grid, start and goal
        self._grid_lock = threading.Lock()
        # where each robot's running move is heading (hand-over spots claimed before the move)
        self._heading: dict[int, tuple[float, float, float]] = {}
        self._spot_lock = threading.Lock()  # choosing a hand-over spot and claiming it: atomic
        self._reach: dict[tuple, bool] = {}  # arm reach per robot and base-frame target
        for rid, prof in self._profiles.items():
            rng = random.Random(self.config.seed * 100003 + rid)
            self._robots[rid] = _Robot(prof, controllers.get(rid), rng=rng)
        self.estimator = Estimator(self)

    # ----------------------------------------------------------------- entry point

    def execute(self, command: int, robot_id: int, args: Sequence[float]) -> Outcome:
        """Run one rp_cmd request; never raises."""
        name = SUBTASK_NAMES.get(command)
        what = f"{name} ({command})" if name else f"command {command}"
        try:
            prof = self._profiles[robot_id] if robot_id in self._profiles else profile(robot_id)
        except UnknownRobot as exc:
            return Outcome(0, [], f"{what}: {exc}")
        robot = self._robots.get(prof.id)
        if robot is None:
            return Outcome(0, [], f"{what}: robot {prof.name} ({prof.id}) is not managed by "
                                  f"this planner")
        if name is None:
            known = ", ".join(f"{k} {v}" for k, v in SUBTASK_NAMES.items())
            return self._refuse(robot, f"unknown command {command} for robot {prof.name} "
                                       f"(known: {known})")
        if not prof.can(command):
            return self._refuse(robot, f"{what} is not supported by robot {prof.name} "
                                       f"({prof.id})")
        try:
            args = [float(a) for a in args]
        except (TypeError, ValueError):
            return self._refuse(robot, f"{what}: arguments {list(args)!r} are not numbers")
        if command == SENSING:  # read-only: runs alongside the robot's other subtasks
            return self._guard(robot, name, lambda: self._sensing(robot, args), stop=False)
        if robot.controller is None:
            return Outcome(0, [], f"{what}: no controller for robot {prof.name}")
        if not robot.lock.acquire(blocking=False):
            # not stopped: the robot is doing its current command
            return Outcome(0, [], f"{what}: robot busy: {prof.name} ({prof.id}) is executing "
                                  f"{robot.busy_with}")
        try:
            with robot.state:
                robot.stop_event.clear()  # a stop before this command does not end it
                robot.busy_with = f"{command} {name}"
            handler = {MOVE: self._move_cmd, GRASP: self._grasp_cmd, GIVE: self._give_cmd,
                       RANDOM_MOVE: self._random_move_cmd}[command]
            return self._guard(robot, name, lambda: handler(robot, args))
        finally:
            with robot.state:
                robot.busy_with = ""
            robot.lock.release()

    def stop(self, robot_id: int, reason: str = "") -> StopOutcome:
        """Stop ``robot_id`` now: its running command (if any) ends with result 0 "stopped:
        <reason>", and its controller is told to stand still right away, from this thread (not
        when the command's loop notices). Never raises."""
        try:
            prof = self._profiles[robot_id] if robot_id in self._profiles else profile(robot_id)
        except UnknownRobot as exc:
            return StopOutcome(0, f"stop: {exc}", 0)
        robot = self._robots.get(prof.id)
        if robot is None or robot.controller is None:
            return StopOutcome(0, f"stop: no controller for robot {prof.name} ({prof.id})", 0)
        why = reason.strip() or "stop requested"
        with robot.state:
            running = robot.busy_with
            if running:
                robot.stop_reason = why
                robot.stop_event.set()
        try:
            robot.controller.stop()
        except Exception as exc:  # the command still ends at its next check of the flag
            self.log(f"stop {prof.name}: the controller did not stop: {exc}")
            return StopOutcome(0, f"stop {prof.name}: the controller did not stop: {exc}",
                               int(bool(running)))
        self.log(f"stop {prof.name}: {why}" + (f" (interrupted {running})" if running else
                                               " (was idle)"))
        if running:
            # an RC motion the command started just before the flag was set would not have
            # been running for the stop above: stop again until the command has ended
            threading.Thread(target=self._stop_until_ended, args=(robot,), daemon=True,
                             name=f"stop {prof.name}").start()
            return StopOutcome(1, f"{prof.name} stopped, interrupted {running}", 1)
        return StopOutcome(1, f"{prof.name} stopped (it was idle)", 0)

    def _stop_until_ended(self, robot: _Robot, period: float = 0.05, bound: float = 5.0) -> None:
        """Repeat the RC stop every ``period`` (wall s) while the stopped command still runs
        (bounded); a new command clears the flag and ends this."""
        end = time.monotonic() + bound
        while time.monotonic() < end:
            time.sleep(period)
            with robot.state:
                if not (robot.busy_with and robot.stop_event.is_set()):
                    return
            try:
                robot.controller.stop()  # type: ignore[union-attr]
            except Exception as exc:  # logged; the first stop's answer was the result
                self.log(f"stop {robot.profile.name}: repeated stop failed: {exc}")

    def estimate(self, robot_id: int, subtasks: Sequence[tuple[int, Sequence[float]]]
                 ) -> Estimate:
        """What ``subtasks`` (command, args) in order would cost ``robot_id`` from its current
        pose, without moving anything (:class:`tms_rp.estimate.Estimator`). Never raises."""
        return self.estimator.estimate(robot_id, subtasks)

    def _ctl(self, robot: _Robot) -> Controller:
        """The robot's controller, checking its stop flag on every call."""
        return _Guarded(robot)  # type: ignore[return-value]

    def _refuse(self, robot: _Robot, message: str) -> Outcome:
        """A request refused before it started: stop the robot unless it is busy with another
        command (stopping would break that one), answer result 0."""
        if robot.controller is not None and robot.lock.acquire(blocking=False):
            try:
                robot.controller.stop()
            except Exception as exc:  # report both
                message += f" (and stopping the robot failed: {exc})"
            finally:
                robot.lock.release()
        self.log(message)
        return Outcome(0, [], message)

    def _guard(self, robot: _Robot, name: str, body: Callable[[], list[float]],
               stop: bool = True) -> Outcome:
        """Run ``body``; on any failure stop the robot and answer result 0 with the reason."""
        wall0, sim0 = time.monotonic(), self._now()
        try:
            val = body()
        except Stopped as exc:
            # the stop request already told the controller to stand still
            message = f"stopped: {exc}"
            self.log(f"{name} {robot.profile.name}: {message}")
            return Outcome(0, [], message)
        except (GoalError, PlanError, IkError, RcError, SimError, RpError, MapError, DbError,
                DbUnavailableError, ValueError) as exc:
            message = f"{name} {robot.profile.name}: {exc}"
        except Exception as exc:  # a bug must still answer, and stop the robot
            message = f"{name} {robot.profile.name}: internal error {type(exc).__name__}: {exc}"
            self.log(traceback.format_exc())
        else:
            self.log(f"{name} {robot.profile.name}: ok in {self._now() - sim0:.2f} s sim, "
                     f"{time.monotonic() - wall0:.2f} s wall")
            return Outcome(1, val, "")
        if stop and robot.stop_event.is_set():  # failed because a stop request cut it short
            message = f"stopped: {robot.stop_reason}"
            self.log(f"{name} {robot.profile.name}: {message}")
            return Outcome(0, [], message)
        if stop and robot.controller is not None:
            try:
                robot.controller.stop()
            except Exception as exc:  # report both; the first failure is the cause
                message += f" (and stopping the robot failed: {exc})"
        self.log(message)
        return Outcome(0, [], message)

    def _now(self) -> float:
        try:
            return float(self.clock.now())
        except Exception:
            return 0.0

    # ----------------------------------------------------------------- DB reads

    def robot_pose(self, robot: _Robot) -> tuple[float, float, float]:
        """The robot's VICON pose from the DB."""
        rec = self.db.current(robot.profile.id, VICON)
        if rec is None:
            raise RpError(f"no VICON pose (sensor {VICON}) of robot {robot.profile.id} in the DB")
        return (float(rec["x"]), float(rec["y"]), float(rec["ry"]))

    def _settled_pose(self, robot: _Robot) -> tuple[float, float, float]:
        """The DB pose once it stands still (the sensing node writes at ~10 Hz)."""
        cfg = self.config
        self._sleep(robot, cfg.settle)
        last = self.robot_pose(robot)
        waited = cfg.settle
        while waited < cfg.settle_timeout:
            self._sleep(robot, cfg.settle_step)
            waited += cfg.settle_step
            pose = self.robot_pose(robot)
            if math.dist(pose[:2], last[:2]) < 0.001 and abs(wrap(pose[2] - last[2])) < 0.002:
                return pose
            last = pose
        return last

    def _sleep(self, robot: _Robot, seconds: float) -> None:
        """Wait on the robots' clock; Stopped as soon as a stop request comes (checked at least
        every watch period)."""
        step = max(self.config.watch_period, 1e-3)
        left = seconds
        while left > 1e-9:
            robot.check_stop()
            self.clock.sleep(min(step, left))
            left -= step
        robot.check_stop()

    def other_robots(self, robot: _Robot, gap: float = 0.0) -> list[Rect]:
        """The footprints (grown by ``gap`` on each side) of the other robots RP knows, where
        they are now (the freshest poses: VICON)."""
        out = []
        for rid, other in self._profiles.items():
            if rid == robot.profile.id:
                continue
            pose = self.poses.pose(rid)
            if pose is not None:
                out.append(Rect(pose[0], pose[1], pose[2], other.length + 2 * gap,
                                other.width + 2 * gap, rid, other.name))
        return out

    def scene(self, robot: _Robot) -> Scene:
        """Things that move, where they are now (robots: the freshest poses; the rest: the
        DB): the other robots' footprints, people, movable furniture."""
        others: list[Shape] = []
        for rec in self._safe_by_type("robot"):
            rid = int(rec["id"])
            if rid == robot.profile.id or rid in self._profiles:
                continue
            pose = self.db.current(rid, VICON)  # a robot RP does not drive: a disc
            if pose is not None:
                others.append(Disc(pose["x"], pose["y"], 0.4, rid, str(rec.get("name", ""))))
        for rec in self._safe_by_type("person"):
            pid = int(rec["id"])
            pose = self.db.current(pid, VICON) or self.db.current(pid)
            if pose is not None:
                others.append(Disc(pose["x"], pose["y"], self.room.person_radius, pid,
                                   str(rec.get("name", ""))))
        for fid in sorted(self.room.movable):
            f = self.room.furniture_by_id(fid)
            pose = self.db.current(fid, VICON) or self.db.current(fid)
            if f is None:
                continue
            if pose is None:
                others.append(f)
            else:
                others.append(Rect(pose["x"], pose["y"], pose["ry"], f.sx, f.sy, fid, f.name))
        return Scene(tuple(self.other_robots(robot)), tuple(others))

    def _obstacles(self, robot: _Robot, gap: float = 0.0, robots: bool = True,
                   scene: Scene | None = None) -> list[Shape]:
        """The scene's shapes: other robots grown by ``gap`` (no robots if not ``robots``)."""
        sc = scene or self.scene(robot)
        if not robots:
            return [o for o in sc.others if not 2000 <= o.id < 3000]
        grown = [Rect(r.cx, r.cy, r.yaw, r.sx + 2 * gap, r.sy + 2 * gap, r.id, r.name)
                 for r in sc.robots]
        return [*grown, *sc.others]

    def _safe_by_type(self, type: str) -> list[Record]:
        try:
            return list(self.db.by_type(type))
        except (DbError, ValueError):
            return []

    def footprint(self, robot: _Robot) -> Footprint:
        return Footprint(robot.profile.length, robot.profile.width, robot.profile.margin)

    def grid_for(self, robot: _Robot, gap: float | None = None, robots: bool = True,
                 scene: Scene | None = None) -> GridMap:
        """The room map as this robot sees it, with the moving obstacles where they are now
        (``scene``, default: read now; other robots grown by ``gap``, default ``robot_gap``;
        none if not ``robots``). Grids are cached per robot and obstacle set, and so are the
        routes planned on them: estimates for every robot stay cheap."""
        with self._init_lock:
            if self._base is None:
                self._base = self.room.grid(0.0, skip=self.room.movable)
        gap = self.config.robot_gap if gap is None else gap
        shapes = self._obstacles(robot, gap, robots, scene)
        key = (robot.profile.id, tuple(shapes))
        with self._grid_lock:
            grid = self._grids.get(key)
            if grid is not None:
                self._grids[key] = self._grids.pop(key)  # most recently used last
                return grid
        grid = self.footprint(robot).grid(self._base.with_shapes(shapes))
        grid.cache_key = key  # type: ignore[attr-defined]  # names its routes in the cache
        with self._grid_lock:
            self._grids[key] = grid
            while len(self._grids) > 4 * len(self._robots):
                self._grids.pop(next(iter(self._grids)))
        return grid

    def plan_on(self, grid: GridMap, robot: _Robot, start: tuple[float, float, float],
                goal: tuple[float, float, float]) -> Route:
        """plan_route for this robot on a grid of :meth:`grid_for`, cached (PlanError too)."""
        fp, holonomic = self.footprint(robot), robot.profile.holonomic
        gkey = getattr(grid, "cache_key", None)
        if gkey is None:
            return plan_route(grid, start, goal, fp, holonomic)
        key = (gkey, tuple(round(v, 4) for v in start), tuple(round(v, 4) for v in goal))
        with self._grid_lock:
            hit = self._routes.pop(key, None)
            if hit is not None:
                self._routes[key] = hit
        if hit is None:
            try:
                hit = plan_route(grid, start, goal, fp, holonomic)
            except PlanError as exc:
                hit = exc
            with self._grid_lock:
                self._routes[key] = hit
                while len(self._routes) > 64:
                    self._routes.pop(next(iter(self._routes)))
        if isinstance(hit, PlanError):
            raise PlanError(str(hit))
        return list(hit)

    def _ik(self, robot: _Robot) -> ArmIk:
        with self._init_lock:
            if robot.ik is None:
                if self.ik_factory is None:
                    raise RpError("no IK available (no robot models loaded)")
                robot.ik = self.ik_factory(robot.profile)
        return robot.ik

    def stand_free(self, robot: _Robot, grid: GridMap) -> Callable[[tuple[float, float, float]],
                                                                    bool]:
        """Whether the robot may stand at a pose: its footprint fits with the margin and its
        centre is on the map."""
        prof = robot.profile

        def free(pose: tuple[float, float, float]) -> bool:
            return grid.free(pose[0], pose[1]) and grid.footprint_free(
                *pose, prof.length, prof.width, prof.margin)

        return free

    # ----------------------------------------------------------------- move

    def _move_cmd(self, robot: _Robot, args: list[float]) -> list[float]:
        grid = self.grid_for(robot)
        goal = resolve_move(args, robot.profile, self.db, self.stand_free(robot, grid))
        return list(self.move_to(robot, goal, grid))

    def route_for(self, robot: _Robot, start: tuple[float, float, float],
                  goal: tuple[float, float, float], through_robots: bool = False,
                  scene: Scene | None = None) -> tuple[Route, GridMap, list[Rect]]:
        """A route from ``start`` to ``goal`` around everything where it is now, keeping
        ``robot_gap`` from the other robots if there is room (else only the margin): (route,
        the grid it was planned on, []). If only the other robots stand in the way:
        RobotsInTheWay, or with ``through_robots`` the route ignoring them and the robots it
        passes through. PlanError if there is no way even without them."""
        fp, holonomic = self.footprint(robot), robot.profile.holonomic
        scene = scene or self.scene(robot)
        first: PlanError | None = None
        for gap in dict.fromkeys((self.config.robot_gap, 0.0)):
            grid = self.grid_for(robot, gap, scene=scene)
            try:
                return self.plan_on(grid, robot, start, goal), grid, []
            except PlanError as exc:
                first = first or exc
        free = self.grid_for(robot, robots=False, scene=scene)
        route = self.plan_on(free, robot, start, goal)  # PlanError: the room is the cause
        others = list(scene.robots)
        robots = [o for o in others if route_clearance(route, fp, holonomic, o) < fp.margin]
        robots = robots or others
        if through_robots:
            return route, free, robots
        raise RobotsInTheWay(str(first), robots)

    def _plan(self, robot: _Robot, start: tuple[float, float, float], goal: Goal,
              since: float | None = None) -> tuple[Route, GridMap, dict[int, float]]:
        """:meth:`route_for`, waiting (bounded by ``block_timeout`` from ``since``) while only
        other robots make the goal unreachable; publishes the route. Also returns the route's
        clearance to each other robot (what the traffic watch tolerates)."""
        cfg = self.config
        t0 = self._now() if since is None else since
        while True:
            try:
                route, grid, _ = self.route_for(robot, start, goal.pose)
                break
            except RobotsInTheWay as exc:
                waited = self._now() - t0
                if waited >= cfg.block_timeout:
                    raise RpError(f"blocked by {exc.names} for {waited:.0f} s: the {goal.what} "
                                  f"cannot be reached while it stands there ({exc})") from None
                self._sleep(robot, cfg.replan_every)
                start = self.robot_pose(robot)
            except PlanError as exc:
                raise RpError(f"cannot reach the goal, the {goal.what}: {exc}") from None
        fp = self.footprint(robot)
        planned = {o.id: route_clearance(route, fp, robot.profile.holonomic, o)
                   for o in self.other_robots(robot)}
        if self.on_plan is not None:
            try:
                self.on_plan(robot.profile, route)
            except Exception as exc:  # showing the plan must not break the move
                self.log(f"move {robot.profile.name}: plan not published: {exc}")
        return route, grid, planned

    def move_to(self, robot: _Robot, goal: Goal,
                grid: GridMap | None = None) -> tuple[float, float, float]:
        """Plan from the DB pose to ``goal`` around everything where it is now, follow the
        route through RC while watching the way ahead (other robots in it: stop, wait or
        replan, see the module doc), then correct on the DB pose until within the tolerances.
        Returns the final DB pose. (``grid``: unused, the route is planned on a fresh one.)
        While it runs, ``goal`` is where the robot is heading: other robots' hand-over spots
        keep off it."""
        with self._spot_lock:
            self._heading[robot.profile.id] = goal.pose
        try:
            return self._move_to(robot, goal)
        finally:
            with self._spot_lock:
                self._heading.pop(robot.profile.id, None)

    def _move_to(self, robot: _Robot, goal: Goal) -> tuple[float, float, float]:
        prof = robot.profile
        start = self._settled_pose(robot)
        route, grid, planned = self._plan(robot, start, goal)
        self.log(f"move {prof.name}: to the {goal.what} ({goal.x:.3f}, {goal.y:.3f}, "
                 f"{goal.yaw:.3f}) in {len(route) - 1} step(s), {path_length(route):.2f} m")
        pose, i = start, 1
        since: float | None = None  # when the robot got blocked (None: it is not)
        while i < len(route):
            blocker = self._blocker(robot, route, i, planned, pose)
            if blocker is None:
                blocker = self._watched_step(robot, pose, route, i, planned)
                pose = self._settled_pose(robot)
                if blocker is None:
                    i, since = i + 1, None
                    continue
            since = self._now() if since is None else since
            self.log(f"move {prof.name}: {blocker.name} in the way, {blocker.distance:.2f} m "
                     f"from the path {blocker.along:.2f} m ahead")
            route, grid, planned = self._unblock(robot, goal, blocker, since, route, i, planned)
            pose, i = route[0].pose, 1
            self.log(f"move {prof.name}: replanned from ({pose[0]:.3f}, {pose[1]:.3f}) in "
                     f"{len(route) - 1} step(s), {path_length(route):.2f} m")
        return self._final_approach(robot, goal, pose, grid)

    def _blocker(self, robot: _Robot, route: Route, index: int, planned: dict[int, float],
                 pose: tuple[float, float, float] | None = None) -> Blocker | None:
        """The robot in the way of ``route[index:]`` from where the robot is now, or None."""
        here = self.poses.pose(robot.profile.id) or pose
        if here is None:
            return None
        cfg = self.config
        return find_blocker(here, route, index, self.footprint(robot), robot.profile.holonomic,
                            self.other_robots(robot), cfg.block_margin, cfg.lookahead, planned)

    def _watched_step(self, robot: _Robot, pose: tuple[float, float, float], route: Route,
                      index: int, planned: dict[int, float]) -> Blocker | None:
        """Route step ``index`` through RC while a watcher checks the way ahead every
        ``watch_period``; a robot getting in the way stops the step: then it is returned."""
        cfg = self.config
        if not cfg.watch or not self.other_robots(robot):
            self._step(robot, pose, route[index])
            return None
        done = threading.Event()
        found: list[Blocker] = []

        def watch() -> None:
            while not done.is_set():
                try:
                    blocker = self._blocker(robot, route, index, planned)
                except Exception as exc:  # a watch that cannot see does not stop the robot
                    self.log(f"move {robot.profile.name}: traffic watch: {exc}")
                    blocker = None
                if blocker is not None:
                    found.append(blocker)
                    try:  # again every period until the step has ended
                        robot.controller.stop()  # type: ignore[union-attr]
                    except Exception as exc:
                        self.log(f"move {robot.profile.name}: stop for {blocker.name}: {exc}")
                try:
                    self.clock.sleep(cfg.watch_period)
                except RuntimeError:
                    return  # the clock is dead: the step itself will fail
                done.wait(0.002)  # a fake clock's sleep does not block

        watcher = threading.Thread(target=watch, name=f"watch {robot.profile.name}",
                                   daemon=True)
        watcher.start()
        try:
            self._step(robot, pose, route[index])
        except RcError:
            if not found:
                raise
        finally:
            done.set()
            watcher.join(5.0)
        return found[0] if found else None

    def _unblock(self, robot: _Robot, goal: Goal, blocker: Blocker, since: float, route: Route,
                 index: int, planned: dict[int, float]
                 ) -> tuple[Route, GridMap, dict[int, float]]:
        """The robot stands, ``blocker`` in its way since ``since``: a new route once there is
        a clear one. The lower id waits up to ``yield_wait`` for the way to clear; the higher
        id replans around at once; after ``block_timeout`` RpError "blocked by <name>"."""
        cfg = self.config
        yields = robot.profile.id > blocker.id
        while not yields and self._now() - since < cfg.yield_wait:
            self._sleep(robot, cfg.watch_period)
            ahead = self._blocker(robot, route, index, planned)
            if ahead is None:
                break  # the other robot made way
            blocker = ahead
        while True:
            waited = self._now() - since
            if waited >= cfg.block_timeout:
                raise RpError(f"blocked by {blocker.name} for {waited:.0f} s")
            new, grid, new_planned = self._plan(robot, self.robot_pose(robot), goal, since)
            ahead = self._blocker(robot, new, 1, new_planned, new[0].pose)
            if ahead is None:
                return new, grid, new_planned
            blocker = ahead
            self._sleep(robot, cfg.replan_every)

    def _step(self, robot: _Robot, pose: tuple[float, float, float], wp: Waypoint) -> None:
        """One route step from ``pose`` (the DB pose): a translation or a turn in place."""
        ctl = self._ctl(robot)
        ex, ey = wp.x - pose[0], wp.y - pose[1]
        dth = wrap(wp.yaw - pose[2])
        if robot.profile.holonomic:
            # the target pose in base_link; residuals of earlier steps are corrected on the way
            c, s = math.cos(pose[2]), math.sin(pose[2])
            dx, dy = c * ex + s * ey, -s * ex + c * ey
            if math.hypot(dx, dy) > 1e-3 or abs(dth) > 1e-3:
                ctl.move_relative(dx, dy, dth)
            return
        if wp.kind == "turn":
            if abs(dth) > 1e-3:
                ctl.turn(dth)
            return
        dist = math.hypot(ex, ey)
        if dist < 1e-3:
            return
        # face the target (a small correction of the planned heading), forward or backward
        heading = math.atan2(ey, ex)
        if abs(wrap(heading - wp.yaw)) > math.pi / 2:
            heading, dist = wrap(heading + math.pi), -dist
        turn = wrap(heading - pose[2])
        if abs(turn) > math.radians(0.5) and abs(dist) > 0.05:
            ctl.turn(turn)
        ctl.drive(dist)

    def _final_approach(self, robot: _Robot, goal: Goal, pose: tuple[float, float, float],
                        grid: GridMap) -> tuple[float, float, float]:
        cfg = self.config
        ctl = self._ctl(robot)
        fp = self.footprint(robot)
        for attempt in range(cfg.max_corrections + 1):
            ex, ey = goal.x - pose[0], goal.y - pose[1]
            eth = wrap(goal.yaw - pose[2])
            if math.hypot(ex, ey) <= cfg.pos_tol and abs(eth) <= cfg.yaw_tol:
                return pose
            if attempt == cfg.max_corrections:
                break
            if robot.profile.holonomic:
                c, s = math.cos(pose[2]), math.sin(pose[2])
                ctl.move_relative(c * ex + s * ey, -s * ex + c * ey, eth)
                pose = self._settled_pose(robot)
                continue
            c, s = math.cos(pose[2]), math.sin(pose[2])
            along, side = c * ex + s * ey, -s * ex + c * ey
            if abs(side) <= cfg.pos_tol * 0.5:
                # on the line: drive along the heading, then turn
                if abs(along) > cfg.pos_tol * 0.25:
                    ctl.drive(along)
                if abs(eth) > cfg.yaw_tol * 0.3:
                    ctl.turn(eth)
                pose = self._settled_pose(robot)
                continue
            # off the line: a small turn-drive-turn route (checked on the map), or a back-off
            try:
                route = plan_route(grid, pose, goal.pose, fp, False)
            except PlanError as exc:
                raise RpError(f"cannot correct the final approach to the {goal.what}: {exc}"
                              ) from None
            if len(route) > 4 or abs(along) < 0.05:
                self._backoff(robot, pose, grid)
                pose = self._settled_pose(robot)
                route = [Waypoint(*pose), Waypoint(goal.x, goal.y, math.atan2(
                    goal.y - pose[1], goal.x - pose[0])), Waypoint(*goal.pose, "turn")]
            for wp in route[1:]:
                self._step(robot, pose, wp)
                pose = self._settled_pose(robot)
        d = math.hypot(goal.x - pose[0], goal.y - pose[1])
        e = math.degrees(abs(wrap(goal.yaw - pose[2])))
        raise RpError(f"did not arrive at the {goal.what} within {cfg.pos_tol * 100:.0f} cm and "
                      f"{math.degrees(cfg.yaw_tol):.0f} deg after {cfg.max_corrections} "
                      f"corrections: at ({pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f}), "
                      f"{d * 100:.1f} cm and {e:.1f} deg off")

    def _backoff(self, robot: _Robot, pose: tuple[float, float, float], grid: GridMap) -> None:
        """Drive straight back (if that is free) so a lateral error becomes a small angle."""
        ctl = self._ctl(robot)
        prof = robot.profile
        back = self.config.backoff
        bx, by = pose[0] - back * math.cos(pose[2]), pose[1] - back * math.sin(pose[2])
        if grid.sweep_free(pose[:2], (bx, by), pose[2], prof.length, prof.width, 0.005):
            ctl.drive(-back)

    # ----------------------------------------------------------------- random move

    def _random_move_cmd(self, robot: _Robot, args: list[float]) -> list[float]:
        grid = self.grid_for(robot)
        start = self._settled_pose(robot)
        lo, hi = self.config.random_radius
        free = self.stand_free(robot, grid)
        fp = self.footprint(robot)
        for _ in range(self.config.random_tries):
            r = robot.rng.uniform(lo, hi)
            a = robot.rng.uniform(-math.pi, math.pi)
            yaw = wrap(start[2] + robot.rng.uniform(-math.pi / 4, math.pi / 4))
            pose = (start[0] + r * math.cos(a), start[1] + r * math.sin(a), yaw)
            if not free(pose):
                continue
            try:
                plan_route(grid, start, pose, fp, robot.profile.holonomic)
            except PlanError:
                continue
            goal = Goal(*pose, f"random pose ({pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f})")
            return list(self.move_to(robot, goal, grid))
        raise RpError(f"no free reachable pose within {hi:.1f} m of ({start[0]:.2f}, "
                      f"{start[1]:.2f}) after {self.config.random_tries} tries")

    # ----------------------------------------------------------------- sensing

    def _sensing(self, robot: _Robot, args: list[float]) -> list[float]:
        """val = x, y, z, yaw of each argument id from the DB (the robot's own pose if none)."""
        ids = [entity_id(a, i, "9007") for i, a in enumerate(args)] or [robot.profile.id]
        val: list[float] = []
        for eid in ids:
            rec = self.db.current(eid, VICON) or self.db.current(eid)
            if rec is None:
                if self.db.definition(eid) is None:
                    raise RpError(f"unknown id {eid}: not in the DB's ID table")
                raise RpError(f"no current data of {eid} in the DB")
            val += [float(rec["x"]), float(rec["y"]), float(rec["z"]), float(rec["ry"])]
        return val

    # ----------------------------------------------------------------- arm helpers

    def _solve(self, robot: _Robot, world_point: Sequence[float], base: Sequence[float],
               what: str, approach: Sequence[float] | None = None,
               quick: bool = False, fixed: Mapping[str, float] | None = None) -> IkSolution:
        """IK for a world point from the robot's base pose; ``approach`` (world direction) for
        the hand's pointing, kept level. ``quick``: from the last solution only (a point next to
        it), restarting only if that fails. ``fixed``: joints held at these values if that
        reaches the point (else free). RpError if the hand cannot get within tolerance."""
        ik = self._ik(robot)
        target = to_base(base, world_point)
        axis = None
        if approach is not None:
            c, s = math.cos(base[2]), math.sin(base[2])
            axis = (c * approach[0] + s * approach[1], -s * approach[0] + c * approach[1],
                    approach[2])
        level = robot.profile.hand_y_sign if axis is not None else False
        sol = None
        if fixed:
            sol = ik.solve(target, approach=axis, level=level, restarts=2, fixed=fixed)
            if sol.ok and sol.extra.get("orientation_error", 0.0) <= 0.15:
                return sol
            sol = None
        if quick:
            last = ik.last
            locked = {j: last[j] for j in robot.profile.line_locked}
            sol = ik.solve(target, approach=axis, level=level, restarts=0, fixed=locked)
            if locked and not sol.ok:
                sol = ik.solve(target, approach=axis, level=level, restarts=0)
        if sol is None or not sol.ok or sol.extra.get("orientation_error", 0.0) > 0.15:
            full = ik.solve(target, approach=axis, level=level)
            if sol is None or not sol.ok or (full.ok and full.extra.get(
                    "orientation_error", 0.0) < sol.extra.get("orientation_error", 0.0)):
                sol = full
        if not sol.ok:
            raise RpError(f"{what} at ({world_point[0]:.3f}, {world_point[1]:.3f}, "
                          f"{world_point[2]:.3f}) is unreachable for {robot.profile.name}'s arm: "
                          f"the hand gets no closer than {sol.error * 100:.1f} cm")
        return sol

    def _line(self, robot: _Robot, base: Sequence[float], p0: Sequence[float],
              p1: Sequence[float], what: str, axis: Sequence[float] | None,
              axis0: Sequence[float] | None = None, coarse: bool = False,
              fixed_to: Mapping[str, float] | None = None) -> list[IkSolution]:
        """IK solutions along the straight line p0 -> p1 (every ``line_step``, p1 included), so
        the hand follows the line instead of the arc a single joint move would take. With
        ``axis0`` the hand's pointing turns gradually from ``axis0`` to ``axis``. ``coarse``:
        longer steps, for motions in the open (to and from the carry pose). ``fixed_to``:
        these joints turn evenly from where they are to these values along the line (at each
        point where that reaches it)."""
        step = self.config.line_step * (2.5 if coarse else 1.0)
        n = max(1, int(math.ceil(math.dist(p0, p1) / step)))
        start = self._ik(robot).last if fixed_to else {}
        out = []
        for k in range(1, n + 1):
            f = k / n
            p = tuple(a + (b - a) * f for a, b in zip(p0, p1, strict=True))
            ax = axis
            if axis is not None and axis0 is not None:
                v = [a0 + (a1 - a0) * f for a0, a1 in zip(axis0, axis, strict=True)]
                norm = math.sqrt(sum(c * c for c in v))
                ax = tuple(c / norm for c in v) if norm > 1e-6 else axis
            fixed = {j: start[j] + (v - start[j]) * f for j, v in (fixed_to or {}).items()}
            out.append(self._solve(robot, p, base, what, ax, quick=True, fixed=fixed))
        return out

    def _carry(self, robot: _Robot) -> dict[str, float]:
        """Joints holding the hand at the profile's carry point (else the profile's home)."""
        sol = self._ik(robot).solve(robot.profile.carry_point, approach=(1.0, 0.0, 0.0),
                                    level=True)
        if sol.ok:
            return sol.joints
        if robot.profile.arm_home:
            return dict(robot.profile.arm_home)
        raise RpError(f"the carry pose {robot.profile.carry_point} is unreachable for "
                      f"{robot.profile.name}'s arm")

    # ----------------------------------------------------------------- grasp

    def _one_id(self, args: list[float], command: str, kind: int, what: str) -> int:
        if len(args) != 1:
            raise RpError(f"{command}: expected one {what} id, got {len(args)} arguments")
        eid = entity_id(args[0], 0, command)
        if eid // 1000 != kind:
            raise RpError(f"{command}: {eid} is not {what} id ({kind}xxx)")
        return eid

    def _grasp_cmd(self, robot: _Robot, args: list[float]) -> list[float]:
        cfg = self.config
        prof = robot.profile
        ctl = self._ctl(robot)
        oid = self._one_id(args, "9002 grasp", 7, "an object")
        if robot.held is not None:
            raise RpError(f"already holding object {robot.held}")
        fid, rec = object_furniture(self.db, oid)  # unknown / not placed -> GoalError
        odefn = self.db.definition(oid) or {}
        oname = str(odefn.get("name") or rec.get("name") or "")
        obj = (float(rec["x"]), float(rec["y"]), float(rec["z"]))
        base = self.robot_pose(robot)
        if math.dist(obj[:2], base[:2]) > 1.5:
            raise RpError(f"object {label(odefn, oid)} at ({obj[0]:.2f}, {obj[1]:.2f}) is "
                          f"{math.dist(obj[:2], base[:2]):.2f} m away: move to it first")
        # approach: horizontal from the robot toward the object, tilted down by the profile's
        # pitch; the pre-grasp point is back along it
        bx, by = obj[0] - base[0], obj[1] - base[1]
        n = math.hypot(bx, by) or 1.0
        cp, sp = math.cos(prof.grasp_pitch), math.sin(prof.grasp_pitch)
        axis = (cp * bx / n, cp * by / n, -sp)
        # the hand origin beside the object's axis, away from the fixed finger
        side = (-by / n * prof.hand_y_sign, bx / n * prof.hand_y_sign)  # z x approach, signed
        obj = (obj[0] + prof.finger_offset * side[0], obj[1] + prof.finger_offset * side[1],
               obj[2])
        back = cfg.pregrasp_back
        pre = (obj[0] - back * axis[0], obj[1] - back * axis[1], obj[2] - back * axis[2])
        lifted = (obj[0], obj[1], obj[2] + cfg.lift)
        retract = (pre[0], pre[1], pre[2] + cfg.lift)
        ready = to_world(base, prof.carry_point)
        what = f"object {label(odefn, oid)}"
        at_obj = self._solve(robot, obj, base, what, axis)  # reachable? (clear message if not)
        self._solve(robot, pre, base, "the pre-grasp point", axis)
        # every hand motion near furniture is a straight line: ready -> pre-grasp -> object,
        # and back out: lift, retract, ready (the carry pose). The waist turns to where the
        # grasp needs it on the way to the pre-grasp point, in the open: the arm and the waist
        # are separate units, and a waist that moves during the approach, starting a little
        # after the arm (two commands), swings the hand sideways into the object.
        waist = {j: at_obj.joints[j] for j in prof.line_locked}
        ready_s = self._carry(robot)
        forward = (math.cos(base[2]), math.sin(base[2]), 0.0)  # the carry pose's pointing
        to_pre = self._line(robot, base, ready, pre, "the pre-grasp point", axis, forward,
                            coarse=True, fixed_to=waist)
        approach = self._line(robot, base, pre, obj, what, axis)
        out = (self._line(robot, base, obj, lifted, "the lift point", axis)
               + self._line(robot, base, lifted, retract, "the retract point", axis)
               + self._line(robot, base, retract, ready, "the carry point", forward, axis,
                            coarse=True))
        ctl.gripper(True)
        ctl.arm(ready_s)
        for sol in (*to_pre, *approach):
            ctl.arm(sol.joints)
        ctl.gripper(False)
        self.sim.attach(prof.name, prof.hand_link, oname, cfg.attach_distance)
        robot.held = oid
        for sol in out:
            ctl.arm(sol.joints)
        carry = out[-1].joints
        hand = to_world(base, self._ik(robot).forward(carry))
        self.db.write([{"id": oid, "x": hand[0], "y": hand[1], "z": hand[2], "place": prof.id,
                        "state": 2, "name": oname}])
        self.log(f"grasp {prof.name}: holding {label(odefn, oid)} taken from furniture {fid}")
        return list(hand)

    # ----------------------------------------------------------------- give

    def _held_object(self, robot: _Robot) -> int:
        if robot.held is not None:
            return robot.held
        for rec in self._safe_by_type("object"):
            if int(rec.get("place", 0)) == robot.profile.id and int(rec.get("state", 0)) == 2:
                robot.held = int(rec["id"])
                return robot.held
        raise RpError(f"{robot.profile.name} holds no object to give")

    def _give_cmd(self, robot: _Robot, args: list[float]) -> list[float]:
        prof = robot.profile
        ctl = self._ctl(robot)
        uid = self._one_id(args, "9003 give", 1, "a person")
        pdefn = self.db.definition(uid)
        if pdefn is None:
            raise RpError(f"unknown person id {uid}: not in the DB's ID table")
        oid = self._held_object(robot)
        odefn = self.db.definition(oid) or {}
        ik = self._ik(robot)
        arm = ik.last  # where the arm is: its last solution (after a grasp, the carry pose)
        try:
            with self._spot_lock:  # chosen and claimed at once: no two robots pick one spot
                goal = self.handover_goal(robot, uid, pdefn)
                self._heading[prof.id] = goal.pose
            base = self.move_to(robot, goal)
        finally:
            with self._spot_lock:
                self._heading.pop(prof.id, None)
        person_rec = self.db.current(uid, VICON) or self.db.current(uid)
        if person_rec is None:
            raise RpError(f"no pose of person {label(pdefn, uid)} in the DB")
        person = (float(person_rec["x"]), float(person_rec["y"]), float(person_rec["ry"]))
        person_xy = person[:2]
        chosen = None
        best = math.inf
        # the hand points at the person, level (the wrist stays on the robot's side)
        bx, by = person_xy[0] - base[0], person_xy[1] - base[1]
        n = math.hypot(bx, by) or 1.0
        axis_w = (bx / n, by / n, 0.0)
        c, s = math.cos(base[2]), math.sin(base[2])
        axis = (c * axis_w[0] + s * axis_w[1], -s * axis_w[0] + c * axis_w[1], 0.0)
        seed: dict[str, float] | None = arm  # the first try from where the arm is, the next
        # ones from the try before (the spot's reach check solved in between)
        for point in handover_candidates(base, person_xy, prof.handover_height, taker=person,
                                         hand=self.room.person_hand):
            sol = ik.solve(to_base(base, point), seed=seed, approach=axis, level=True,
                           restarts=2)
            seed = None
            if sol.ok:
                chosen = (point, sol)
                break
            best = min(best, sol.error)
        if chosen is None:
            raise RpError(f"no hand-over point in front of person {label(pdefn, uid)} is "
                          f"reachable for {prof.name}'s arm (closest miss {best * 100:.1f} cm)")
        point, final = chosen
        carry = to_world(base, robot.profile.carry_point)
        # from the carry point (on the hand-over pose's IK branch) straight to the hand-over
        # point, and back the same way: the same arm poses in reverse, nothing new near them
        path = self._hand_path(robot, base, final, carry, point, "the hand-over point", axis_w)
        for joints in path:
            ctl.arm(joints)
        self.sim.detach(str(odefn.get("name") or ""), str(pdefn.get("name") or ""))
        robot.held = None
        ctl.gripper(True)
        for joints in reversed(path[:-1]):
            ctl.arm(joints)
        self.db.write([{"id": oid, "x": point[0], "y": point[1], "z": point[2], "place": uid,
                        "state": 1, "name": str(odefn.get("name") or "")}])
        self.log(f"give {prof.name}: handed {label(odefn, oid)} to {label(pdefn, uid)} at "
                 f"({point[0]:.3f}, {point[1]:.3f}, {point[2]:.3f})")
        return list(point)

    def handover_goal(self, robot: _Robot, uid: int, pdefn: Record | None = None) -> Goal:
        """Where ``robot`` stands to hand an object to person ``uid``: the spot rule of
        :func:`tms_rp.handover.choose_spot` over the map, the other robots where they stand
        now (the freshest poses) and where their moves are heading, this robot's arm reach
        and its way there. GoalError if no pose around the person is free."""
        prof = robot.profile
        cfg = self.config
        pdefn = pdefn if pdefn is not None else self.db.definition(uid)
        person, _ = pose_of(self.db, uid, "person")
        scene = self.scene(robot)
        grid = self.grid_for(robot, scene=scene)
        heading: dict[int, tuple[float, float, float]] = {}
        goals: list[Rect] = []
        for rid, pose in self._heading.items():
            other = self._profiles.get(rid)
            if rid != prof.id and other is not None:
                heading[rid] = pose
                goals.append(Rect(*pose, other.length, other.width, rid, other.name))
        start = self.robot_pose(robot)
        own_way: dict[int, bool] = {}  # per robot heading somewhere: a way without this one
        spot = choose_spot(
            person, prof.length, prof.width, self.stand_free(robot, grid),
            keep_off=[*scene.robots, *goals], gap=cfg.handover_gap,
            arm_reaches=lambda pose: self._arm_reaches(robot, pose, person),
            way=lambda pose: self._way_to_spot(robot, start, pose, scene, heading, goals,
                                               own_way))
        what = f"person {label(pdefn, uid)}"
        if spot is None:
            raise GoalError(f"no free pose in front of {what} at ({person[0]:.2f}, "
                            f"{person[1]:.2f}) within reach of a hand-over")
        if spot.index or spot.way != WAY_CLEAR:
            by = f", nearer ones too close to {', '.join(spot.near)}" if spot.near else ""
            self.log(f"give {prof.name}: hand-over spot ({spot.pose[0]:.3f}, "
                     f"{spot.pose[1]:.3f}, {spot.pose[2]:.3f}), candidate {spot.index} around "
                     f"{what}{by}; way there: {spot.way}")
        return Goal(*spot.pose, f"pose in front of {what}")

    def _arm_reaches(self, robot: _Robot, stand: tuple[float, float, float],
                     person: tuple[float, float, float]) -> bool:
        """Whether the arm reaches one of the first ``reach_points`` hand-over points the person
        can take from ``stand`` (facing the person). The answer depends only on the point in
        the base frame: cached per robot and base-frame target. No random restarts (they would
        change the IK's later results)."""
        prof = robot.profile
        ik = self._ik(robot)
        points = handover_candidates(stand, person[:2], prof.handover_height, taker=person,
                                     hand=self.room.person_hand)
        for i, point in enumerate(points):
            if i >= self.config.reach_points:
                break
            target = to_base(stand, point)
            key = (prof.id, *(round(v, 3) for v in target))
            ok = self._reach.get(key)
            if ok is None:
                ok = ik.solve(target, approach=(1.0, 0.0, 0.0), level=True, restarts=0).ok
                self._reach[key] = ok
            if ok:
                return True
        return False

    def _has_way(self, prof: RobotProfile, start: tuple[float, float, float],
                 goal: tuple[float, float, float], shapes: Sequence[Shape]) -> bool:
        """Whether the planner finds a route for ``prof`` from ``start`` to ``goal`` among the
        room and ``shapes`` (a fresh grid: these checks do not evict the cached ones)."""
        fp = Footprint(prof.length, prof.width, prof.margin)
        with self._init_lock:
            if self._base is None:
                self._base = self.room.grid(0.0, skip=self.room.movable)
        try:
            plan_route(fp.grid(self._base.with_shapes(list(shapes))), start, goal, fp,
                       prof.holonomic)
        except PlanError:
            return False
        return True

    def _way_to_spot(self, robot: _Robot, start: tuple[float, float, float],
                     pose: tuple[float, float, float], scene: Scene,
                     heading: Mapping[int, tuple[float, float, float]], goals: Sequence[Rect],
                     own_way: dict[int, bool]) -> str:
        """WAY_CLEAR if the robot has a way to ``pose`` now (around the other robots where they
        stand and where they are heading), WAY_WAIT if only once the robots standing in the way
        have moved on, else WAY_NONE; WAY_NONE too if standing at ``pose`` would cut another
        robot off from where it is heading."""
        prof = robot.profile
        others, now = list(scene.others), list(scene.robots)
        if self._has_way(prof, start, pose, [*others, *now, *goals]):
            verdict = WAY_CLEAR
        elif self._has_way(prof, start, pose, [*others, *goals]):
            verdict = WAY_WAIT
        else:
            return WAY_NONE
        me = Rect(*pose, prof.length, prof.width, prof.id, prof.name)
        for rid, goal in heading.items():
            other, at = self._profiles[rid], self.poses.pose(rid)
            if at is None:
                continue
            rest = [*others, *(r for r in now if r.id != rid)]
            if rid not in own_way:
                own_way[rid] = self._has_way(other, at, goal, rest)
            if own_way[rid] and not self._has_way(other, at, goal, [*rest, me]):
                return WAY_NONE
        return verdict

    def _hand_path(self, robot: _Robot, base: Sequence[float], final: IkSolution,
                   p0: Sequence[float], p1: Sequence[float], what: str,
                   axis_w: Sequence[float]) -> list[dict[str, float]]:
        """Arm poses along the straight line p0 -> p1 (both included, coarse steps), ending at
        p1, on one IK branch: from an anchor solution every other point is solved locally
        from its neighbour (the profile's line-locked joints held; the position alone if the
        hand's pointing cannot be kept), so the arm does not switch branches on the way (a
        switch for a better hand orientation swings the arm through the space next to the
        person). Anchors tried: ``final`` (the solution at p1), then fresh solutions at the
        points from p1 back to p0. If none keeps one branch (joint limits), the path from
        ``final`` with a fresh solution wherever it breaks."""
        ik = self._ik(robot)
        c, s = math.cos(base[2]), math.sin(base[2])
        axis = (c * axis_w[0] + s * axis_w[1], -s * axis_w[0] + c * axis_w[1], axis_w[2])
        level = robot.profile.hand_y_sign
        n = max(1, int(math.ceil(math.dist(p0, p1) / (self.config.line_step * 2.5))))
        points = [tuple(a + (b - a) * k / n for a, b in zip(p0, p1, strict=True))
                  for k in range(n + 1)]

        def local(p: Sequence[float], prev: Mapping[str, float]) -> IkSolution:
            target = to_base(base, p)
            fixed = {j: prev[j] for j in robot.profile.line_locked if j in prev}
            sol = ik.solve(target, seed=prev, approach=axis, level=level, restarts=0,
                           fixed=fixed or None)
            if not sol.ok and fixed:
                sol = ik.solve(target, seed=prev, approach=axis, level=level, restarts=0)
            if not sol.ok:
                sol = ik.solve(target, seed=prev, restarts=0)
            return sol

        def outward(k: int, anchor: IkSolution, patch: bool = False
                    ) -> list[dict[str, float]] | None:
            """The path through ``anchor`` at point k; None where a local step fails (with
            ``patch``: a fresh solution there instead)."""
            poses: dict[int, dict[str, float]] = {k: dict(anchor.joints)}
            for order in (range(k - 1, -1, -1), range(k + 1, n + 1)):
                prev = anchor.joints
                for i in order:
                    sol = local(points[i], prev)
                    if not sol.ok:
                        if not patch:
                            return None
                        sol = self._solve(robot, points[i], base, what, axis_w)
                    poses[i] = dict(sol.joints)
                    prev = sol.joints
            return [poses[i] for i in range(n + 1)]

        path = outward(n, final)
        for k in range(n - 1, -1, -1):
            if path is not None:
                return path
            path = outward(k, self._solve(robot, points[k], base, what, axis_w))
        return path if path is not None else outward(n, final, patch=True)  # type: ignore

    # ----------------------------------------------------------------- teardown

    def preload(self) -> list[str]:
        """Load every robot's IK and build the room grid now (not during the first grasp or
        estimate); the problems, if any."""
        problems = []
        with self._init_lock:
            if self._base is None:
                self._base = self.room.grid(0.0, skip=self.room.movable)
        for robot in self._robots.values():
            try:
                self._ik(robot)
            except Exception as exc:  # reported; a grasp will report it again
                problems.append(f"{robot.profile.name}: {exc}")
        return problems

    def close(self) -> None:
        """Release the IK clients."""
        for robot in self._robots.values():
            if robot.ik is not None:
                robot.ik.close()
                robot.ik = None
