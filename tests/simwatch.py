"""Shared pieces of the tests that watch the whole simulated system (tests/tms_system.py):
the clock, VICON poses, odometry and footprint gaps of both robots; robot planning's services;
bringing a system up and down.
"""
from __future__ import annotations

import math
import threading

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


def start_system(rospy_node, tmp, scenario: str, fast: bool):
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


def stop_system(rospy_node, system, watch) -> None:
    watch.close()
    system.stop()
    # tms_sim.launch sets /use_sim_time on the shared master; later modules run on wall time
    if rospy_node.has_param("/use_sim_time"):
        rospy_node.delete_param("/use_sim_time")


def standstill_latency(watch: Watch, rid: int, t_call: float) -> float:
    """Sim seconds from ``t_call`` to the first odometry of ``rid`` from which on the base stands
    still (zero twist, no displacement); it must have been moving at ``t_call``."""
    watch.wait_sim(1.0)
    with watch.lock:
        odom = [o for o in watch.odom[rid] if o[0] >= t_call - 0.1]
    moving_before = [o for o in odom if o[0] <= t_call and math.hypot(o[3], o[4]) > 0.05]
    assert moving_before, "not moving when the stop was called"
    for i, o in enumerate(odom):
        if o[0] < t_call:
            continue
        rest = odom[i:]
        if all(abs(r[3]) + abs(r[4]) + abs(r[5]) < 1e-6 for r in rest) and \
                max(math.dist(r[1:3], o[1:3]) for r in rest) < 1e-4:
            return o[0] - t_call
    raise AssertionError(f"never stood still after the stop: {odom[-5:]}")
