"""``rosrun tms_ur request`` against a fake scheduler and a fake DB in this pytest node, plus the
ROS-free helpers of tms_ur.cli."""
from __future__ import annotations

import os
import re
import signal
import subprocess
from types import SimpleNamespace

import pytest
from doubles.db_double import FakeDb
from doubles.ts_double import FAIL_MESSAGE, REJECT_MESSAGE, FakeScheduler
from doubles.ur_world import WORLD
from rosutil import Master, free_port, stop_process, wait_for

from tms_ur.cli import (
    CliError,
    ConnectionWatch,
    Look,
    RunTracker,
    VocabularySource,
    build_parser,
    check_id,
    needs_names,
    parse_ref,
    plan_request,
    resolve_ref,
)
from tms_ur.text import UnresolvedRequest, Vocabulary

PAPER_ARGS = ("8001", "--robot", "2002", "--object", "7001", "--user", "1001")


# ---------------------------------------------------------------- ROS-free: tms_ur.cli -------
@pytest.fixture(scope="module")
def source() -> VocabularySource:
    return VocabularySource(Vocabulary(WORLD))


def plan(source, *argv):
    return plan_request(build_parser().parse_args(list(argv)), source)


def test_parse_ref():
    assert parse_ref(" 2002 ", "--robot") == 2002
    assert parse_ref("smartpal5_1", "--robot") == "smartpal5_1"
    with pytest.raises(CliError, match="--robot: '-3' is negative"):
        parse_ref("-3", "--robot")
    with pytest.raises(CliError, match="--object: empty"):
        parse_ref("  ", "--object")


def test_check_id_ranges():
    assert check_id(2006, "robot", "--robot") == 2006
    assert check_id(0, "robot", "--robot") == 0  # the system chooses
    assert check_id(6010, "object", "--object") == 6010  # a move target may be furniture
    with pytest.raises(CliError, match="--robot: 7001 is not a robot id; robot ids are 2000-2999"):
        check_id(7001, "robot", "--robot")
    with pytest.raises(CliError, match="--task: 0 is not a task id"):
        check_id(0, "task", "--task")


@pytest.mark.parametrize("value, kind, expected", [
    ("smartpal5_1", "robot", 2002), ("SmartPalV", "robot", 2002), ("ＫＸＰ", "robot", 2006),
    ("2006", "robot", 2006), ("get_object", "task", 8001), ("bring", "task", 8001),
    ("chipstar", "object", 7001), ("shelf", "object", 6010), ("me", "user", 1001),
    ("Alice", "user", 1002), ("small table", "place", 6003),
])
def test_resolve_ref_ids_and_names(source, value, kind, expected):
    assert resolve_ref(value, kind, source)[0] == expected


def test_resolve_ref_unknown_name_lists_known(source):
    with pytest.raises(CliError) as err:
        resolve_ref("R2D2", "robot", source)
    assert "--robot: no robot named 'R2D2'" in str(err.value)
    assert "smartpal5_1 (SmartPalV), kxp (KXP)" in str(err.value)
    with pytest.raises(CliError, match="no robot named 'chipstar'"):
        resolve_ref("chipstar", "robot", source)  # an object's name is no robot


def test_resolve_ref_ambiguous_name():
    world = WORLD + [{"id": 2007, "type": "robot", "name": "kxp_2", "note": "KXP"}]
    with pytest.raises(CliError, match="'KXP' names several robots: kxp \\(2006\\), kxp_2"):
        resolve_ref("KXP", "robot", VocabularySource(Vocabulary(world)))


def test_resolve_ref_name_without_db():
    with pytest.raises(CliError, match="no database"):
        resolve_ref("kxp", "robot", None)


def test_plan_request_by_ids_and_names(source):
    req = plan(source, *PAPER_ARGS)
    assert (req.task_id, req.robot_id, req.object_id, req.user_id, req.place_id) == (
        8001, 2002, 7001, 1001, 0)
    req = plan(source, "get_object", "--robot", "SmartPalV", "--object", "chipstar", "--user", "me")
    assert req.explain() == ("task 8001 get_object, robot 2002 smartpal5_1, "
                             "object 7001 chipstar_red, user 1001 person_1")


def test_plan_request_text_with_overrides(source):
    req = plan(source, "--text", "SmartPalV, bring me the chipstar", "--robot", "kxp")
    assert (req.task_id, req.robot_id, req.object_id, req.user_id) == (8001, 2006, 7001, 1001)
    req = plan(source, "--text", "SmartPalV, bring me the chipstar", "--user", "Alice")
    assert req.user_id == 1002  # --user says who "me" is
    with pytest.raises(UnresolvedRequest, match="'banana'"):
        plan(source, "--text", "KXP, bring me the banana")


@pytest.mark.parametrize("argv, message", [
    ((), "give a task"), (("8001", "--text", "bring"), "not both"), (("--text", " "), "empty"),
])
def test_plan_request_bad_combinations(source, argv, message):
    with pytest.raises(CliError, match=message):
        plan(source, *argv)


def test_needs_names():
    parser = build_parser()
    assert not needs_names(parser.parse_args(list(PAPER_ARGS)))
    assert needs_names(parser.parse_args(["8001", "--robot", "kxp"]))
    assert needs_names(parser.parse_args(["--text", "KXP, patrol"]))


def _status(run_id, state, active=(), done=0, message=""):
    return SimpleNamespace(run_id=run_id, state=state, active=list(active), done=done, total=3,
                           message=message)


def _event(run_id, label, event, message="", duration=0.0):
    return SimpleNamespace(run_id=run_id, label=label, event=event, message=message,
                           duration=duration)


def test_run_tracker_follows_one_run():
    t = RunTracker(7)
    assert t.on_status(_status(7, "running", ["move"])) == "run 7: running 0/3 [move]"
    assert t.on_status(_status(7, "running", ["move"])) is None  # nothing new
    assert t.on_status(_status(8, "succeeded", [], 3)) is None  # someone else's run
    assert t.on_event(_event(7, "move", "started")) is None
    assert t.on_event(_event(7, "move", "aborted", "no path", 1.5)) == (
        "  move aborted after 1.50 s wall: no path")
    assert t.outcome is None
    assert t.on_status(_status(7, "aborted", [], 0)) == "run 7: aborted 0/3"
    assert t.outcome == "aborted"
    assert t.reason == "subtask move aborted: no path"  # the status said no more


def _stamped(event, stamp):
    event.header = SimpleNamespace(stamp=SimpleNamespace(to_sec=lambda: stamp))
    return event


def test_under_sim_time_a_subtask_says_its_sim_and_wall_durations():
    t = RunTracker(7, sim=True)
    assert t.on_event(_stamped(_event(7, "move", "started"), 100.0)) is None
    assert t.on_event(_stamped(_event(7, "move", "succeeded", duration=9.81), 129.5)) == (
        "  move succeeded after 29.50 s sim (9.81 s wall)")
    # an end whose start this client did not see: the wall figure alone, named
    assert t.on_event(_stamped(_event(7, "grasp", "succeeded", duration=2.0), 140.0)) == (
        "  grasp succeeded after 2.00 s wall")
    assert t.on_status(_status(7, "succeeded", [], 3)) is not None
    assert t.on_event(_event(7, "give", "succeeded", duration=1.0)) is None  # it ended
    assert t.on_late_event(_event(7, "give", "succeeded", duration=1.0)) == (
        "  give succeeded after 1.00 s wall")  # a last event that came after the end


def test_the_journal_ends_a_run_the_topics_did_not():
    t = RunTracker(6)
    assert t.on_journal({"run_id": 6, "state": "running", "message": "running"}) is None
    assert t.on_journal({"run_id": 5, "state": "aborted", "message": "x"}) is None
    assert t.on_journal({"run_id": 6, "state": "aborted", "message": "scheduler restarted"}) == (
        "run 6: aborted - scheduler restarted (from the journal)")
    assert (t.outcome, t.reason) == ("aborted", "scheduler restarted")
    assert t.on_status(_status(6, "aborted")) is None  # it had ended


def test_history_gives_a_run_s_duration_on_both_clocks():
    from tms_ur.history import run_details, runs_table

    run = dict(run_id=6, task_id=8001, task_name="get_object", robot_id=2002, priority=0,
               state="succeeded", message="all 3 subtasks ended normally",
               submitted="2026-01-01T10:00:00.000000+00:00",
               started="2026-01-01T10:00:00.500000+00:00",
               ended="2026-01-01T10:00:30.400000+00:00", submitted_stamp=10.0,
               started_stamp=11.0, ended_stamp=100.04,
               request='{"candidates": [{"robot_id": 2002, "name": "smartpal5_1", '
                       '"capable": true, "cost": 12.0, "waiting": 2.0, "duration": 10.0, '
                       '"path_length": 3.5}]}')
    assert "89.0 s sim (29.9 s wall)" in runs_table([run]).splitlines()[1]
    details = run_details(run, [])
    assert "took 89.0 s sim (29.9 s wall)" in details
    assert "cost 12.0 s sim = 2.0 s sim waiting + 10.0 s sim, 3.50 m" in details
    # without the simulator the ROS stamps are wall-clock times: one figure, named wall
    wall = dict(run, submitted_stamp=1.7e9, started_stamp=1.7e9 + 0.5, ended_stamp=1.7e9 + 30.4)
    assert "took 29.9 s wall" in run_details(wall, []) and "s sim" not in run_details(wall, [])
    # ended by the next scheduler, whose (relaunched) sim clock started over: wall time only
    restarted = dict(run, state="aborted", message="scheduler restarted", ended_stamp=0.004)
    assert "took 29.9 s wall (until the restart)" in run_details(restarted, [])
    unended = runs_table([dict(run, state="running", ended_stamp=0.0, ended="")])
    assert re.search(r"running\s+-\s+all 3", unended.splitlines()[1]), unended


M1, M2 = (100, "run-a"), (200, "run-b")


def test_the_watch_tells_a_scheduler_restart_and_reads_the_journal_until_heard_again():
    w = ConnectionWatch(6, Look(M1, "rosrpc://h:1"), "http://h:11311")
    v = w.update(Look(M1, "rosrpc://h:1"))
    assert (v.notes, v.resubscribe, v.read_journal) == ([], False, False)
    v = w.update(Look(M1, None))  # killed
    assert v.notes == ["the task scheduler (tms_ts_master) is gone; waiting for it to come back "
                       "(run 6's outcome is then read from the journal)"]
    assert v.read_journal and not v.resubscribe
    assert w.update(Look(M1, None)).notes == []  # said once
    w.heard()  # a status, but the scheduler is still away: keep reading the journal
    v = w.update(Look(M1, "rosrpc://h:2"))
    assert v.notes == ["the task scheduler is back"] and v.read_journal
    w.heard()
    assert not w.update(Look(M1, "rosrpc://h:2")).read_journal
    # a restart between two looks: another URI
    v = w.update(Look(M1, "rosrpc://h:3"))
    assert v.notes == ["the task scheduler restarted; reading run 6 from the journal"]
    assert v.read_journal and not v.resubscribe


def test_the_watch_tells_a_master_restart_and_subscribes_again():
    w = ConnectionWatch(6, Look(M1, "rosrpc://h:1"), "http://h:11311")
    v = w.update(Look(None, None))
    assert v.notes == ["the ROS master at http://h:11311 does not answer; waiting for it (run 6's "
                       "outcome is then read from the journal)"]
    assert not v.read_journal  # nothing to read it through while the master is away
    v = w.update(Look(M2, None))
    assert v.notes[0] == ("the ROS master restarted (run_id run-a -> run_id run-b): subscribing "
                          "again, and reading run 6 from the journal")
    assert v.resubscribe and v.read_journal
    assert w.update(Look(M2, "rosrpc://h:9")).notes == ["the task scheduler is back"]
    # a bare master has no /run_id: its pid tells it apart
    v = w.update(Look((300, ""), "rosrpc://h:9"))
    assert v.resubscribe and "(run_id run-b -> pid 300)" in v.notes[0]
    # ... and it gets one when roslaunch starts nodes on it: the same master still
    v = w.update(Look((300, "run-c"), "rosrpc://h:9"))
    assert (v.notes, v.resubscribe) == ([], False)
    assert w.update(Look((300, "run-d"), "rosrpc://h:9")).resubscribe  # another launch's


# ------------------------------------------------------- the script, through rosrun -------
def request(*args: str, timeout: float = 30.0, env: dict | None = None):
    """Run the script to its end; its environment carries the fixture's ROS_MASTER_URI."""
    proc = subprocess.run(["rosrun", "tms_ur", "request", *args], capture_output=True,
                          text=True, timeout=timeout, env=env or dict(os.environ))
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc


def sent(req):
    return (req.task_id, req.robot_id, req.object_id, req.user_id, req.place_id, req.priority)


@pytest.fixture
def scheduler(rospy_node, request):
    fake = FakeScheduler(rospy_node, getattr(request, "param", "succeeded"))
    yield fake
    fake.close()


@pytest.fixture
def fake_db(rospy_node):
    db = FakeDb(rospy_node, WORLD)
    yield db
    db.close()


def in_order(text: str, *parts: str) -> bool:
    pos = 0
    for part in parts:
        pos = text.find(part, pos)
        if pos < 0:
            return False
    return True


def test_succeeded_run_prints_progress_and_exits_0(scheduler):
    proc = request(*PAPER_ARGS, "--priority", "3", "--wait", "--timeout", "20")
    assert proc.returncode == 0, proc.stderr
    assert [sent(r) for r in scheduler.requests] == [(8001, 2002, 7001, 1001, 0, 3)]
    run = 42
    assert in_order(proc.stdout, f"accepted: run {run}", f"run {run}: queued 0/3",
                    f"run {run}: running 0/3 [move]", "move succeeded after 0.10 s wall",
                    f"run {run}: running 1/3 [grasp]", f"run {run}: running 2/3 [give]",
                    f"run {run}: succeeded 3/3 - task complete", f"run {run} succeeded"), \
        proc.stdout


def test_without_wait_exits_0_once_accepted(scheduler):
    proc = request(*PAPER_ARGS)
    assert proc.returncode == 0, proc.stderr
    assert "accepted: run 42" in proc.stdout and "running" not in proc.stdout


@pytest.mark.parametrize("scheduler", ["aborted"], indirect=True)
def test_aborted_run_exits_1_with_the_reason(scheduler):
    proc = request(*PAPER_ARGS, "--wait", "--timeout", "20")
    assert proc.returncode == 1, proc.stdout
    assert f"run 42 aborted: subtask grasp aborted: {FAIL_MESSAGE}" in proc.stderr
    assert "someone else's run" not in proc.stdout  # run 142's success was not ours
    assert "run 42: running 1/3 [grasp]" in proc.stdout


@pytest.mark.parametrize("scheduler", ["reject"], indirect=True)
def test_rejected_request_exits_1_with_the_reason(scheduler):
    proc = request("8999", "--robot", "2002", "--wait")
    assert proc.returncode == 1
    assert f"rejected by the task scheduler: {REJECT_MESSAGE}" in proc.stderr


@pytest.mark.parametrize("scheduler", ["hang"], indirect=True)
def test_wait_is_bounded_by_timeout(scheduler):
    proc = request(*PAPER_ARGS, "--wait", "--timeout", "0.5")
    assert proc.returncode == 1
    assert "run 42 did not finish within 0.5 s wall (last state: running 0/3)" in proc.stderr
    assert scheduler.cancels == []  # a timeout leaves the run alone


@pytest.mark.parametrize("scheduler", ["hang"], indirect=True)
def test_ctrl_c_cancels_the_run_and_exits_130(scheduler, tmp_path):
    log = tmp_path / "request.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(["rosrun", "tms_ur", "request", *PAPER_ARGS, "--wait"],
                                stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        wait_for(lambda: "run 42: running 0/3 [move]" in log.read_text(), 20,
                 what="the run to be reported running")
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(20) == 130
    finally:
        stop_process(proc)
    text = log.read_text()
    assert scheduler.cancels == [42]
    assert "cancelled run 42" in text and "Traceback" not in text


def test_names_are_resolved_through_the_db(scheduler, fake_db):
    proc = request("get_object", "--robot", "SmartPalV", "--object", "chipstar", "--user", "me")
    assert proc.returncode == 0, proc.stderr
    assert [sent(r) for r in scheduler.requests] == [(8001, 2002, 7001, 1001, 0, 0)]
    assert fake_db.queries  # asked, not guessed


def test_unknown_robot_name_exits_2(scheduler, fake_db):
    proc = request("get_object", "--robot", "R2D2", "--object", "7001", "--user", "1001")
    assert proc.returncode == 2
    assert "--robot: no robot named 'R2D2'" in proc.stderr
    assert "smartpal5_1 (SmartPalV)" in proc.stderr
    assert scheduler.requests == []


@pytest.mark.parametrize("text, robot", [("SmartPalV, bring me the chipstar", 2002),
                                         ("KXP，私にチップスターを持ってきて", 2006)])
def test_text_request_end_to_end(scheduler, fake_db, text, robot):
    proc = request("--text", text, "--wait", "--timeout", "20")
    assert proc.returncode == 0, proc.stderr
    assert [sent(r) for r in scheduler.requests] == [(8001, robot, 7001, 1001, 0, 0)]
    assert "request: task 8001 get_object, robot" in proc.stdout
    assert "run 42 succeeded" in proc.stdout


def test_unresolvable_text_exits_2(scheduler, fake_db):
    proc = request("--text", "KXP, bring me the banana")
    assert proc.returncode == 2
    assert "'banana'" in proc.stderr and "known objects" in proc.stderr
    assert scheduler.requests == []


def test_clear_message_when_the_scheduler_is_not_up(rospy_node):
    proc = request(*PAPER_ARGS, "--wait", "--connect-timeout", "0.5")
    assert proc.returncode == 1
    assert "for the task scheduler to offer /tms_ts_master (--connect-timeout)" in proc.stderr
    assert "service tms_ts_master is not available (waited 0.5 s wall)" in proc.stderr
    assert "task scheduler" in proc.stderr


def test_clear_message_when_the_db_is_not_up(scheduler):
    proc = request("get_object", "--robot", "kxp", "--connect-timeout", "0.5")
    assert proc.returncode == 1
    assert "service tms_db_reader is not available (waited 0.5 s wall); is the database " \
           "(rosrun tms_db tms_db_manager) running?" in proc.stderr
    assert scheduler.requests == []


def test_clear_message_when_no_master(ros_master):
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{free_port()}")
    proc = request(*PAPER_ARGS, "--connect-timeout", "0.5", env=env)
    assert proc.returncode == 1
    assert "no ROS master at" in proc.stderr and "(waited 0.5 s wall)" in proc.stderr


def test_a_request_sent_before_the_master_is_up_waits_for_it(ros_master, tmp_path):
    master = Master()  # its port is chosen; it starts once the request is waiting for it
    log = tmp_path / "request.log"
    env = dict(os.environ, ROS_MASTER_URI=master.uri)
    with open(log, "wb") as out:
        proc = subprocess.Popen(["rosrun", "tms_ur", "request", *PAPER_ARGS,
                                 "--connect-timeout", "60"], env=env, stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
    try:
        wait_for(lambda: "for the ROS master at" in log.read_text(), 30,
                 what="the request to say it waits for the master")
        assert proc.poll() is None  # waiting, not failed
        master.start()
        # the master came: now it waits for the scheduler (none on this master)
        wait_for(lambda: "for the task scheduler" in log.read_text(), 30,
                 what="the request to say it waits for the scheduler")
        assert proc.poll() is None
    finally:
        stop_process(proc)
        master.stop()
    text = log.read_text()
    assert "waiting up to" in text and "(--connect-timeout)" in text
    assert "no ROS master" not in text and "Traceback" not in text


@pytest.mark.parametrize("argv, message", [
    (("8001", "--robot", "7001"), "--robot: 7001 is not a robot id"),
    ((), "give a task"),
    (("8001", "--timeout", "-1"), "must be a positive"),
    (("8001", "--priority", "high"), "invalid int value"),
])
def test_bad_arguments_exit_2(ros_master, argv, message):
    proc = request(*argv)
    assert proc.returncode == 2
    assert message in proc.stderr
