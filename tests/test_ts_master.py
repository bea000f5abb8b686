"""tms_ts's core beyond one run: robot selection, deadlines, cancel by robot, the journal and the
recovery after a restart (tms_ts.selection, deadlines, journal, scheduler, master).

The ROS-free parts are tested alone; TaskMaster runs real SMACH machines of real ServiceStates
against the in-process rp_cmd double (tests/doubles/rp_double.py), so these tests need the
session's master but no other node.
"""
from __future__ import annotations

import math
import re
import threading
import time
from types import SimpleNamespace

import pytest
from doubles.rp_double import RpCmdDouble

from tms_ts import clocks, deadlines, journal, rpn, selection
from tms_ts.executor import Executor
from tms_ts.master import TaskMaster
from tms_ts.scheduler import Run, Scheduler
from tms_ts.smach_compat import route_smach_logs_to_logging
from tms_ts.timing import TimingControl

route_smach_logs_to_logging()

A, B = 2002, 2006
CHIPSTAR, USER = 7001, 1001
FETCH = "9001$oid 9002$oid + 9003$uid +"
PATROL = "9001$rid 9006$oid 9007$oid | +"
DB_DEADLINES = {9001: 180.0, 9002: 90.0, 9003: 120.0, 9006: 90.0, 9007: 15.0}
ALL = frozenset({9001, 9002, 9003, 9006, 9007})


# ---------------------------------------------------------------------------------- deadlines

def tree(text: str, rid: int = A) -> rpn.Node:
    return rpn.bind(rpn.parse(text), {"oid": CHIPSTAR, "uid": USER, "rid": rid, "pid": 6001})


def test_run_deadline_defaults_to_the_longest_path_of_subtask_deadlines():
    assert deadlines.resolve(tree(FETCH), DB_DEADLINES).run == 180 + 90 + 120
    # move, then random_move beside sensing: the parallel block takes its longest child
    assert deadlines.resolve(tree(PATROL), DB_DEADLINES).run == 180 + 90


def test_request_overrides_one_subtask_type_and_the_run():
    d = deadlines.resolve(tree(FETCH), DB_DEADLINES, 0.0, [9002], [5.0])
    assert (d.of(9001), d.of(9002), d.run) == (180.0, 5.0, 180 + 5 + 120)
    assert deadlines.resolve(tree(FETCH), DB_DEADLINES, 42.0).run == 42.0
    # a type without a DB deadline gets the documented default
    assert deadlines.resolve(tree(FETCH), {}).of(9001) == deadlines.DEFAULT_SUBTASK_DEADLINE


@pytest.mark.parametrize("ids, secs, run, words", [
    ([9001], [], 0.0, "timeout_subtask_ids has 1 entries but timeout_seconds has 0"),
    ([9004], [3.0], 0.0, "the task has no subtask 9004"),
    ([9001], [math.nan], 0.0, "timeout_seconds[0]"),
    ([9001], [-1.0], 0.0, "must be > 0"),
    ([], [], math.inf, "run_timeout"),
    ([], [], 1e9, "run_timeout"),
])
def test_bad_deadline_overrides_are_named(ids, secs, run, words):
    with pytest.raises(deadlines.DeadlineError, match=words.replace("[", r"\[").replace(
            "]", r"\]")):
        deadlines.resolve(tree(FETCH), DB_DEADLINES, run, ids, secs)


def test_critical_path_of_a_very_deep_tree_has_no_recursion_limit():
    text = "9007$1 " + " ".join(["9007$1 |", "9007$1 +"] * 5000)
    t = rpn.parse(text, limits=rpn.NO_LIMITS)  # deeper than a task may be: the walk itself
    assert deadlines.critical_path(t, lambda i, leaf: 1.0) == 5001.0


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_deadline_monitor_fires_once_on_its_clock_not_the_wall_clock():
    clock, fired = FakeClock(), []
    mon = deadlines.DeadlineMonitor(clock, lambda k, lbl, why: fired.append((k, lbl, why)),
                                    poll=0.005)
    try:
        mon.watch(1, "move", 5.0, "move")
        mon.watch(1, None, 8.0, "the run")
        mon.watch(2, "grasp", 1.0, "grasp")
        mon.unwatch(2, "grasp")
        time.sleep(0.05)
        assert fired == []  # wall time passed, the clock did not
        clock.t += 5.0
        deadline = time.monotonic() + 5
        while not fired and time.monotonic() < deadline:
            time.sleep(0.005)
        time.sleep(0.03)
        assert fired == [(1, "move", "move exceeded its deadline of 5 s wall")]
        mon.forget(1)
        clock.t += 10.0
        time.sleep(0.03)
        assert len(fired) == 1 and mon.watched() == 0
    finally:
        mon.close()


# ---------------------------------------------------------------------------------- selection

ROBOTS = [selection.RobotInfo(A, "smartpal5_1", ALL), selection.RobotInfo(B, "kxp", ALL)]


def estimator_of(costs, calls=None):
    def estimate(rid, subtasks):
        if calls is not None:
            calls.append((rid, subtasks))
        if rid not in costs:
            return selection.Estimate(False, message="no path to the shelf")
        metres, secs = costs[rid]
        return selection.Estimate(True, metres, secs, [secs / len(subtasks)] * len(subtasks))
    return estimate


def test_the_cheaper_robot_is_chosen_and_every_candidate_reported():
    calls = []
    rid, cands = selection.choose(ROBOTS, lambda r: tree(FETCH, r),
                                  estimator_of({A: (3.0, 30.0), B: (1.0, 12.0)}, calls),
                                  lambda r: 0.0)
    assert rid == B
    assert [(c.robot_id, c.capable, c.cost) for c in cands] == [(A, True, 30.0), (B, True, 12.0)]
    # robot planning was asked about the bound subtasks, in order
    assert sorted(calls)[0][1] == [(9001, [7001.0]), (9002, [7001.0]), (9003, [1001.0])]


def test_work_queued_on_a_robot_counts_against_it():
    est = estimator_of({A: (1.0, 10.0), B: (3.0, 25.0)})
    waits = {A: 20.0, B: 0.0}
    rid, cands = selection.choose(ROBOTS, lambda r: tree(FETCH, r), est, waits.get)
    assert rid == B and cands[0].waiting == 20.0 and cands[0].cost == 30.0
    waits[A] = 10.0
    assert selection.choose(ROBOTS, lambda r: tree(FETCH, r), est, waits.get)[0] == A


def test_parallel_subtasks_overlap_in_the_duration():
    est = selection.Estimate(True, 2.0, 30.0, [10.0, 15.0, 5.0])
    assert selection.task_duration(tree(PATROL), est) == 10.0 + 15.0


def test_capabilities_from_the_db_decide_who_may_be_asked():
    robots = [selection.RobotInfo(A, "smartpal5_1", frozenset({9001})),
              selection.RobotInfo(B, "kxp", None)]
    with pytest.raises(selection.SelectionError) as err:
        selection.choose(robots, lambda r: tree(FETCH, r), estimator_of({A: (1, 1), B: (1, 1)}),
                         lambda r: 0.0, {9002: "grasp", 9003: "give"})
    text = str(err.value)
    assert "smartpal5_1 (2002): cannot do 9002 grasp, 9003 give" in text
    assert "kxp (2006): no capabilities declared in the database" in text
    assert [c.capable for c in err.value.candidates] == [False, False]


def test_a_robot_planning_cannot_route_is_not_chosen_and_says_why():
    rid, cands = selection.choose(ROBOTS, lambda r: tree(FETCH, r),
                                  estimator_of({B: (9.0, 90.0)}), lambda r: 0.0)
    assert rid == B and cands[0].message == "no path to the shelf" and not cands[0].capable


def test_an_estimator_that_raises_or_hangs_is_that_robots_reason():
    def est(rid, subtasks):
        if rid == A:
            raise RuntimeError("tms_rp/estimate not available within 2 s")
        time.sleep(0.5)
        return selection.Estimate(True, 1.0, 1.0)

    with pytest.raises(selection.SelectionError) as err:
        selection.choose(ROBOTS, lambda r: tree(FETCH, r), est, lambda r: 0.0, timeout=0.1)
    assert "estimate failed: tms_rp/estimate not available" in str(err.value)
    assert "no estimate within 0.1 s" in str(err.value)


# ---------------------------------------------------------------------------------- journal

class FlakySink:
    def __init__(self, down: int = 0, bad: str = "") -> None:
        self.down, self.bad = down, bad
        self.stored: list[dict] = []
        self.calls = 0

    def __call__(self, batch):
        self.calls += 1
        if self.down > 0:
            self.down -= 1
            raise journal.Unavailable("tms_db/journal_write not available within 2 s")
        if any(e.get("message") == self.bad for e in batch):
            raise journal.Rejected("entry 0: message is bad")
        self.stored.extend(batch)


def test_journal_writes_survive_the_db_being_away_in_order():
    sink = FlakySink(down=3)
    writer = journal.JournalWriter(sink)
    for i in range(50):
        writer.add({"kind": "event", "run_id": 1, "message": str(i)})
    assert writer.flush(10.0)
    assert [e["message"] for e in sink.stored] == [str(i) for i in range(50)]
    assert writer.retries == 3 and writer.close()
    assert all(e["time"] for e in sink.stored)  # stamped when made, not when stored


def test_a_rejected_entry_is_skipped_alone():
    sink = FlakySink(bad="poison")
    writer = journal.JournalWriter(sink)
    for m in ("a", "poison", "b"):
        writer.add({"kind": "event", "run_id": 1, "message": m})
    assert writer.close(5.0)
    assert [e["message"] for e in sink.stored] == ["a", "b"] and writer.skipped == 1


def test_flush_is_bounded_when_the_db_never_comes_back():
    writer = journal.JournalWriter(FlakySink(down=10**9))
    writer.add({"kind": "event", "run_id": 1})
    t0 = time.monotonic()
    assert not writer.flush(0.2) and time.monotonic() - t0 < 5
    assert not writer.close(0.1) and writer.backlog() == 1


def test_request_json_is_data_and_comes_back_as_data():
    req = SimpleNamespace(rostime=0, task_id=8001, robot_id=0, object_id=7001, user_id=1001,
                          place_id=0, priority=2, run_timeout=0.0, timeout_subtask_ids=[9001],
                          timeout_seconds=[3.0])
    text = journal.request_json(req, chosen_robot_id=A)
    back = journal.parse_request(text)
    assert back["chosen_robot_id"] == A and back["timeout_subtask_ids"] == [9001]
    with pytest.raises(ValueError):
        journal.parse_request("[1, 2]")


def test_recover_requeues_queued_runs_in_order_and_ends_running_ones():
    rows = [{"run_id": 3, "state": "running"}, {"run_id": 4, "state": "queued"},
            {"run_id": 5, "state": "queued"}]
    again, ended = [], []
    requeued, aborted = journal.recover(
        rows, lambda r: again.append(r["run_id"]) or (None if r["run_id"] == 4 else "no task"),
        lambda r, why: ended.append((r["run_id"], why)))
    assert (requeued, aborted, again) == ([4], [3, 5], [4, 5])
    assert ended == [(3, "scheduler restarted"),
                     (5, "scheduler restarted; could not queue it again: no task")]


# ---------------------------------------------------------------------------------- scheduler

def test_waiting_counts_the_running_rest_and_the_queued_runs_ahead():
    clock = FakeClock()
    gate = threading.Event()
    sched = Scheduler(lambda run: (gate.wait(5), ("succeeded", ""))[1], clock=clock)
    runs = [Run(sched.new_run_id(), 8001, A, priority=p, estimate=e)
            for p, e in ((0, 10.0), (0, 7.0), (5, 3.0))]
    for r in runs:
        sched.submit(r)
    clock.t += 4.0
    assert sched.waiting(A, 0) == (10 - 4) + 7 + 3
    assert sched.waiting(A, 5) == (10 - 4) + 3   # a priority-5 run would pass the 7 s one
    assert sched.waiting(B, 0) == 0.0
    results = sched.cancel_robot(A)
    assert [r[0] for r in results] == [1, 2, 3] and all(ok for _, ok, _ in results)
    gate.set()
    assert all(r.done.wait(5) for r in runs)
    # this executor ignores preempts, so the running one ends as it says; the queued never start
    assert [r.state for r in runs] == ["succeeded", "preempted", "preempted"]
    assert runs[0].cancel_requested


def test_run_ids_continue_after_the_journal_and_old_runs_are_forgotten():
    sched = Scheduler(lambda run: ("succeeded", ""))
    sched.reserve_ids(41)
    assert sched.new_run_id() == 42
    sched.keep_ended = 5
    runs = [Run(sched.new_run_id(), 8001, A) for _ in range(120)]
    for r in runs:
        sched.submit(r)
        assert r.done.wait(5)
    time.sleep(0.05)
    assert len(sched.runs()) <= 5 + 100 + 1


def test_close_keeps_queued_runs_unended():
    gate = threading.Event()
    sched = Scheduler(lambda run: (gate.wait(5), ("succeeded", ""))[1])
    first, second = Run(1, 8001, A), Run(2, 8001, A)
    sched.submit(first)
    sched.submit(second)
    assert sched.close() == [second] and second.state == "queued"
    with pytest.raises(RuntimeError):
        sched.submit(Run(3, 8001, A))
    gate.set()
    assert first.done.wait(5)


# ---------------------------------------------------------------------------------- TaskMaster

class Lookup:
    """The DB as the scheduler reads it, in memory."""

    def __init__(self, dl=None, robots=None) -> None:
        self.defs = {8001: {"type": "task", "name": "get_object", "etcdata": FETCH},
                     8002: {"type": "task", "name": "patrol", "etcdata": PATROL},
                     A: {"type": "robot", "name": "smartpal5_1"},
                     B: {"type": "robot", "name": "kxp"},
                     CHIPSTAR: {"type": "object", "name": "chipstar"},
                     USER: {"type": "person", "name": "user"}}
        self.dl = dict(DB_DEADLINES if dl is None else dl)
        self._robots = ROBOTS if robots is None else robots

    def definition(self, i):
        return self.defs.get(i)

    def subtask_names(self):
        return {9001: "move", 9002: "grasp", 9003: "give", 9006: "random_move",
                9007: "sensing"}

    def subtask_deadlines(self):
        return dict(self.dl)

    def robots(self):
        return list(self._robots)


class Reporter:
    def __init__(self) -> None:
        self.final: dict[int, Run] = {}
        self.events: list[tuple] = []
        self.cond = threading.Condition()

    def status(self, run, state, active, done, total, message):
        pass

    def event(self, run, label, command, args, event, message, duration):
        self.events.append((run.run_id, label, event, message))

    def script(self, run, text, path):
        pass

    def changed(self, run):
        if run.state in ("succeeded", "aborted", "preempted"):
            with self.cond:
                self.final[run.run_id] = run
                self.cond.notify_all()

    def wait(self, run_id, timeout=10.0):
        deadline = time.monotonic() + timeout
        with self.cond:
            while run_id not in self.final:
                left = deadline - time.monotonic()
                assert left > 0, f"run {run_id} did not end"
                self.cond.wait(left)
            return self.final[run_id]


class Journal:
    def __init__(self, unfinished=(), max_id=0) -> None:
        self.entries: list[dict] = []
        self.unfinished, self.max_id = list(unfinished), max_id

    def write(self, entries):
        self.entries.extend(entries)

    def read_unfinished(self):
        return list(self.unfinished), self.max_id


_names = iter(range(10**6))


@pytest.fixture
def rig(rospy_node):
    """A TaskMaster over a fresh rp_cmd double; stops and estimates recorded."""
    made = []

    def make(costs=None, lookup=None, journal_store=None, clock=time.monotonic, **rp_kw):
        name = f"/rp_master_{next(_names)}"
        rp = RpCmdDouble(name, **rp_kw)
        stops: list[tuple[int, str]] = []
        reporter = Reporter()
        ex = Executor(TimingControl(), reporter, service_name=name, wait_timeout=2.0,
                      call_timeout=10.0, clock=clock,
                      stop_robot=lambda rid, why: stops.append((rid, why)))
        est = estimator_of(costs or {A: (3.0, 0.3), B: (1.0, 0.2)})
        tm = TaskMaster(lookup or Lookup(), ex, reporter, estimator=est,
                        stop_robot=lambda rid, why: stops.append((rid, why)),
                        journal_store=journal_store or Journal(), clock=clock)
        got = SimpleNamespace(tm=tm, rp=rp, stops=stops, reporter=reporter,
                              journal=tm._journal_store)
        made.append(got)
        return got

    yield make
    for got in made:
        got.rp.release()
        got.tm.shutdown(timeout=2.0)
        got.rp.shutdown()


def req(task=8001, robot=0, priority=0, **kw):
    fields = dict(rostime=0, task_id=task, robot_id=robot, object_id=CHIPSTAR, user_id=USER,
                  place_id=0, priority=priority, run_timeout=0.0, timeout_subtask_ids=[],
                  timeout_seconds=[])
    fields.update(kw)
    return SimpleNamespace(**fields)


def test_robot_id_0_runs_on_the_chosen_robot(rig):
    r = rig()
    got = r.tm.request(req())
    assert got.result == 1 and got.robot_id == B, got.message
    assert [c.robot_id for c in got.candidates] == [A, B] and "chosen of 2" in got.message
    assert r.reporter.wait(got.run_id).state == "succeeded"
    assert {c.robot_id for c in r.rp.calls} == {B}


def test_a_busy_robot_is_passed_over_when_waiting_costs_more(rig):
    r = rig(costs={A: (1.0, 10.0), B: (3.0, 25.0)}, blocked=True)
    first = r.tm.request(req())
    assert first.robot_id == A
    r.rp.wait_calls(1)
    second = r.tm.request(req())     # A: 10 s left + 10 s = 20 < 25
    third = r.tm.request(req())      # A: 10 + 10 + 10 = 30 > 25: B
    assert (second.robot_id, third.robot_id) == (A, B)
    assert [c.waiting for c in third.candidates][0] == pytest.approx(20.0, abs=1.0)


def test_a_task_no_robot_can_do_is_rejected_with_the_reason(rig):
    r = rig(lookup=Lookup(robots=[selection.RobotInfo(A, "smartpal5_1", frozenset({9001}))]))
    got = r.tm.request(req())
    assert got.result == 0 and got.run_id == 0
    assert "cannot do 9002 grasp, 9003 give" in got.message
    assert len(got.candidates) == 1 and not got.candidates[0].capable


def test_a_subtask_over_its_db_deadline_aborts_the_run_and_stops_the_robot(rig):
    r = rig(lookup=Lookup(dl={9001: 0.3}), blocked=True)
    got = r.tm.request(req(robot=A))
    final = r.reporter.wait(got.run_id)
    assert final.state == "aborted"
    assert final.message == "deadline: move exceeded its deadline of 0.3 s wall"
    assert (A, final.message) in r.stops
    assert r.rp.commands == [9001]  # nothing after the move started


def test_a_request_overrides_the_subtask_deadline(rig):
    r = rig(blocked=True)
    got = r.tm.request(req(robot=A, timeout_subtask_ids=[9001], timeout_seconds=[0.2]))
    final = r.reporter.wait(got.run_id)
    assert (final.state, final.message) == ("aborted",
                                            "deadline: move exceeded its deadline of 0.2 s wall")


def test_the_whole_run_has_a_deadline(rig):
    r = rig(delay=0.25)
    got = r.tm.request(req(robot=A, run_timeout=0.4))
    final = r.reporter.wait(got.run_id)
    assert (final.state, final.message) == ("aborted",
                                            "deadline: the run exceeded its deadline of 0.4 s wall")
    assert len(r.rp.calls) < 3 and r.stops


def test_bad_deadlines_in_a_request_are_rejected(rig):
    r = rig()
    got = r.tm.request(req(robot=A, timeout_subtask_ids=[9001, 9002], timeout_seconds=[1.0]))
    assert got.result == 0 and "timeout_seconds has 1" in got.message


def test_cancel_every_run_of_a_robot(rig):
    r = rig(blocked=True)
    ids = [r.tm.request(req(robot=A)).run_id for _ in range(3)]
    other = r.tm.request(req(robot=B)).run_id
    r.rp.wait_in_flight(2)
    ok, message, cancelled = r.tm.cancel(0, A)
    assert ok and cancelled == ids, message
    assert [r.reporter.wait(i).state for i in ids] == ["preempted"] * 3
    assert [s for s in r.stops if s[0] == A][0] == (A, f"run {ids[0]} cancelled")
    assert other not in r.reporter.final  # the other robot goes on
    assert r.tm.cancel(0, 2999)[:2] == (False, "robot 2999 has no queued or running run")
    assert not r.tm.cancel(0, 0)[0]


def test_a_run_s_message_and_journal_give_it_one_duration_on_each_named_clock(rig):
    # sim time at 3x the wall clock, as in fast mode
    sim = clocks.NamedClock(lambda: 3.0 * time.monotonic(), clocks.SIM)
    r = rig(clock=sim, delay=0.05)
    got = r.tm.request(req())  # the system chooses: the response weighs estimates
    assert re.search(r"estimated \d+\.\d s sim \+ \d+\.\d s sim waiting", got.message), \
        got.message
    run = r.reporter.wait(got.run_id)
    sim_s, wall_s = run.ended_at - run.started_at, run.ended_wall - run.started_wall
    assert sim_s == pytest.approx(3.0 * wall_s, rel=0.02) and wall_s >= 0.15  # 3 x 50 ms
    assert run.message == f"all 3 subtasks ended normally in {clocks.span(sim_s, wall_s, True)}"
    assert re.fullmatch(r"all 3 subtasks ended normally in \d+\.\d s sim \(\d+\.\d s wall\)",
                        run.message)
    assert r.tm.journal.flush(5.0)
    # the journal's started/ended (history's figure) are the same two instants
    at = {e["state"]: (e["stamp"], e["time"]) for e in r.journal.entries
          if e["run_id"] == got.run_id and e.get("state") in ("running", "succeeded")}
    assert at["running"] == (run.started_at, journal.iso_of(run.started_wall))
    assert at["succeeded"] == (run.ended_at, journal.iso_of(run.ended_wall))


def test_a_deadline_on_sim_time_says_so(rig):
    sim = clocks.NamedClock(time.monotonic, clocks.SIM)
    r = rig(lookup=Lookup(dl={9001: 0.3}), blocked=True, clock=sim)
    final = r.reporter.wait(r.tm.request(req(robot=A)).run_id)
    assert final.message == "deadline: move exceeded its deadline of 0.3 s sim"


def test_every_run_is_journalled_from_request_to_outcome(rig):
    r = rig()
    got = r.tm.request(req(robot=A))
    r.reporter.wait(got.run_id)
    assert r.tm.journal.flush(5.0)
    mine = [e for e in r.journal.entries if e["run_id"] == got.run_id]
    assert mine[0]["kind"] == "run" and '"task_id": 8001' in mine[0]["request"]
    states = [(e["kind"], e["state"]) for e in mine if e.get("state")]
    assert states == [("event", "queued"), ("event", "running"), ("event", "succeeded"),
                      ("run", "succeeded")]
    assert mine[-1]["message"].startswith("all 3 subtasks ended normally")
    sub = [(e["label"], e["event"]) for e in mine if e.get("label")]
    assert sub == [("move", "started"), ("move", "succeeded"), ("grasp", "started"),
                   ("grasp", "succeeded"), ("give", "started"), ("give", "succeeded")]


def test_a_restart_continues_queued_runs_and_ends_running_ones(rig):
    def row(run_id, state, robot):
        return {"run_id": run_id, "state": state, "robot_id": robot, "task_id": 8001,
                "priority": 0, "task_name": "get_object",
                "request": journal.request_json(req(robot=robot), chosen_robot_id=robot)}

    later = row(6, "queued", A)
    later["priority"] = 3  # journalled before 8 but with a higher priority: it runs first
    store = Journal([later, row(7, "running", A), row(8, "queued", A), row(9, "queued", B)],
                    max_id=9)
    r = rig(journal_store=store)
    requeued, aborted = r.tm.recover()
    assert (requeued, aborted) == ([6, 8, 9], [7])
    assert (A, "scheduler restarted") in r.stops
    assert r.reporter.final[7].state == "aborted"
    assert all(r.reporter.wait(i).state == "succeeded" for i in (6, 8, 9))
    sched = r.tm.scheduler
    assert sched.get(6).started_at < sched.get(8).started_at  # priority, not journal order
    assert r.tm.request(req(robot=A)).run_id == 10
    assert r.tm.journal.flush(5.0)
    ended = [e for e in store.entries if e["run_id"] == 7]
    assert ended[0]["state"] == "aborted" and ended[0]["message"] == "scheduler restarted"


def test_shutdown_leaves_queued_runs_queued_and_aborts_running_ones(rig):
    store = Journal()
    r = rig(journal_store=store, blocked=True)
    running = r.tm.request(req(robot=A)).run_id
    queued = r.tm.request(req(robot=A)).run_id
    r.rp.wait_calls(1)
    r.tm.shutdown(timeout=5.0)
    assert r.reporter.final[running].state == "aborted"
    assert r.reporter.final[running].message == "task scheduler shut down"
    assert queued not in r.reporter.final
    states = [e.get("state") for e in store.entries if e["run_id"] == queued and e.get("state")]
    assert states == ["queued"]


def test_shutdown_journals_a_running_run_s_end_while_its_robot_is_still_being_stopped(rig):
    """A Ctrl-C stops robot planning too: stopping the robot can take ~rp_timeout, longer than
    the DB serves on after the same signal, so the end must reach the journal meanwhile."""
    class Store(Journal):
        def __init__(self) -> None:
            super().__init__()
            self.cond = threading.Condition()

        def write(self, entries):
            with self.cond:
                super().write(entries)
                self.cond.notify_all()

        def ended(self, run_id):
            return [e for e in self.entries if e["run_id"] == run_id and
                    e.get("state") == "aborted"]

    store = Store()
    r = rig(journal_store=store, blocked=True)
    running = r.tm.request(req(robot=A)).run_id
    r.rp.wait_calls(1)
    seen = []

    def slow_stop(rid, why):  # returns once the end is journalled (10 s: a hang guard)
        with store.cond:
            seen.append(store.cond.wait_for(lambda: store.ended(running), 10.0))
        r.stops.append((rid, why))

    r.tm.stop_robot = r.tm.executor.stop_robot = slow_stop
    r.tm.shutdown(timeout=15.0)
    assert seen and all(seen), "the end was journalled only after the robot was stopped"
    final = r.reporter.final[running]
    assert (final.state, final.message) == ("aborted", "task scheduler shut down")
    assert (A, "task scheduler shut down") in r.stops
    ends = store.ended(running)  # once, not again when the run has ended (same end)
    assert [(e["kind"], e["message"]) for e in ends] == [
        ("event", "task scheduler shut down"), ("run", "task scheduler shut down")]
    # at the instant the status gives: the run's own end was taken then
    assert {e["stamp"] for e in ends} == {final.ended_at}
    assert {e["time"] for e in ends} == {journal.iso_of(final.ended_wall)}


def test_each_run_is_handed_to_the_live_view_and_taken_off_with_its_outcome(rig):
    class View:
        def __init__(self) -> None:
            self.log = []

        def add(self, path, sm, local_data):
            self.log.append(("add", path, type(sm).__name__, local_data["robot_id"]))

        def remove(self, path, info=""):
            self.log.append(("remove", path, info.split(":")[0]))

    r = rig()
    r.tm.executor.introspector = view = View()
    got = r.tm.request(req(robot=A))
    r.reporter.wait(got.run_id)
    time.sleep(0.05)
    path = f"/run_{got.run_id}_get_object"  # run id and task name: the viewer shows the label
    assert view.log == [("add", path, "SeriesContainer", A),
                        ("remove", path, "ENDED succeeded")]
