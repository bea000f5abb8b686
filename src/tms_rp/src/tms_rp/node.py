"""Thin rospy adapters of robot planning over :class:`RobotPlanning`: the services ``rp_cmd``,
``tms_rp/estimate`` (rp_estimate) and ``tms_rp/stop`` (rp_stop), the latched planned paths
``tms_rp/<robot>/plan`` (nav_msgs/Path, frame ``world``) and the events ``tms_rp/cmd_event``.

The interfaces of :mod:`tms_rp.interfaces` over ROS: the DB through ``tms_db_reader`` (reads)
and ``tms_db_data`` (writes, confirmed by reading back), SmartPal V through
``/<robot>/rc_robot_control``, KXP through ``/<robot>/tms_rc_pmove`` and
``/<robot>/tms_rc_katana``, the fleet's generic bases through ``/<robot>/tms_rc_pmove``
(tms_rc's base_controller), the simulator's ``/tms_sim/attach`` and ``/tms_sim/detach``, time
from rospy (sim time under the simulator), and the robots' poses for the traffic watch from
their VICON topics ``/vicon/<robot>/<robot>`` (the DB's records when a topic is silent).

Parameters: ~scenario (a scenario name or path: plan for exactly its robots, on its world;
empty: SmartPal V and KXP), ~world (world file, default the scenario's, else
sim_worlds/worlds/tms_room.yaml), ~grid_resolution (m per map cell, 0.02; a big hall plans
faster on a coarser grid), ~seed (0),
~rc_timeout (wall s per RC call, 300), ~rc_alive_timeout (wall s: an RC that does not answer
a probe this long during a call is hung, 3), ~db_timeout (s, 2), ~pos_tol (m, 0.02), ~yaw_tol
(rad, 3 degrees), ~max_corrections (6); the traffic watch (sim s / m, see RpConfig):
~watch (true), ~watch_period 0.05, ~lookahead 1.0, ~block_margin 0.05, ~robot_gap 0.10,
~yield_wait 2.0, ~replan_every 0.5, ~block_timeout 30.
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import rospy
from geometry_msgs.msg import PoseStamped, TransformStamped
from nav_msgs.msg import Path as PathMsg

from tms_db.client import DbClient, DbUnavailable, to_record
from tms_db.store import blank_record
from tms_msg_db.msg import Tmsdb, TmsdbStamped
from tms_msg_rc.srv import rc_robot_control, tms_rc_katana, tms_rc_pmove
from tms_msg_rp.msg import RpCmdEvent
from tms_msg_rp.srv import (
    rp_cmd,
    rp_cmdResponse,
    rp_estimate,
    rp_estimateResponse,
    rp_stop,
    rp_stopResponse,
)
from tms_msg_sim.srv import Attach, Detach
from tms_rp import rc_call
from tms_rp.commands import Outcome, RobotPlanning, RpConfig
from tms_rp.grid_map import RESOLUTION, GridMap, Room, load_room
from tms_rp.ik import ArmIk
from tms_rp.interfaces import VICON, DbUnavailableError, RcError, Record, SimError
from tms_rp.planner import Waypoint
from tms_rp.restart import stop_at_start
from tms_rp.robots import FLEET_IDS, PROFILES, RobotProfile, base_profile
from tms_rp.trip import TripMeter
from tms_rp.validate import COMMANDS, check_rp_cmd

SMARTPAL_GRIPPER_OPEN = 0.8  # rad; the URDF allows 0 (closed) .. 1


def call_bounded(service: str, srv_type: Any, request: Any, timeout: float) -> Any:
    """Call a service on a fresh connection (so a stop can run beside a motion), bounded in wall
    time and ended early when the server stops answering (:mod:`tms_rp.rc_call`); RuntimeError
    naming the service on any failure."""
    return rc_call.call_bounded(service, srv_type, request, timeout)


class RosDb:
    """The Db interface over tms_db_reader and tms_db_data."""

    def __init__(self, timeout: float = 2.0, confirm_timeout: float = 3.0) -> None:
        self.client = DbClient(timeout=timeout)
        self.pub = rospy.Publisher("tms_db_data", TmsdbStamped, queue_size=10)
        self.confirm_timeout = confirm_timeout

    def _read(self, fn: Callable[[], Any]) -> Any:
        try:
            return fn()
        except DbUnavailable as exc:
            raise DbUnavailableError(f"database: {exc}") from None

    def definition(self, id: int) -> Record | None:
        row = self._read(lambda: self.client.definition(int(id)))
        return to_record(row) if row is not None else None

    def current(self, id: int, sensor: int = 0) -> Record | None:
        row = self._read(lambda: self.client.current(int(id), int(sensor)))
        return to_record(row) if row is not None else None

    def by_type(self, type: str) -> list[Record]:
        return [to_record(r) for r in self._read(lambda: self.client.by_type(type))]

    def write(self, records: Sequence[Record]) -> None:
        """Publish the records and wait (bounded) until the DB shows them."""
        msg = TmsdbStamped()
        msg.header.stamp = rospy.Time.now()
        msg.tmsdb = [Tmsdb(**blank_record(**r)) for r in records]
        deadline = time.monotonic() + self.confirm_timeout
        while self.pub.get_num_connections() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)  # the DB's subscription is not connected yet
        republish = time.monotonic() + 1.0
        self.pub.publish(msg)
        while time.monotonic() < deadline:
            if all(self._shows(r) for r in records):
                return
            if time.monotonic() > republish:  # a lost message: publish once more
                self.pub.publish(msg)
                republish = deadline
            time.sleep(0.01)
        ids = ", ".join(str(r["id"]) for r in records)
        raise DbUnavailableError(f"database: the write of {ids} did not show within "
                                 f"{self.confirm_timeout:g} s")

    def _shows(self, rec: Record) -> bool:
        cur = self.current(int(rec["id"]), int(rec.get("sensor", 0)))
        if cur is None:
            return False
        for k in ("place", "state"):
            if k in rec and cur[k] != rec[k]:
                return False
        return all(abs(cur[k] - rec[k]) < 1e-6 for k in ("x", "y", "z") if k in rec)


class SmartPalRc:
    """Controller of SmartPal V over rc_robot_control (units: 1 vehicle, 2 right arm,
    4 right gripper, 6 waist)."""

    def __init__(self, robot: RobotProfile, timeout: float) -> None:
        self.robot = robot
        self.service = f"/{robot.name}/rc_robot_control"
        self.timeout = timeout
        self.waist = [j for j in robot.ik_joints if j.startswith("waist_")]
        self.arm_joints = [j for j in robot.ik_joints if j.startswith("r_arm_")]
        self._waist_sent: list[float] | None = None  # last waist target reached

    def _cmd(self, unit: int, cmd: int, arg: Sequence[float], what: str,
             timeout: float | None = None) -> list[float]:
        try:
            resp = call_bounded(self.service, rc_robot_control,
                                rc_robot_control._request_class(unit=unit, cmd=cmd,
                                                                arg=list(arg)),
                                timeout or self.timeout)
        except RuntimeError as exc:
            raise RcError(f"{what}: {exc}") from None
        if resp.result != 1:
            raise RcError(f"{what} failed: {resp.message or 'no reason given'}")
        return list(resp.val)

    def move_relative(self, dx: float, dy: float, dth: float) -> None:
        self._cmd(1, 16, [dx, dy, dth],
                  f"vehicle move relative ({dx:.3f}, {dy:.3f}, {dth:.3f})")

    def turn(self, angle: float) -> None:
        raise RcError(f"{self.robot.name} has no turn command (holonomic base: move relative)")

    def drive(self, distance: float) -> None:
        raise RcError(f"{self.robot.name} has no drive command (holonomic base: move relative)")

    def arm(self, joints: Mapping[str, float]) -> None:
        missing = [j for j in (*self.waist, *self.arm_joints) if j not in joints]
        if missing:
            raise RcError(f"arm move: no target for joint(s) {', '.join(missing)}")
        waist = [joints[j] for j in self.waist]
        if self._waist_sent is not None and max(
                abs(a - b) for a, b in zip(waist, self._waist_sent, strict=True)) < 1e-6:
            # the waist stays (a straight hand motion): move the arm only
            self._cmd(2, 15, [joints[j] for j in self.arm_joints], "right arm move")
            return
        self._waist_sent = None  # unknown until this move succeeds
        # waist and arm together: one after the other would swing the hand off its path
        box: dict[str, Exception] = {}

        def move_waist() -> None:
            try:
                self._cmd(6, 15, waist, "waist move")
            except RcError as exc:
                box["error"] = exc

        worker = threading.Thread(target=move_waist, name="waist move", daemon=True)
        worker.start()
        try:
            self._cmd(2, 15, [joints[j] for j in self.arm_joints], "right arm move")
        finally:
            worker.join(self.timeout + 1.0)
        if "error" in box:
            raise box["error"]
        self._waist_sent = waist

    def gripper(self, open: bool) -> None:
        self._cmd(4, 15, [SMARTPAL_GRIPPER_OPEN if open else 0.0],
                  "right gripper " + ("open" if open else "close"))

    def stop(self) -> None:
        self._waist_sent = None
        self._cmd(0, 6, [], "stop", timeout=10.0)


class BaseRc:
    """Controller of a bare mobile base (the fleet's) over tms_rc_pmove: drive, turn, stop."""

    def __init__(self, robot: RobotProfile, timeout: float) -> None:
        self.robot = robot
        self.pmove_srv = f"/{robot.name}/tms_rc_pmove"
        self.timeout = timeout

    def _pmove(self, command: int, what: str, pdist: float = 0.0, pangle: float = 0.0,
               timeout: float | None = None) -> None:
        req = tms_rc_pmove._request_class(command=command, pdist=pdist, pangle=pangle)
        try:
            resp = call_bounded(self.pmove_srv, tms_rc_pmove, req, timeout or self.timeout)
        except RuntimeError as exc:
            raise RcError(f"{what}: {exc}") from None
        if resp.success != 1:
            raise RcError(f"{what} failed: {resp.message or 'no reason given'}")

    def move_relative(self, dx: float, dy: float, dth: float) -> None:
        raise RcError(f"{self.robot.name} cannot move sideways (pmove: turn, drive)")

    def turn(self, angle: float) -> None:
        self._pmove(2, f"turn {math.degrees(angle):.1f} deg", pangle=angle)

    def drive(self, distance: float) -> None:
        self._pmove(1, f"drive {distance:.3f} m", pdist=distance)

    def arm(self, joints: Mapping[str, float]) -> None:
        raise RcError(f"{self.robot.name} has no arm")

    def gripper(self, open: bool) -> None:
        raise RcError(f"{self.robot.name} has no gripper")

    def stop(self) -> None:
        self._pmove(3, "base stop", timeout=10.0)


class KxpRc(BaseRc):
    """Controller of KXP: the base over tms_rc_pmove (as :class:`BaseRc`), arm and gripper over
    tms_rc_katana."""

    def __init__(self, robot: RobotProfile, timeout: float) -> None:
        super().__init__(robot, timeout)
        self.katana_srv = f"/{robot.name}/tms_rc_katana"

    def _katana(self, command: int, what: str, joints: Sequence[float] = (),
                timeout: float | None = None) -> None:
        req = tms_rc_katana._request_class(command=command, joints=list(joints), speed=0.0)
        try:
            resp = call_bounded(self.katana_srv, tms_rc_katana, req, timeout or self.timeout)
        except RuntimeError as exc:
            raise RcError(f"{what}: {exc}") from None
        if resp.result != 1:
            raise RcError(f"{what} failed: {resp.message or 'no reason given'}")

    def arm(self, joints: Mapping[str, float]) -> None:
        missing = [j for j in self.robot.ik_joints if j not in joints]
        if missing:
            raise RcError(f"katana move: no target for joint(s) {', '.join(missing)}")
        self._katana(1, "katana move", [joints[j] for j in self.robot.ik_joints])

    def gripper(self, open: bool) -> None:
        self._katana(2 if open else 3, "katana gripper " + ("open" if open else "close"))

    def stop(self) -> None:
        errors = []
        for fn in (lambda: self._pmove(3, "base stop", timeout=10.0),
                   lambda: self._katana(5, "katana stop", timeout=10.0)):
            try:
                fn()
            except RcError as exc:
                errors.append(str(exc))
        if errors:
            raise RcError("; ".join(errors))


def controller_for(prof: RobotProfile, timeout: float) -> SmartPalRc | KxpRc | BaseRc:
    """The RC adapter of a profile's interface (``rc``: smartpal, kxp or base)."""
    kinds = {"smartpal": SmartPalRc, "kxp": KxpRc, "base": BaseRc}
    if prof.rc not in kinds:
        raise ValueError(f"robot {prof.name} ({prof.id}): unknown RC interface {prof.rc!r} "
                         f"(known: {', '.join(kinds)})")
    return kinds[prof.rc](prof, timeout)


def scenario_profiles(scenario: str) -> tuple[dict[int, RobotProfile], str]:
    """The profiles of a scenario's robots (the paper's robots by id, any other robot of the
    fleet range as a generic base with its drive from the world file) and the world file's
    path. ValueError naming the scenario, robot or id."""
    from tms_sim.spec import SpecError, load_scenario, load_world

    try:
        sc = load_scenario(scenario)
        world = load_world(sc.world)
    except SpecError as exc:
        raise ValueError(f"parameter ~scenario: {exc}") from None
    out: dict[int, RobotProfile] = {}
    for name in sc.robots:
        spec = world.robot_named(name)
        if spec.id in PROFILES:
            out[spec.id] = PROFILES[spec.id]
        elif spec.id in FLEET_IDS:
            out[spec.id] = base_profile(spec.id, name, spec.drive == "holonomic")
        else:
            raise ValueError(f"scenario {sc.name}: robot {name} ({spec.id}) has no profile "
                             f"(known: {', '.join(map(str, PROFILES))}, fleet "
                             f"{FLEET_IDS.start}..{FLEET_IDS.stop - 1})")
    return out, world.path


class RosSim:
    """The simulator bridge's attach/detach."""

    def __init__(self, timeout: float = 10.0) -> None:
        self.timeout = timeout

    def attach(self, robot: str, link: str, obj: str, max_distance: float) -> None:
        req = Attach._request_class(robot=robot, link=link, object=obj,
                                    max_distance=max_distance)
        try:
            resp = call_bounded("/tms_sim/attach", Attach, req, self.timeout)
        except RuntimeError as exc:
            raise SimError(f"attach {obj} to {robot}/{link}: {exc}") from None
        if not resp.ok:
            raise SimError(f"attach {obj} to {robot}/{link} failed: {resp.message}")

    def detach(self, obj: str, to_body: str = "") -> None:
        req = Detach._request_class(object=obj, to_body=to_body)
        try:
            resp = call_bounded("/tms_sim/detach", Detach, req, self.timeout)
        except RuntimeError as exc:
            raise SimError(f"detach {obj}: {exc}") from None
        if not resp.ok:
            raise SimError(f"detach {obj} to {to_body or 'nobody'} failed: {resp.message}")


class RosClock:
    """rospy time (sim time with /use_sim_time); sleeps are bounded in wall time."""

    def __init__(self, stall: float = 10.0) -> None:
        self.stall = stall  # wall seconds without sim-time progress that count as a dead clock

    def now(self) -> float:
        return rospy.get_time()

    def sleep(self, seconds: float) -> None:
        end = rospy.get_time() + seconds
        last, last_change = rospy.get_time(), time.monotonic()
        while not rospy.is_shutdown():
            t = rospy.get_time()
            if t >= end:
                return
            if t != last:
                last, last_change = t, time.monotonic()
            elif time.monotonic() - last_change > self.stall:
                raise RuntimeError(f"the clock stood still for {self.stall:g} s (is the "
                                   f"simulator running?)")
            # 4 ms: with a fleet, tens of threads sleep at once; 1 ms polls cost a core
            time.sleep(0.004)
        raise RuntimeError("shutting down")


def yaw_of(q: Any) -> float:
    """Yaw of a geometry_msgs Quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


class ViconPoses:
    """The Poses interface: each robot's latest VICON pose from its topic, the DB's VICON
    record when the topic has been silent for ``max_age`` wall seconds."""

    def __init__(self, db: RosDb, max_age: float = 1.0) -> None:
        self.db = db
        self.max_age = max_age
        self._latest: dict[int, tuple[float, float, float, float]] = {}
        self._lock = threading.Lock()

    def update(self, robot_id: int, msg: Any) -> None:
        t, q = msg.transform.translation, msg.transform.rotation
        with self._lock:
            self._latest[robot_id] = (t.x, t.y, yaw_of(q), time.monotonic())

    def pose(self, robot_id: int) -> tuple[float, float, float] | None:
        with self._lock:
            got = self._latest.get(robot_id)
        if got is not None and time.monotonic() - got[3] <= self.max_age:
            return got[:3]
        try:
            rec = self.db.current(robot_id, VICON)
        except Exception:  # unknown, like a robot never seen: the caller copes
            return None
        return None if rec is None else (float(rec["x"]), float(rec["y"]), float(rec["ry"]))


def path_message(route: Sequence[Waypoint], stamp: Any, frame: str = "world") -> Any:
    """A planned route as nav_msgs/Path (positions on the floor, headings as quaternions)."""
    msg = PathMsg()
    msg.header.stamp, msg.header.frame_id = stamp, frame
    for wp in route:
        ps = PoseStamped()
        ps.header = msg.header
        ps.pose.position.x, ps.pose.position.y = wp.x, wp.y
        ps.pose.orientation.z, ps.pose.orientation.w = math.sin(wp.yaw / 2), math.cos(wp.yaw / 2)
        msg.poses.append(ps)
    return msg


@dataclass(frozen=True)
class ResolvedRoom(Room):
    """A Room whose grids have ``cell`` metres per cell. A* time grows with the number of cells:
    a 20 m x 14 m hall at 2 cm holds 700 000, and an estimate for each of 20 robots then takes
    ~0.1 s; at 5 cm ~0.02 s (the exact footprint sweeps keep the routes as safe)."""

    cell: float = RESOLUTION

    def grid(self, inflation: float, turn_radius: float | None = None,
             resolution: float = RESOLUTION, skip: Iterable[int] = ()) -> GridMap:
        return super().grid(inflation, turn_radius, self.cell, skip)


def _default_world() -> str:
    try:
        from tms_sim.spec import default_world_path

        return str(default_world_path())
    except Exception:  # tms_sim missing or sim_worlds not found: the workspace layout
        return str(Path(__file__).resolve().parents[4] / "sim_worlds" / "worlds" /
                   "tms_room.yaml")


def _urdf_paths(world: str, profiles: Mapping[int, RobotProfile]) -> dict[int, str]:
    """URDF of each robot profile: as the world file names it, else next to the world."""
    paths = {p.id: str(Path(world).resolve().parents[1] / "robots" / p.urdf)
             for p in profiles.values()}
    try:
        from tms_sim.spec import load_world

        spec = load_world(world)
        for p in profiles.values():
            r = spec.robot_named(p.name)
            if r is not None:
                paths[p.id] = r.urdf
    except Exception as exc:  # the map loader reports a bad world; here the default paths do
        rospy.logwarn("tms_rp: robot models from the default place (%s)", exc)
    return paths


class RpNode:
    """The rp_cmd, tms_rp/estimate and tms_rp/stop services, the plan topics."""

    def __init__(self) -> None:
        scenario = str(rospy.get_param("~scenario", ""))
        world = str(rospy.get_param("~world", ""))
        if scenario:  # exactly the scenario's robots (a fleet: its bases), on its world
            self.profiles, scenario_world = scenario_profiles(scenario)
            world = world or scenario_world
        else:
            self.profiles = dict(PROFILES)
        world = world or _default_world()
        room = load_room(world)
        cell = float(rospy.get_param("~grid_resolution", RESOLUTION))
        if not (math.isfinite(cell) and 0.005 <= cell <= 0.2):
            raise ValueError(f"parameter ~grid_resolution = {cell!r} must lie in 0.005..0.2 m")
        if cell != RESOLUTION:
            room = ResolvedRoom(**{f.name: getattr(room, f.name) for f in fields(Room)},
                                cell=cell)
        urdfs = _urdf_paths(world, self.profiles)

        def ik_factory(prof: RobotProfile) -> ArmIk:
            if not prof.ik_joints:
                raise ValueError(f"{prof.name} has no arm")
            return ArmIk(urdfs[prof.id], prof.ik_joints, prof.hand_link,
                         seed=int(rospy.get_param("~seed", 0)))

        timeout = float(rospy.get_param("~rc_timeout", 300.0))
        rc_call.configure(alive_timeout=rospy.get_param("~rc_alive_timeout", 3.0))
        controllers = {rid: controller_for(p, timeout) for rid, p in self.profiles.items()}
        cfg = RpConfig(pos_tol=float(rospy.get_param("~pos_tol", 0.02)),
                       yaw_tol=float(rospy.get_param("~yaw_tol", math.radians(3.0))),
                       max_corrections=int(rospy.get_param("~max_corrections", 6)),
                       seed=int(rospy.get_param("~seed", 0)))
        for name in ("watch_period", "lookahead", "block_margin", "robot_gap", "yield_wait",
                     "replan_every", "block_timeout"):
            value = rospy.get_param("~" + name, getattr(cfg, name))
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"parameter ~{name} = {value!r} is not a number") from None
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"parameter ~{name} = {value!r} must be a number >= 0")
            setattr(cfg, name, value)
        cfg.watch = bool(rospy.get_param("~watch", True))
        self.db = RosDb(timeout=float(rospy.get_param("~db_timeout", 2.0)))
        self.poses = ViconPoses(self.db)
        self.plan_pubs = {p.id: rospy.Publisher(f"tms_rp/{p.name}/plan", PathMsg, queue_size=1,
                                                latch=True) for p in self.profiles.values()}
        self.core = RobotPlanning(room, self.db, controllers, RosSim(), RosClock(), ik_factory,
                                  cfg, profiles=self.profiles, log=rospy.loginfo,
                                  poses=self.poses, on_plan=self._on_plan)
        armless = tuple(f"{p.name}:" for p in self.profiles.values() if not p.ik_joints)
        for problem in self.core.preload():
            if not problem.startswith(armless):  # a base without an arm needs no IK
                rospy.logerr("tms_rp: no IK: %s", problem)
        # services are not recordable: every call also goes out as an event, with the metres
        # the robot's base travelled during it (from its VICON poses)
        self.trips = TripMeter()
        self._vicon_subs = [
            rospy.Subscriber(f"/vicon/{p.name}/{p.name}", TransformStamped, self._on_vicon,
                             callback_args=p, queue_size=10)
            for p in self.profiles.values()]
        self.event_pub = rospy.Publisher("tms_rp/cmd_event", RpCmdEvent, queue_size=100)
        # before serving: no robot goes on with a command of a planner that died
        stop_at_start(controllers, log=lambda m: rospy.loginfo("tms_rp: %s", m))
        self.service = rospy.Service("rp_cmd", rp_cmd, self.handle)
        self.estimate_service = rospy.Service("tms_rp/estimate", rp_estimate,
                                              self.handle_estimate)
        self.stop_service = rospy.Service("tms_rp/stop", rp_stop, self.handle_stop)
        rospy.loginfo("tms_rp: serving rp_cmd, tms_rp/estimate, tms_rp/stop for %s; map %s",
                      ", ".join(f"{p.id} {p.name}" for p in self.profiles.values()), world)

    def _on_vicon(self, msg: Any, robot: RobotProfile) -> None:
        t = msg.transform.translation
        self.trips.add(robot.name, t.x, t.y)
        self.poses.update(robot.id, msg)

    def _on_plan(self, robot: RobotProfile, route: Sequence[Waypoint]) -> None:
        pub = self.plan_pubs.get(robot.id)
        if pub is not None:
            pub.publish(path_message(route, rospy.Time.now()))

    def handle_estimate(self, req: Any) -> rp_estimateResponse:
        """rp_estimate: never a traceback to the caller."""
        wall0 = time.monotonic()
        try:
            subtasks = [(int(st.command), list(st.arg)) for st in req.subtasks]
            out = self.core.estimate(int(req.robot_id), subtasks)
        except Exception as exc:  # a bug: still an answer
            rospy.logerr("tms_rp: estimate for %s: %s", req.robot_id, exc)
            return rp_estimateResponse(result=0, message=f"internal error: {exc}")
        rospy.logdebug("tms_rp: estimate for %d in %.1f ms: %s", req.robot_id,
                       (time.monotonic() - wall0) * 1e3, out)
        return rp_estimateResponse(result=out.result, path_length=out.path_length,
                                   duration=out.duration, durations=list(out.durations),
                                   message=out.message)

    def handle_stop(self, req: Any) -> rp_stopResponse:
        """rp_stop: never a traceback to the caller."""
        try:
            out = self.core.stop(int(req.robot_id), str(req.reason))
        except Exception as exc:  # a bug: still an answer
            rospy.logerr("tms_rp: stop %s: %s", req.robot_id, exc)
            return rp_stopResponse(result=0, message=f"internal error: {exc}", interrupted=0)
        if not out.result:
            rospy.logwarn("tms_rp: stop %d: %s", req.robot_id, out.message)
        return rp_stopResponse(result=out.result, message=out.message,
                               interrupted=out.interrupted)

    def handle(self, req: Any) -> rp_cmdResponse:
        prof = self.profiles.get(int(req.robot_id))
        trip0 = self.trips.reading(prof.name) if prof else 0.0
        start, wall0 = rospy.Time.now(), time.monotonic()
        # a malformed request ends here: nothing looked up, the robot not touched
        problem = check_rp_cmd(int(req.command), int(req.robot_id), list(req.arg),
                               {rid: p.name for rid, p in self.profiles.items()}, COMMANDS)
        out = Outcome(0, [], problem) if problem is not None else \
            self.core.execute(int(req.command), int(req.robot_id), list(req.arg))
        if not out.result:
            rospy.logwarn("tms_rp: %d for %d failed: %s", req.command, req.robot_id, out.message)
        resp = rp_cmdResponse(result=out.result, val=list(out.val), message=out.message)
        ev = RpCmdEvent(command=req.command, robot_id=req.robot_id, arg=list(req.arg),
                        result=resp.result, val=resp.val, message=resp.message, start=start,
                        end=rospy.Time.now(), wall_duration=time.monotonic() - wall0,
                        path_length=(self.trips.reading(prof.name) - trip0) if prof else 0.0)
        ev.header.stamp = ev.end
        try:
            self.event_pub.publish(ev)
        except rospy.ROSException as exc:  # shutting down
            rospy.logdebug("tms_rp: cmd event not published: %s", exc)
        return resp

    def close(self) -> None:
        self.core.close()


def main() -> None:
    rospy.init_node("tms_rp")
    try:
        node = RpNode()
    except Exception as exc:
        rospy.logfatal("tms_rp: cannot start: %s", exc)
        raise SystemExit(1) from None
    rospy.on_shutdown(node.close)
    rospy.spin()
