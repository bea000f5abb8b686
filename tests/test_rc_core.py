"""tms_rc cores without ROS: base motions, joint groups and the two command schemes.

The controllers run against kinematic models stepped in a thread faster than real time
(tests/doubles/kinematics.py), exactly as the nodes run against the simulator's odometry.
"""
from __future__ import annotations

import math
import threading
import time

import pytest
from doubles.kinematics import Joints, KinematicBase, Stepper

from tms_rc.joints import JointCommandError, JointGroup, JointLimit, parse_urdf_limits
from tms_rc.motion import (
    ZERO,
    BaseController,
    BaseLimits,
    Drive,
    GoRelative,
    GoTo,
    MotionError,
    Outcome,
    Pose2D,
    Supervision,
    Turn,
    Twist2D,
    compose,
    limit_accel,
    speed_profile,
    wrap_angle,
)
from tms_rc.robots import KATANA_ARM, KATANA_GRIPPER, SMARTPAL_UNITS, Kxp, SmartPal5

POS_TOL, ANG_TOL = 0.01, math.radians(1.0)
FAST = Supervision(clock_guard=2.0)


# -- pure functions --------------------------------------------------------------------------
def test_wrap_and_compose():
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-3 * math.pi / 2) == pytest.approx(math.pi / 2)
    p = compose(Pose2D(1.0, 2.0, math.pi / 2), 1.0, 0.5, math.pi)
    assert (p.x, p.y) == (pytest.approx(0.5), pytest.approx(3.0))
    assert abs(wrap_angle(p.th + math.pi / 2)) < 1e-9


def test_speed_profile_caps_brakes_and_creeps():
    assert speed_profile(0.0, 0.3, 0.5, 1.5, 0.01) == 0.0
    assert speed_profile(5.0, 0.3, 0.5, 1.5, 0.01) == 0.3
    # near the goal: slow enough to stop within the remaining distance, never below the creep
    for d in (0.001, 0.01, 0.05, 0.1):
        v = speed_profile(d, 0.3, 0.5, 1.5, 0.01)
        assert 0.01 <= v <= max(0.01, math.sqrt(2 * 0.5 * d))


def test_limit_accel_bounds_the_change():
    lim = BaseLimits()
    out = limit_accel(ZERO, Twist2D(0.3, 0.3, 0.5), 0.02, lim)
    assert math.hypot(out.vx, out.vy) == pytest.approx(lim.acc_lin * 0.02)
    assert out.wz == pytest.approx(lim.acc_ang * 0.02)
    braking = limit_accel(Twist2D(0.3, 0, 0), ZERO, 0.02, lim)
    assert braking.vx == pytest.approx(0.3 - 2 * lim.acc_lin * 0.02)


def test_goto_velocity_is_in_base_link():
    m = GoTo(1.0, 0.0, math.pi / 2)
    m.begin(Pose2D(0, 0, math.pi / 2), BaseLimits())
    v = m.velocity(Pose2D(0, 0, math.pi / 2), BaseLimits())
    # facing +y, the goal at +x lies to the robot's right: -vy, no rotation needed
    assert v.vy < 0 and abs(v.vx) < 1e-9 and v.wz == 0.0


def test_bad_numbers_are_named():
    with pytest.raises(MotionError, match="goal.*nan"):
        GoTo(float("nan"), 0, 0)
    with pytest.raises(MotionError, match="drive distance"):
        Drive(float("inf"))
    with pytest.raises(MotionError, match="max_lin"):
        BaseLimits(max_lin=-1).check()


# -- base controller on a kinematic base ---------------------------------------------------------
class Rig:
    """A kinematic base, its controller and the recorded commands."""

    def __init__(self, holonomic=True, start=(0.0, 0.0, 0.0), blocked=None, sup=FAST,
                 limits=None):
        self.model = KinematicBase(*start, holonomic=holonomic, blocked=blocked)
        self.sent: list[tuple[float, Twist2D]] = []
        self.stepper = Stepper()
        self.ctl = BaseController("robot", self.send, holonomic, limits=limits, supervision=sup)
        self.stepper.hooks.append(self.tick)
        self.stepper.start()

    def send(self, tw: Twist2D) -> None:
        self.sent.append((self.stepper.t, tw))
        self.model.set_cmd(tw.vx, tw.vy, tw.wz)

    def tick(self, t: float) -> None:
        self.ctl.feed(Pose2D(*self.model.step(self.stepper.dt)), t)

    def pose(self) -> Pose2D:
        return Pose2D(self.model.x, self.model.y, self.model.th)

    def close(self):
        self.stepper.close()


@pytest.fixture
def rig_factory():
    rigs = []

    def make(**kw):
        rigs.append(Rig(**kw))
        return rigs[-1]

    yield make
    for r in rigs:
        r.close()


def in_background(fn, *args):
    box = {}
    th = threading.Thread(target=lambda: box.setdefault("out", fn(*args)), daemon=True)
    th.start()
    return th, box


def wait_until(pred, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.005)


def test_holonomic_goto_arrives_within_tolerance_and_limits(rig_factory):
    rig = rig_factory(start=(1.0, 1.0, 0.3))
    out = rig.ctl.run(GoTo(1.8, 0.5, -2.0))
    assert out.ok, out.message
    p = rig.pose()
    assert math.hypot(p.x - 1.8, p.y - 0.5) <= POS_TOL
    assert abs(wrap_angle(p.th + 2.0)) <= ANG_TOL
    lim = rig.ctl.limits
    moving = [tw for _, tw in rig.sent]
    assert max(math.hypot(t.vx, t.vy) for t in moving) <= lim.max_lin + 1e-9
    assert max(abs(t.wz) for t in moving) <= lim.max_ang + 1e-9
    assert max(abs(t.vy) for t in moving) > 0.05  # it really moved sideways, holonomically
    assert rig.sent[-1][1] == ZERO
    # acceleration bounded between consecutive commands while the motion ran
    for (t0, a), (t1, b) in zip(rig.sent, rig.sent[1:], strict=False):
        if b == ZERO or a == ZERO:
            continue
        dt = max(t1 - t0, rig.ctl.sup.min_period)
        assert math.hypot(b.vx - a.vx, b.vy - a.vy) <= 2 * lim.acc_lin * 3 * dt + 1e-9


def test_relative_move_is_in_base_link(rig_factory):
    rig = rig_factory(start=(2.0, 1.0, math.pi / 2))
    out = rig.ctl.run(GoRelative(0.3, 0.0, math.pi / 4))
    assert out.ok, out.message
    p = rig.pose()
    assert (p.x, p.y) == (pytest.approx(2.0, abs=POS_TOL), pytest.approx(1.3, abs=POS_TOL))
    assert abs(wrap_angle(p.th - 3 * math.pi / 4)) <= ANG_TOL


@pytest.mark.parametrize("angle", [math.pi / 2, -0.3, 1.5 * math.pi])
def test_differential_turn_in_place(rig_factory, angle):
    rig = rig_factory(holonomic=False, start=(4.7, 0.8, 0.0))
    out = rig.ctl.run(Turn(angle))
    assert out.ok, out.message
    p = rig.pose()
    assert (p.x, p.y) == (4.7, 0.8)
    assert abs(wrap_angle(p.th - angle)) <= ANG_TOL
    assert all(tw.vx == 0 and tw.vy == 0 for _, tw in rig.sent)


@pytest.mark.parametrize("dist", [0.8, -0.25])
def test_differential_drive_straight(rig_factory, dist):
    rig = rig_factory(holonomic=False, start=(1.0, 2.0, math.pi / 4))
    out = rig.ctl.run(Drive(dist))
    assert out.ok, out.message
    p = rig.pose()
    assert math.hypot(p.x - (1.0 + dist * math.cos(math.pi / 4)),
                      p.y - (2.0 + dist * math.sin(math.pi / 4))) <= POS_TOL
    assert all(tw.vy == 0 for _, tw in rig.sent)


def test_goto_needs_a_holonomic_base(rig_factory):
    rig = rig_factory(holonomic=False)
    out = rig.ctl.run(GoTo(1, 0, 0))
    assert not out.ok and "holonomic" in out.message


def test_blocked_motion_fails_with_no_progress_and_stops(rig_factory):
    rig = rig_factory(start=(0.0, 0.0, 0.0), blocked=lambda x, y: x > 0.3)
    out = rig.ctl.run(GoTo(1.0, 0.0, 0.0))
    assert not out.ok
    assert "no progress for 2 s" in out.message and "blocked" in out.message
    assert rig.model.blocked_steps > 0
    assert rig.sent[-1][1] == ZERO and not rig.ctl.busy


def test_stop_from_another_thread_interrupts(rig_factory):
    rig = rig_factory()
    th, box = in_background(rig.ctl.run, GoTo(5.0, 0.0, 0.0))
    wait_until(lambda: rig.model.x > 0.05)
    rig.ctl.stop()
    n_after_stop = len(rig.sent)
    th.join(5.0)
    out = box["out"]
    assert not out.ok and "stopped by a stop command" in out.message
    assert all(tw == ZERO for _, tw in rig.sent[n_after_stop - 1:])
    x = rig.model.x
    time.sleep(0.05)
    assert rig.model.x == x and x < 4.0


def test_pause_holds_and_resume_completes(rig_factory):
    rig = rig_factory()
    th, box = in_background(rig.ctl.run, GoTo(1.0, 0.0, 0.0))
    wait_until(lambda: rig.model.x > 0.2)
    rig.ctl.pause()
    assert rig.model.cmd == (0.0, 0.0, 0.0)
    x, t = rig.model.x, rig.stepper.t
    wait_until(lambda: rig.stepper.t > t + 3.0)  # longer than the stall window: not a stall
    assert rig.model.x == x and rig.ctl.busy
    rig.ctl.resume()
    th.join(10.0)
    assert box["out"].ok, box["out"].message
    assert rig.model.x == pytest.approx(1.0, abs=POS_TOL)


def test_pause_is_bounded(rig_factory):
    rig = rig_factory(sup=Supervision(pause_timeout=1.0, clock_guard=2.0))
    th, box = in_background(rig.ctl.run, GoTo(3.0, 0.0, 0.0))
    wait_until(lambda: rig.model.x > 0.05)
    rig.ctl.pause()
    th.join(10.0)
    assert not box["out"].ok and "paused for more than 1 s" in box["out"].message


def test_motion_timeout_in_sim_time(rig_factory):
    rig = rig_factory(sup=Supervision(motion_timeout=1.0, clock_guard=2.0))
    out = rig.ctl.run(GoTo(3.0, 0.0, 0.0))
    assert not out.ok and "timed out after 1 s" in out.message


def test_frozen_clock_gives_an_error_not_a_hang(rig_factory):
    rig = rig_factory(sup=Supervision(clock_guard=0.3))
    th, box = in_background(rig.ctl.run, GoTo(3.0, 0.0, 0.0))
    wait_until(lambda: rig.model.x > 0.05)
    rig.stepper.frozen.set()
    th.join(10.0)
    assert not box["out"].ok
    assert "no odometry for 0.3 s" in box["out"].message and "simulator" in box["out"].message


def test_second_motion_while_busy_is_refused(rig_factory):
    rig = rig_factory()
    th, box = in_background(rig.ctl.run, GoTo(2.0, 0.0, 0.0))
    wait_until(lambda: rig.ctl.busy)
    out = rig.ctl.run(GoTo(0.0, 1.0, 0.0))
    assert not out.ok and "busy with move to" in out.message
    rig.ctl.stop()
    th.join(5.0)


def test_wait_pose_without_odometry_is_bounded():
    ctl = BaseController("r", lambda tw: None, True, supervision=Supervision(clock_guard=0.1))
    with pytest.raises(MotionError, match="no odometry received within 0.1 s"):
        ctl.wait_pose()


# -- joint groups ------------------------------------------------------------------------------
ARM = [f"r_arm_j{i}" for i in range(1, 8)]


class JointRig:
    def __init__(self, names, limits=None, sup=FAST, fail: str = ""):
        self.model = Joints(dict.fromkeys(names, 0.0))
        self.fail = fail
        self.stepper = Stepper()
        self.groups: list[JointGroup] = []
        self.stepper.hooks.append(self.tick)
        self.names = names
        self.limits = limits
        self.sup = sup

    def send(self, names, positions, vmax):
        if self.fail:
            raise JointCommandError(self.fail)
        err = self.model.set_targets(names, positions, vmax)
        if err:
            raise JointCommandError(err)

    def group(self, name, joints, **kw):
        g = JointGroup(name, joints, self.send, supervision=self.sup, limits=self.limits, **kw)
        self.groups.append(g)
        return g

    def tick(self, t):
        q = self.model.step(self.stepper.dt)
        for g in self.groups:
            g.feed(q, t)

    def start(self):
        self.stepper.start()
        return self

    def close(self):
        self.stepper.close()


@pytest.fixture
def joint_rig():
    rigs = []

    def make(*a, **kw):
        rigs.append(JointRig(*a, **kw))
        return rigs[-1]

    yield make
    for r in rigs:
        r.close()


def test_joint_move_completes(joint_rig):
    rig = joint_rig(ARM)
    arm = rig.group("right arm", ARM, speed=0.8)
    rig.start()
    target = [0.1, -0.5, 0.3, 1.2, 0.0, -0.4, 0.7]
    out = arm.run(target)
    assert out.ok, out.message
    assert arm.positions() == pytest.approx(target, abs=0.01)
    assert rig.model.commands[0] == (ARM, target, 0.8)


def test_joint_input_checked(joint_rig):
    lims = {"r_arm_j2": JointLimit(-1.0, 1.0)}
    rig = joint_rig(ARM, limits=lims)
    arm = rig.group("right arm", ARM)
    rig.start()
    out = arm.run([0.0] * 6)
    assert not out.ok and "expected 7 joint value(s)" in out.message
    out = arm.run([0.0, 0.0, float("nan"), 0, 0, 0, 0])
    assert not out.ok and "value 2 (r_arm_j3)" in out.message
    out = arm.run([0.0, 1.5, 0, 0, 0, 0, 0])
    assert not out.ok and "r_arm_j2 = 1.5000 outside its limits [-1.0000, 1.0000]" in out.message
    out = arm.run([0.0] * 7, speed=-1.0)
    assert not out.ok and "speed" in out.message
    assert rig.model.commands == []
    # a hair beyond a limit (relative arithmetic) is clamped onto it, not refused
    assert arm.run([0.0, 1.0 + 5e-4, 0, 0, 0, 0, 0]).ok
    assert rig.model.commands[-1][1][1] == 1.0


def test_blocked_joint_fails_but_a_closing_gripper_grips(joint_rig):
    rig = joint_rig(ARM + ["r_gripper_joint"])
    rig.model.reach = {"r_arm_j4": (-3.0, 0.3), "r_gripper_joint": (0.2, 1.0)}
    arm = rig.group("right arm", ARM)
    hand = rig.group("right gripper", ["r_gripper_joint"])
    rig.start()
    out = arm.run([0, 0, 0, 1.0, 0, 0, 0])
    assert not out.ok and "no progress" in out.message and "r_arm_j4 at 0.3000" in out.message
    rig.model.q["r_gripper_joint"] = 0.8
    rig.model.target["r_gripper_joint"] = 0.8
    assert hand.run([0.0], stall_ok=True).ok
    assert hand.positions() == [pytest.approx(0.2)]


def test_joint_held_just_short_of_its_target_is_done(joint_rig):
    # the servo's holding error under load: stopped 0.02 rad short (within 0.03) is done,
    # 0.05 short is not
    rig = joint_rig(["waist_yaw"])
    rig.model.reach = {"waist_yaw": (-1.0, 0.28)}
    waist = rig.group("waist", ["waist_yaw"], settle_tolerance=0.03)
    rig.start()
    assert waist.run([0.30]) == Outcome(True, "")
    out = waist.run([0.33])
    assert not out.ok and "no progress" in out.message and "0.0500 from target" in out.message


def test_joint_stop_pause_resume(joint_rig):
    rig = joint_rig(ARM)
    arm = rig.group("right arm", ARM, speed=0.3)
    rig.start()
    th, box = in_background(arm.run, [1.5] * 7)
    wait_until(lambda: (arm.positions() or [0])[0] > 0.1)
    assert arm.pause() == ""
    held = rig.model.commands[-1][1]
    t = rig.stepper.t
    wait_until(lambda: rig.stepper.t > t + 2.5)
    assert arm.busy and arm.positions() == pytest.approx(held, abs=1e-9)
    assert arm.resume() == ""
    wait_until(lambda: arm.positions()[0] > held[0] + 0.05)
    assert arm.stop() == ""
    th.join(5.0)
    assert not box["out"].ok and "stopped by a stop command" in box["out"].message
    assert rig.model.commands[-1][1][0] < 1.5  # held where it was


def test_joint_stop_holds_where_the_joints_are_not_where_the_feed_last_said(joint_rig):
    # a controller SIGSTOPped and resumed stops its moves before its feed has caught up: the
    # hold must not drive the joints back to the positions it last heard of
    rig = joint_rig(ARM)
    arm = rig.group("right arm", ARM, speed=0.3)
    rig.start()
    th, box = in_background(arm.run, [1.5] * 7)
    wait_until(lambda: (arm.positions() or [0])[0] > 0.1)
    rig.groups.remove(arm)  # the feed stops reaching the group
    stale = arm.positions()[0]
    wait_until(lambda: rig.model.q[ARM[0]] > stale + 0.2)
    assert arm.stop() == ""
    th.join(5.0)
    assert not box["out"].ok and "stopped by a stop command" in box["out"].message
    held = rig.model.commands[-1][1][0]
    assert held > stale + 0.2
    t = rig.stepper.t
    wait_until(lambda: rig.stepper.t > t + 1.0)
    assert rig.model.q[ARM[0]] == pytest.approx(held, abs=1e-6)


def test_joint_command_refused_is_reported(joint_rig):
    rig = joint_rig(ARM, fail="bridge: unknown robot")
    arm = rig.group("right arm", ARM)
    rig.start()
    out = arm.run([0.0] * 7)
    assert not out.ok and out.message == "right arm: bridge: unknown robot"


def test_joint_states_missing_is_bounded():
    g = JointGroup("waist", ["waist_yaw"], lambda *a: None,
                   supervision=Supervision(clock_guard=0.2))
    out = g.run([0.1])
    assert not out.ok and "no joint states for 0.2 s" in out.message
    with pytest.raises(MotionError, match="no joint states for waist_yaw"):
        g.wait_positions()


def test_parse_urdf_limits():
    urdf = """<robot name="r"><link name="a"/><link name="b"/>
      <joint name="j1" type="revolute"><limit lower="-1.5" upper="2.0" velocity="1.2"
        effort="10"/></joint>
      <joint name="wheel" type="continuous"/>
      <joint name="fix" type="fixed"/></robot>"""
    lims = parse_urdf_limits(urdf)
    assert lims["j1"] == JointLimit(-1.5, 2.0, 1.2)
    assert lims["wheel"].lower == -math.inf and "fix" not in lims
    with pytest.raises(MotionError, match="not valid XML"):
        parse_urdf_limits("<robot")


# -- the command schemes --------------------------------------------------------------------------
@pytest.fixture
def smartpal(rig_factory, joint_rig):
    base = rig_factory(start=(5.5, 1.5, math.pi))
    names = [j for js in SMARTPAL_UNITS.values() for j in js]
    jr = joint_rig(names)
    groups = {u: jr.group(f"unit {u}", js) for u, js in SMARTPAL_UNITS.items()}
    jr.start()
    return SmartPal5(base.ctl, groups), base, jr


def test_smartpal_scheme(smartpal):
    sp, base, jr = smartpal
    assert sp.handle(9, 15, [])[2].startswith("unknown unit 9")
    assert sp.handle(1, 42, [])[2] == "unknown cmd 42 for unit 1 (vehicle)"
    assert "expected 3 arguments x, y, th" in sp.handle(1, 15, [1.0])[2]
    assert "has no pose" in sp.handle(2, 8, [])[2]
    assert sp.handle(1, 2, [1.0]) == (1, [], "")  # servo: nothing to do in simulation
    result, val, msg = sp.handle(1, 8, [])
    assert result == 1 and val == pytest.approx([5.5, 1.5, math.pi], abs=1e-6)
    result, val, msg = sp.handle(1, 15, [4.9, 1.65, math.pi])
    assert (result, msg) == (1, "")
    _, val, _ = sp.handle(1, 8, [])
    assert math.hypot(val[0] - 4.9, val[1] - 1.65) <= POS_TOL
    assert sp.handle(6, 15, [0.2, 0.1]) == (1, [], "")
    _, val, _ = sp.handle(6, 7, [])
    assert val == pytest.approx([0.2, 0.1], abs=0.01)
    assert sp.handle(6, 16, [-0.2, 0.0, 0.5])[0] == 1  # relative, with a speed
    assert sp.handle(6, 7, [])[1] == pytest.approx([0.0, 0.1], abs=0.01)
    assert "expected 7 joint value(s)" in sp.handle(2, 15, [0.0])[2]
    assert sp.handle(0, 15, [])[2] == "unit 0 (all) cannot move: command one unit"
    # a gripper closing on an object stops short of its target: success
    jr.model.q["r_gripper_joint"] = jr.model.target["r_gripper_joint"] = 0.6
    jr.model.reach["r_gripper_joint"] = (0.25, 1.0)
    wait_until(lambda: sp.groups[4].positions() == [0.6])
    assert sp.handle(4, 15, [0.0]) == (1, [], "")
    assert sp.groups[4].positions() == [pytest.approx(0.25)]
    result, val, _ = sp.handle(0, 7, [])
    assert result == 1 and len(val) == 3 + 7 + 7 + 1 + 1 + 2


def test_smartpal_stop_all_interrupts_the_vehicle(smartpal):
    sp, base, jr = smartpal
    th, box = in_background(sp.handle, 1, 16, [2.0, 0.0, 0.0])
    wait_until(lambda: base.model.x < 5.4)
    assert sp.handle(0, 6, []) == (1, [], "")
    th.join(5.0)
    result, _, msg = box["out"]
    assert result == 0 and "stopped by a stop command" in msg


@pytest.fixture
def kxp(rig_factory, joint_rig):
    base = rig_factory(holonomic=False, start=(4.7, 0.8, 0.0))
    jr = joint_rig(KATANA_ARM + KATANA_GRIPPER)
    k = Kxp(base.ctl, jr.group("katana", KATANA_ARM), jr.group("gripper", KATANA_GRIPPER),
            gripper_open=0.5, gripper_closed=0.0)
    jr.start()
    return k, base, jr


def test_kxp_pmove_and_katana(kxp):
    k, base, jr = kxp
    assert k.pmove(2, 0.0, math.pi / 2) == (1, "")
    assert k.pmove(1, 0.5, 0.0, w_x=0.1) == (1, "")
    assert max(tw.vx for _, tw in base.sent) <= 0.1 + 1e-9  # w_x lowered the speed
    ok, msg = k.pmove(6, 0, 0)
    x, y, th = map(float, msg.split())
    assert ok == 1 and (x, y) == (pytest.approx(4.7, abs=POS_TOL), pytest.approx(1.3, abs=POS_TOL))
    assert abs(wrap_angle(th - math.pi / 2)) <= 2 * ANG_TOL
    assert k.pmove(9, 0, 0)[1].startswith("unknown pmove command 9")
    assert "w_x" in k.pmove(1, 0.5, 0.0, w_x=-1)[1]
    assert "not a finite number" in k.pmove(1, float("nan"), 0.0)[1]
    assert k.katana(1, [0.1, 0.2, 0.3, 0.4, 0.5], 0.0) == (1, [], "")
    assert k.katana(2, [], 0.0) == (1, [], "")
    jr.model.reach["katana_gripper_joint"] = (0.1, 1.0)  # the can in the fingers
    assert k.katana(3, [], 0.0) == (1, [], "")
    result, val, _ = k.katana(4, [], 0.0)
    assert result == 1 and val == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.1], abs=0.01)
    assert "expected 5 joint value(s)" in k.katana(1, [0.1], 0.0)[2]
    assert k.katana(8, [], 0.0)[2].startswith("unknown katana command 8")
    assert k.katana(5, [], 0.0) == (1, [], "")
