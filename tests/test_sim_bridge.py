"""The simulator bridge node (tms_sim_bridge) in fast mode: topics, tf, services and status.

This test process is a rospy node on wall time (no use_sim_time): it checks what the bridge
publishes and serves, not timing.
"""
from __future__ import annotations

import math
import threading

import pytest
from geometry_msgs.msg import TransformStamped, Twist
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from rosutil import rosrun, stop_process, wait_for
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from tms_msg_sim.msg import ObjectStates, SimStatus
from tms_msg_sim.srv import Attach, Detach, Render, SetJointTargets
from tms_sim.imaging import PNG_SIGNATURE, decode_png

# SmartPal V stands 1.25 cm in front of the shelf (so its arm can touch it), KXP in the open
SCENARIO = """\
world: tms_room
robots:
  smartpal5_1: [4.57, 1.50, pi]
  kxp: [4.70, 0.80, 0.0]
person: [6.50, 1.00, pi]
objects:
  chipstar_red: {place: shelf, at: [-0.30, -0.06]}
"""


class Latest:
    """The last message of a topic and how many arrived."""

    def __init__(self, rospy, topic: str, cls, keep=None) -> None:
        self.msg = None
        self.count = 0
        self.kept: list = []
        self._keep = keep
        self._lock = threading.Lock()
        self.sub = rospy.Subscriber(topic, cls, self._cb, queue_size=50)

    def _cb(self, msg) -> None:
        with self._lock:
            self.msg = msg
            self.count += 1
            if self._keep is not None and self._keep(msg):
                self.kept.append(msg)

    def wait(self, timeout: float = 10.0, pred=None, what: str = "message"):
        def ok():
            m = self.msg
            return m if m is not None and (pred is None or pred(m)) else None
        return wait_for(ok, timeout, what=what)

    def close(self) -> None:
        self.sub.unregister()


@pytest.fixture(scope="module")
def bridge(rospy_node, tmp_path_factory):
    rospy = rospy_node
    d = tmp_path_factory.mktemp("sim_bridge")
    scenario = d / "bridge_test.yaml"
    scenario.write_text(SCENARIO)
    proc = rosrun("tms_sim", "tms_sim_bridge", name="tms_sim_bridge", log=d / "bridge.log",
                  params={"realtime": "false", "scenario": str(scenario), "cmd_timeout": 2.0,
                          "seed": 3})
    status = Latest(rospy, "/tms_sim/status", SimStatus)
    try:
        try:
            status.wait(30.0, what="/tms_sim/status from the bridge")
        except TimeoutError:
            raise AssertionError("bridge did not come up:\n" +
                                 (d / "bridge.log").read_text()[-3000:]) from None
        yield rospy, status
    finally:
        status.close()
        stop_process(proc)


def call(rospy, name: str, cls, **fields):
    rospy.wait_for_service(name, timeout=10.0)
    return rospy.ServiceProxy(name, cls)(**fields)


def test_clock_advances_and_status_reports_rtf(bridge):
    rospy, status = bridge
    clock = Latest(rospy, "/clock", Clock)
    try:
        first = clock.wait(what="/clock").clock.to_sec()
        clock.wait(pred=lambda m: m.clock.to_sec() > first + 1.0, what="/clock +1 s")
        s = status.wait(pred=lambda m: m.sim_time > 1.0 and m.real_time_factor > 0,
                        what="status with an RTF")
        assert s.steps >= int(s.sim_time * 240) - 1 and s.wall_time > 0
    finally:
        clock.close()


def test_vicon_poses_with_frame_ids(bridge):
    rospy, _ = bridge
    subs = {s: Latest(rospy, f"/vicon/{s}/{s}", TransformStamped)
            for s in ("smartpal5_1", "kxp", "wagon", "person_1")}
    try:
        for s, sub in subs.items():
            m = sub.wait(what=f"/vicon/{s}/{s}")
            assert m.header.frame_id == "world" and m.child_frame_id == f"vicon/{s}"
            q = m.transform.rotation
            assert math.isclose(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2, 1.0, abs_tol=1e-6)
            # stamps on the 100 Hz grid of sim time
            t = m.header.stamp.to_sec()
            assert abs(t * 100 - round(t * 100)) < 1e-4
        t = subs["person_1"].msg.transform.translation
        assert (t.x, t.y, t.z) == pytest.approx((6.50, 1.00, 1.60), abs=1e-3)
        t = subs["wagon"].msg.transform.translation
        assert (t.x, t.y) == pytest.approx((2.0, 2.0), abs=0.01)
        t = subs["smartpal5_1"].msg.transform.translation
        assert (t.x, t.y, t.z) == pytest.approx((4.57, 1.50, 0.0), abs=1e-3)
    finally:
        for sub in subs.values():
            sub.close()


def test_odometry_joint_states_and_tf(bridge):
    rospy, _ = bridge
    odom = Latest(rospy, "/kxp/odom", Odometry)
    js = Latest(rospy, "/smartpal5_1/joint_states", JointState)
    seen: dict[tuple[str, str], TransformStamped] = {}

    def keep(msg: TFMessage) -> bool:
        for t in msg.transforms:
            seen[(t.header.frame_id, t.child_frame_id)] = t
        return False

    tf = Latest(rospy, "/tf", TFMessage, keep=keep)
    tf_static = Latest(rospy, "/tf_static", TFMessage)
    try:
        m = odom.wait(what="/kxp/odom")
        assert m.header.frame_id == "kxp/odom" and m.child_frame_id == "kxp/base_link"
        j = js.wait(what="/smartpal5_1/joint_states")
        assert len(j.name) == 18 and len(j.position) == 18 and "r_arm_j7" in j.name
        need = {("kxp/odom", "kxp/base_link"), ("smartpal5_1/odom", "smartpal5_1/base_link"),
                ("smartpal5_1/base_link", "smartpal5_1/r_hand_link"),
                ("kxp/base_link", "kxp/katana_hand_link"), ("world", "vicon/kxp")}
        wait_for(lambda: need <= set(seen), 10.0, what=f"tf frames {need - set(seen)}")
        hand = seen[("smartpal5_1/base_link", "smartpal5_1/r_hand_link")].transform.translation
        assert (hand.x, hand.y, hand.z) == pytest.approx((0.05, -0.25, 0.44), abs=0.01)
        st = tf_static.wait(what="/tf_static")
        static = {(t.header.frame_id, t.child_frame_id): t for t in st.transforms}
        k = static[("world", "kxp/odom")].transform.translation
        assert (k.x, k.y) == pytest.approx((4.70, 0.80))
    finally:
        for s in (odom, js, tf, tf_static):
            s.close()


def test_cmd_vel_moves_the_robot_and_the_watchdog_stops_it(bridge):
    rospy, _ = bridge
    vicon = Latest(rospy, "/vicon/kxp/kxp", TransformStamped)
    odom = Latest(rospy, "/kxp/odom", Odometry)
    pub = rospy.Publisher("/kxp/cmd_vel", Twist, queue_size=1)
    try:
        wait_for(lambda: pub.get_num_connections() > 0, 10.0, what="bridge on /kxp/cmd_vel")
        x0 = vicon.wait(what="/vicon/kxp/kxp").transform.translation.x
        cmd = Twist()
        cmd.linear.x = 0.3

        def moved():
            pub.publish(cmd)
            m = vicon.msg
            return m is not None and m.transform.translation.x > x0 + 0.2
        wait_for(moved, 15.0, interval=0.05, what="kxp to drive 0.2 m forward")
        o = odom.wait(pred=lambda m: m.pose.pose.position.x > 0.1, what="odometry forward")
        assert abs(o.pose.pose.position.y) < 0.01
        # no more commands: stopped by the watchdog (2 s sim here). A command still in flight
        # may move it once more, so wait until it stays put for 50 VICON frames.
        wait_for(lambda: odom.msg.twist.twist.linear.x == 0.0, 15.0, what="kxp to stop")

        def stays_put() -> bool:
            x1, n = vicon.msg.transform.translation.x, vicon.count
            wait_for(lambda: vicon.count > n + 50, 10.0, what="more VICON frames")
            return vicon.msg.transform.translation.x == pytest.approx(x1, abs=1e-6)
        wait_for(stays_put, 20.0, interval=0.0, what="kxp to stay stopped")
        assert odom.msg.twist.twist.linear.x == 0.0
        # back to about where it started, so later tests find the room as the scenario has it
        cmd.linear.x = -0.3

        def back() -> bool:
            pub.publish(cmd)
            return vicon.msg.transform.translation.x < x0 + 0.05
        wait_for(back, 30.0, interval=0.05, what="kxp to drive back")
        wait_for(stays_put, 20.0, interval=0.0, what="kxp to stay stopped again")
    finally:
        pub.unregister()
        vicon.close()
        odom.close()


def test_set_joint_targets_service(bridge):
    rospy, _ = bridge
    js = Latest(rospy, "/kxp/joint_states", JointState)
    try:
        r = call(rospy, "/tms_sim/set_joint_targets", SetJointTargets, robot="kxp",
                 names=["katana_j2", "katana_j4"], positions=[0.5, 1.2], max_velocity=0.0)
        assert r.ok, r.message

        def reached(m):
            q = dict(zip(m.name, m.position, strict=True))
            return abs(q["katana_j2"] - 0.5) < 0.01 and abs(q["katana_j4"] - 1.2) < 0.01
        js.wait(15.0, pred=reached, what="katana_j2/j4 at their targets")
        for fields, text in (
                (dict(robot="r2d2", names=["a"], positions=[0.0]), "unknown robot 'r2d2'"),
                (dict(robot="kxp", names=["elbow"], positions=[0.0]), "no joint 'elbow'"),
                (dict(robot="kxp", names=["katana_j2"], positions=[float("nan")]),
                 "not a finite number"),
                (dict(robot="kxp", names=["katana_j2"], positions=[3.0]), "outside its limits"),
                (dict(robot="kxp", names=["katana_j2", "katana_j3"], positions=[0.1]),
                 "2 names but 1 positions")):
            r = call(rospy, "/tms_sim/set_joint_targets", SetJointTargets, max_velocity=0.0,
                     **fields)
            assert not r.ok and text in r.message, (fields, r.message)
    finally:
        js.close()


def test_attach_and_detach_services(bridge):
    rospy, _ = bridge

    def held(name: str, by: str):
        def pred(m):
            return any(o.name == name and o.held_by == by for o in m.objects)
        return pred

    objs = Latest(rospy, "/tms_sim/objects", ObjectStates)
    try:
        m = objs.wait(what="/tms_sim/objects")
        chip = next(o for o in m.objects if o.name == "chipstar_red")
        assert chip.id == 7001 and chip.furniture_id == 6010 and chip.held_by == ""
        r = call(rospy, "/tms_sim/attach", Attach, robot="smartpal5_1", link="r_hand_link",
                 object="greentea_bottle", max_distance=0.05)
        assert not r.ok and "farther than max_distance" in r.message
        r = call(rospy, "/tms_sim/attach", Attach, robot="smartpal5_1", link="r_hand_link",
                 object="pringles", max_distance=0.05)
        assert not r.ok and "unknown object 'pringles'" in r.message
        r = call(rospy, "/tms_sim/attach", Attach, robot="smartpal5_1", link="r_hand_link",
                 object="greentea_bottle", max_distance=1.0)
        assert r.ok, r.message
        objs.wait(pred=held("greentea_bottle", "smartpal5_1"), what="greentea held")
        r = call(rospy, "/tms_sim/detach", Detach, object="greentea_bottle", to_body="person_1")
        assert not r.ok and "reach" in r.message
        r = call(rospy, "/tms_sim/detach", Detach, object="greentea_bottle", to_body="")
        assert r.ok, r.message
        objs.wait(pred=held("greentea_bottle", ""), what="greentea released")
        r = call(rospy, "/tms_sim/detach", Detach, object="greentea_bottle", to_body="")
        assert not r.ok and "not held" in r.message
    finally:
        objs.close()


def test_render_returns_png_and_raw_image(bridge):
    rospy, _ = bridge
    r = call(rospy, "/tms_sim/render", Render, camera="shelf", width=64, height=48)
    assert r.ok, r.message
    assert r.compressed.format == "png" and r.compressed.data.startswith(PNG_SIGNATURE)
    img = r.image
    assert (img.width, img.height, img.encoding, img.step) == (64, 48, "rgb8", 192)
    assert len(img.data) == 64 * 48 * 3
    assert decode_png(r.compressed.data).tobytes() == bytes(img.data)
    r = call(rospy, "/tms_sim/render", Render, camera="ceiling", width=0, height=0)
    assert not r.ok and "unknown camera 'ceiling'" in r.message
    r = call(rospy, "/tms_sim/render", Render, camera="", width=-3, height=10)
    assert not r.ok and "width -3" in r.message


def test_rosrun_render_writes_a_png_file_instead_of_printing_pixels(bridge, tmp_path):
    import subprocess

    rospy, _ = bridge
    out = subprocess.run(["rosrun", "tms_sim", "render", "--camera", "shelf", "--width", "64",
                          "--height", "48", "-o", str(tmp_path / "frame.png")],
                         capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    data = (tmp_path / "frame.png").read_bytes()
    assert decode_png(data).shape == (48, 64, 3)
    assert out.stdout.startswith("render: 64x48 from camera shelf at ") and \
        f"-> {tmp_path / 'frame.png'} ({len(data)} bytes)" in out.stdout
    assert len(out.stdout) < 300  # one line, not a dump of pixel values
    # the default name is the camera's, in the working directory
    out = subprocess.run(["rosrun", "tms_sim", "render", "--width", "32", "--height", "24"],
                         capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert out.returncode == 0 and (tmp_path / "overview.png").read_bytes().startswith(
        PNG_SIGNATURE), out.stderr
    out = subprocess.run(["rosrun", "tms_sim", "render", "--camera", "ceiling", "-o",
                          str(tmp_path / "no.png")], capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and "unknown camera 'ceiling'" in out.stderr
    assert not (tmp_path / "no.png").exists()
    out = subprocess.run(["rosrun", "tms_sim", "render", "--width", "4"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2 and "--width 4: give 0" in out.stderr


def test_status_counts_vicon_and_reports_contacts(bridge):
    rospy, status = bridge
    s0 = status.wait()
    assert list(s0.vicon_subjects) == ["smartpal5_1", "kxp", "wagon", "person_1"]
    s1 = status.wait(pred=lambda m: m.vicon_published[1] > s0.vicon_published[1] + 100,
                     what="VICON counts to grow")
    assert all(c > 0 for c in s1.vicon_published)
    # swing SmartPal's hanging right arm forward into the shelf right in front of it
    r = call(rospy, "/tms_sim/set_joint_targets", SetJointTargets, robot="smartpal5_1",
             names=["r_arm_j1"], positions=[-1.0], max_velocity=0.0)
    assert r.ok, r.message
    s = status.wait(15.0, pred=lambda m: "smartpal5_1|shelf" in m.contacts,
                    what="a smartpal5_1|shelf contact")
    assert s.contact_events >= 1
