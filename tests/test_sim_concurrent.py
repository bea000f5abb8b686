"""Both robots fetching at the same time in one room (the whole simulated system, fast mode).

Scenario both_fetch: SmartPal V (2002) fetches the chipstar (7001) from the shelf, KXP (2006) the
green chipstar (7003) from the small table, both for the one user (1001). The two get_object
requests (task 8001, robot_id set) reach the task scheduler at the same time. Both runs must
overlap in time and succeed, both objects must end with the user (DB place 1001), the robots'
footprints (from VICON, every frame) must never touch, and the simulator must report no contact
of a robot with the other robot, furniture, a wall or the person.
"""
from __future__ import annotations

import math
import threading

import pytest
from simwatch import start_system, stop_system
from tms_system import StatusLog, request

SMARTPAL, KXP = 2002, 2006
FETCHES = {SMARTPAL: 7001, KXP: 7003}  # robot -> object (scenario both_fetch)
USER = 1001
GET_OBJECT = 8001


@pytest.fixture()
def sim(rospy_node, tmp_path):
    system, watch, _ = start_system(rospy_node, tmp_path, "both_fetch", fast=True)
    log = StatusLog(rospy_node)
    try:
        log.wait_connected()
        yield watch, log
    finally:
        log.close()
        stop_system(rospy_node, system, watch)


def run_interval(log: StatusLog, run_id: int) -> tuple[float, float]:
    """(first running, final) stamps of a run, seconds of sim time."""
    with log.cond:
        msgs = list(log.status.get(run_id, []))
    running = [m.header.stamp.to_sec() for m in msgs if m.state == "running"]
    final = [m.header.stamp.to_sec() for m in msgs if m.state in ("succeeded", "aborted",
                                                                   "preempted")]
    assert running and final, [m.state for m in msgs]
    return min(running), min(final)


class ContactTimes:
    """When (sim time) each robot|body contact pair was first reported on /tms_sim/status."""

    def __init__(self, rospy, watch) -> None:
        from tms_msg_sim.msg import SimStatus

        self.watch = watch
        self.lock = threading.Lock()
        self.first: dict[str, str] = {}
        self.sub = rospy.Subscriber("/tms_sim/status", SimStatus, self._on_status)

    def _on_status(self, msg) -> None:
        with self.lock:
            for pair in msg.contacts:
                if pair not in self.first:
                    poses = {rid: tuple(round(v, 3) for v in self.watch.pose(rid))
                             for rid in FETCHES}
                    self.first[pair] = f"{msg.sim_time:.2f} s sim, robots at {poses}"

    def close(self) -> None:
        self.sub.unregister()


def both_fetch_at_once(rospy_node, watch, log) -> dict:
    """Send both requests at the same moment; wait for both runs; what the test checks."""
    times = ContactTimes(rospy_node, watch)
    with watch.lock:
        events0 = watch.status.contact_events
        watch.contact_pairs.clear()
        watch.min_gap = math.inf
    answers: dict[int, object] = {}
    go = threading.Barrier(len(FETCHES))

    def send(rid: int, oid: int) -> None:
        go.wait(10)
        answers[rid] = request(rospy_node, GET_OBJECT, rid, oid, USER)

    threads = [threading.Thread(target=send, args=item) for item in FETCHES.items()]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert set(answers) == set(FETCHES), "a request got no answer"
    for rid, resp in answers.items():
        assert resp.result == 1 and resp.robot_id == rid, resp.message
    finals = {rid: log.final(resp.run_id, timeout=300) for rid, resp in answers.items()}
    watch.wait_sim(0.5)  # one more status message after the runs ended
    from tms_db.client import DbClient

    db = DbClient()
    try:
        objects = {oid: db.current(oid) for oid in FETCHES.values()}
    finally:
        db.close()
    times.close()
    with watch.lock:
        contacts = sorted(f"{p} (first at {times.first.get(p, '?')})"
                          for p in watch.contact_pairs)
        events = watch.status.contact_events - events0
        gap = watch.min_gap
    return {"finals": finals, "intervals": {rid: run_interval(log, a.run_id)
                                            for rid, a in answers.items()},
            "objects": objects, "contacts": contacts, "contact_events": events, "gap": gap,
            "stands": {rid: tuple(round(v, 3) for v in watch.pose(rid)) for rid in FETCHES}}


@pytest.mark.timeout(400)
def test_both_robots_fetch_at_once_without_touching(rospy_node, sim):
    watch, log = sim
    out = both_fetch_at_once(rospy_node, watch, log)
    for rid, final in out["finals"].items():
        assert final.state == "succeeded", (rid, final.message)
    (a0, a1), (b0, b1) = out["intervals"][SMARTPAL], out["intervals"][KXP]
    assert a0 < b1 and b0 < a1, f"the runs did not overlap: {out['intervals']}"
    for oid, rec in out["objects"].items():
        assert rec is not None and rec.place == USER and rec.state == 1, (oid, rec)
    assert out["gap"] > 0.0 and math.isfinite(out["gap"]), out["gap"]
    assert out["contacts"] == [] and out["contact_events"] == 0, out["contacts"]
    print(f"\nSmartPal V {a1 - a0:.1f} s, KXP {b1 - b0:.1f} s sim, overlap "
          f"{min(a1, b1) - max(a0, b0):.1f} s; min footprint gap {out['gap']:.3f} m; "
          f"hand-over stands {out['stands']}")
