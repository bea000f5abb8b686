"""The task scheduler end to end: real master, DB and tms_ts_master nodes, an rp_cmd double.

The rp_cmd double is served from this test process (tests/doubles/rp_double.py); the DB and the
scheduler run as real nodes started through the Python bringup.
"""
from __future__ import annotations

import threading
import time

import pytest
from doubles.rp_double import RpCmdDouble
from doubles.smach_viewer_model import ViewerModel
from rosutil import wait_for
from tms_system import StatusLog, TmsSystem, request, write_task

ROBOT_SP5, ROBOT_KXP = 2002, 2006
CHIPSTAR, USER = 7001, 1001


@pytest.fixture(scope="module")
def system(rospy_node, tmp_path_factory):
    sys_ = TmsSystem(tmp_path_factory.mktemp("tms"), "service_wait_timeout:=1.0").start()
    yield sys_
    sys_.stop()


@pytest.fixture(scope="module")
def log(system, rospy_node):
    status = StatusLog(rospy_node)
    status.wait_connected()
    yield status
    status.close()


@pytest.fixture
def rp(system, rospy_node):
    server = RpCmdDouble("/rp_cmd")
    yield server
    server.shutdown()


def calls(server):
    return [(c.command, c.robot_id, list(c.arg)) for c in server.calls]


def run_ok(rospy_node, log, *args, **kw):
    resp = request(rospy_node, *args, **kw)
    assert resp.result == 1, resp.message
    final = log.final(resp.run_id)
    return resp, final


def test_paper_example_call_sequence(rospy_node, log, rp, system):
    resp, final = run_ok(rospy_node, log, 8001, ROBOT_SP5, CHIPSTAR, USER)
    assert final.state == "succeeded", final.message
    assert calls(rp) == [(9001, 2002, [7001.0]), (9002, 2002, [7001.0]), (9003, 2002, [1001.0])]
    states = log.states(resp.run_id)
    assert states[0] == "queued" and "running" in states and states[-1] == "succeeded"
    assert (final.done, final.total) == (3, 3)
    labels = [e.label for e in log.wait_events(resp.run_id, 6) if e.event == "started"]
    assert labels == ["move", "grasp", "give"]
    scripts = list(system.artifact_dir.glob(f"run_{resp.run_id:04d}_*.py"))
    assert len(scripts) == 1
    text = scripts[0].read_text()
    assert "rp_cmdRequest(9001, 2002, [7001])" in text and "'move'" in text


@pytest.mark.parametrize("task_id", [8001, 8002, 8003, 8004, 8005])
def test_every_seeded_task_succeeds(rospy_node, log, rp, task_id):
    resp, final = run_ok(rospy_node, log, task_id, ROBOT_KXP, CHIPSTAR, USER, 5001)
    assert final.state == "succeeded", final.message
    assert final.done == final.total == len(rp.calls) > 0
    assert all(c.robot_id == ROBOT_KXP for c in rp.calls)
    if task_id == 8004:  # explicit poses keep their fractions (the original truncated them)
        assert [list(c.arg) for c in rp.calls] == [
            [-1.0, 5.5, 2.0, -1.5708], [-1.0, 2.0, 3.0, 1.5708], [-1.0, 5.5, 2.0, -1.5708]]


def test_two_runs_in_a_row_stay_drawable_by_smach_viewer(rospy_node, log, rp):
    """What tms_ts_master publishes for smach_viewer, fed to a model of the released viewer
    (tests/doubles/smach_viewer_model.py; its rules are stated in tests/test_ts_introspection.py
    test_runs_one_after_another_stay_drawable_by_smach_viewer): two runs one after the other,
    the second started after the first ended, are drawn under one root, both at once."""
    from smach_msgs.msg import SmachContainerStatus, SmachContainerStructure

    model, lock = ViewerModel(), threading.Lock()

    def feed(kind):
        def cb(msg):
            fields = {k: getattr(msg, k) for k in msg.__slots__ if k != "header"}
            with lock:
                getattr(model, kind)(fields)
        return cb

    subs = [rospy_node.Subscriber("/tms_ts/smach/container_structure", SmachContainerStructure,
                                  feed("structure"), queue_size=200),
            rospy_node.Subscriber("/tms_ts/smach/container_status", SmachContainerStatus,
                                  feed("status"), queue_size=200)]
    try:
        wait_for(lambda: all(s.get_num_connections() > 0 for s in subs), 10,
                 what="subscriptions to the smach_viewer topics")
        first, done1 = run_ok(rospy_node, log, 8005, ROBOT_KXP, CHIPSTAR, USER, 5001)
        second, done2 = run_ok(rospy_node, log, 8001, ROBOT_SP5, CHIPSTAR, USER)
        assert (done1.state, done2.state) == ("succeeded", "succeeded")
        labels = [f"run_{first.run_id}_simple_task", f"run_{second.run_id}_get_object"]
        root = "/ROS_TMS"

        def both_drawn_ended() -> bool:
            with lock:
                node = model.containers.get(root)
                return (node is not None and labels[0] in node.children
                        and labels[1] in node.children and not node.active
                        and all(model.containers.get(f"{root}/{lb}") is not None
                                and model.containers[f"{root}/{lb}"].info.startswith("ENDED")
                                for lb in labels))

        # bounded by the 2 s heartbeat, which also repairs a status that overtook its
        # structure (they travel on two connections)
        wait_for(both_drawn_ended, 10, what="both runs drawn, ended, under the root")
        with lock:
            assert model.top == [root]
            label, children = model.tree()  # raises as wx does if there were a second root
            assert label == "ROS_TMS"
            assert [c for c, _ in children][-2:] == labels
            assert {f"{root}/{lb}" for lb in labels} <= set(model.drawn())
            assert model.decode_errors == [] and model.dangling() == []
            run = model.containers[f"{root}/{labels[1]}"]
            assert run.children == ["move", "grasp", "give"] and run.active == ["None"]
            assert run.local_data["run_id"] == second.run_id
    finally:
        for sub in subs:
            sub.unregister()


def overlap(a, b) -> bool:
    return a.start < b.end and b.start < a.end


def test_parallel_subtasks_overlap(rospy_node, log, rp):
    rp.delay = {9006: 0.5, 9007: 0.5}
    _, final = run_ok(rospy_node, log, 8003, ROBOT_SP5, CHIPSTAR)
    assert final.state == "succeeded", final.message
    by_cmd = {c.command: c for c in rp.calls}
    assert overlap(by_cmd[9006], by_cmd[9007])


def test_series_nested_in_parallel(rospy_node, log, rp):
    write_task(rospy_node, 8091, "nested_test", "9001$oid 9002$oid + 9007$oid |")
    rp.delay = {9001: 0.2, 9002: 0.2, 9007: 0.5}
    _, final = run_ok(rospy_node, log, 8091, ROBOT_SP5, CHIPSTAR)
    assert final.state == "succeeded", final.message
    c = {x.command: x for x in rp.calls}
    assert c[9001].end <= c[9002].start  # series inside
    assert overlap(c[9007], c[9001]) and overlap(c[9007], c[9002])  # parallel outside


def test_two_robots_overlap_one_robot_serialises(rospy_node, log, rp):
    rp.delay = {9001: 0.4}
    runs = [request(rospy_node, 8005, robot, CHIPSTAR)
            for robot in (ROBOT_SP5, ROBOT_SP5, ROBOT_KXP, ROBOT_KXP)]
    assert all(r.result == 1 for r in runs), [r.message for r in runs]
    for r in runs:
        assert log.final(r.run_id).state == "succeeded"
    sp5 = [c for c in rp.calls if c.robot_id == ROBOT_SP5]
    kxp = [c for c in rp.calls if c.robot_id == ROBOT_KXP]
    assert len(sp5) == len(kxp) == 2
    assert not overlap(sp5[0], sp5[1]) and not overlap(kxp[0], kxp[1])
    assert overlap(sp5[0], kxp[0])


def test_aborting_subtask_aborts_run_and_next_run_succeeds(rospy_node, log, rp):
    rp.fail = {9002: "gripper could not close on the object"}
    resp, final = run_ok(rospy_node, log, 8001, ROBOT_SP5, CHIPSTAR, USER)
    assert final.state == "aborted"
    assert "grasp" in final.message and "gripper could not close" in final.message
    assert [c[0] for c in calls(rp)] == [9001, 9002]  # give never ran
    ends = [e for e in log.wait_events(resp.run_id, 4) if e.event != "started"]
    assert [(e.label, e.event) for e in ends] == [("move", "succeeded"), ("grasp", "aborted")]
    rp.fail = {}
    _, final = run_ok(rospy_node, log, 8001, ROBOT_SP5, CHIPSTAR, USER)
    assert final.state == "succeeded", final.message


def test_abort_in_parallel_preempts_sibling(rospy_node, log, rp):
    rp.delay = {9007: 3.0}
    rp.fail = {9006: "no free space to move to"}
    resp, final = run_ok(rospy_node, log, 8003, ROBOT_SP5, CHIPSTAR)
    assert final.state == "aborted" and "no free space" in final.message
    ends = {e.label: e.event for e in log.wait_events(resp.run_id, 4) if e.event != "started"}
    assert ends == {"random_move": "aborted", "sensing": "preempted"}


def test_cancel_running_run(rospy_node, log, rp):
    from tms_msg_ts.srv import ts_cancel

    rp.delay = {9001: 5.0}
    resp = request(rospy_node, 8001, ROBOT_SP5, CHIPSTAR, USER)
    assert resp.result == 1
    deadline = time.monotonic() + 10
    while not rp.calls:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    out = rospy_node.ServiceProxy("/tms_ts/cancel", ts_cancel)(run_id=resp.run_id)
    assert out.result == 1, out.message
    final = log.final(resp.run_id)
    assert final.state == "preempted"
    assert [c[0] for c in calls(rp)] == [9001]


def test_rp_cmd_not_served_aborts_within_bound(rospy_node, log, system):
    # no rp fixture: nothing serves /rp_cmd; the node waits service_wait_timeout (1 s)
    resp = request(rospy_node, 8005, ROBOT_SP5, CHIPSTAR)
    assert resp.result == 1, resp.message
    final = log.final(resp.run_id, timeout=20)
    assert final.state == "aborted" and "rp_cmd" in final.message


# --- bad input: result 0 naming what is wrong; nothing runs; the next good request runs ------

BAD_TASKS = {
    8092: ("", "empty"),
    8093: ("9001$oid 9002$oid x", "'x'"),
    8094: ("9001$oid |", "'|'"),
    8095: ("9001$oid 9002$oid", "left over"),
    8096: ("10001$oid +", "10001"),
    8097: ("9050$oid +", "9050"),
    8098: ("9001$abc +", "abc"),
    8099: ("9001$qid +", "qid"),
}


@pytest.fixture(scope="module")
def bad_tasks(rospy_node, system):
    for task_id, (rpn, _) in BAD_TASKS.items():
        write_task(rospy_node, task_id, f"bad_{task_id}", rpn)
    return BAD_TASKS


@pytest.mark.parametrize("task_id", sorted(BAD_TASKS))
def test_bad_task_strings_rejected(rospy_node, log, rp, bad_tasks, task_id):
    _, needle = bad_tasks[task_id]
    resp = request(rospy_node, task_id, ROBOT_SP5, CHIPSTAR, USER)
    assert resp.result == 0 and resp.run_id == 0
    assert needle in resp.message and str(task_id) in resp.message, resp.message
    assert rp.calls == []
    _, final = run_ok(rospy_node, log, 8005, ROBOT_SP5, CHIPSTAR)
    assert final.state == "succeeded"


@pytest.mark.parametrize("fields, needle", [
    (dict(task_id=8999, robot_id=ROBOT_SP5), "unknown task 8999"),
    (dict(task_id=8001, robot_id=2999, object_id=CHIPSTAR, user_id=USER), "2999"),
    (dict(task_id=8001, robot_id=ROBOT_SP5, object_id=7999, user_id=USER), "7999"),
    (dict(task_id=8001, robot_id=ROBOT_SP5, object_id=CHIPSTAR, user_id=1999), "1999"),
    (dict(task_id=8001, robot_id=CHIPSTAR, object_id=CHIPSTAR, user_id=USER), "not a robot"),
    (dict(task_id=8001, robot_id=ROBOT_SP5, user_id=USER), "object_id"),
    (dict(task_id=0, robot_id=ROBOT_SP5), "task_id"),
])
def test_bad_requests_rejected(rospy_node, log, rp, fields, needle):
    resp = request(rospy_node, **fields)
    assert resp.result == 0 and needle in resp.message, resp.message
    assert rp.calls == []
    _, final = run_ok(rospy_node, log, 8005, ROBOT_SP5, CHIPSTAR)
    assert final.state == "succeeded"
