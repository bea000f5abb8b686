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
from simwatch import ROBOTS, Rp, Watch, standstill_latency, start_system, stop_system

PI = math.pi


@pytest.fixture(scope="class")
def fast(rospy_node, tmp_path_factory):
    system, watch, rp = start_system(rospy_node, tmp_path_factory.mktemp("rp_multi_fast"),
                                "shelf_fetch", fast=True)
    yield watch, rp
    stop_system(rospy_node, system, watch)


@pytest.fixture(scope="class")
def realtime(rospy_node, tmp_path_factory):
    system, watch, rp = start_system(rospy_node, tmp_path_factory.mktemp("rp_multi_rt"),
                                "smartpal_fetch", fast=False)
    yield watch, rp
    stop_system(rospy_node, system, watch)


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
    latency = standstill_latency(watch, 2002, t_call)
    print(f"\nstop latency: {latency:.3f} s sim (from /tms_rp/stop to zero twist in odometry)")
    assert latency <= 0.2
