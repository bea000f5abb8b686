"""tms_rc nodes over ROS against a simulator: smartpal5_controller and kxp_controller.

By default the simulator is the kinematic double (tests/doubles/sim_double.py) with a box that
blocks KXP's way; it publishes /clock and the controllers run on sim time. Ground truth comes from
the simulator's VICON topics, not from the controllers.
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from rosutil import rosrun, stop_process, wait_for

from tms_msg_rc.srv import rc_robot_control, tms_rc_katana, tms_rc_pmove

HERE = Path(__file__).resolve().parent
START = {"smartpal5_1": (5.50, 1.50, math.pi), "kxp": (4.70, 0.80, 0.0)}
BLOCK = (5.6, 0.5, 6.0, 1.1)  # the double's box in front of KXP's start
POS_TOL, ANG_TOL = 0.01, math.radians(1.0)
START_TIMEOUT = 30.0


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


class Vicon:
    """The latest ground-truth pose (x, y, yaw) of each robot from /vicon/<r>/<r>."""

    def __init__(self, rospy):
        from geometry_msgs.msg import TransformStamped

        self.poses: dict[str, tuple[float, float, float]] = {}
        self.subs = [rospy.Subscriber(f"/vicon/{r}/{r}", TransformStamped, self._cb, r)
                     for r in START]

    def _cb(self, msg, robot):
        t, q = msg.transform.translation, msg.transform.rotation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        self.poses[robot] = (t.x, t.y, yaw)

    def settled(self, robot):
        """The pose once messages sent before now have arrived (0.3 s wall > 4 VICON periods)."""
        time.sleep(0.3)
        return self.poses[robot]

    def still(self, robot, wall=0.4):
        """True if the robot does not move over ``wall`` seconds (after settling)."""
        a = self.settled(robot)
        time.sleep(wall)
        b = self.poses[robot]
        return math.hypot(a[0] - b[0], a[1] - b[1]) < 1e-4 and abs(wrap(a[2] - b[2])) < 1e-4

    def close(self):
        for s in self.subs:
            s.unregister()


BRIDGE = HERE.parent / "src" / "tms_sim" / "scripts" / "tms_sim_bridge"


def start_simulator(kind, log_dir):
    """The kinematic double (with a box in KXP's way) or the real bridge, default scenario."""
    if kind == "double":
        log = open(log_dir / "sim.log", "ab")  # noqa: SIM115 - the child owns it
        proc = subprocess.Popen(
            [sys.executable, str(HERE / "doubles" / "sim_double.py"), "--rtf", "4",
             "--vicon-rate", "50", "--block", ",".join(map(str, BLOCK)),
             "--reach", "katana_gripper_joint=0.1,2.0"],
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        log.close()
        return proc
    return rosrun("tms_sim", "tms_sim_bridge", name="tms_sim_bridge",
                  params={"scenario": "shelf_fetch", "realtime": "false", "vicon_rate": 20,
                          "cmd_timeout": 0.1},
                  log=log_dir / "sim.log")


@pytest.fixture(scope="module", params=["double", "bridge"])
def sim(request, rospy_node, tmp_path_factory):
    kind = request.param
    if kind == "bridge" and not BRIDGE.is_file():
        pytest.skip("tms_sim_bridge is not there yet")
    log_dir = tmp_path_factory.mktemp(f"rc_nodes_{kind}")
    procs = []

    def logs():
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-4000:]}"
                         for p in log_dir.glob("*.log"))

    try:
        # as in the launch file: every node started here (the bridge too) is on sim time
        rospy_node.set_param("/use_sim_time", True)
        procs.append(start_simulator(kind, log_dir))
        params = {"motion_timeout": 30.0, "clock_guard": 2.0}
        procs.append(rosrun("tms_rc", "smartpal5_controller", name="smartpal5_controller",
                            params=params, log=log_dir / "sp5.log"))
        procs.append(rosrun("tms_rc", "kxp_controller", name="kxp_controller", params=params,
                            log=log_dir / "kxp.log"))
        for srv in ("/tms_sim/set_joint_targets", "/smartpal5_1/rc_robot_control",
                    "/kxp/tms_rc_pmove", "/kxp/tms_rc_katana"):
            try:
                rospy_node.wait_for_service(srv, timeout=START_TIMEOUT)
            except rospy_node.ROSException:
                raise AssertionError(f"{srv} did not come up; logs:\n{logs()}") from None
        rospy_node.delete_param("/use_sim_time")  # the nodes read it at start only
        vicon = Vicon(rospy_node)
        wait_for(lambda: len(vicon.poses) == 2, 10.0, what="VICON poses of both robots")
        yield Sim(kind, vicon, procs[0], log_dir)
        vicon.close()
    finally:
        if rospy_node.has_param("/use_sim_time"):
            rospy_node.delete_param("/use_sim_time")
        for p in reversed(procs):
            stop_process(p)


class Sim:
    def __init__(self, kind, vicon, proc, log_dir):
        self.kind, self.vicon, self.proc, self.log_dir = kind, vicon, proc, log_dir

    def __iter__(self):  # vicon, log_dir = sim
        return iter((self.vicon, self.log_dir))


def sp5(rospy, unit, cmd, arg=()):
    return rospy.ServiceProxy("/smartpal5_1/rc_robot_control", rc_robot_control)(
        unit, cmd, list(arg))


def pmove(rospy, command, pdist=0.0, pangle=0.0, w_x=0.0, w_th=0.0):
    return rospy.ServiceProxy("/kxp/tms_rc_pmove", tms_rc_pmove)(
        command, pdist, pangle, w_x, 0.0, w_th)


def katana(rospy, command, joints=(), speed=0.0):
    return rospy.ServiceProxy("/kxp/tms_rc_katana", tms_rc_katana)(command, list(joints), speed)


def world_of(robot, odom):
    """The world pose of an odom-frame pose (the odom origin is the start pose)."""
    sx, sy, sth = START[robot]
    x, y, th = odom
    return (sx + math.cos(sth) * x - math.sin(sth) * y, sy + math.sin(sth) * x + math.cos(sth) * y,
            wrap(sth + th))


def in_thread(fn, *args):
    box = {}
    th = threading.Thread(target=lambda: box.setdefault("resp", fn(*args)), daemon=True)
    th.start()
    return th, box


def test_smartpal_moves_holonomically_to_an_odom_pose(rospy_node, sim):
    vicon, _ = sim
    resp = sp5(rospy_node, 1, 8)
    assert resp.result == 1 and len(resp.val) == 3
    goal = (resp.val[0] + 0.35, resp.val[1] - 0.25, wrap(resp.val[2] + 0.6))
    resp = sp5(rospy_node, 1, 15, goal)
    assert (resp.result, resp.message) == (1, "")
    got = sp5(rospy_node, 1, 8).val
    assert math.hypot(got[0] - goal[0], got[1] - goal[1]) <= POS_TOL
    assert abs(wrap(got[2] - goal[2])) <= ANG_TOL
    truth, want = vicon.settled("smartpal5_1"), world_of("smartpal5_1", goal)
    assert math.hypot(truth[0] - want[0], truth[1] - want[1]) <= POS_TOL
    assert abs(wrap(truth[2] - want[2])) <= ANG_TOL
    assert vicon.still("smartpal5_1")


def test_smartpal_stop_from_another_client_interrupts(rospy_node, sim):
    vicon, _ = sim
    before = vicon.settled("smartpal5_1")
    th, box = in_thread(sp5, rospy_node, 1, 16, [-3.0, 0.0, 0.0])  # backwards: open floor
    wait_for(lambda: math.dist(vicon.poses["smartpal5_1"][:2], before[:2]) > 0.05, 20.0,
             what="SmartPal moving")
    assert sp5(rospy_node, 1, 6).result == 1
    th.join(10.0)
    resp = box["resp"]
    assert resp.result == 0 and "stopped by a stop command" in resp.message
    assert vicon.still("smartpal5_1")
    assert math.dist(vicon.poses["smartpal5_1"][:2], before[:2]) < 2.5


def test_smartpal_joints_and_errors(rospy_node, sim):
    arm = [0.1, -0.3, 0.2, -0.9, 0.0, 0.3, -0.2]
    assert sp5(rospy_node, 2, 15, arm + [1.0]).result == 1
    resp = sp5(rospy_node, 2, 7)
    assert resp.result == 1 and list(resp.val) == pytest.approx(arm, abs=0.01)
    assert sp5(rospy_node, 4, 15, [0.5]).result == 1
    assert sp5(rospy_node, 6, 15, [0.2, 0.1]).result == 1
    resp = sp5(rospy_node, 3, 15, [0.0] * 3)
    assert resp.result == 0 and "expected 7 joint value(s)" in resp.message
    resp = sp5(rospy_node, 7, 15, [])
    assert resp.result == 0 and resp.message.startswith("unknown unit 7")
    resp = sp5(rospy_node, 1, 15, [1.0, float("nan"), 0.0])
    assert resp.result == 0 and "not a finite number" in resp.message
    # back to the zero pose, relative to where the arm is (keeps the hand off the furniture)
    here = sp5(rospy_node, 2, 7).val
    assert sp5(rospy_node, 2, 16, [-q for q in here]).result == 1
    assert list(sp5(rospy_node, 2, 7).val) == pytest.approx([0.0] * 7, abs=0.02)


def test_kxp_blocked_drive_fails_and_leaves_it_stopped(rospy_node, sim):
    # the double's box, or (real bridge, default scenario) the person standing at (6.5, 1.0)
    vicon, _ = sim
    x0 = vicon.settled("kxp")[0]
    resp = pmove(rospy_node, 1, pdist=1.5)
    assert resp.success == 0
    assert "no progress for 2 s" in resp.message and "blocked" in resp.message
    assert vicon.still("kxp")
    x_stop = vicon.poses["kxp"][0]
    assert x0 + 0.5 < x_stop < x0 + 1.5 - 0.1
    # it can back away from the obstacle afterwards
    resp = pmove(rospy_node, 1, pdist=-0.3)
    assert (resp.success, resp.message) == (1, "")
    assert vicon.settled("kxp")[0] == pytest.approx(x_stop - 0.3, abs=POS_TOL)


def test_kxp_turns_in_place_and_drives(rospy_node, sim):
    vicon, _ = sim
    x0, y0, th0 = vicon.settled("kxp")
    resp = pmove(rospy_node, 2, pangle=-math.pi / 2)
    assert (resp.success, resp.message) == (1, "")
    x1, y1, th1 = vicon.settled("kxp")
    assert math.hypot(x1 - x0, y1 - y0) < 1e-3  # in place
    assert abs(wrap(th1 - th0 + math.pi / 2)) <= ANG_TOL
    resp = pmove(rospy_node, 1, pdist=0.4, w_x=0.2)
    assert (resp.success, resp.message) == (1, "")
    x2, y2, _ = vicon.settled("kxp")
    assert math.hypot(x2 - x1, y2 - (y1 - 0.4)) <= POS_TOL
    resp = pmove(rospy_node, 6)
    x, y, th = map(float, resp.message.split())
    assert resp.success == 1 and abs(wrap(th + math.pi / 2)) <= 2 * ANG_TOL
    assert pmove(rospy_node, 7).message.startswith("unknown pmove command 7")


def test_kxp_pause_and_resume_over_ros(rospy_node, sim):
    vicon, _ = sim
    y0 = vicon.settled("kxp")[1]
    th, box = in_thread(pmove, rospy_node, 1, -0.5)  # backwards: toward +y again
    wait_for(lambda: abs(vicon.poses["kxp"][1] - y0) > 0.05, 20.0, what="KXP moving")
    assert pmove(rospy_node, 4).success == 1
    assert vicon.still("kxp", wall=0.8) and th.is_alive()  # longer than the stall window
    assert pmove(rospy_node, 5).success == 1
    th.join(20.0)
    assert (box["resp"].success, box["resp"].message) == (1, "")
    assert abs(vicon.settled("kxp")[1] - (y0 + 0.5)) <= POS_TOL


def test_katana_and_gripper(rospy_node, sim):
    q = [0.2, 0.4, -0.3, 0.5, 0.1]
    assert katana(rospy_node, 1, q, 1.0).result == 1
    assert katana(rospy_node, 2).result == 1  # open
    # the double puts a can between the fingers (they stop at 0.1: success); the bridge has none
    closed = 0.1 if sim.kind == "double" else 0.0
    resp = katana(rospy_node, 3)
    assert (resp.result, resp.message) == (1, "")
    resp = katana(rospy_node, 4)
    # a joint reached within the 0.01 rad tolerance may sag a little under load afterwards
    assert resp.result == 1 and list(resp.val) == pytest.approx(q + [closed], abs=0.02)
    resp = katana(rospy_node, 1, [0.0, float("inf"), 0, 0, 0])
    assert resp.result == 0 and "katana_j2" in resp.message


def test_frozen_simulator_gives_an_error_not_a_hang(rospy_node, sim):
    os.killpg(sim.proc.pid, signal.SIGSTOP)  # the simulator hangs: no /clock, no odometry
    try:
        time.sleep(0.2)
        resp = sp5(rospy_node, 1, 16, [0.2, 0.0, 0.0])
        assert resp.result == 0 and "no odometry for 2 s (wall clock)" in resp.message
    finally:
        os.killpg(sim.proc.pid, signal.SIGCONT)
    resp = sp5(rospy_node, 1, 16, [-0.05, 0.0, 0.0])  # and works again once it runs
    assert (resp.result, resp.message) == (1, "")
