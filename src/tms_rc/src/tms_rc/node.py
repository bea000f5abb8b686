"""Thin rospy adapters: the SmartPal V, KXP and fleet-base controller nodes over the simulator
bridge.

Each node commands its robot only through ``/R/cmd_vel`` and ``/tms_sim/set_joint_targets`` and
reads ``/R/odom`` and ``/R/joint_states``. rospy serves every service connection in a thread of
its own, so a stop sent by another client interrupts a motion in progress.

Motion commands are leased to their caller's connection (:mod:`tms_rc.lease`): if the caller
(robot planning) dies or hangs up while its move runs, the move stops at once, and a command whose
caller hung up before it started (one that queued while this controller was hung) is not executed.

Parameters (private; times in sim seconds unless marked wall):
  ~robot (smartpal5_1 / kxp), ~motion_timeout 60, ~pause_timeout 60, ~stall_time 2,
  ~clock_guard 5 (wall: no odometry/joint states for this long = the simulator is not running),
  ~call_timeout 5 (wall, one set_joint_targets call), ~max_lin, ~max_ang, ~acc_lin, ~acc_ang,
  ~pos_tolerance 0.01, ~ang_tolerance 0.01745, ~joint_tolerance 0.01,
  ~joint_settle_tolerance 0.03 (a joint stopped this close to its target is done), ~arm_speed 0.5,
  ~gripper_speed 0.5, ~urdf (path of the robot's URDF for joint limits; default: the
  ``<robot>/robot_description`` parameter, else sim_worlds/robots/<model>.urdf of the workspace),
  KXP: ~gripper_open, ~gripper_closed (default: the URDF limits of katana_gripper_joint).
base_controller (one process for many bases): ~scenario (its robots without hands), ~robots
  (names, instead), the base parameters above (~max_lin 0.5, ~max_ang 1.0 by default).
"""
from __future__ import annotations

import contextlib
import math
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import rospy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState

from tms_msg_rc.srv import (
    rc_robot_control,
    rc_robot_controlResponse,
    tms_rc_katana,
    tms_rc_katanaResponse,
    tms_rc_pmove,
    tms_rc_pmoveResponse,
)
from tms_msg_sim.srv import SetJointTargets, SetJointTargetsRequest
from tms_rc.joints import JointCommandError, JointGroup, JointLimit, parse_urdf_limits
from tms_rc.lease import CallerGone, Lease
from tms_rc.motion import BaseController, BaseLimits, MotionError, Pose2D, Supervision, Twist2D
from tms_rc.robots import (
    CMD_MOVE_ABS,
    CMD_MOVE_REL,
    KATANA_ARM,
    KATANA_GRIPPER,
    SMARTPAL_UNITS,
    UNIT_ALL,
    UNIT_GRIPPER_L,
    UNIT_GRIPPER_R,
    UNIT_NAMES,
    UNIT_VEHICLE,
    Kxp,
    PmoveBase,
    SmartPal5,
)

SET_JOINT_TARGETS = "/tms_sim/set_joint_targets"


class ConfigError(ValueError):
    """A parameter with a value the node cannot use."""


_serving = threading.local()  # the connection of the request this thread is handling


class LeasedService(rospy.Service):
    """A rospy.Service whose handler can see the connection of the request it serves (rospy
    handles each connection in a thread of its own), for :func:`caller_lease`."""

    def _handle_request(self, transport, request):  # rospy's hook, one call per request
        _serving.transport = transport
        try:
            super()._handle_request(transport, request)
        finally:
            _serving.transport = None


def caller_lease(robot: str, what: str, stop: Callable[[str], object]):
    """A :class:`~tms_rc.lease.Lease` on the connection of the request being served (a no-op
    context outside a LeasedService handler); CallerGone on entering if the caller left."""
    transport = getattr(_serving, "transport", None)
    sock = getattr(transport, "socket", None)
    if sock is None:
        return contextlib.nullcontext()
    caller = str(getattr(transport, "endpoint_id", "") or "the caller")

    def lost(reason: str) -> None:
        rospy.logwarn("%s: %s", robot, reason)

    return Lease(sock, stop, f"{robot} {what}", caller, on_lost=lost)


def leased(robot: str, what: str, stop: Callable[[str], object], run: Callable[[], tuple],
           failed: Callable[[str], tuple]) -> tuple:
    """``run()`` under a lease on its caller's connection; ``failed(message)`` if the caller hung
    up before it started (the command is not executed)."""
    try:
        with caller_lease(robot, what, stop):
            return run()
    except CallerGone as exc:
        rospy.logwarn("%s", exc)
        return failed(str(exc))


def _num(name: str, default: float, positive: bool = True) -> float:
    value = rospy.get_param("~" + name, default)
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"parameter ~{name} = {value!r} is not a number") from None
    if not math.isfinite(value) or (positive and value <= 0):
        raise ConfigError(f"parameter ~{name} = {value!r} must be a positive number")
    return value


def yaw_of(q) -> float:
    """Yaw of a geometry_msgs Quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _stamp(header) -> float:
    t = header.stamp.to_sec()
    return t if t > 0 else rospy.get_time()


def call_bounded(name: str, srv_type, request, timeout: float):
    """Call a service on a connection of its own; closing it on a deadline bounds a stuck call."""
    proxy = rospy.ServiceProxy(name, srv_type, persistent=True)
    timer = threading.Timer(timeout, proxy.close)
    timer.daemon = True
    timer.start()
    try:
        return proxy.call(request)
    except rospy.ServiceException as exc:
        raise JointCommandError(f"{name}: {exc}") from None
    except Exception as exc:  # a connection closed by the deadline surfaces as various errors
        if not timer.is_alive():
            raise JointCommandError(f"{name} did not answer within {timeout:g} s") from None
        raise JointCommandError(f"{name}: {exc}") from None
    finally:
        timer.cancel()
        proxy.close()


class SimLink:
    """One robot's side of the simulator bridge: cmd_vel out, odometry and joint states in."""

    def __init__(self, robot: str, call_timeout: float) -> None:
        self.robot = robot
        self.call_timeout = call_timeout
        self.base: BaseController | None = None
        self.groups: list[JointGroup] = []
        self._pub = rospy.Publisher(f"/{robot}/cmd_vel", Twist, queue_size=5, tcp_nodelay=True)

    def listen(self) -> None:
        """Subscribe once the base and groups are attached (queue 1: only the newest counts);
        a bare base (no joint groups) does not listen to joint states."""
        rospy.Subscriber(f"/{self.robot}/odom", Odometry, self._on_odom, queue_size=1,
                         tcp_nodelay=True)
        if self.groups:
            rospy.Subscriber(f"/{self.robot}/joint_states", JointState, self._on_joints,
                             queue_size=1, tcp_nodelay=True)

    def send_twist(self, tw: Twist2D) -> None:
        msg = Twist()
        msg.linear.x, msg.linear.y, msg.angular.z = tw.vx, tw.vy, tw.wz
        self._pub.publish(msg)

    def send_joints(self, names: list[str], positions: list[float], max_velocity: float) -> None:
        req = SetJointTargetsRequest(robot=self.robot, names=list(names),
                                     positions=list(positions), max_velocity=max_velocity)
        resp = call_bounded(SET_JOINT_TARGETS, SetJointTargets, req, self.call_timeout)
        if not resp.ok:
            raise JointCommandError(f"simulator refused the joint targets: {resp.message}")

    def _on_odom(self, msg: Odometry) -> None:
        p = msg.pose.pose
        if self.base is not None:
            self.base.feed(Pose2D(p.position.x, p.position.y, yaw_of(p.orientation)),
                           _stamp(msg.header))

    def _on_joints(self, msg: JointState) -> None:
        q = dict(zip(msg.name, msg.position, strict=False))
        t = _stamp(msg.header)
        for g in self.groups:
            g.feed(q, t)


def _default_urdf(model: str) -> Path:
    import rospkg

    return Path(rospkg.RosPack().get_path("tms_rc")).resolve().parents[1] / "sim_worlds" / \
        "robots" / f"{model}.urdf"


def load_limits(robot: str, model: str) -> dict[str, JointLimit]:
    """Joint limits from ~urdf, /<robot>/robot_description or the workspace's URDF ({} if none)."""
    path = rospy.get_param("~urdf", "")
    text = ""
    source = ""
    try:
        if path:
            text, source = Path(path).read_text(), path
        elif rospy.has_param(f"/{robot}/robot_description"):
            text, source = rospy.get_param(f"/{robot}/robot_description"), "robot_description"
        else:
            default = _default_urdf(model)
            if default.is_file():
                text, source = default.read_text(), str(default)
    except OSError as exc:
        raise ConfigError(f"parameter ~urdf: cannot read {path}: {exc}") from None
    except Exception as exc:  # rospkg could not find the package: no limits, not fatal
        rospy.logwarn("%s: no URDF found (%s); joint limits are not checked", robot, exc)
        return {}
    if not text:
        rospy.logwarn("%s: no URDF found; joint limits are not checked here", robot)
        return {}
    try:
        limits = parse_urdf_limits(text)
    except MotionError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    rospy.loginfo("%s: joint limits of %d joints from %s", robot, len(limits), source)
    return limits


def _base_params(defaults: BaseLimits) -> tuple[Supervision, BaseLimits]:
    """The supervision and base limits from the node's parameters."""
    sup = Supervision(motion_timeout=_num("motion_timeout", 60.0),
                      pause_timeout=_num("pause_timeout", 60.0),
                      stall_time=_num("stall_time", 2.0),
                      clock_guard=_num("clock_guard", 5.0))
    limits = BaseLimits(max_lin=_num("max_lin", defaults.max_lin),
                        max_ang=_num("max_ang", defaults.max_ang),
                        acc_lin=_num("acc_lin", defaults.acc_lin),
                        acc_ang=_num("acc_ang", defaults.acc_ang),
                        pos_tol=_num("pos_tolerance", defaults.pos_tol),
                        ang_tol=_num("ang_tolerance", defaults.ang_tol))
    return sup, limits


def _common(robot: str, holonomic: bool, defaults: BaseLimits
            ) -> tuple[SimLink, BaseController, Supervision, dict, dict[str, JointLimit]]:
    sup, limits = _base_params(defaults)
    link = SimLink(robot, _num("call_timeout", 5.0))
    base = BaseController(f"{robot} base", link.send_twist, holonomic, limits, sup)
    link.base = base
    joint_kw = {"tolerance": _num("joint_tolerance", 0.01),
                "settle_tolerance": _num("joint_settle_tolerance", 0.03)}
    return link, base, sup, joint_kw, load_limits(
        robot, "smartpal5" if holonomic else "kxp")


def _on_shutdown(base: BaseController, groups: list[JointGroup]) -> None:
    base.stop("the controller is shutting down")
    for g in groups:
        g.stop("the controller is shutting down")


def run_smartpal5() -> None:
    """Node smartpal5_controller: service /<robot>/rc_robot_control."""
    rospy.init_node("smartpal5_controller")
    try:
        robot = str(rospy.get_param("~robot", "smartpal5_1"))
        link, base, sup, jkw, limits = _common(robot, True, BaseLimits(max_lin=0.3, max_ang=0.5))
        arm_speed, grip_speed = _num("arm_speed", 0.5), _num("gripper_speed", 0.5)
    except ConfigError as exc:
        rospy.logfatal("smartpal5_controller: %s", exc)
        sys.exit(2)
    groups = {
        u: JointGroup(f"{robot} {UNIT_NAMES[u]}", joints, link.send_joints, sup, limits=limits,
                      speed=grip_speed if u in (UNIT_GRIPPER_R, UNIT_GRIPPER_L) else arm_speed,
                      **jkw)
        for u, joints in SMARTPAL_UNITS.items()}
    link.groups = list(groups.values())
    robot_ctl = SmartPal5(base, groups)
    link.listen()

    def handle(req):
        if req.cmd not in (7, 8):  # queries are frequent; commands are worth a line
            rospy.loginfo("%s rc_robot_control unit %d cmd %d %s", robot, req.unit, req.cmd,
                          [round(a, 4) for a in req.arg])
        unit, cmd, arg = int(req.unit), int(req.cmd), list(req.arg)
        try:
            if cmd in (CMD_MOVE_ABS, CMD_MOVE_REL) and unit in UNIT_NAMES and unit != UNIT_ALL:
                stop = base.stop if unit == UNIT_VEHICLE else groups[unit].stop
                result, val, message = leased(
                    robot, f"{UNIT_NAMES[unit]} move", stop,
                    lambda: robot_ctl.handle(unit, cmd, arg), lambda m: (0, [], m))
            else:
                result, val, message = robot_ctl.handle(unit, cmd, arg)
        except Exception as exc:  # never a traceback to the caller
            result, val, message = 0, [], f"internal error: {type(exc).__name__}: {exc}"
        if not result:
            rospy.logwarn("%s rc_robot_control unit %d cmd %d %s: %s", robot, req.unit, req.cmd,
                          list(req.arg), message)
        return rc_robot_controlResponse(result=result, val=val, message=message)

    LeasedService(f"/{robot}/rc_robot_control", rc_robot_control, handle)
    rospy.on_shutdown(lambda: _on_shutdown(base, link.groups))
    rospy.loginfo("smartpal5_controller: serving /%s/rc_robot_control", robot)
    rospy.spin()


def _pmove_handler(name: str, pmove, stop, log):
    """The tms_rc_pmove handler of one base: drive and turn leased to the caller (``stop`` when
    it hangs up), every other command run as it is; never a traceback to the caller."""

    def handle(req):
        if req.command != 6:
            log("%s tms_rc_pmove %d pdist %.4f pangle %.4f", name, req.command, req.pdist,
                req.pangle)

        def run():
            return pmove(int(req.command), float(req.pdist), float(req.pangle),
                         float(req.w_x), float(req.w_y), float(req.w_th))

        try:
            if req.command in (1, 2):
                success, message = leased(name, "drive" if req.command == 1 else "turn", stop,
                                          run, lambda m: (0, m))
            else:
                success, message = run()
        except Exception as exc:  # never a traceback to the caller
            success, message = 0, f"internal error: {type(exc).__name__}: {exc}"
        if not success:
            rospy.logwarn("%s tms_rc_pmove %d: %s", name, req.command, message)
        return tms_rc_pmoveResponse(success=success, message=message)

    return handle


def run_kxp() -> None:
    """Node kxp_controller: services /<robot>/tms_rc_pmove and /<robot>/tms_rc_katana."""
    rospy.init_node("kxp_controller")
    try:
        robot = str(rospy.get_param("~robot", "kxp"))
        link, base, sup, jkw, limits = _common(robot, False, BaseLimits(max_lin=0.3, max_ang=0.6))
        arm_speed, grip_speed = _num("arm_speed", 0.5), _num("gripper_speed", 0.5)
        glim = limits.get(KATANA_GRIPPER[0])
        g_open = rospy.get_param("~gripper_open", glim.upper if glim else 0.5)
        g_closed = rospy.get_param("~gripper_closed", glim.lower if glim else 0.0)
        for label, v in (("gripper_open", g_open), ("gripper_closed", g_closed)):
            if not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(f"parameter ~{label} = {v!r} is not a finite number")
    except ConfigError as exc:
        rospy.logfatal("kxp_controller: %s", exc)
        sys.exit(2)
    arm = JointGroup(f"{robot} katana", KATANA_ARM, link.send_joints, sup, limits=limits,
                     speed=arm_speed, **jkw)
    gripper = JointGroup(f"{robot} gripper", KATANA_GRIPPER, link.send_joints, sup,
                         limits=limits, speed=grip_speed, **jkw)
    link.groups = [arm, gripper]
    robot_ctl = Kxp(base, arm, gripper, float(g_open), float(g_closed))
    link.listen()

    handle_pmove = _pmove_handler(robot, robot_ctl.pmove, base.stop, rospy.loginfo)

    def handle_katana(req):
        if req.command != 4:
            rospy.loginfo("%s tms_rc_katana %d %s", robot, req.command,
                          [round(j, 4) for j in req.joints])
        def run():
            return robot_ctl.katana(int(req.command), list(req.joints), float(req.speed))

        try:
            if req.command in (1, 2, 3):
                group = arm if req.command == 1 else gripper
                result, val, message = leased(
                    robot, "katana move" if req.command == 1 else "gripper move", group.stop,
                    run, lambda m: (0, [], m))
            else:
                result, val, message = run()
        except Exception as exc:
            result, val, message = 0, [], f"internal error: {type(exc).__name__}: {exc}"
        if not result:
            rospy.logwarn("%s tms_rc_katana %d: %s", robot, req.command, message)
        return tms_rc_katanaResponse(result=result, val=val, message=message)

    LeasedService(f"/{robot}/tms_rc_pmove", tms_rc_pmove, handle_pmove)
    LeasedService(f"/{robot}/tms_rc_katana", tms_rc_katana, handle_katana)
    rospy.on_shutdown(lambda: _on_shutdown(base, link.groups))
    rospy.loginfo("kxp_controller: serving /%s/tms_rc_pmove and /%s/tms_rc_katana", robot, robot)
    rospy.spin()


def base_robots(robots_param: object, scenario: str) -> list[tuple[str, bool]]:
    """(name, holonomic) of the bases to serve: ``~robots`` (a list of names or a comma-separated
    string) if given, else every robot of ``scenario`` without hands (a bare mobile base); their
    drives from the scenario's world. ConfigError naming what is wrong."""
    from tms_sim.spec import SpecError, load_scenario, load_world

    if not scenario:
        raise ConfigError("parameter ~scenario is empty: name the scenario whose bases to serve")
    try:
        sc = load_scenario(scenario)
        world = load_world(sc.world)
    except SpecError as exc:
        raise ConfigError(f"parameter ~scenario: {exc}") from None
    if robots_param in (None, "", []):
        names = [n for n in sc.robots if not world.robot_named(n).hands]
        if not names:
            raise ConfigError(f"scenario {sc.name} has no bare mobile base (a robot without "
                              "hands): name the robots in ~robots")
    else:
        if isinstance(robots_param, str):
            names = [n.strip() for n in robots_param.split(",") if n.strip()]
        elif isinstance(robots_param, list) and all(isinstance(n, str) for n in robots_param):
            names = list(robots_param)
        else:
            raise ConfigError(f"parameter ~robots = {robots_param!r} must be a list of robot "
                              "names or a comma-separated string")
        unknown = [n for n in names if n not in sc.robots]
        if unknown:
            raise ConfigError(f"parameter ~robots: {', '.join(unknown)} not in scenario "
                              f"{sc.name} (robots: {', '.join(sc.robots)})")
    return [(n, world.robot_named(n).drive == "holonomic") for n in names]


def run_bases() -> None:
    """Node base_controller: one process serving /<robot>/tms_rc_pmove for every base of
    ~scenario (or of ~robots), each closed loop on its own odometry."""
    rospy.init_node("base_controller")
    try:
        robots = base_robots(rospy.get_param("~robots", ""),
                             str(rospy.get_param("~scenario", "")))
        sup, limits = _base_params(BaseLimits(max_lin=0.5, max_ang=1.0))
        call_timeout = _num("call_timeout", 5.0)
    except ConfigError as exc:
        rospy.logfatal("base_controller: %s", exc)
        sys.exit(2)
    controllers: dict[str, PmoveBase] = {}
    bases: list[BaseController] = []
    for name, holonomic in robots:
        link = SimLink(name, call_timeout)
        base = BaseController(f"{name} base", link.send_twist, holonomic, limits, sup)
        link.base = base
        link.listen()
        controllers[name] = PmoveBase(base)
        bases.append(base)

    for name, ctl in controllers.items():
        LeasedService(f"/{name}/tms_rc_pmove", tms_rc_pmove,
                      _pmove_handler(name, ctl.pmove, ctl.base.stop, rospy.logdebug))

    def shutdown() -> None:
        for base in bases:
            base.stop("the controller is shutting down")

    rospy.on_shutdown(shutdown)
    rospy.loginfo("base_controller: serving tms_rc_pmove for %d bases: %s", len(controllers),
                  ", ".join(controllers))
    rospy.spin()
