"""Robot selection and cancel through the task scheduler, in the simulated room (the whole
system, real time: cancel-to-standstill is a sim-time property).

Scenario shelf_fetch: the chipstar on the shelf, both robots idle at their start poses.
1. A fetch with robot_id 0: the robot nearer the shelf (its approach pose there) is chosen, and
   the response lists both robots with robot planning's estimates.
2. With that robot busy on it, a second fetch with robot_id 0 goes to the other robot, because
   waiting for the first would cost more.
3. /tms_ts/cancel of the first run while its robot drives: the run ends preempted and the base
   stands still within 0.2 s of sim time of the cancel.
4. /tms_ts/cancel of every run of the second robot (run_id 0, robot_id): preempted too.
"""
from __future__ import annotations

import math

import pytest
from rosutil import wait_for
from simwatch import standstill_latency, start_system, stop_system
from tms_system import StatusLog, request

SMARTPAL, KXP = 2002, 2006
CHIPSTAR, USER = 7001, 1001
SHELF = 6010


@pytest.fixture(scope="module")
def sim(rospy_node, tmp_path_factory):
    system, watch, rp = start_system(rospy_node, tmp_path_factory.mktemp("select"),
                                     "shelf_fetch", fast=False)
    log = StatusLog(rospy_node)
    log.wait_connected()
    yield watch, log
    log.close()
    stop_system(rospy_node, system, watch)


def shelf_approaches(rospy_node) -> dict[str, tuple[float, float, float]]:
    """Where each robot stands to reach into the shelf (the ID table's approach poses)."""
    from tms_db.store import approach_poses
    from tms_msg_db.msg import Tmsdb
    from tms_msg_db.srv import TmsdbGetData

    rows = rospy_node.ServiceProxy("/tms_db_reader", TmsdbGetData)(
        Tmsdb(id=SHELF + 100000)).tmsdb
    return approach_poses(rows[0].etcdata)


def cancel(rospy_node, run_id: int = 0, robot_id: int = 0):
    from tms_msg_ts.srv import ts_cancel

    return rospy_node.ServiceProxy("/tms_ts/cancel", ts_cancel)(run_id=run_id,
                                                                robot_id=robot_id)


@pytest.mark.timeout(300)
def test_choose_the_nearer_robot_then_the_other_then_cancel(rospy_node, sim):
    watch, log = sim
    approach = shelf_approaches(rospy_node)
    dist = {rid: math.dist(watch.pose(rid)[:2], approach[name][:2])
            for rid, name in ((SMARTPAL, "smartpal5_1"), (KXP, "kxp"))}
    nearer, other = sorted(dist, key=dist.get)

    first = request(rospy_node, 8001, 0, CHIPSTAR, USER)
    assert first.result == 1, first.message
    assert first.robot_id == nearer, (first.message, dist)
    cands = {c.robot_id: c for c in first.candidates}
    assert set(cands) == {SMARTPAL, KXP} and cands[nearer].capable
    assert cands[nearer].path_length > 0 and cands[nearer].duration > 0
    assert cands[nearer].cost == min(c.cost for c in first.candidates if c.capable)

    # the chosen robot drives away: it is busy now
    start = watch.pose(nearer)
    wait_for(lambda: math.dist(watch.pose(nearer)[:2], start[:2]) > 0.2, 60,
             what=f"robot {nearer} under way")
    second = request(rospy_node, 8001, 0, CHIPSTAR, USER)
    assert second.result == 1, second.message
    cands2 = {c.robot_id: c for c in second.candidates}
    assert cands2[nearer].waiting > 0, second.candidates
    assert second.robot_id == other, second.message
    assert cands2[other].cost < cands2[nearer].cost

    # cancel the first run while its robot moves: preempted, standing still within 0.2 s sim
    t_call = watch.now()
    resp = cancel(rospy_node, run_id=first.run_id)
    assert resp.result == 1 and list(resp.run_ids) == [first.run_id], resp.message
    final = log.final(first.run_id, timeout=30)
    assert final.state == "preempted", final.message
    latency = standstill_latency(watch, nearer, t_call)
    print(f"\ncancel -> standstill: {latency:.3f} s sim")
    assert latency <= 0.2

    # every run of the other robot
    resp = cancel(rospy_node, robot_id=other)
    assert resp.result == 1 and second.run_id in resp.run_ids, resp.message
    assert log.final(second.run_id, timeout=30).state == "preempted"
