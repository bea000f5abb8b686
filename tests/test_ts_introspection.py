"""tms_ts.introspection (smach_viewer's protocol, ROS-free) and its rospy adapter."""
from __future__ import annotations

import base64
import hashlib
import pickle
import pickletools
import threading
from pathlib import Path

import pytest
from doubles.smach_viewer_model import SecondRootError, ViewerModel, decode_head
from rosutil import wait_for

import tms_ts.service_state
from tms_ts import builder, containers, introspection, rpn
from tms_ts.introspection import Introspector
from tms_ts.smach_compat import route_smach_logs_to_logging, smach

NAMES = {9001: "move", 9002: "grasp", 9003: "give", 9004: "open", 9005: "close",
         9006: "random_move", 9007: "sensing"}
VALUES = {"oid": 7001, "uid": 1001, "pid": 5001, "rid": 2002}
BOUND = 10.0  # every wait here ends by then at the latest
STRUCTURE_KEYS = {"path", "children", "internal_outcomes", "outcomes_from", "outcomes_to",
                  "container_outcomes"}
STATUS_KEYS = {"path", "initial_states", "active_states", "local_data", "info"}
SRC = Path(__file__).resolve().parents[1] / "src"
R = introspection.ROOT  # every run is published under this one root: '/ROS_TMS/run_3'

route_smach_logs_to_logging()


# ------------------------------------------------------------------------------ doubles

class FakeLeaf(smach.State):
    """Stands in for ServiceState in builder-made machines: waits at its gate (if the test set
    one for its label), then ends with the outcome the test chose (default succeeded)."""

    gates: dict[str, threading.Event] = {}
    outcomes: dict[str, str] = {}

    def __init__(self, service_name, service_spec, request=None, observer=None, label="",
                 wait_timeout=5.0, call_timeout=60.0, **_kw):
        super().__init__(outcomes=containers.OUTCOMES)
        self.label, self.request = label, request

    def execute(self, ud):
        gate = self.gates.get(self.label)
        if gate is not None and not gate.wait(BOUND):
            return "aborted"
        return self.outcomes.get(self.label, "succeeded")


@pytest.fixture
def fake_leaves(monkeypatch):
    """builder.build makes FakeLeaf states instead of rp_cmd ServiceStates (no ROS needed)."""
    monkeypatch.setattr(tms_ts.service_state, "ServiceState", FakeLeaf)
    FakeLeaf.gates, FakeLeaf.outcomes = {}, {}
    yield FakeLeaf
    for gate in FakeLeaf.gates.values():
        gate.set()


def machine(text: str):
    return builder.build(rpn.bind(rpn.parse(text), VALUES), 2002, NAMES).sm


class Recorder:
    """The two publish callables, recording what they get (thread-safe)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.structures: list[dict] = []
        self.statuses: list[dict] = []

    def structure(self, fields: dict) -> None:
        with self.lock:
            self.structures.append(fields)

    def status(self, fields: dict) -> None:
        with self.lock:
            self.statuses.append(fields)

    def status_of(self, path: str, skip_heartbeats: bool = True) -> list[dict]:
        with self.lock:
            return [s for s in self.statuses if s["path"] == path
                    and not (skip_heartbeats and s["info"] == "HEARTBEAT")]

    def last_active(self, path: str) -> list[str] | None:
        got = self.status_of(path, skip_heartbeats=False)
        return got[-1]["active_states"] if got else None


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def rec():
    return Recorder()


@pytest.fixture
def intro(rec):
    made = []

    def make(period: float = 60.0, **kw) -> Introspector:
        i = Introspector(rec.structure, rec.status, period=period, **kw)
        made.append(i)
        return i

    yield make
    for i in made:
        assert i.close(BOUND)


def run_bounded(sm) -> str:
    box: dict = {}
    t = threading.Thread(target=lambda: box.setdefault("o", sm.execute(smach.UserData())),
                         daemon=True)
    t.start()
    t.join(BOUND)
    assert not t.is_alive(), "machine did not finish"
    return box["o"]


def start_bounded(sm) -> tuple[threading.Thread, dict]:
    box: dict = {}
    t = threading.Thread(target=lambda: box.setdefault("o", sm.execute(smach.UserData())),
                         daemon=True)
    t.start()
    return t, box


def decode(local_data: str):
    return pickle.loads(base64.b64decode(local_data))  # the test plays smach_viewer


# ------------------------------------------------------------------------------ structure

def test_structure_of_a_series(fake_leaves):
    sm = machine("9001$oid 9002$oid + 9003$uid +")
    [s] = introspection.structure_fields(sm, "/run_1")
    assert set(s) == STRUCTURE_KEYS
    assert s["path"] == "/run_1"
    assert s["children"] == ["move", "grasp", "give"]
    edges = list(zip(s["internal_outcomes"], s["outcomes_from"], s["outcomes_to"], strict=True))
    # every transition of every child; fall-through ones point at 'None' as upstream's do
    assert ("succeeded", "move", "grasp") in edges
    assert ("succeeded", "grasp", "give") in edges
    assert ("succeeded", "give", "succeeded") in edges and ("aborted", "give", "aborted") in edges
    assert ("aborted", "move", "None") in edges and ("preempted", "give", "None") in edges
    assert len(edges) == 9
    assert s["container_outcomes"] == ["succeeded", "aborted", "preempted"]


def test_structure_of_nested_parallel_and_series(fake_leaves):
    sm = machine("9001$1 9001$2 9002$3 | 9003$4 + 9004$5 9005$6 + | +")
    got = {s["path"]: s for s in introspection.structure_fields(sm, "/run_7")}
    assert list(got) == ["/run_7", "/run_7/parallel", "/run_7/parallel/series",
                         "/run_7/parallel/series/parallel_2", "/run_7/parallel/series_2"]
    assert got["/run_7"]["children"] == ["move", "parallel"]
    outer = got["/run_7/parallel"]
    assert outer["children"] == ["series", "series_2"]
    # a parallel block shows its policy: each child's outcome leads to the same block outcome
    edges = set(zip(outer["internal_outcomes"], outer["outcomes_from"], outer["outcomes_to"],
                    strict=True))
    assert edges == {(o, c, o) for o in containers.OUTCOMES for c in ("series", "series_2")}
    inner = got["/run_7/parallel/series"]
    assert inner["children"] == ["parallel_2", "give"]
    assert ("succeeded", "parallel_2", "give") in zip(
        inner["internal_outcomes"], inner["outcomes_from"], inner["outcomes_to"], strict=True)
    assert got["/run_7/parallel/series/parallel_2"]["children"] == ["move_2", "grasp"]
    assert got["/run_7/parallel/series_2"]["children"] == ["open", "close"]
    for s in got.values():
        assert set(s) == STRUCTURE_KEYS
        assert len(s["internal_outcomes"]) == len(s["outcomes_from"]) == len(s["outcomes_to"])


def test_plain_concurrence_edges_come_from_its_outcome_map():
    class Done(smach.State):
        def __init__(self):
            super().__init__(outcomes=["done", "failed"])

        def execute(self, ud):
            return "done"

    cc = smach.Concurrence(outcomes=["ok", "bad"], default_outcome="bad",
                           outcome_map={"ok": {"a": "done", "b": "done"}})
    with cc:
        smach.Concurrence.add("a", Done())
        smach.Concurrence.add("b", Done())
    [s] = introspection.structure_fields(cc, "/cc")
    assert sorted(zip(s["internal_outcomes"], s["outcomes_from"], s["outcomes_to"],
                      strict=True)) == [("done", "a", "ok"), ("done", "b", "ok")]
    assert s["container_outcomes"] == ["bad", "ok"]


def test_status_fields_when_idle(fake_leaves):
    sm = machine("9001$rid 9006$oid 9007$oid | +")
    got = introspection.status_fields(sm, "/run_2", info="x", local_data={"run_id": 2})
    assert [s["path"] for s in got] == ["/run_2", "/run_2/parallel"]
    root, par = got
    assert set(root) == STATUS_KEYS
    assert root["initial_states"] == ["move"] and root["active_states"] == ["None"]
    assert par["initial_states"] == ["random_move", "sensing"] and par["active_states"] == []
    assert root["info"] == "x" and decode(root["local_data"]) == {"run_id": 2}


@pytest.mark.parametrize("path", ["run_1", "/run_1/", "/", "", "/a//b", "/a b", "/a:b", None])
def test_bad_paths_are_errors(fake_leaves, path, intro):
    sm = machine("9001$oid +")
    with pytest.raises(ValueError, match="path"):
        introspection.structure_fields(sm, path)
    with pytest.raises(ValueError, match="path"):
        intro().add(path, sm)


def test_a_run_is_one_segment_under_the_root(fake_leaves, intro):
    with pytest.raises(ValueError, match="one segment"):
        intro().add("/run_1/inner", machine("9001$oid +"))


def test_run_path():
    assert introspection.run_path(12) == "/run_12"
    assert introspection.run_path(3, "get object!") == "/run_3_get_object"
    for bad in (-1, True, "3", 1.0):
        with pytest.raises(ValueError, match="run_id"):
            introspection.run_path(bad)


# ------------------------------------------------------------------------------ live status

def test_add_publishes_structure_and_initial_status(fake_leaves, rec, intro):
    sm = machine("9001$rid 9006$oid 9007$oid | +")
    i = intro()
    i.add("/run_3", sm, {"run_id": 3})
    assert i.flush(BOUND)
    # the root first (now listing the run), then the run's containers, parents first
    assert [s["path"] for s in rec.structures] == [R, f"{R}/run_3", f"{R}/run_3/parallel"]
    assert rec.structures[0] == {"path": R, "children": ["run_3"], "internal_outcomes": [],
                                 "outcomes_from": [], "outcomes_to": [],
                                 "container_outcomes": []}
    assert rec.structures[1:] == introspection.structure_fields(sm, f"{R}/run_3")
    assert [(s["path"], s["info"]) for s in rec.statuses] == [
        (R, "ADDED run_3"), (f"{R}/run_3", "INITIAL"), (f"{R}/run_3/parallel", "INITIAL")]
    assert rec.statuses[0]["active_states"] == ["run_3"]
    assert i.paths() == ["/run_3"] and i.shown() == [f"{R}/run_3"]


def test_status_on_every_series_transition_shows_the_active_state(fake_leaves, rec, intro):
    gates = {label: threading.Event() for label in ("move", "grasp", "give")}
    fake_leaves.gates = gates
    sm = machine("9001$oid 9002$oid + 9003$uid +")
    i = intro()
    i.add("/run_4", sm)
    t, box = start_bounded(sm)
    for label in ("move", "grasp", "give"):
        # while a subtask runs, the latest status names it as the active state
        wait_for(lambda label=label: rec.last_active(f"{R}/run_4") == [label], BOUND,
                 what=f"active state {label}")
        gates[label].set()
    t.join(BOUND)
    assert box["o"] == "succeeded"
    assert i.flush(BOUND)
    seen = [(s["info"].split(" ")[0], s["active_states"]) for s in rec.status_of(f"{R}/run_4")]
    assert seen == [("INITIAL", ["None"]), ("START", ["move"]), ("TRANSITION", ["grasp"]),
                    ("TRANSITION", ["give"]), ("TERMINATED", ["None"])]
    assert rec.status_of(f"{R}/run_4")[-1]["info"] == "TERMINATED succeeded"
    assert all(s["initial_states"] == ["move"] for s in rec.status_of(f"{R}/run_4"))


def test_status_of_a_parallel_block_shows_its_running_children(fake_leaves, rec, intro):
    gates = {"random_move": threading.Event(), "sensing": threading.Event()}
    fake_leaves.gates = gates
    sm = machine("9001$rid 9006$oid 9007$oid | +")
    i = intro()
    i.add("/run_5", sm)
    t, box = start_bounded(sm)
    wait_for(lambda: sorted(rec.last_active(f"{R}/run_5/parallel") or []) == ["random_move",
                                                                          "sensing"],
             BOUND, what="both parallel children active")
    assert rec.last_active(f"{R}/run_5") == ["parallel"]
    gates["sensing"].set()
    wait_for(lambda: rec.last_active(f"{R}/run_5/parallel") == ["random_move"], BOUND,
             what="only random_move still active")
    gates["random_move"].set()
    t.join(BOUND)
    assert box["o"] == "succeeded"
    assert i.flush(BOUND)
    last = rec.status_of(f"{R}/run_5/parallel")[-1]
    assert last["active_states"] == [] and last["info"] == "TERMINATED succeeded"
    assert rec.status_of(f"{R}/run_5")[-1]["active_states"] == ["None"]


def test_order_is_kept_over_many_fast_transitions(fake_leaves, rec, intro):
    n = 300
    sm = builder.build(rpn.parse("9001$0 " + " ".join(f"9001${k} +" for k in range(1, n))),
                       2002, NAMES).sm
    i = intro()
    i.add("/run_6", sm)
    assert run_bounded(sm) == "succeeded"
    assert i.flush(BOUND)
    active = [s["active_states"][0] for s in rec.status_of(f"{R}/run_6")]
    labels = ["move"] + [f"move_{k}" for k in range(2, n + 1)]
    assert active == ["None"] + labels + ["None"]
    assert i.dropped == 0 and i.errors == 0


def test_aborted_run_reports_its_outcome(fake_leaves, rec, intro):
    fake_leaves.outcomes = {"grasp": "aborted"}
    sm = machine("9001$oid 9002$oid + 9003$uid +")
    i = intro()
    i.add("/run_8", sm)
    assert run_bounded(sm) == "aborted"
    assert i.flush(BOUND)
    assert [s["active_states"] for s in rec.status_of(f"{R}/run_8")][-2:] == [["grasp"], ["None"]]
    assert rec.status_of(f"{R}/run_8")[-1]["info"] == "TERMINATED aborted"


def test_periodic_republish(fake_leaves, rec, intro):
    sm = machine("9006$oid 9007$oid |")
    i = intro(period=0.05)
    i.add("/run_9", sm)

    def beats():
        with rec.lock:
            return sum(s["info"] == "HEARTBEAT" and s["path"] == f"{R}/run_9/parallel"
                       for s in rec.statuses)

    wait_for(lambda: beats() >= 3, BOUND, what="three heartbeats")
    with rec.lock:
        assert sum(s["path"] == f"{R}/run_9/parallel" for s in rec.structures) >= 4  # add + beats


def test_heartbeat_follows_the_given_clock(fake_leaves, rec, intro):
    clock = FakeClock()
    i = intro(period=0.2, clock=clock)
    i.add("/run_10", machine("9001$oid +"))
    assert i.flush(BOUND)
    # the clock has not moved: only what add published (the root and the run)
    assert [s["path"] for s in rec.structures] == [R, f"{R}/run_10"]
    assert [s["info"] for s in rec.statuses] == ["ADDED run_10", "INITIAL"]
    clock.now = 0.25
    wait_for(lambda: rec.status_of(f"{R}/run_10", skip_heartbeats=False)[-1]["info"]
             == "HEARTBEAT", BOUND, what="a heartbeat after the clock moved")
    assert i.flush(BOUND)
    assert [s["path"] for s in rec.structures[2:4]] == [R, f"{R}/run_10"]
    assert rec.status_of(R, skip_heartbeats=False)[-1]["info"] == "HEARTBEAT"


def test_remove_publishes_a_final_status_and_keeps_it(fake_leaves, rec, intro):
    clock = FakeClock()
    sm = machine("9001$rid 9006$oid 9007$oid | +")
    i = intro(period=0.2, clock=clock)
    i.add("/run_11", sm)
    i.add("/run_12", machine("9001$oid +"))
    assert len(sm._transition_cbs) == 1
    assert run_bounded(sm) == "succeeded"
    assert i.remove("/run_11", info="ENDED succeeded")
    assert i.flush(BOUND)
    for path in (f"{R}/run_11", f"{R}/run_11/parallel"):
        last = rec.status_of(path)[-1]
        assert last["info"] == "ENDED succeeded"
    assert rec.status_of(f"{R}/run_11")[-1]["active_states"] == ["None"]
    assert sm._start_cbs == [] and sm._transition_cbs == [] and sm._termination_cbs == []
    assert i.paths() == ["/run_12"]
    # still listed under the root (ended), no longer among its active children
    assert i.shown() == [f"{R}/run_11", f"{R}/run_12"]
    root = rec.status_of(R)[-1]
    assert root["info"] == "ENDED run_11" and root["active_states"] == ["run_12"]
    assert decode(root["local_data"]) == {"running": ["run_12"], "ended": ["run_11"],
                                          "keep_ended": introspection.KEEP_ENDED}
    assert i.remove("/run_11") is False and i.remove("/nothing") is False
    # later heartbeats repeat the ended tree's final status; running it again publishes nothing
    count = len(rec.status_of(f"{R}/run_11", skip_heartbeats=False))
    clock.now = 1.0
    wait_for(lambda: rec.status_of(f"{R}/run_12", skip_heartbeats=False)[-1]["info"]
             == "HEARTBEAT", BOUND, what="heartbeat of the remaining run")
    assert run_bounded(sm) == "succeeded"
    assert i.flush(BOUND)
    after = rec.status_of(f"{R}/run_11", skip_heartbeats=False)[count:]
    assert after and all(s["info"] == "ENDED succeeded" and s["active_states"] == ["None"]
                         for s in after)
    # the path can be used again: the ended one is replaced, listed last
    i.add("/run_11", sm)
    assert i.shown() == [f"{R}/run_12", f"{R}/run_11"] and i.paths() == ["/run_12", "/run_11"]


def test_the_root_keeps_the_last_ended_runs(fake_leaves, rec, intro):
    i = intro(keep_ended=2)
    children = []
    for k in range(1, 6):
        sm = machine("9001$oid +")
        i.add(f"/run_{k}_simple_task", sm)
        assert run_bounded(sm) == "succeeded"
        assert i.remove(f"/run_{k}_simple_task", info="ENDED succeeded")
        assert i.flush(BOUND)
        children.append(rec.structures[-1]["children"])
        assert rec.structures[-1]["path"] == R
    assert children == [["run_1_simple_task"], ["run_1_simple_task", "run_2_simple_task"],
                        ["run_2_simple_task", "run_3_simple_task"],
                        ["run_3_simple_task", "run_4_simple_task"],
                        ["run_4_simple_task", "run_5_simple_task"]]
    i.add("/run_6", machine("9001$oid +"))  # a running one is listed beside the ended ones
    assert i.shown() == [f"{R}/run_4_simple_task", f"{R}/run_5_simple_task", f"{R}/run_6"]
    i0 = intro(keep_ended=0)
    sm = machine("9001$oid +")
    i0.add("/run_7", sm)
    i0.remove("/run_7")
    assert i0.shown() == []


@pytest.mark.parametrize("kw, word", [({"root": "ROS_TMS"}, "path"), ({"root": "/a/b"}, "root"),
                                      ({"keep_ended": -1}, "keep_ended"),
                                      ({"keep_ended": True}, "keep_ended"),
                                      ({"keep_ended": 2.0}, "keep_ended"),
                                      ({"keep_ended": 10**6}, "keep_ended")])
def test_bad_root_or_keep_ended(rec, kw, word):
    with pytest.raises(ValueError, match=word):
        Introspector(rec.structure, rec.status, **kw)


# ------------------------------------------------------------------------------ local_data

def test_local_data_is_a_pickle_of_exactly_our_plain_dict(fake_leaves, rec, intro):
    sm = machine("9001$oid 9002$oid + 9003$uid +")
    sm.userdata.secret = "from the request"  # a machine's userdata is never sent
    ours = {"run_id": 3, "task": "get_object", "robot_id": 2002, "progress": 0.5,
            "args": [7001, 1001], "cancelled": False, "note": None}
    i = intro()
    i.add("/run_13", sm, ours)
    assert run_bounded(sm) == "succeeded"
    assert i.flush(BOUND)
    expected = dict(ours, args=[7001, 1001])
    for s in rec.statuses:
        raw = base64.b64decode(s["local_data"], validate=True)
        if s["path"] == R:  # the root's own: which runs it lists
            assert pickle.loads(raw) == {"running": ["run_13"], "ended": [], "keep_ended": 3}
        else:
            assert pickle.loads(raw) == expected
        # builtins only: nothing in it names a class or calls anything when loaded
        ops = {op.name for op, _arg, _pos in pickletools.genops(raw)}
        assert not ops & {"GLOBAL", "STACK_GLOBAL", "REDUCE", "BUILD", "INST", "OBJ",
                          "NEWOBJ", "NEWOBJ_EX", "EXT1", "EXT2", "EXT4"}
        assert raw[:2] == b"\x80\x02"  # protocol 2, as upstream
    assert "secret" not in decode(rec.statuses[-1]["local_data"])


def test_no_local_data_is_an_empty_dict_not_an_empty_string():
    assert decode(introspection.encode_local_data(None)) == {}


@pytest.mark.parametrize("bad, word", [({"a": object()}, "'a'"), ({"n": {"x": 1}}, "'n'"),
                                       ({1: 2}, "key 1"), ({"l": [1, b"x"]}, "'l'")])
def test_unplain_local_data_is_refused(fake_leaves, intro, bad, word):
    with pytest.raises(TypeError, match=word):
        introspection.encode_local_data(bad)
    i = intro()
    with pytest.raises(TypeError, match=word):
        i.add("/run_14", machine("9001$oid +"), bad)
    assert i.paths() == []


def test_container_init_commands_are_never_read():
    # the core has nothing that decodes a pickle; the adapter subscribes to nothing
    core = (SRC / "tms_ts/src/tms_ts/introspection.py").read_text()
    adapter = (SRC / "tms_ts/src/tms_ts/introspection_ros.py").read_text()
    for text in (core, adapter):
        assert "pickle.loads" not in text and "pickle.load(" not in text
        assert "Unpickler" not in text
    assert "Subscriber" not in adapter


# ------------------------------------------------------------------------------ robustness

def test_callbacks_never_raise_into_smach(fake_leaves, intro):
    def broken(_fields):
        raise RuntimeError("publisher gone")

    warnings: list[str] = []
    i = Introspector(broken, broken, period=0.05, log=warnings.append)
    try:
        sm = machine("9001$rid 9006$oid 9007$oid | +")
        i.add("/run_15", sm)
        assert run_bounded(sm) == "succeeded"
        assert i.flush(BOUND)
        assert i.errors > 0 and warnings and "publisher gone" in warnings[0]
        # a container that fails when read: the run still ends normally
        sm2 = machine("9001$oid 9002$oid +")
        i.add("/run_16", sm2)

        def fail():
            raise RuntimeError("cannot read")

        sm2.get_initial_states = fail
        before = i.errors
        assert run_bounded(sm2) == "succeeded"
        assert i.errors > before
    finally:
        assert i.close(BOUND)


def test_a_broken_logger_does_not_break_a_run(fake_leaves):
    def broken(_x):
        raise RuntimeError("no")

    i = Introspector(broken, broken, log=broken)
    try:
        sm = machine("9001$oid +")
        i.add("/run_17", sm)
        assert run_bounded(sm) == "succeeded"
        assert i.flush(BOUND)
    finally:
        assert i.close(BOUND)


def test_bad_arguments_and_close(fake_leaves, rec, intro):
    for period in (0, -1, float("nan"), "2", True):
        with pytest.raises(ValueError, match="period"):
            Introspector(rec.structure, rec.status, period=period)
    i = intro()
    with pytest.raises(TypeError, match="not a smach container"):
        i.add("/run_18", FakeLeaf("x", None))
    sm = machine("9001$oid +")
    i.add("/run_18", sm)
    with pytest.raises(ValueError, match="already added"):
        i.add("/run_18", machine("9001$oid +"))
    assert i.close(BOUND)
    n = len(rec.statuses)
    assert run_bounded(sm) == "succeeded"  # callbacks after close are ignored
    assert len(rec.statuses) == n
    with pytest.raises(RuntimeError, match="closed"):
        i.add("/run_19", machine("9001$oid +"))


def test_close_publishes_what_is_queued(fake_leaves, rec):
    gate = threading.Event()

    def slow_structure(fields):
        gate.wait(BOUND)
        rec.structure(fields)

    i = Introspector(slow_structure, rec.status)
    i.add("/run_20", machine("9001$oid 9002$oid +"))
    i.remove("/run_20", info="ENDED")
    gate.set()
    assert i.close(BOUND)
    assert [s["info"] for s in rec.statuses] == ["ADDED run_20", "INITIAL", "ENDED",
                                                 "ENDED run_20"]  # then the root's structure
    assert [s["path"] for s in rec.structures] == [R, f"{R}/run_20", R]


# ------------------------------------------------------------------------------ smach_viewer

class ViewerFeed:
    """The two publish callables feeding a smach_viewer model, keeping the order of both."""

    def __init__(self) -> None:
        self.model = ViewerModel()
        self.log: list[tuple[str, dict]] = []  # only the worker thread appends

    def structure(self, fields: dict) -> None:
        self.log.append(("structure", fields))
        self.model.structure(fields)

    def status(self, fields: dict) -> None:
        self.log.append(("status", fields))
        self.model.status(fields)


def replay(log: list[tuple[str, dict]]) -> ViewerModel:
    model = ViewerModel()
    for kind, fields in log:
        getattr(model, kind)(fields)
    return model


def test_runs_one_after_another_stay_drawable_by_smach_viewer(fake_leaves):
    """Several runs, one after another and overlapping, stay drawable by smach_viewer 4.1.0.

    The viewer's rules (ros-visualization/executive_smach_visualization, tag 4.1.0; ``base`` =
    smach_viewer/src/smach_viewer/smach_viewer_base.py, ``script`` =
    smach_viewer/scripts/smach_viewer.py; modelled in tests/doubles/smach_viewer_model.py):

    1. One root. Every structure path whose parent path is '' becomes a top container for good
       (base 437-461), and the tree view adds each as a wx root (script 590-603). wx.TreeCtrl
       takes one: a second top-level path, ever, raises wxAssertionError "AddRoot(): tree can
       have only one root" and the window stops updating. So there is exactly one top-level
       path, and it stays the same.
    2. Nothing is forgotten. No message removes a container (base 447-457); the graph starts at
       the top container and follows each container's ``children`` (base 184-230). A run
       leaves the view only when the root's structure stops listing it, so the root's
       structure goes out again whenever that list changes.
    3. Structure before status: a status of a path with no container yet is dropped
       (base 487-494).
    4. Parent before child: a new container is drawn at once only if its parent is known
       (base 463-466), otherwise not until the parent's structure changes.
    5. Paths: a container's path is its parent's + '/' + its label, and the label (last
       segment) is all the viewer shows of it (base 33-35, 150) -> run id and task name in the
       run's label; no ':' in it (selections and outcome URLs are split at ':', script 465,
       base 168, 263). Edges name children or container outcomes (an edge to 'None' goes to the
       outcome of its own name, base 257-260) and initial states name children (base 239),
       else dot draws a stray node.
    6. Active: a child is highlighted when its label is in its parent's ``active_states``
       (base 189-196, script 146-150) -> the root's active states are the running runs.
    7. local_data: 4.1.0 unpickles the text and, failing that, its base64 (base 72-81), which
       is what smach_ros sends (executive_smach noetic-devel,
       smach_ros/src/smach_ros/introspection.py 226). The viewer's later master branch
       (e82d7ef) unpickles the UTF-8 text itself and decodes neither ours nor smach_ros's.
    8. A viewer started late learns everything from one heartbeat (it subscribes within ~1 s
       of a server appearing, base 403-427, and nothing is latched).
    9. A change can be missed while the viewer lays out a new structure: its graph thread waits
       without a predicate (base 348-354) and callbacks notify outside it (base 469-474,
       492-494), so a notify in between is lost. When a run ends, the root's status therefore
       goes out before the root's structure: a layout made after it draws the run ended.
    """
    clock = FakeClock()
    feed = ViewerFeed()
    model = feed.model
    i = Introspector(feed.structure, feed.status, period=0.5, clock=clock, keep_ended=2)
    gates = {label: threading.Event() for label in ("grasp", "sensing")}
    fake_leaves.gates = gates
    given: dict[str, dict] = {}

    def start(name: str, text: str, run_id: int) -> tuple[threading.Thread, dict]:
        sm = machine(text)
        given[f"{R}/{name}"] = {"run_id": run_id, "task_name": name.split("_", 2)[2]}
        i.add(f"/{name}", sm, given[f"{R}/{name}"])
        return start_bounded(sm)

    def active(path: str) -> list[str] | None:
        node = model.containers.get(path)
        return node.active if node is not None else None

    def end(name: str, t: threading.Thread, box: dict) -> None:
        t.join(BOUND)
        assert box["o"] == "succeeded"
        assert i.remove(f"/{name}", info="ENDED succeeded: all subtasks ended normally")
        assert i.flush(BOUND)

    def check(drawn: list[str], running: list[str]) -> None:
        assert i.flush(BOUND)
        assert model.tree()[0] == R[1:]  # one root: this would raise SecondRootError
        assert model.top == [R]
        assert model.drawn() == drawn
        assert model.highlighted(R) == running
        assert model.dropped_statuses == [] and model.late_children == []
        assert model.decode_errors == [] and model.dangling() == []

    try:
        run1 = "run_1_get_object"
        t, box = start(run1, "9001$oid 9002$oid + 9003$uid +", 1)
        wait_for(lambda: active(f"{R}/{run1}") == ["grasp"], BOUND, what="run 1 at grasp")
        check([R, f"{R}/{run1}"], [run1])
        gates["grasp"].set()
        end(run1, t, box)
        check([R, f"{R}/{run1}"], [])  # ended, still shown
        assert active(f"{R}/{run1}") == ["None"]
        assert model.containers[f"{R}/{run1}"].info.startswith("ENDED succeeded")

        # the case of the report: a second run's tree after the first ended
        run2 = "run_2_patrol"
        t2, box2 = start(run2, "9001$rid 9006$oid 9007$oid | +", 2)
        wait_for(lambda: active(f"{R}/{run2}/parallel") == ["sensing"], BOUND,
                 what="run 2 sensing")
        check([R, f"{R}/{run1}", f"{R}/{run2}", f"{R}/{run2}/parallel"], [run2])
        assert model.highlighted(f"{R}/{run2}") == ["parallel"]
        run3 = "run_3_simple_task"  # overlapping run 2, and ending first
        t3, box3 = start(run3, "9001$oid +", 3)
        end(run3, t3, box3)
        check([R, f"{R}/{run1}", f"{R}/{run2}", f"{R}/{run2}/parallel", f"{R}/{run3}"],
              [run2])
        gates["sensing"].set()
        mark = len(feed.log)
        end(run2, t2, box2)
        root_msgs = [(k, f.get("info")) for k, f in feed.log[mark:] if f["path"] == R]
        assert root_msgs == [("status", f"ENDED {run2}"), ("structure", None)]
        # three ended, two kept: run 1 is no longer listed, so no longer drawn (yet known)
        check([R, f"{R}/{run2}", f"{R}/{run2}/parallel", f"{R}/{run3}"], [])
        assert f"{R}/{run1}" in model.containers
        assert model.tree() == (R[1:], [(run2, [("move", []), ("parallel", [
            ("random_move", []), ("sensing", [])])]), (run3, [("move", [])])])

        for path, node in model.containers.items():
            assert ":" not in path
            if path.count("/") == 2:  # a run: its local_data is what we gave
                assert node.local_data == given[path]
        with pytest.raises(Exception):  # noqa: B017 - the later branch cannot decode any
            decode_head(feed.log[-1][1]["local_data"])

        # a viewer started now (after the first run ended) draws the same from one heartbeat
        assert i.flush(BOUND)
        start_at = len(feed.log)
        clock.now = 1.0
        wait_for(lambda: any(k == "status" and f["path"] == R and f["info"] == "HEARTBEAT"
                             for k, f in feed.log[start_at:]), BOUND, what="a heartbeat")
        assert i.flush(BOUND)
        late = replay(feed.log[start_at:])
        assert late.top == [R] and late.dropped_statuses == [] and late.late_children == []
        assert late.drawn() == model.drawn()
        for path in late.drawn():
            assert (late.containers[path].active, late.containers[path].local_data) == (
                model.containers[path].active, model.containers[path].local_data)
    finally:
        for gate in gates.values():
            gate.set()
        assert i.close(BOUND)


def test_the_model_catches_the_old_layout(fake_leaves):
    """The check above can fail: runs published as top-level trees (the old /run_<id>) break
    the viewer at the second run, and a child published before its parent is noticed."""
    model = ViewerModel()
    for path in ("/run_1", "/run_2"):
        for fields in introspection.structure_fields(machine("9001$oid +"), path):
            model.structure(fields)
    with pytest.raises(SecondRootError, match="only one root"):
        model.tree()
    model = ViewerModel()
    model.structure({"path": R, "children": ["run_3"], "internal_outcomes": [],
                     "outcomes_from": [], "outcomes_to": [], "container_outcomes": []})
    sm = machine("9001$rid 9006$oid 9007$oid | +")
    for fields in reversed(introspection.structure_fields(sm, f"{R}/run_3")):
        model.status({"path": fields["path"], "initial_states": [], "active_states": [],
                      "local_data": introspection.encode_local_data(None), "info": ""})
        model.structure(fields)
    assert model.late_children == [f"{R}/run_3/parallel"]
    assert model.dropped_statuses == [f"{R}/run_3/parallel", f"{R}/run_3"]


# ------------------------------------------------------------------------------ md5 / ROS

UPSTREAM_MD5 = {  # smach_msgs as released upstream
    "SmachContainerStatus": "5ba2bb79ac19e3842d562a191f2a675b",
    "SmachContainerStructure": "3d3d1e0d0f99779ee9e58101a5dcf7ea",
    "SmachContainerInitialStatusCmd": "45f8cf31fc29b829db77f23001f788d6",
}


def test_smach_msgs_md5_equal_upstream():
    import smach_msgs.msg as m

    for name, md5 in UPSTREAM_MD5.items():
        cls = getattr(m, name)
        assert cls._type == f"smach_msgs/{name}"
        assert cls._md5sum == md5, name
    # and independently of the generated code: ROS md5 text = "type name" lines, Header by md5
    header_md5 = __import__("std_msgs.msg", fromlist=["Header"]).Header._md5sum
    text = (f"{header_md5} header\nstring path\nstring[] initial_states\nstring[] active_states"
            "\nstring local_data\nstring info")
    assert hashlib.md5(text.encode()).hexdigest() == UPSTREAM_MD5["SmachContainerStatus"]
    assert set(m.SmachContainerStructure.__slots__) == STRUCTURE_KEYS | {"header"}
    assert set(m.SmachContainerStatus.__slots__) == STATUS_KEYS | {"header"}


def test_publisher_on_a_master(rospy_node, fake_leaves):
    from smach_msgs.msg import SmachContainerStatus, SmachContainerStructure
    from tms_ts.introspection_ros import IntrospectionPublisher

    rospy = rospy_node
    server = "/test_introspection"
    got: dict[str, list] = {"structure": [], "status": []}
    lock = threading.Lock()

    def keep(kind):
        def cb(msg):
            with lock:
                got[kind].append(msg)
        return cb

    pub = IntrospectionPublisher(server, period=0.2)
    assert pub.structure_topic == "/test_introspection/smach/container_structure"
    assert pub.status_topic == "/test_introspection/smach/container_status"
    subs = [rospy.Subscriber(pub.structure_topic, SmachContainerStructure, keep("structure"),
                             queue_size=100),
            rospy.Subscriber(pub.status_topic, SmachContainerStatus, keep("status"),
                             queue_size=100)]
    try:
        wait_for(lambda: pub._structure_pub.get_num_connections() > 0
                 and pub._status_pub.get_num_connections() > 0, BOUND, what="subscribers")
        # smach_viewer finds servers by this type at the master
        types = dict(rospy.get_published_topics())
        assert types[pub.status_topic] == "smach_msgs/SmachContainerStatus"
        gate = threading.Event()
        fake_leaves.gates = {"grasp": gate}
        sm = machine("9001$oid 9002$oid + 9003$uid +")
        pub.add("/run_21", sm, {"run_id": 21, "task": "get_object", "robot_id": 2002})
        t, box = start_bounded(sm)

        def statuses(path):
            with lock:
                return [m for m in got["status"] if m.path == path]

        wait_for(lambda: any(m.active_states == ["grasp"] for m in statuses(f"{R}/run_21")),
                 BOUND, what="status with grasp active")
        gate.set()
        t.join(BOUND)
        assert box["o"] == "succeeded"
        pub.remove("/run_21", info="ENDED succeeded")
        assert pub.flush(BOUND)
        wait_for(lambda: any(m.info == "ENDED succeeded" for m in statuses(f"{R}/run_21")), BOUND,
                 what="final status")
        with lock:
            structs = [m for m in got["structure"] if m.path == f"{R}/run_21"]
        assert structs and structs[0].children == ["move", "grasp", "give"]
        assert structs[0].container_outcomes == ["succeeded", "aborted", "preempted"]
        assert structs[0].header.stamp.to_sec() > 0
        events = [m for m in statuses(f"{R}/run_21") if m.info != "HEARTBEAT"]
        ended = [m.info for m in events].index("ENDED succeeded")
        seq = [m.active_states for m in events[:ended + 1]]
        assert seq == [["None"], ["move"], ["grasp"], ["give"], ["None"], ["None"]]
        final = events[ended]
        # the root listed the run as active while it ran, and still lists it, ended
        wait_for(lambda: any(m.info == "ENDED run_21" for m in statuses(R)), BOUND,
                 what="the root's status after the run ended")
        with lock:
            roots = [m for m in got["structure"] if m.path == R]
        assert roots and all(m.children == ["run_21"] for m in roots)
        root_status = [m for m in statuses(R) if m.info != "HEARTBEAT"]
        assert [(m.info, m.active_states) for m in root_status] == [
            ("ADDED run_21", ["run_21"]), ("ENDED run_21", [])]
        assert final.header.stamp.to_sec() > 0 and final.initial_states == ["move"]
        assert decode(final.local_data) == {"run_id": 21, "task": "get_object",
                                            "robot_id": 2002}
    finally:
        for s in subs:
            s.unregister()
        assert pub.close(BOUND)
    with pytest.raises(ValueError, match="server name"):
        IntrospectionPublisher("bad name!")
