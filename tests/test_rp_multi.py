"""Robot planning with both robots in one simulated room (the whole system, tests/tms_system.py):
moves at the same time on crossing routes, a stop during a move (real time: the latency is a
sim-time property), estimates for robot selection.

VICON gives each robot's true pose at 100 Hz; the footprints' distance is computed here from
those poses (rectangles of the robots' sizes), independently of the planner.
"""
from __future__ import annotations

import math
import threading

import pytest
from rosutil import wait_for
from tms_system import TmsSystem

PI = math.pi
ROBOTS = {2002: ("smartpal5_1", 0.555, 0.613), 2006: ("kxp", 0.500, 0.600)}


def yaw_of(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def footprint_gap(a, b) -> float:
    """Distance between two robots' footprints, each (x, y, yaw, length, width)."""
    from tms_rp.grid_map import Rect

    return Rect(*a).distance_to_polygon(Rect(*b).polygon())


class Watch:
    """/clock, /tms_sim/status, each robot's VICON pose and odometry, and the smallest gap
    between the two footprints over every VICON frame."""

    def __init__(self, rospy) -> None:
        from geometry_msgs.msg import TransformStamped
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock

        from tms_msg_sim.msg import SimStatus

        self.lock = threading.Lock()
        self.clock = 0.0
        self.status = None
        self.contact_pairs: set[str] = set()
        self.vicon: dict[int, tuple[float, float, float, float]] = {}
        self.odom: dict[int, list[tuple[float, float, float, float, float, float]]] = {
            rid: [] for rid in ROBOTS}
        self.min_gap = math.inf
        self.subs = [rospy.Subscriber("/clock", Clock, self._on_clock, queue_size=10),
                     rospy.Subscriber("/tms_sim/status", SimStatus, self._on_status)]
        for rid, (name, _, _) in ROBOTS.items():
            self.subs.append(rospy.Subscriber(f"/vicon/{name}/{name}", TransformStamped,
                                              self._on_vicon, callback_args=rid,
                                              queue_size=100))
            self.subs.append(rospy.Subscriber(f"/{name}/odom", Odometry, self._on_odom,
                                              callback_args=rid, queue_size=100))

    def _on_clock(self, msg) -> None:
        with self.lock:
            self.clock = max(self.clock, msg.clock.to_sec())

    def _on_status(self, msg) -> None:
        with self.lock:
            self.status = msg
            self.contact_pairs.update(msg.contacts)

    def _on_vicon(self, msg, rid: int) -> None:
        t, q = msg.transform.translation, msg.transform.rotation
        with self.lock:
            self.vicon[rid] = (t.x, t.y, yaw_of(q), msg.header.stamp.to_sec())
            if len(self.vicon) == 2:
                a, b = (self.vicon[r] for r in ROBOTS)
                if abs(a[3] - b[3]) < 0.02:  # the same frame (or the one before)
                    gap = footprint_gap((*a[:3], *ROBOTS[2002][1:]), (*b[:3], *ROBOTS[2006][1:]))
                    self.min_gap = min(self.min_gap, gap)

    def _on_odom(self, msg, rid: int) -> None:
        p, tw = msg.pose.pose.position, msg.twist.twist
        with self.lock:
            self.odom[rid].append((msg.header.stamp.to_sec(), p.x, p.y, tw.linear.x,
                                   tw.linear.y, tw.angular.z))

    def now(self) -> float:
        with self.lock:
            return self.clock

    def pose(self, rid: int) -> tuple[float, float, float]:
        with self.lock:
            return self.vicon[rid][:3]

    def wait_sim(self, seconds: float, timeout: float = 30.0) -> None:
        t0 = self.now()
        wait_for(lambda: self.now() >= t0 + seconds, timeout, what=f"{seconds} s of sim time")

    def close(self) -> None:
        for sub in self.subs:
            sub.unregister()


class Rp:
    """Proxies of robot planning's services."""

    def __init__(self, rospy) -> None:
        from tms_msg_rp.srv import rp_cmd, rp_estimate, rp_stop

        for srv in ("/rp_cmd", "/tms_rp/estimate", "/tms_rp/stop"):
            rospy.wait_for_service(srv, timeout=30)
        self.cmd = rospy.ServiceProxy("/rp_cmd", rp_cmd)
        self.est = rospy.ServiceProxy("/tms_rp/estimate", rp_estimate)
        self.stop = rospy.ServiceProxy("/tms_rp/stop", rp_stop)

    def estimate(self, robot: int, subtasks):
        from tms_msg_rp.msg import Subtask

        return self.est(robot, [Subtask(c, a) for c, a in subtasks])


def _system(rospy_node, tmp, scenario: str, fast: bool):
    args = ["--sim", "--scenario", scenario, "--no-record"] + (["--fast"] if fast else [])
    system = TmsSystem(tmp, *args).start(timeout=120)
    watch = None
    try:
        watch = Watch(rospy_node)
        wait_for(lambda: watch.status is not None and len(watch.vicon) == 2 and watch.now() > 0,
                 30, what="the simulator's clock, status and VICON")
        return system, watch, Rp(rospy_node)
    except Exception:
        if watch:
            watch.close()
        system.stop()
        raise


def _teardown(rospy_node, system, watch) -> None:
    watch.close()
    system.stop()
    # tms_sim.launch sets /use_sim_time on the shared master; later modules run on wall time
    if rospy_node.has_param("/use_sim_time"):
        rospy_node.delete_param("/use_sim_time")


@pytest.fixture(scope="class")
def fast(rospy_node, tmp_path_factory):
    system, watch, rp = _system(rospy_node, tmp_path_factory.mktemp("rp_multi_fast"),
                                "shelf_fetch", fast=True)
    yield watch, rp
    _teardown(rospy_node, system, watch)


@pytest.fixture(scope="class")
def realtime(rospy_node, tmp_path_factory):
    system, watch, rp = _system(rospy_node, tmp_path_factory.mktemp("rp_multi_rt"),
                                "smartpal_fetch", fast=False)
    yield watch, rp
    _teardown(rospy_node, system, watch)


@pytest.mark.timeout(300)
class TestFastMode:
    """One fast-mode system (shelf_fetch) for what does not depend on timing."""

    def test_estimate_prefers_the_nearer_robot(self, fast):
        estimate_prefers_the_nearer_robot(*fast)

    def test_both_robots_cross_each_others_way(self, fast):
        both_robots_cross_each_others_way(*fast)


@pytest.mark.timeout(300)
class TestRealTime:
    def test_stop_stands_the_robot_still_within_0_2_s_sim(self, realtime):
        stop_stands_the_robot_still(*realtime)


def estimate_prefers_the_nearer_robot(watch: Watch, rp: Rp) -> None:
    """Scenario shelf_fetch: the chipstar on the shelf; SmartPal V stands 0.6 m from its
    approach pose, KXP farther (and its approach pose is where SmartPal V stands)."""
    fetch = [(9001, [7001]), (9002, [7001]), (9003, [1001])]
    sp, kxp = rp.estimate(2002, fetch), rp.estimate(2006, fetch)
    assert sp.result == 1 and kxp.result == 1, (sp.message, kxp.message)
    assert sp.duration < kxp.duration and sp.durations[0] < kxp.durations[0]
    assert sp.path_length < kxp.path_length
    # nothing moved
    before = {rid: watch.pose(rid) for rid in ROBOTS}
    watch.wait_sim(0.5)
    for rid in ROBOTS:
        assert math.dist(watch.pose(rid)[:2], before[rid][:2]) < 0.002


def both_robots_cross_each_others_way(watch: Watch, rp: Rp) -> None:
    """Moves commanded at the same time on crossing routes: both arrive, no robot touches
    anything, the footprints never meet."""
    goals = {2002: [-1, 4.9, 2.6, PI], 2006: [-1, 6.0, 2.4, 0.0]}  # crossing near (5.4, 1.7)
    events0 = watch.status.contact_events
    with watch.lock:
        watch.min_gap = math.inf
    box = {}
    threads = [threading.Thread(target=lambda r=rid: box.setdefault(r, rp.cmd(9001, r, goals[r])))
               for rid in goals]
    for t in threads:
        t.start()
    for t in threads:
        t.join(240)
    for rid, goal in goals.items():
        assert box[rid].result == 1, (ROBOTS[rid][0], box[rid].message)
        assert math.dist(watch.pose(rid)[:2], goal[1:3]) < 0.03
    assert watch.status.contact_events == events0, watch.contact_pairs
    assert not any("smartpal5_1" in p and "kxp" in p for p in watch.contact_pairs)
    assert 0.0 < watch.min_gap < math.inf, watch.min_gap
    print(f"\nclosest the footprints came: {watch.min_gap:.3f} m")


def stop_stands_the_robot_still(watch: Watch, rp: Rp) -> None:
    """/tms_rp/stop during a move: from the call to the base standing still (zero twist in its
    odometry from then on, no displacement) within 0.2 s of sim time."""
    box = {}
    start = watch.pose(2002)
    t = threading.Thread(target=lambda: box.setdefault("move", rp.cmd(9001, 2002, [6011])))
    t.start()
    try:
        # under way at cruise speed
        wait_for(lambda: math.dist(watch.pose(2002)[:2], start[:2]) > 0.3 or not t.is_alive(),
                 60, what="smartpal5_1 under way")
        assert t.is_alive(), box
        t_call = watch.now()
        out = rp.stop(2002, "stop test")
        assert (out.result, out.interrupted) == (1, 1), out.message
    finally:
        t.join(60)
    assert box["move"].result == 0 and box["move"].message == "stopped: stop test"
    watch.wait_sim(1.0)
    with watch.lock:
        odom = [o for o in watch.odom[2002] if o[0] >= t_call - 0.1]
    moving_before = [o for o in odom if o[0] <= t_call and math.hypot(o[3], o[4]) > 0.05]
    assert moving_before, "not moving when the stop was called"
    # the first odometry from which on the base stands still (zero twist, no displacement)
    still = None
    for i, o in enumerate(odom):
        if o[0] < t_call:
            continue
        rest = odom[i:]
        if all(abs(r[3]) + abs(r[4]) + abs(r[5]) < 1e-6 for r in rest) and \
                max(math.dist(r[1:3], o[1:3]) for r in rest) < 1e-4:
            still = o[0]
            break
    assert still is not None, odom[-5:]
    latency = still - t_call
    print(f"\nstop latency: {latency:.3f} s sim (from /tms_rp/stop to zero twist in odometry)")
    assert latency <= 0.2
