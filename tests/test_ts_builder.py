"""tms_ts.containers and tms_ts.builder: the SMACH machine of a task tree."""
from __future__ import annotations

import threading
import time

import pytest

from tms_ts import builder, containers, rpn
from tms_ts.smach_compat import route_smach_logs_to_logging, smach

NAMES = {9001: "move", 9002: "grasp", 9003: "give", 9004: "open", 9005: "close",
         9006: "random_move", 9007: "sensing"}
VALUES = {"oid": 7001, "uid": 1001, "pid": 5001, "rid": 2002}
BOUND = 10.0  # every wait in these tests ends by then at the latest

route_smach_logs_to_logging()  # keep smach's per-transition prints off stdout


def tree_of(text: str) -> rpn.Node:
    return rpn.bind(rpn.parse(text), VALUES)


# ------------------------------------------------------------------------- containers

class Step(smach.State):
    """A trivial state: after ``delay`` s returns ``outcome``; a preempt ends it early."""

    def __init__(self, outcome: str = "succeeded", delay: float = 0.0, log: list | None = None,
                 name: str = "") -> None:
        super().__init__(outcomes=containers.OUTCOMES)
        self.outcome, self.delay, self.name = outcome, delay, name
        self.log = log if log is not None else []
        self.started = threading.Event()
        self._wake = threading.Event()
        self.preempt_seen = False
        self.result: str | None = None

    def request_preempt(self) -> None:
        self.preempt_seen = True
        super().request_preempt()
        self._wake.set()

    def execute(self, ud):
        self.started.set()
        self.log.append(("start", self.name))
        if self.preempt_requested():
            self.service_preempt()
            self.result = "preempted"
        elif self._wake.wait(self.delay) and self.preempt_requested():
            self.service_preempt()
            self.result = "preempted"
        else:
            self.result = self.outcome
        self.log.append((self.result, self.name))
        return self.result


class Boom(smach.State):
    def __init__(self) -> None:
        super().__init__(outcomes=containers.OUTCOMES)

    def execute(self, ud):
        raise RuntimeError("boom")


def run_bounded(state, timeout: float = BOUND):
    """Execute ``state`` in a thread; fail (instead of hanging) if it does not end in time."""
    box: dict = {}

    def target():
        try:
            box["outcome"] = state.execute(smach.UserData())
        except Exception as exc:  # noqa: BLE001 - handed to the test
            box["error"] = exc

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(timeout)
    assert not t.is_alive(), f"{type(state).__name__} did not finish within {timeout} s"
    if "error" in box:
        raise box["error"]
    return box["outcome"]


def par(**children) -> containers.ParallelContainer:
    p = containers.parallel()
    with p:
        for label, state in children.items():
            smach.Concurrence.add(label, state)
    return p


def seq(*pairs) -> containers.SeriesContainer:
    s = containers.series()
    labels = [lbl for lbl, _ in pairs]
    with s:
        for i, (label, state) in enumerate(pairs):
            smach.StateMachine.add(label, state,
                                   transitions=builder.series_transitions(labels, i))
    return s


def test_parallel_all_succeed():
    a, b = Step(delay=0.01), Step(delay=0.05)
    p = par(a=a, b=b)
    assert isinstance(p, smach.Concurrence)
    assert run_bounded(p) == "succeeded"
    assert a.result == b.result == "succeeded"


def test_parallel_abort_preempts_sibling_and_aborts():
    slow = Step(delay=BOUND)
    p = par(fail=Step("aborted", delay=0.01), slow=slow)
    assert run_bounded(p) == "aborted"
    assert slow.preempt_seen and slow.result == "preempted"


def test_parallel_fast_success_does_not_preempt_slow_sibling():
    slow = Step(delay=0.3)
    fast = Step(delay=0.0)
    p = par(fast=fast, slow=slow)
    assert run_bounded(p) == "succeeded"
    assert slow.result == "succeeded"
    assert not slow.preempt_seen


def test_parallel_preempted_child_without_abort_gives_preempted():
    p = par(a=Step("preempted"), b=Step(delay=BOUND))
    assert run_bounded(p) == "preempted"


def test_parallel_abort_wins_over_preempt():
    assert containers.parallel_outcome({"a": "preempted", "b": "aborted"}) == "aborted"
    assert containers.parallel_outcome({"a": "succeeded", "b": None}) == "aborted"
    assert containers.parallel_outcome({"a": "succeeded", "b": "succeeded"}) == "succeeded"


def test_parallel_preempt_while_running():
    a, b = Step(delay=BOUND), Step(delay=BOUND)
    p = par(a=a, b=b)
    box = {}
    t = threading.Thread(target=lambda: box.setdefault("o", p.execute(smach.UserData())),
                         daemon=True)
    t.start()
    assert a.started.wait(BOUND) and b.started.wait(BOUND)
    p.request_preempt()
    t.join(BOUND)
    assert not t.is_alive()
    assert box["o"] == "preempted"
    assert a.result == b.result == "preempted"


def test_parallel_preempted_before_start_runs_nothing():
    a = Step()
    p = par(a=a)
    p.request_preempt()
    assert run_bounded(p) == "preempted"
    assert not a.started.is_set()
    assert not p.preempt_requested()


class Stubborn(smach.State):
    """Ignores preempts (like a call that cannot be interrupted) until released."""

    def __init__(self) -> None:
        super().__init__(outcomes=containers.OUTCOMES)
        self.started, self.release = threading.Event(), threading.Event()

    def execute(self, ud):
        self.started.set()
        self.release.wait(BOUND)
        return "succeeded"


def test_preempted_series_does_not_run_a_later_parallel():
    # upstream smach loses a preempt that reaches a Concurrence before it starts waiting: the
    # series preempts the next state (here the parallel block) before executing it
    first = Stubborn()
    later = Step(delay=BOUND)
    s = seq(("first", first), ("parallel", par(later=later)))
    box = {}
    t = threading.Thread(target=lambda: box.setdefault("o", s.execute(smach.UserData())),
                         daemon=True)
    t.start()
    assert first.started.wait(BOUND)
    s.request_preempt()
    first.release.set()
    t.join(BOUND)
    assert not t.is_alive()
    assert box["o"] == "preempted"
    assert not later.started.is_set()


def test_series_in_parallel_stops_when_sibling_aborts():
    log: list = []
    step1, step2 = Step(delay=BOUND, log=log, name="s1"), Step(log=log, name="s2")
    p = par(series=seq(("s1", step1), ("s2", step2)),
            fail=Step("aborted", delay=0.01, log=log, name="fail"))
    assert run_bounded(p) == "aborted"
    assert step1.result == "preempted"
    assert not step2.started.is_set()


def test_series_stops_at_first_abort():
    log: list = []
    s = seq(("a", Step(log=log, name="a")), ("b", Step("aborted", log=log, name="b")),
            ("c", Step(log=log, name="c")))
    assert run_bounded(s) == "aborted"
    assert ("start", "c") not in log


def test_empty_parallel_raises_instead_of_hanging():
    with pytest.raises(smach.InvalidStateError, match="no children"):
        run_bounded(containers.parallel())


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_empty_series_inside_parallel_raises_instead_of_hanging():
    with pytest.raises(smach.InvalidStateError):
        run_bounded(par(a=Step(), empty=containers.series()))


def test_series_not_running_after_a_state_raised():
    s = seq(("boom", Boom()))
    with pytest.raises(smach.InvalidUserCodeError):
        run_bounded(s)
    assert not s.is_running()


# ---------------------------------------------------------------------------- builder

def request_of(state):
    req = state._request
    return (req.command, req.robot_id, list(req.arg))


def test_build_8001_series():
    m = builder.build(tree_of("9001$oid 9002$oid + 9003$uid +"), 2002, NAMES)
    assert isinstance(m.sm, smach.StateMachine)
    assert m.labels == ["move", "grasp", "give"]
    assert m.total == 3
    assert list(m.sm.get_children()) == ["move", "grasp", "give"]
    t = m.sm._transitions
    assert t["move"]["succeeded"] == "grasp"
    assert t["grasp"]["succeeded"] == "give"
    assert t["give"]["succeeded"] == "succeeded" and t["give"]["aborted"] == "aborted"
    # every other outcome falls through to the container outcome of the same name
    assert t["move"]["aborted"] is None and t["move"]["preempted"] is None
    assert m.sm.get_initial_states() == ["move"]
    kids = m.sm.get_children()
    assert request_of(kids["move"]) == (9001, 2002, [7001.0])
    assert request_of(kids["give"]) == (9003, 2002, [1001.0])
    assert kids["give"].label == "give"
    assert m.leaves["grasp"] == rpn.Subtask(9002, (7001.0,))
    assert m.leaves["grasp"].position == 2


def test_build_8004_unique_labels_and_float_args():
    m = builder.build(tree_of(
        "9001$-1$5.5$2.0$-1.5708 9001$-1$2.0$3.0$1.5708 + 9001$-1$5.5$2.0$-1.5708 +"),
        2002, NAMES)
    assert m.labels == ["move", "move_2", "move_3"]
    kids = m.sm.get_children()
    assert request_of(kids["move_2"]) == (9001, 2002, [-1.0, 2.0, 3.0, 1.5708])
    assert all(isinstance(a, float) for a in kids["move"]._request.arg)
    assert m.sm._transitions["move_2"]["succeeded"] == "move_3"


def test_parallel_root_is_wrapped():
    m = builder.build(tree_of("9006$oid 9007$oid |"), 2002, NAMES)
    assert isinstance(m.sm, smach.StateMachine)
    assert list(m.sm.get_children()) == ["parallel"]
    p = m.sm.get_children()["parallel"]
    assert isinstance(p, containers.ParallelContainer)
    assert list(p.get_children()) == ["random_move", "sensing"]
    assert m.sm._transitions["parallel"]["succeeded"] == "succeeded"
    assert m.labels == ["random_move", "sensing"]


def test_single_subtask_roots():
    for text in ("9001$oid +", "9001$oid"):
        m = builder.build(tree_of(text), 2006, NAMES)
        assert list(m.sm.get_children()) == ["move"]
        assert request_of(m.sm.get_children()["move"]) == (9001, 2006, [7001.0])


def test_8002_series_with_parallel():
    m = builder.build(tree_of("9001$rid 9006$oid 9007$oid | +"), 2002, NAMES)
    assert list(m.sm.get_children()) == ["move", "parallel"]
    assert m.sm._transitions["move"]["succeeded"] == "parallel"
    p = m.sm.get_children()["parallel"]
    assert isinstance(p, smach.Concurrence)
    assert request_of(p.get_children()["random_move"]) == (9006, 2002, [7001.0])
    assert request_of(m.sm.get_children()["move"]) == (9001, 2002, [2002.0])


def test_series_nested_in_parallel_and_deeper():
    # parallel( series( parallel(move, grasp), give ), series(open, close) ) after a move
    m = builder.build(tree_of(
        "9001$1 9001$2 9002$3 | 9003$4 + 9004$5 9005$6 + | +"), 2002, NAMES)
    assert m.labels == ["move", "move_2", "grasp", "give", "open", "close"]
    root = m.sm.get_children()
    assert list(root) == ["move", "parallel"]
    outer = root["parallel"]
    assert isinstance(outer, smach.Concurrence)
    assert list(outer.get_children()) == ["series", "series_2"]
    s1 = outer.get_children()["series"]
    assert isinstance(s1, smach.StateMachine) and not isinstance(s1, smach.Concurrence)
    assert list(s1.get_children()) == ["parallel_2", "give"]
    assert s1._transitions["parallel_2"]["succeeded"] == "give"
    inner = s1.get_children()["parallel_2"]
    assert isinstance(inner, smach.Concurrence)
    assert list(inner.get_children()) == ["move_2", "grasp"]
    assert request_of(inner.get_children()["grasp"]) == (9002, 2002, [3.0])


def test_labels_unknown_ids_odd_names_and_outcome_names():
    names = {9001: "move", 9002: "succeeded", 9003: "give it/now", 9004: "move_2"}
    m = builder.build(tree_of("9001$1 9001$1 + 9002$1 + 9003$1 + 9004$1 + 9010$1 +"), 2, names)
    assert m.labels == ["move", "move_2", "succeeded_2", "give_it_now", "move_2_2",
                        "subtask_9010"]
    assert len(set(m.labels)) == len(m.labels)


def test_options_reach_the_service_states():
    observer = object()
    m = builder.build(tree_of("9001$oid +"), 2002, NAMES, service_name="rp_cmd_sim",
                      observer=observer, wait_timeout=1.5, call_timeout=7.0)
    state = m.sm.get_children()["move"]
    assert state._service_name == "rp_cmd_sim"
    assert state.observer is observer
    assert state.wait_timeout == 1.5 and state.call_timeout == 7.0
    assert state.label == "move"


def test_unbound_placeholder_is_an_error():
    with pytest.raises(rpn.RpnError) as err:
        builder.build(rpn.parse("9001$oid 9003$uid +"), 2002, NAMES)
    assert err.value.position == 1 and "'oid'" in str(err.value)


@pytest.mark.parametrize("tree", [
    rpn.Series(()), rpn.Parallel(()), rpn.Series((rpn.Subtask(9001, ()),)),
    rpn.Subtask(8001, (1.0,)), rpn.Subtask(9001, (float("nan"),))])
def test_bad_hand_made_trees_are_errors(tree):
    with pytest.raises(rpn.RpnError):
        builder.build(tree, 2002, NAMES)


def test_bad_robot_id():
    with pytest.raises(ValueError, match="robot_id"):
        builder.build(tree_of("9001$oid +"), -1, NAMES)


def test_deep_and_long_trees_build():
    depth = rpn.MAX_DEPTH
    text = "9001$0 " + " ".join(f"9002${i} {'+' if i % 2 else '|'}" for i in range(depth))
    m = builder.build(rpn.parse(text), 2002, NAMES)
    assert m.total == depth + 1
    assert len(set(m.labels)) == m.total
    # a deeper tree can only be made without limits: the builder refuses it all the same
    deeper = rpn.parse(text + " 9003$1 |", limits=rpn.NO_LIMITS)
    with pytest.raises(rpn.RpnError, match="nesting deeper than 64"):
        builder.build(deeper, 2002, NAMES)
    n = 2000
    m = builder.build(rpn.parse("9001$0 " + " ".join(f"9001${i} +" for i in range(1, n))),
                      2002, NAMES)
    assert m.labels[:3] == ["move", "move_2", "move_3"] and m.total == n


def test_concurrent_builds_do_not_mix():
    # smach's construction stack is global; the builder serialises builds
    trees = [tree_of("9001$oid 9002$oid + 9003$uid +"), tree_of("9006$oid 9007$oid |")]
    results, errors = [], []

    def work(k):
        try:
            for _ in range(30):
                m = builder.build(trees[k % 2], 2002, NAMES)
                results.append((k % 2, m.labels))
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(BOUND)
    assert not errors
    expected = {0: ["move", "grasp", "give"], 1: ["random_move", "sensing"]}
    assert all(labels == expected[k] for k, labels in results) and len(results) == 120


# ------------------------------------------------------------- a run against rp_cmd

def test_built_machine_runs_against_rp_cmd(rospy_node):
    from tms_msg_rp.srv import rp_cmd, rp_cmdResponse

    calls: list = []
    fail = {9002}

    def handle(req):
        calls.append((req.command, req.robot_id, tuple(req.arg)))
        if req.command == 9006:
            time.sleep(0.05)  # the slower parallel child must not be cut short
        ok = req.command not in fail
        return rp_cmdResponse(result=1 if ok else 0, val=[], message="" if ok else "no grasp")

    name = f"/test_builder_rp_cmd_{id(calls)}"
    srv = rospy_node.Service(name, rp_cmd, handle)
    try:
        m = builder.build(tree_of("9001$rid 9006$oid 9007$oid | +"), 2002, NAMES,
                          service_name=name, wait_timeout=5.0, call_timeout=5.0)
        assert run_bounded(m.sm) == "succeeded"
        assert calls[0] == (9001, 2002, (2002.0,))
        assert sorted(c[0] for c in calls[1:]) == [9006, 9007]

        calls.clear()
        m = builder.build(tree_of("9001$oid 9002$oid + 9003$uid +"), 2002, NAMES,
                          service_name=name, wait_timeout=5.0, call_timeout=5.0)
        assert run_bounded(m.sm) == "aborted"
        assert [c[0] for c in calls] == [9001, 9002]  # give never ran
        assert m.sm.get_children()["grasp"].last_message == "no grasp"
    finally:
        srv.shutdown()
