"""Faults injected into the running simulated system (fast sim, scenario shelf_fetch): real
processes killed and hung, respawned by the launch files (issue 6 section 1).

One system serves the three faults, each of which leaves the robots stopped and the system
serving, so they run in order on it:

1. robot planning (tms_rp) SIGKILLed while KXP drives: the run ends aborted with rp_cmd's lost
   connection as the reason, KXP stands still at once (its controller's move is leased to robot
   planning's connection), the launch respawns tms_rp, and the next move (home) succeeds.
2. SmartPal V's controller SIGSTOPped (hung) once its grasp has started: robot planning finds it
   not answering its probes, the run ends aborted naming smartpal5_controller, the robot stands
   still; after SIGCONT the commands that had queued in the hung controller do not move the robot
   (their caller left), and the next grasp succeeds.
3. the DB (tms_db_manager) SIGKILLed with one KXP run running and two queued (short moves that
   read the DB): every run ends in a defined state, the launch respawns the DB, the task
   scheduler writes the journal entries it kept meanwhile, nothing journalled before the kill is
   missing, every run's events are in the journal in order, the entity tables kept their rows,
   and the next move succeeds.

Bounds (waits, not timing assertions) are stated beside each wait. Figures: one "fault" row per
case (tests/figures.py), detection_s = wall seconds from the injection to the run's final status.
"""
from __future__ import annotations

import math
import os
import signal
import sqlite3
import time

import figures
import pytest
from rosutil import wait_for
from simwatch import start_system, stop_system
from tms_system import StatusLog, request, write_task

from tms_bringup.graph import bounded_proxy

pytestmark = pytest.mark.faults

SMARTPAL, KXP = 2002, 2006
CHIPSTAR, USER = 7001, 1001
BIG_SHELF = 6011
GET_OBJECT = 8001
# tasks the fixture writes into the DB: a move to a place's approach pose, KXP back to its start
# pose, a grasp alone
TASKS = {8090: ("fault_goto", "9001$pid +"), 8091: ("fault_kxp_home", "9001$-1$4.70$0.80$0.0 +"),
         8092: ("fault_grasp", "9002$oid +")}
GOTO, KXP_HOME, GRASP = list(TASKS)
# launch respawn_delay 1 s + a node's start (robot planning loads its map and IK: the longest)
RESPAWN_BOUND = 30.0
# a run whose rp_cmd connection broke: TS ends it at once, then asks tms_rp/stop (rp_timeout 2 s)
RP_LOST_BOUND = 15.0
# a hung RC: probe after 1 s, ~rc_alive_timeout 3 s, robot planning's stop after the failure
# (0.5 s recheck), then TS's stop (rp_timeout 2 s)
RC_HUNG_BOUND = 25.0
STILL_POS, STILL_YAW = 0.002, 0.005  # m, rad over 0.5 s of sim time
COAST_BOUND = 0.3  # m a robot may travel after its planner died (0.3 m/s, braking, fast sim)


def node_pid(name: str) -> int | None:
    """The pid of the running node ``name`` (master lookupNode + the node's getPid), or None."""
    import rosgraph

    try:
        api = rosgraph.Master("/tms_faults").lookupNode(name)
        code, _, pid = bounded_proxy(api, 2.0).getPid(
            "/tms_faults")
    except Exception:  # noqa: BLE001 - not registered, dead, or not answering
        return None
    return int(pid) if code == 1 else None


def node_pids(rospy) -> dict[str, int | None]:
    """{node: pid} of every node registered at the master but this test process."""
    import rosgraph

    state = rosgraph.Master("/tms_faults").getSystemState()
    names = {n for kind in state for _, nodes in kind for n in nodes} - {rospy.get_name()}
    return {n: node_pid(n) for n in sorted(names)}


def assert_others_untouched(before: dict[str, int | None], after: dict[str, int | None],
                            killed: str) -> None:
    """No node but the killed one was restarted: a respawned node's registration makes the
    master send "shutdown" to the dead node's old XML-RPC address, which must not have reached
    another node that got the same port."""
    changed = {n: (pid, after.get(n)) for n, pid in before.items()
               if n != killed and pid is not None and after.get(n) != pid}
    assert not changed, f"other nodes restarted or gone (pid before, after): {changed}"


def respawned(name: str, old_pid: int) -> int:
    """Wait (RESPAWN_BOUND) for a new process of node ``name`` answering; its pid."""
    return wait_for(lambda: (lambda p: p if p and p != old_pid else None)(node_pid(name)),
                    RESPAWN_BOUND, interval=0.1, what=f"{name} respawned by the launch")


def assert_still(watch, rid: int) -> tuple[float, float, float]:
    """The robot's VICON pose does not change over 0.5 s of sim time; that pose."""
    p0 = watch.pose(rid)
    watch.wait_sim(0.5)
    p1 = watch.pose(rid)
    moved = math.dist(p0[:2], p1[:2])
    turned = abs(math.remainder(p1[2] - p0[2], 2 * math.pi))
    assert moved < STILL_POS and turned < STILL_YAW, \
        f"robot {rid} still moving: {moved:.4f} m, {turned:.4f} rad in 0.5 s sim"
    return p1


def wait_moving(watch, rid: int, start, metres: float = 0.1, timeout: float = 60.0) -> None:
    wait_for(lambda: math.dist(watch.pose(rid)[:2], start[:2]) > metres, timeout,
             what=f"robot {rid} under way (VICON)")


def run_events(log: StatusLog, run_id: int) -> list[tuple[str, str]]:
    with log.cond:
        return [(e.label, e.event) for e in log.events.get(run_id, [])]


def ok_request(rospy, *args, **kw):
    resp = request(rospy, *args, **kw)
    assert resp.result == 1, resp.message
    return resp


def journal(timeout: float = 5.0):
    from tms_db.client import JournalClient

    runs, events, _ = JournalClient(timeout=timeout).read(limit=100000, events=True)
    return {r["run_id"]: r for r in runs}, events


def entity_rows(db_path) -> dict[str, object]:
    """What the entity tables hold (read-only, beside the running DB)."""
    con = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True, timeout=5)
    try:
        return {"definitions": con.execute("SELECT COUNT(*) FROM definitions").fetchone()[0],
                "current": set(con.execute("SELECT id, sensor FROM current").fetchall()),
                "history": con.execute("SELECT COUNT(*) FROM history").fetchone()[0]}
    finally:
        con.close()


def _readable() -> bool:
    try:
        journal(timeout=1.0)
        return True
    except Exception:  # noqa: BLE001 - not back yet
        return False


def event_key(e: dict) -> tuple:
    return (e["run_id"], e["event"], e["label"], e["state"], e["message"], e["stamp"])


def assert_journalled(log: StatusLog, finals: dict) -> tuple[dict, list]:
    """Wait (30 s: the scheduler's writer retries with backoff up to 2 s) until the journal holds
    each run's outcome; then each run's subtask events there are the ones published, in order,
    its events in time order, its state and message the final status's. (runs, events)."""
    def caught_up():
        runs_now, _ = journal()
        return all(runs_now.get(i, {}).get("state") == f.state for i, f in finals.items())

    wait_for(caught_up, 30, interval=0.2, what="the journal caught up with the runs' outcomes")
    runs, events = journal()
    for i, final in finals.items():
        mine = [e for e in events if e["run_id"] == i]
        journalled = [(e["label"], e["event"]) for e in mine if e["label"]]
        assert journalled == run_events(log, i), (i, journalled, run_events(log, i))
        stamps = [e["stamp"] for e in mine]
        assert stamps == sorted(stamps), (i, stamps)
        assert runs[i]["state"] == final.state, (i, runs[i], final)
        assert runs[i]["message"] == final.message, (i, runs[i], final)
    return runs, events


def test_lease_stops_a_motion_when_its_caller_hangs_up_and_refuses_a_stale_one():
    """tms_rc.lease on a socket pair (no ROS): the stop comes when the peer closes, repeatedly
    until the motion ends; none while the peer stays; a command whose caller left is refused."""
    import socket
    import threading

    from tms_rc.lease import CallerGone, Lease

    server, client = socket.socketpair()
    stops: list[str] = []
    ended = threading.Event()
    with Lease(server, stops.append, "drive", "/tms_rp"):
        time.sleep(0.1)
        assert stops == [], "stopped while the caller was there"
    with Lease(server, lambda why: (stops.append(why), ended.set()), "drive", "/tms_rp"):
        client.close()
        assert ended.wait(2.0), "no stop after the caller hung up"
        time.sleep(0.15)
    assert len(stops) >= 2 and "/tms_rp hung up" in stops[0], stops  # repeated until the end
    with pytest.raises(CallerGone, match="hung up before it started"):
        with Lease(server, stops.append, "drive", "/tms_rp"):
            pytest.fail("a command whose caller left was executed")
    server.close()


@pytest.fixture(scope="module")
def sim(rospy_node, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("faults")
    system, watch, rp = start_system(rospy_node, tmp, "shelf_fetch", fast=True)
    log = StatusLog(rospy_node)
    try:
        log.wait_connected()
        for task_id, (name, rpn) in TASKS.items():
            write_task(rospy_node, task_id, name, rpn)
        yield system, watch, log
    finally:
        log.close()
        stop_system(rospy_node, system, watch)


@pytest.mark.timeout(120)
def test_rp_killed_mid_move_robot_stops_rp_respawns_next_move_succeeds(rospy_node, sim):
    _, watch, log = sim
    pids = node_pids(rospy_node)
    start = watch.pose(KXP)
    run = ok_request(rospy_node, GOTO, KXP, place_id=BIG_SHELF)
    wait_moving(watch, KXP, start)
    pid = pids.get("/tms_rp")
    assert pid, f"tms_rp not found: {pids}"
    at_kill = watch.pose(KXP)
    t0 = time.perf_counter()
    os.kill(pid, signal.SIGKILL)
    final = log.final(run.run_id, timeout=RP_LOST_BOUND)
    detection = log.end_time(run.run_id) - t0
    assert final.state == "aborted", (final.state, final.message)
    assert "rp_cmd" in final.message, final.message
    rest = assert_still(watch, KXP)
    coast = math.dist(at_kill[:2], rest[:2])
    # its controller stopped the drive when the caller's connection dropped (braking ~0.05 m);
    # without that it would have driven on until the respawned planner stopped it (~0.6 m)
    assert coast < COAST_BOUND, f"KXP drove on {coast:.3f} m after robot planning died"
    respawned("/tms_rp", pid)
    assert_others_untouched(pids, node_pids(rospy_node), "/tms_rp")
    # the next task: served by the respawned planner
    nxt = ok_request(rospy_node, KXP_HOME, KXP)
    nfinal = log.final(nxt.run_id, timeout=120)
    assert nfinal.state == "succeeded", nfinal.message
    assert_journalled(log, {run.run_id: final, nxt.run_id: nfinal})
    print(f"\nRP killed: run ended {final.state} after {detection:.2f} s: {final.message!r}; "
          f"KXP went {coast:.3f} m after the kill; next run {nfinal.state}")
    figures.record("fault", "rp killed mid-move", detection_s=round(detection, 3),
                   outcome=final.state, reason=final.message, next=nfinal.state,
                   journal="intact")


class Joints:
    """The latest joint positions of a robot (the simulator publishes them, not the RC)."""

    def __init__(self, rospy, robot: str) -> None:
        from sensor_msgs.msg import JointState

        self.latest: dict[str, float] = {}
        self.sub = rospy.Subscriber(f"/{robot}/joint_states", JointState, self._on, queue_size=1)
        wait_for(lambda: self.latest, 10, what=f"{robot} joint states")

    def _on(self, msg) -> None:
        self.latest = dict(zip(msg.name, msg.position, strict=False))

    def now(self) -> dict[str, float]:
        return dict(self.latest)

    def close(self) -> None:
        self.sub.unregister()


def changed(a: dict[str, float], b: dict[str, float], tol: float) -> dict[str, float]:
    return {j: round(b[j] - a[j], 4) for j in a if j in b and abs(b[j] - a[j]) > tol}


@pytest.mark.timeout(180)
def test_rc_hung_mid_grasp_run_ends_naming_it_and_stale_commands_do_not_move(rospy_node, sim):
    system, watch, log = sim
    joints = Joints(rospy_node, "smartpal5_1")
    try:
        run = ok_request(rospy_node, GET_OBJECT, SMARTPAL, CHIPSTAR, USER)
        wait_for(lambda: ("grasp", "started") in run_events(log, run.run_id), 60,
                 what="the grasp subtask started")
        # hang it in the middle of an arm motion (a command it is carrying out)
        at_grasp = joints.now()
        wait_for(lambda: [j for j in changed(at_grasp, joints.now(), 0.02)
                          if j.startswith("r_arm_")], 30, what="the arm moving")
        pid = node_pid("/smartpal5_controller")
        assert pid, "smartpal5_controller not found"
        t0 = time.perf_counter()
        os.kill(pid, signal.SIGSTOP)
        try:
            final = log.final(run.run_id, timeout=RC_HUNG_BOUND)
            detection = log.end_time(run.run_id) - t0
            assert final.state == "aborted", (final.state, final.message)
            assert "smartpal5_controller did not answer" in final.message, final.message
            assert_still(watch, SMARTPAL)  # no cmd_vel: the simulator holds the base
            hung = joints.now()  # the arm has reached the target it was given, and holds it
        finally:
            os.kill(pid, signal.SIGCONT)
        # the command it was carrying out, and any that queued, find their caller gone: the
        # robot must not move now
        p_hung = watch.pose(SMARTPAL)
        watch.wait_sim(1.0)
        moved = changed(hung, joints.now(), 2e-3)
        assert not moved, f"joints moved after SIGCONT: {moved}"
        assert math.dist(p_hung[:2], watch.pose(SMARTPAL)[:2]) < STILL_POS
    finally:
        joints.close()
    assert node_pid("/smartpal5_controller") == pid, "the controller did not survive the hang"
    nxt = ok_request(rospy_node, GRASP, SMARTPAL, CHIPSTAR)
    nfinal = log.final(nxt.run_id, timeout=120)
    assert nfinal.state == "succeeded", nfinal.message
    assert_journalled(log, {run.run_id: final, nxt.run_id: nfinal})
    text = system.log.read_text(errors="replace")
    leased = text.count("hung up (connection lost) during smartpal5_1")
    refused = text.count("hung up before it started")
    print(f"\nRC hung: run ended {final.state} after {detection:.2f} s: {final.message!r}; "
          f"after SIGCONT {leased} motion(s) stopped and {refused} stale command(s) refused "
          f"(their caller gone); next run {nfinal.state}")
    figures.record("fault", "rc hung mid-grasp", detection_s=round(detection, 3),
                   outcome=final.state, reason=final.message, next=nfinal.state,
                   journal="intact")


@pytest.mark.timeout(180)
def test_db_killed_with_runs_queued_and_running_journal_intact(rospy_node, sim):
    system, watch, log = sim
    pids = node_pids(rospy_node)
    # three moves of KXP to its start pose (where test 1 left it): short runs that read the DB
    # (poses, goal) and command RC (the final approach), the first one killed in the middle
    ids = [ok_request(rospy_node, KXP_HOME, KXP).run_id for _ in range(3)]
    # the journal's writer gathers entries for up to 20 ms: wait until it holds all three
    wait_for(lambda: [journal()[0].get(i, {}).get("state") for i in ids]
             == ["running", "queued", "queued"], 10, interval=0.05,
             what=f"run {ids[0]} running and the others queued (journal)")
    snap_runs, snap_events = journal()
    rows_before = entity_rows(system.db_path)
    at_kill = [snap_runs.get(i, {}).get("state") for i in ids]
    assert at_kill == ["running", "queued", "queued"], at_kill
    pid = pids.get("/tms_db_manager")
    assert pid, f"tms_db_manager not found: {pids}"
    t0 = time.perf_counter()
    os.kill(pid, signal.SIGKILL)
    respawned("/tms_db_manager", pid)
    wait_for(_readable, 10, interval=0.1, what="the respawned DB's journal")
    outage = time.perf_counter() - t0
    assert_others_untouched(pids, node_pids(rospy_node), "/tms_db_manager")
    # a run ends in a defined state within its subtask's bounds (RP's DB reads wait out a short
    # outage, bounded by its db_timeout, or fail with a reason)
    finals = {i: log.final(i, timeout=60) for i in ids}
    detection = log.end_time(ids[0]) - t0
    for i, final in finals.items():
        assert final.state == "succeeded" or final.message, (i, final.state, "no reason")
    assert_still(watch, KXP)
    # the journal once the scheduler has written what it kept while the DB was away
    runs_after, events_after = assert_journalled(log, finals)
    keys_after = [event_key(e) for e in events_after]
    missing = [k for k in (event_key(e) for e in snap_events) if k not in keys_after]
    assert not missing, f"journal events lost: {missing}"
    order = [keys_after.index(event_key(e)) for e in snap_events]
    assert order == sorted(order), "journal events reordered"
    lost_runs = [r for r in snap_runs if r not in runs_after]
    assert not lost_runs, f"journalled runs lost: {lost_runs}"
    rows_after = entity_rows(system.db_path)
    assert rows_after["definitions"] == rows_before["definitions"], (rows_before, rows_after)
    assert rows_before["current"] <= rows_after["current"], "current rows lost"
    assert rows_after["history"] >= rows_before["history"], "history rows lost"
    nxt = ok_request(rospy_node, KXP_HOME, KXP)
    nfinal = log.final(nxt.run_id, timeout=120)
    assert nfinal.state == "succeeded", nfinal.message
    outcome = "/".join(finals[i].state for i in ids)
    print(f"\nDB killed: runs {outcome} ({[finals[i].message for i in ids]}); first ended "
          f"{detection:.2f} s after the kill; DB back after {outage:.2f} s; "
          f"{len(snap_events)} events before, "
          f"{len(events_after)} after; rows {rows_before['definitions']} definitions, "
          f"{len(rows_before['current'])} -> {len(rows_after['current'])} current; "
          f"next run {nfinal.state}")
    figures.record("fault", "db killed with runs queued", detection_s=round(detection, 3),
                   outcome=outcome, reason=finals[ids[0]].message, next=nfinal.state,
                   journal="intact", outage_s=round(outage, 3))
