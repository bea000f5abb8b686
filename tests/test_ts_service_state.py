"""tms_ts.service_state.ServiceState and tms_ts.smach_compat, against in-process rp_cmd doubles."""
from __future__ import annotations

import itertools
import json
import logging
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from doubles.rp_double import RpCmdDouble
from rosutil import stop_process, wait_for

from tms_ts.smach_compat import empty_concurrences, route_smach_logs_to_logging, smach

HERE = Path(__file__).resolve().parent
_names = itertools.count(1)


def unique_name() -> str:
    return f"/rp_cmd_{os.getpid()}_{next(_names)}"


@pytest.fixture
def ss(rospy_node):
    """The service_state module, with its connection pool emptied after each test."""
    from tms_ts import service_state

    yield service_state
    service_state.close_all_connections()


@pytest.fixture
def rp(rospy_node):
    server = RpCmdDouble(unique_name())
    yield server
    server.release()
    server.shutdown()


def req(command=9001, robot_id=2002, arg=(7001,)):
    from tms_msg_rp.srv import rp_cmdRequest

    return rp_cmdRequest(command, robot_id, list(arg))


def make(ss, name, **kw):
    from tms_msg_rp.srv import rp_cmd

    return ss.ServiceState(name, rp_cmd, **kw)


def run_in_thread(state, ud=None):
    box = {}

    def target():
        box["outcome"] = state.execute(ud if ud is not None else smach.UserData())

    t = threading.Thread(target=target, daemon=True)
    t.start()
    return t, box


class Recorder:
    """Observer that records every notification."""

    def __init__(self):
        self.events = []

    def subtask_started(self, label, request):
        self.events.append(("started", label, request.command))

    def subtask_ended(self, label, outcome, message, duration):
        assert duration >= 0
        self.events.append(("ended", label, outcome, message))

    def ended(self):
        return [e for e in self.events if e[0] == "ended"]


# --- smach_compat -----------------------------------------------------------------------------

def test_isalive_alias_lets_concurrence_run():
    assert hasattr(threading.Thread, "isAlive")
    cc = smach.Concurrence(outcomes=["done", "failed"], default_outcome="failed",
                           outcome_map={"done": {"a": "ok", "b": "ok"}})
    with cc:
        smach.Concurrence.add("a", smach.CBState(lambda ud: "ok", outcomes=["ok"]))
        smach.Concurrence.add("b", smach.CBState(lambda ud: "ok", outcomes=["ok"]))
    assert cc.execute(smach.UserData()) == "done"


def test_empty_concurrences_are_found():
    sm = smach.StateMachine(outcomes=["x"])
    empty = smach.Concurrence(outcomes=["x"], default_outcome="x")
    full = smach.Concurrence(outcomes=["x"], default_outcome="x")
    with full:
        smach.Concurrence.add("leaf", smach.CBState(lambda ud: "x", outcomes=["x"]))
    with sm:
        smach.StateMachine.add("P", full, transitions={"x": "E"})
        smach.StateMachine.add("E", empty, transitions={"x": "x"})
    assert empty_concurrences(sm) == ["/E"]
    assert empty_concurrences(empty) == ["/"]
    assert empty_concurrences(full) == []


def test_smach_logs_route_to_logging(caplog):
    saved = (smach.loginfo, smach.logwarn, smach.logdebug, smach.logerr)
    try:
        route_smach_logs_to_logging(logging.getLogger("smach_test"))
        with caplog.at_level(logging.DEBUG, logger="smach_test"):
            smach.loginfo("hello info")
            smach.logerr("hello error")
        assert [(r.levelname, r.message) for r in caplog.records] == [
            ("INFO", "hello info"), ("ERROR", "hello error")]
    finally:
        smach.set_loggers(*saved[:2], saved[2], saved[3])


def test_service_state_imports_without_master():
    env = dict(os.environ, ROS_MASTER_URI="http://127.0.0.1:9")  # nothing listens there
    code = "import tms_ts.service_state as s; s.close_all_connections(); print('ok')"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


# --- construction -----------------------------------------------------------------------------

def test_bad_constructor_arguments_name_the_problem(ss):
    from std_srvs.srv import Trigger  # noqa: F401 - only to show another spec is accepted

    with pytest.raises(smach.InvalidStateError, match="'comand'"):
        make(ss, "/x", request_slots=["comand"])
    with pytest.raises(smach.InvalidStateError, match="'nope'"):
        make(ss, "/x", response_slots=["nope"])
    with pytest.raises(smach.InvalidStateError, match="request_cb"):
        make(ss, "/x", request_cb="not callable")
    with pytest.raises(smach.InvalidStateError, match="wait_timeout"):
        make(ss, "/x", wait_timeout=-1)
    with pytest.raises(smach.InvalidStateError, match="call_timeout"):
        make(ss, "/x", call_timeout="soon")
    with pytest.raises(smach.InvalidStateError, match="rp_cmdRequest"):
        make(ss, "/x", request=object())
    with pytest.raises(smach.InvalidStateError, match="service_spec"):
        ss.ServiceState("/x", int)


def test_outcomes_and_keys_registered_like_smach_ros(ss):
    @smach.cb_interface(input_keys=["target"], output_keys=["sent"])
    def request_cb(ud, request):
        return None

    @smach.cb_interface(outcomes=["retry"], input_keys=["limit"], output_keys=["answer"])
    def response_cb(ud, response):
        return None

    state = make(ss, "/x", request_cb=request_cb, response_cb=response_cb,
                 request_key="rq", request_slots=["robot_id"], response_key="rs",
                 response_slots=["val"], input_keys=["extra_in"], output_keys=["extra_out"],
                 outcomes=["custom"])
    assert set(state.get_registered_outcomes()) == {
        "succeeded", "aborted", "preempted", "retry", "custom"}
    assert set(state.get_registered_input_keys()) == {
        "target", "rq", "robot_id", "limit", "extra_in"}
    assert set(state.get_registered_output_keys()) == {
        "sent", "answer", "extra_out", "rs", "val"}


# --- outcomes of a call -----------------------------------------------------------------------

def test_succeeded_on_result_1(ss, rp):
    state = make(ss, rp.name, request=req(9001, 2002, [7001]))
    assert state.execute(smach.UserData()) == "succeeded"
    assert state.last_message == ""
    assert state.last_response.result == 1
    assert [(c.command, c.robot_id, c.arg) for c in rp.calls] == [(9001, 2002, (7001.0,))]


def test_aborted_with_message_on_result_0(ss, rp):
    rp.fail = {9002: "gripper could not close on the object"}
    state = make(ss, rp.name, request=req(9002))
    assert state.execute(smach.UserData()) == "aborted"
    assert state.last_message == "gripper could not close on the object"
    assert state.last_response.result == 0


def test_response_without_result_field_keeps_smach_ros_behaviour(ss):
    from std_srvs.srv import SetBool, SetBoolResponse

    name = unique_name()
    srv = ss.rospy.Service(name, SetBool, lambda r: SetBoolResponse(False, "no"))
    try:
        state = ss.ServiceState(name, SetBool)
        assert state.execute(smach.UserData()) == "succeeded"
        assert state.last_response.message == "no"
    finally:
        srv.shutdown()


def test_service_exception_aborts_with_its_message(ss, rp):
    rp.error = {9003: "planner crashed"}
    state = make(ss, rp.name, request=req(9003))
    assert state.execute(smach.UserData()) == "aborted"
    assert "planner crashed" in state.last_message
    # the next call on the same state goes through
    rp.error = {}
    assert state.execute(smach.UserData()) == "succeeded"


def test_bad_request_from_callback_aborts_without_raising(ss, rp):
    state = make(ss, rp.name, request_cb=lambda ud, r: "not a request")
    assert state.execute(smach.UserData()) == "aborted"
    assert "TypeError" in state.last_message
    boom = make(ss, rp.name, request_cb=lambda ud, r: 1 / 0)
    assert boom.execute(smach.UserData()) == "aborted"
    assert "ZeroDivisionError" in boom.last_message
    assert rp.calls == []


# --- where the request comes from ---------------------------------------------------------------

def test_request_from_key_slots_and_callback(ss, rp):
    ud = smach.UserData()
    ud.the_request = req(9004, 2006, [6010])
    assert make(ss, rp.name, request_key="the_request").execute(ud) == "succeeded"

    template = req(9001, 2002, [0])
    ud.robot_id, ud.arg = 2006, [1.5, 2.5]
    by_slots = make(ss, rp.name, request=template, request_slots=["robot_id", "arg"])
    assert by_slots.execute(ud) == "succeeded"
    assert (template.robot_id, list(template.arg)) == (2002, [0.0])  # template untouched

    @smach.cb_interface(input_keys=["target"])
    def build(ud, request):
        return req(9002, 2002, [ud.target])

    ud.target = 7003
    assert make(ss, rp.name, request_cb=build).execute(ud) == "succeeded"

    def in_place(ud, request, command, robot_id=0):
        request.command, request.robot_id = command, robot_id  # returns None: keeps request

    cb_state = make(ss, rp.name, request_cb=in_place, request_cb_args=[9005],
                    request_cb_kwargs={"robot_id": 2002})
    assert cb_state.execute(ud) == "succeeded"

    assert [(c.command, c.robot_id, c.arg) for c in rp.calls] == [
        (9004, 2006, (6010.0,)), (9001, 2006, (1.5, 2.5)), (9002, 2002, (7003.0,)),
        (9005, 2002, ())]


def test_missing_request_key_or_slot_aborts(ss, rp):
    ud = smach.UserData()
    state = make(ss, rp.name, request_key="absent")
    assert state.execute(ud) == "aborted" and "'absent'" in state.last_message
    state = make(ss, rp.name, request_slots=["robot_id"])
    assert state.execute(ud) == "aborted" and "'robot_id'" in state.last_message
    assert rp.calls == []


# --- what happens with the response -------------------------------------------------------------

def test_response_cb_outcome_and_response_key_slots(ss, rp):
    @smach.cb_interface(outcomes=["retry"], output_keys=["seen"])
    def judge(ud, response, tag):
        ud.seen = (tag, response.result)
        return "retry"

    ud = smach.UserData()
    state = make(ss, rp.name, request=req(), response_cb=judge, response_cb_args=["t"],
                 response_key="resp", response_slots=["result", "message"])
    assert state.execute(ud) == "retry"
    assert ud.seen == ("t", 1)
    assert ud.resp.result == 1 and ud.result == 1 and ud.message == ""


def test_response_cb_decides_even_on_result_0_and_bad_outcomes_abort(ss, rp):
    rp.fail = {9001: "blocked"}
    state = make(ss, rp.name, request=req(), response_cb=lambda ud, r: None)
    assert state.execute(smach.UserData()) == "succeeded"  # smach_ros: None -> succeeded
    rogue = make(ss, rp.name, request=req(), response_cb=lambda ud, r: "unregistered")
    assert rogue.execute(smach.UserData()) == "aborted"
    assert "'unregistered'" in rogue.last_message
    raising = make(ss, rp.name, request=req(), response_cb=lambda ud, r: r.nothing)
    assert raising.execute(smach.UserData()) == "aborted"
    assert "AttributeError" in raising.last_message


# --- bounds: waiting, calling, preempting -----------------------------------------------------

def test_service_never_advertised_aborts_within_bound(ss, rospy_node):
    name = unique_name()
    state = make(ss, name, request=req(), wait_timeout=0.3)
    assert state.execute(smach.UserData()) == "aborted"
    assert state.last_message == f"service {name} not available within 0.3 s wall"


def test_default_wait_timeout_message(ss, rospy_node):
    state = make(ss, "/rp_cmd_absent_default", request=req(), wait_timeout=0)
    assert state.execute(smach.UserData()) == "aborted"
    assert state.last_message == "service /rp_cmd_absent_default not available within 0.0 s wall"
    assert make(ss, "/rp_cmd").wait_timeout == 5.0


def test_service_advertised_while_waiting_is_called(ss, rospy_node):
    name = unique_name()
    state = make(ss, name, request=req(), wait_timeout=10.0)
    t, box = run_in_thread(state)
    server = RpCmdDouble(name, start=False)
    try:
        threading.Timer(0.2, server.start).start()
        t.join(15)
        assert not t.is_alive()
        assert box["outcome"] == "succeeded"
        assert len(server.calls) == 1
    finally:
        wait_for(lambda: server._service is not None, 5, what="double started")
        server.shutdown()


def test_call_exceeding_call_timeout_aborts(ss, rp):
    rp.block()
    state = make(ss, rp.name, request=req(), call_timeout=0.2)
    t, box = run_in_thread(state)
    t.join(10)
    assert not t.is_alive()
    assert box["outcome"] == "aborted"
    assert "0.2 s wall deadline" in state.last_message and rp.name in state.last_message
    assert len(rp.calls) == 1  # sent once, never resent
    rp.release()
    assert make(ss, rp.name, request=req()).execute(smach.UserData()) == "succeeded"


def test_preempt_interrupts_a_blocked_call(ss, rp):
    rp.block()
    state = make(ss, rp.name, request=req(), call_timeout=None)
    t, box = run_in_thread(state)
    rp.wait_calls(1)
    state.request_preempt()
    t.join(10)
    assert not t.is_alive(), "preempt did not end the call in flight"
    assert box["outcome"] == "preempted"
    assert not state.preempt_requested()  # serviced
    assert "preempted" in state.last_message
    rp.release()
    assert state.execute(smach.UserData()) == "succeeded"  # the state is reusable


def test_preempt_before_execute(ss, rp):
    state = make(ss, rp.name, request=req())
    state.request_preempt()
    assert state.execute(smach.UserData()) == "preempted"
    assert rp.calls == []
    assert state.execute(smach.UserData()) == "succeeded"


def test_preempt_while_waiting_for_service(ss, rospy_node):
    state = make(ss, unique_name(), request=req(), wait_timeout=None)  # would wait forever
    t, box = run_in_thread(state)
    threading.Timer(0.2, state.request_preempt).start()
    t.join(10)
    assert not t.is_alive()
    assert box["outcome"] == "preempted"
    assert "waiting for service" in state.last_message


# --- connections: reuse, staleness, parallel use --------------------------------------------------

def test_persistent_connection_is_reused(ss, rp):
    before = ss.pool_stats()
    a = make(ss, rp.name, request=req(9001))
    b = make(ss, rp.name, request=req(9002))
    for state in (a, b, a, b):
        assert state.execute(smach.UserData()) == "succeeded"
    after = ss.pool_stats()
    assert after["created"] - before["created"] == 1
    assert after["reused"] - before["reused"] == 3
    assert rp.commands == [9001, 9002, 9001, 9002]


def test_server_restart_between_calls(ss, rospy_node):
    name = unique_name()
    first = RpCmdDouble(name)
    state = make(ss, name, request=req(9001))
    try:
        assert state.execute(smach.UserData()) == "succeeded"
    finally:
        first.shutdown()
    stale_before = ss.pool_stats()["stale"]
    second = RpCmdDouble(name)
    try:
        assert state.execute(smach.UserData()) == "succeeded"
        assert ss.pool_stats()["stale"] == stale_before + 1  # noticed before sending
        assert len(first.calls) == 1
        assert len(second.calls) == 1  # the request reached the new server exactly once
    finally:
        second.shutdown()


def _double_process(name: str, record: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(HERE / "doubles" / "rp_double.py"), "--name", name,
         "--record", str(record)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def _advertised_by(rospy, name: str, proc: subprocess.Popen) -> bool:
    import rosgraph

    assert proc.poll() is None, "rp double process died"
    try:
        uri = rosgraph.Master("/probe").lookupService(name)
    except rosgraph.MasterError:
        return False
    return bool(uri)


def test_server_process_restart_between_calls(ss, rospy_node, tmp_path):
    import signal

    name = unique_name()
    record = tmp_path / "calls.jsonl"
    state = make(ss, name, request=req(9001), wait_timeout=20.0)
    proc = _double_process(name, record)
    try:
        wait_for(lambda: _advertised_by(rospy_node, name, proc), 30, what="double process")
        assert state.execute(smach.UserData()) == "succeeded"
        os.killpg(proc.pid, signal.SIGKILL)  # a crash: no unregistering, sockets reset
        proc.wait(10)
        proc = _double_process(name, record)
        wait_for(lambda: _advertised_by(rospy_node, name, proc), 30, what="double restarted")
        assert state.execute(smach.UserData()) == "succeeded", state.last_message
        wait_for(lambda: record.exists() and len(record.read_text().splitlines()) >= 2, 5,
                 what="both calls recorded")
        rows = [json.loads(line) for line in record.read_text().splitlines()]
        assert [r["command"] for r in rows] == [9001, 9001]  # one per server, none resent
    finally:
        stop_process(proc)


def test_four_states_in_parallel_get_their_own_connections(ss, rp):
    rp.block()
    states = [make(ss, rp.name, request=req(9001 + i)) for i in range(4)]
    outcomes = [[] for _ in states]

    def worker(i):
        for _ in range(10):
            outcomes[i].append(states[i].execute(smach.UserData()))

    threads = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(4)]
    for t in threads:
        t.start()
    rp.wait_in_flight(4)  # only possible with 4 connections at once
    rp.release()
    for t in threads:
        t.join(20)
    assert not any(t.is_alive() for t in threads)
    assert outcomes == [["succeeded"] * 10] * 4
    assert sorted(rp.commands) == sorted([9001, 9002, 9003, 9004] * 10)


def test_close_all_connections_then_reconnect(ss, rp):
    state = make(ss, rp.name, request=req())
    assert state.execute(smach.UserData()) == "succeeded"
    assert ss.close_all_connections() >= 1
    assert ss.pool_stats()["live"] == 0
    assert state.execute(smach.UserData()) == "succeeded"
    assert len(rp.calls) == 2


def test_no_deadline_left_behind(ss, rp):
    state = make(ss, rp.name, request=req(), call_timeout=30.0)
    for _ in range(5):
        assert state.execute(smach.UserData()) == "succeeded"
    assert ss._WATCHDOG.pending() == 0


def test_watchdog_fires_overdue_and_compacts_cancelled_deadlines(ss):
    import time

    class FakeConn:
        def __init__(self):
            self.timed_out = False
            self.closed = threading.Event()

        def close(self):
            self.closed.set()

    dog = ss._Watchdog()
    far = time.monotonic() + 3600
    for _ in range(5000):  # a long series of calls that all finished in time
        assert dog.cancel(dog.add(far, FakeConn()))
    assert len(dog._heap) < 2000 and dog.pending() == 0
    late = FakeConn()
    dog.add(time.monotonic() + 0.05, late)
    assert late.closed.wait(5)
    assert late.timed_out
    early = FakeConn()
    entry = dog.add(time.monotonic(), early)
    assert early.closed.wait(5)
    assert not dog.cancel(entry)  # already fired: the caller must not pool the connection


def test_label_defaults_to_service_name(ss):
    assert make(ss, "/rp_cmd_lbl").label == "/rp_cmd_lbl"
    assert make(ss, "/rp_cmd_lbl", label="move").label == "move"


# --- observer ---------------------------------------------------------------------------------

def _observer_case(ss, rp, path):
    rec = Recorder()
    kw = dict(request=req(9001), observer=rec, label="move")
    if path == "ok":
        state = make(ss, rp.name, **kw)
    elif path == "result0":
        rp.fail = {9001: "no path"}
        state = make(ss, rp.name, **kw)
    elif path == "service_exception":
        rp.error = {9001: "crash"}
        state = make(ss, rp.name, **kw)
    elif path == "call_timeout":
        rp.block()
        state = make(ss, rp.name, call_timeout=0.1, **kw)
    elif path == "wait_timeout":
        state = make(ss, unique_name(), wait_timeout=0.1, **kw)
    elif path == "preempt_before":
        state = make(ss, rp.name, **kw)
        state.request_preempt()
    elif path == "request_cb_raises":
        state = make(ss, rp.name, request_cb=lambda ud, r: 1 / 0, **kw)
    else:  # preempt_in_flight
        rp.block()
        state = make(ss, rp.name, **kw)
        t, box = run_in_thread(state)
        rp.wait_calls(1)
        state.request_preempt()
        t.join(10)
        assert not t.is_alive()
        return box["outcome"], rec
    return state.execute(smach.UserData()), rec


@pytest.mark.parametrize("path, outcome, started", [
    ("ok", "succeeded", True),
    ("result0", "aborted", True),
    ("service_exception", "aborted", True),
    ("call_timeout", "aborted", True),
    ("wait_timeout", "aborted", True),
    ("preempt_in_flight", "preempted", True),
    ("preempt_before", "preempted", False),
    ("request_cb_raises", "aborted", False),
])
def test_observer_hears_each_path_exactly_once(ss, rp, path, outcome, started):
    got, rec = _observer_case(ss, rp, path)
    assert got == outcome
    ended = rec.ended()
    assert len(ended) == 1
    assert ended[0][1:3] == ("move", outcome)
    assert (ended[0][3] == "") == (outcome == "succeeded")
    starts = [e for e in rec.events if e[0] == "started"]
    assert starts == ([("started", "move", 9001)] if started else [])
    if started:
        assert rec.events[0][0] == "started"


def test_raising_observer_does_not_break_the_state(ss, rp):
    class Broken:
        def subtask_started(self, label, request):
            raise RuntimeError("observer bug")

        def subtask_ended(self, label, outcome, message, duration):
            raise RuntimeError("observer bug")

    state = make(ss, rp.name, request=req(), observer=Broken())
    assert state.execute(smach.UserData()) == "succeeded"
    assert len(rp.calls) == 1


# --- inside smach -----------------------------------------------------------------------------

def _paper_machine(ss, name, observer=None):
    sm = smach.StateMachine(outcomes=["succeeded", "aborted", "preempted"])
    with sm:
        smach.StateMachine.add("move", make(ss, name, request=req(9001, 2002, [7001]),
                                            observer=observer, label="move"),
                               transitions={"succeeded": "grasp"})
        smach.StateMachine.add("grasp", make(ss, name, request=req(9002, 2002, [7001]),
                                             observer=observer, label="grasp"),
                               transitions={"succeeded": "give"})
        smach.StateMachine.add("give", make(ss, name, request=req(9003, 2002, [1001]),
                                            observer=observer, label="give"),
                               transitions={"succeeded": "succeeded", "aborted": "aborted"})
    return sm


def test_state_machine_of_three_calls_in_order(ss, rp):
    rec = Recorder()
    sm = _paper_machine(ss, rp.name, rec)
    assert sm.execute() == "succeeded"
    assert not sm.is_running()
    assert [(c.command, c.arg) for c in rp.calls] == [
        (9001, (7001.0,)), (9002, (7001.0,)), (9003, (1001.0,))]
    assert all(a.end <= b.start for a, b in zip(rp.calls, rp.calls[1:], strict=False))
    assert [e[1] for e in rec.ended()] == ["move", "grasp", "give"]


def test_state_machine_stops_at_the_failing_state(ss, rp):
    rp.fail = {9002: "object not found"}
    sm = _paper_machine(ss, rp.name)
    assert sm.execute() == "aborted"
    assert not sm.is_running()
    assert rp.commands == [9001, 9002]
    assert sm["grasp"].last_message == "object not found"


def test_state_machine_preempted_during_a_call(ss, rp):
    rp.block()
    sm = _paper_machine(ss, rp.name)
    box = {}
    t = threading.Thread(target=lambda: box.setdefault("o", sm.execute()), daemon=True)
    t.start()
    rp.wait_calls(1)
    sm.request_preempt()
    t.join(10)
    assert not t.is_alive()
    assert box["o"] == "preempted"
    assert rp.commands == [9001]
