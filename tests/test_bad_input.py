"""Bad input where it enters the system (issue 6 §2): malformed DB writes, rp_cmd and ts_req.

Each is rejected with a message naming the field and value; nothing is stored, queued,
journalled or moved; the node keeps serving and a valid input still works afterwards.

* ROS-free: the store (both engines) and the journal, :func:`tms_rp.validate.check_rp_cmd`,
  :func:`tms_ts.validate.check_ts_req`, and robot planning's rp_cmd handler with a fake core.
* Over ROS: a real tms_db_manager (writes on ``tms_db_data``, ``tms_db/journal_write``), a real
  tms_ts_master (``/tms_ts_master``, robot selection off, an in-process rp_cmd double) and the
  real tms_rp node without a simulator (its services remapped under ``/bad_input_rp``): a
  rejected rp_cmd never needs the DB, a controller or the simulator.
* Hypothesis over the same entry points; the fuzz figures are recorded (db writes, rp_cmd
  requests, ts_req requests).
"""
from __future__ import annotations

import math
import sqlite3
import threading
from types import SimpleNamespace

import figures
import pytest
from doubles.rp_double import RpCmdDouble
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rosutil import rosrun, stop_process, wait_for
from tms_system import StatusLog

from tms_db.journal import Journal
from tms_db.store import (
    DEFINITION_OFFSET,
    FIELD_KINDS,
    MAX_BATCH,
    DbError,
    Store,
    type_of_id,
)
from tms_rp.validate import COMMANDS, MAX_ARGS, check_rp_cmd
from tms_ts import prepare as ts_prepare
from tms_ts.master import TaskMaster
from tms_ts.validate import MAX_OVERRIDES, check_ts_req

pytestmark = pytest.mark.fuzz
pytest_plugins = ["pgserver"]

ROBOTS = {2002: "smartpal5_1", 2006: "kxp"}
CHIPSTAR, USER = 7001, 1001
TABLES = {"meta": "key", "definitions": "id", "current": "id, sensor", "history": "seq",
          "runs": "run_id", "run_events": "seq"}
FLOAT_FIELDS = [k for k, kind in FIELD_KINDS.items() if kind is float]
SQL = ["'; DROP TABLE definitions; --", "x'); DELETE FROM current; --", "\" OR \"\"=\"",
       "1 OR 1=1", "%", "_%_", "\\", "' UNION SELECT * FROM runs --",
       "Robert'); DROP TABLE history;--", "$1; TRUNCATE meta"]
CALL_BOUND = 20.0  # s: a service call not answered by then counts as a hang


# ----------------------------------------------------------------- the store (both engines)

@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def store(request, tmp_path_factory):
    """One seeded store with its journal per engine for the module: rejected writes leave it
    as it was."""
    if request.param == "sqlite":
        s = Store(str(tmp_path_factory.mktemp("bad_db") / "tms.sqlite"))
        Journal(s)  # its tables, as the node has them
        yield s
        s.close()
        return
    server = request.getfixturevalue("pg_server")
    url = server.create_schema()
    s = Store(url)
    Journal(s)
    yield s
    s.close()
    server.drop_schema(url)


def snapshot(store: Store) -> dict[str, list[dict]]:
    """Every row of every table, in key order."""
    with store.lock:
        return {t: [dict(r) for r in store.engine.execute(
            f"SELECT * FROM {t} ORDER BY {key}").fetchall()] for t, key in TABLES.items()}


BAD_WRITES = [
    # ids out of the SPEC's ranges (1000..9999 data, 101000..109999 definitions)
    ({"id": -1}, "'id' = -1 out of range"),
    ({"id": 0}, "'id' = 0 out of range"),
    ({"id": 999}, "'id' = 999 out of range"),
    ({"id": 10000}, "'id' = 10000 out of range"),
    ({"id": 100999, "name": "x"}, "'id' = 999 out of range"),
    ({"id": 110000, "name": "x"}, "'id' = 10000 out of range"),
    ({"id": 2 ** 31 - 1}, "out of range"),
    ({"id": 2 ** 31}, "'id' = 2147483648 is out of the int32 range"),
    ({"id": 2002, "place": -(2 ** 31) - 1}, "'place' = -2147483649 is out of the int32 range"),
    # wrong types
    ({"id": "2002"}, "'id' must be an integer, got '2002'"),
    ({"id": 2002.0}, "'id' must be an integer, got 2002.0"),
    ({"id": True}, "'id' must be an integer, got True"),
    ({"id": 2002, "x": "1.5"}, "'x' must be a number, got '1.5'"),
    ({"id": 2002, "y": None}, "'y' must be a number, got None"),
    ({"id": 2002, "ry": [0.0]}, "'ry' must be a number"),
    ({"id": 2002, "state": 1.0}, "'state' must be an integer, got 1.0"),
    ({"id": 2002, "sensor": "3001"}, "'sensor' must be an integer"),
    ({"id": 2002, "name": 5}, "'name' must be a string, got 5"),
    ({"id": 2002, "etcdata": b"kxp"}, "'etcdata' must be a string"),
    ({"id": 2002, "x": 10 ** 400}, "'x' = 1000"),
    ({"id": 2002, "speed": 1.0}, "unknown field(s) speed"),
    # oversize and unstorable strings
    ({"id": 2002, "name": "n" * 257}, "'name' is 257 bytes long; the limit is 256"),
    ({"id": 2002, "name": "あ" * 86}, "'name' is 258 bytes long; the limit is 256"),
    ({"id": 2002, "rfid": "r" * 257}, "'rfid' is 257 bytes long; the limit is 256"),
    ({"id": 2002, "time": "t" * 65}, "'time' is 65 bytes long; the limit is 64"),
    ({"id": 2002, "etcdata": "e" * 65537}, "'etcdata' is 65537 bytes long; the limit is 65536"),
    ({"id": 2002, "note": "é" * 32769}, "'note' is 65538 bytes long"),
    ({"id": 2002, "tag": "a\x00b"}, "'tag' contains a NUL character at position 1"),
    ({"id": 2002, "joint": "ok\ud800"}, "'joint' is not valid Unicode text (character 2"),
    # records that do not fit the ID table
    ({"id": 2002, "type": "object"}, "'type' = 'object' does not fit id 2002"),
    ({"id": 2002, "type": "robot'; DROP TABLE current; --"}, "does not fit id 2002"),
    ({"id": 2002, "sensor": 3004}, "'sensor' = 3004 is not a defined sensor"),
    ({"id": 108099, "etcdata": "9001$oid +"}, "a definition needs a name"),
    # etcdata that robot planning / the scheduler would parse later: a string for a number ...
    ({"id": 106099, "name": "box", "etcdata": "kxp;abc,1,2"}, "pose of 'kxp' is not numbers"),
    ({"id": 106099, "name": "box", "etcdata": "kxp;1,2"}, "must be 3 finite numbers"),
    ({"id": 106099, "name": "box", "etcdata": "kxp;1,nan,2"}, "must be 3 finite numbers"),
    ({"id": 106099, "name": "box", "etcdata": "kxp"}, "expected name;x,y,yaw pairs"),
    ({"id": 102099, "name": "r2", "etcdata": "capabilities;9001,move"}, "capability 1"),
    ({"id": 102099, "name": "r2", "etcdata": "capabilities;9001;kxp;1,inf,0"}, "3 finite"),
    ({"id": 109099, "name": "wait", "etcdata": "deadline;soon"}, "deadline 'soon' must be"),
    ({"id": 109099, "name": "wait", "etcdata": "deadline;nan"}, "deadline 'nan' must be"),
] + [({"id": 2002, f: v}, f"'{f}' = {v!r} is not finite")
     for f in FLOAT_FIELDS for v in (math.nan, math.inf, -math.inf)]


@pytest.mark.parametrize("record, needle", BAD_WRITES,
                         ids=[f"{i}-{str(r)[:40]}" for i, (r, _) in enumerate(BAD_WRITES)])
def test_a_bad_record_is_rejected_naming_the_field_and_changes_nothing(store, record, needle):
    before = snapshot(store)
    good = {"id": 7002, "state": 2, "place": 2006}
    for batch in ([record], [good, record]):  # alone, and after a good record: no partial rows
        with pytest.raises(DbError) as err:
            store.write(batch)
        text = str(err.value)
        assert needle in text, text
        assert f"record {len(batch) - 1}" in text, text
        assert len(text) < 600, text  # a clipped value, not the 64 KiB one
        assert snapshot(store) == before


@pytest.mark.parametrize("batch, needle", [
    ("not a list", "expected a list of records, got str"),
    ({"id": 2002}, "expected a list of records, got dict"),
    ([5], "record 0: not a record"),
    ([{"id": 2002, "sensor": 3001}] * (MAX_BATCH + 1), f"at most {MAX_BATCH} a batch"),
])
def test_a_malformed_batch_is_rejected(store, batch, needle):
    before = snapshot(store)
    with pytest.raises(DbError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        store.write(batch)
    assert snapshot(store) == before


def test_sql_text_is_stored_verbatim_and_the_tables_stay(store):
    before = snapshot(store)
    text_fields = [k for k, kind in FIELD_KINDS.items() if kind is str and k not in ("type",)]
    data = {k: SQL[i % len(SQL)] for i, k in enumerate(text_fields)}
    definition = dict(data, id=107098, time="")
    store.write([dict(data, id=7001, sensor=3005), definition])
    [row] = store.history(7001, 3005, limit=1)
    assert {k: row[k] for k in data} == data
    stored = store.definition(7098)
    assert {k: stored[k] for k in data if k != "time"} == {k: v for k, v in data.items()
                                                            if k != "time"}
    assert [r["id"] for r in store.by_name(data["name"])] == [7098]
    after = snapshot(store)
    assert set(after) == set(TABLES)  # every table still there (the snapshot selects them all)
    assert len(after["definitions"]) == len(before["definitions"]) + 1
    assert len(after["history"]) == len(before["history"]) + 1
    assert [r for r in after["definitions"] if r["id"] != 7098] == before["definitions"]
    assert store.definition(8001)["etcdata"] == "9001$oid 9002$oid + 9003$uid +"


@pytest.mark.parametrize("entry, needle", [
    ({"kind": "run", "run_id": 1, "stamp": math.nan}, "'stamp' = nan is not finite"),
    ({"kind": "run", "run_id": 1, "stamp": -1.0}, "'stamp' = -1.0 is negative"),
    ({"kind": "event", "run_id": 1, "arg": [1.0, math.inf]}, "arg[1] = inf is not finite"),
    ({"kind": "event", "run_id": 1, "arg": [1.0] * 65}, "'arg' has 65 values; the limit is 64"),
    ({"kind": "run", "run_id": 0}, "'run_id' = 0 is not a run id"),
    ({"kind": "run", "run_id": 1, "task_id": 7001}, "'task_id' = 7001 out of range"),
    ({"kind": "run", "run_id": 1, "robot_id": -5}, "'robot_id' = -5 out of range"),
    ({"kind": "run", "run_id": 1, "state": "done"}, "'state' = 'done' is not a state"),
    ({"kind": "drop", "run_id": 1}, "'kind' = 'drop' is neither"),
    ({"kind": "run", "run_id": 1, "request": "'; DROP TABLE runs; --"}, "not valid JSON"),
    ({"kind": "run", "run_id": 1, "request": '{"x": NaN}'}, "not valid JSON"),
    ({"kind": "run", "run_id": 1, "request": "[1]"}, "must be a JSON object"),
    ({"kind": "run", "run_id": 1, "time": "yesterday"}, "'time' = 'yesterday' is not an ISO"),
    ({"kind": "run", "run_id": 1, "task_name": "n" * 257}, "'task_name' is 257 bytes"),
    ({"kind": "run", "run_id": 1, "message": "m" * 65537}, "'message' is 65537 bytes"),
    ({"kind": "run", "run_id": 1, "priority": 2 ** 31}, "'priority' = 2147483648 is out of"),
    ({"kind": "run", "run_id": 1, "sql": "x"}, "unknown field(s) sql"),
])
def test_a_bad_journal_entry_is_rejected_and_changes_nothing(store, entry, needle):
    journal = Journal(store)
    before = snapshot(store)
    good = {"kind": "run", "run_id": 77, "task_id": 8001, "state": "queued"}
    with pytest.raises(DbError) as err:
        journal.write([good, entry])
    assert needle in str(err.value) and "entry 1" in str(err.value), str(err.value)
    assert snapshot(store) == before


# ----------------------------------------------------------------- hypothesis over the store

_WRONG = st.one_of(st.none(), st.booleans(), st.text(max_size=4), st.floats(),
                   st.lists(st.integers(), max_size=2), st.binary(max_size=3))
_I32 = st.integers(-(2 ** 31), 2 ** 31 - 1)
_KNOWN_IDS = [1001, 2002, 2006, 3001, 5001, 6010, 6019, 7001, 7002, 8001, 9001, 7500, 6500]
# what fits each kind of field, and what does not (the limits are 256 bytes for a name and
# 64 KiB for etcdata/note; 64 for time and type)
_GOOD = {
    "id": st.sampled_from(_KNOWN_IDS + [i + DEFINITION_OFFSET for i in _KNOWN_IDS]),
    "sensor": st.sampled_from([0, 3001, 3003, 3005]),
    "type": st.just(""),
    str: st.one_of(st.text(max_size=30), st.sampled_from(SQL),
                   st.sampled_from(["a" * 64, "é" * 32, "あ" * 21])),
    int: st.one_of(_I32, st.sampled_from([0, 2 ** 31 - 1, -(2 ** 31)])),
    float: st.one_of(st.floats(allow_nan=False, allow_infinity=False),
                     st.integers(-(2 ** 70), 2 ** 70)),
}
_BAD = {
    "id": st.one_of(st.integers(-10, 120000), _WRONG),
    "sensor": st.one_of(st.sampled_from([3004, 2002, -1, 3999]), _WRONG),
    "type": st.sampled_from(["robot", "object", "furniture", "task", "ROBOT", SQL[0]]),
    str: st.one_of(_WRONG, st.builds(
        lambda ch, n: ch * n, st.sampled_from(["a", "é", "あ", "\x00", "\ud800"]),
        st.sampled_from([1, 65, 86, 257, 21846, 65537]))),
    int: st.one_of(_WRONG, st.integers(-(2 ** 40), 2 ** 40)),
    float: st.one_of(_WRONG, st.sampled_from([math.nan, math.inf, -math.inf, 10 ** 400])),
}


def _mostly(good: st.SearchStrategy, bad: st.SearchStrategy, n: int) -> st.SearchStrategy:
    """``good`` n times in n + 1, else ``bad`` (one_of would not weigh repeated branches)."""
    return st.integers(0, n).flatmap(lambda k: bad if k == n else good)


def _field(name: str, kind: type) -> st.SearchStrategy:
    """Mostly a value that fits the field, one time in six one that may not."""
    key = name if name in _GOOD else kind
    return _mostly(_GOOD[key], _BAD[key], 5)


_OTHER_FIELDS = [k for k in FIELD_KINDS if k != "id"] + ["speed"]


@st.composite
def _records(draw):
    """A Tmsdb-like record: an id and up to four other fields (or an unknown one)."""
    rec = {"id": draw(_field("id", int))}
    for name in draw(st.lists(st.sampled_from(_OTHER_FIELDS), max_size=4, unique=True)):
        rec[name] = draw(_field(name, FIELD_KINDS.get(name, float)))
    return rec


def _expected(store: Store, rec: dict) -> tuple[str, int, dict]:
    """Where an accepted record is to be read back and what it must read."""
    want = {k: (float(v) if FIELD_KINDS[k] is float else v) for k, v in rec.items()}
    if rec["id"] > DEFINITION_OFFSET:
        eid = rec["id"] - DEFINITION_OFFSET
        want["id"] = eid
        want["type"] = rec.get("type") or type_of_id(eid)
        return "definition", eid, want
    defn = store.definition(rec["id"])
    want["type"] = rec.get("type") or type_of_id(rec["id"])
    if not rec.get("name") and defn is not None:
        want["name"] = defn["name"]
    if not rec.get("time"):
        want.pop("time", None)  # filled with the time of the write
    return "data", rec["id"], want


def _fuzz_store(store: Store, n: int, counts: dict, failures: list) -> None:
    @settings(max_examples=n, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                     HealthCheck.large_base_example])
    @given(_records())
    def one(rec):
        counts["inputs"] += 1
        before = snapshot(store)
        try:
            store.write([rec])
        except DbError as exc:
            counts["rejected"] += 1
            if not str(exc) or snapshot(store) != before:
                failures.append(("rejected but changed the DB or said nothing", rec, str(exc)))
            return
        except Exception as exc:  # noqa: BLE001 - the property: nothing but DbError
            counts["crashes"] += 1
            failures.append(("crash", rec, repr(exc)))
            return
        counts["valid"] += 1
        where, eid, want = _expected(store, rec)
        if where == "definition":
            got = store.definition(eid)
        else:
            got = store.history(eid, rec.get("sensor", 0), limit=1)[0]
            if not got["time"]:
                failures.append(("no time filled", rec, got))
        diff = {k: (v, got[k]) for k, v in want.items() if got[k] != v}
        if diff:
            failures.append(("read back differs", rec, diff))

    one()


def test_hypothesis_a_write_is_stored_exactly_or_refused(store, request):
    counts = dict(inputs=0, valid=0, rejected=0, crashes=0, hangs=0)
    failures: list = []
    _fuzz_store(store, figures.count(60, 1500), counts, failures)
    engine = request.node.callspec.params["store"]
    _STORE_FUZZ[engine] = counts
    if len(_STORE_FUZZ) == 2:  # both engines done: one figure for the DB writes
        total = {k: sum(c[k] for c in _STORE_FUZZ.values()) for k in counts}
        figures.record("fuzz", "db writes", engines="sqlite+postgresql", **total)
    assert counts["valid"] > 0 and counts["rejected"] > 0, counts  # both sides exercised
    assert failures == [], failures[:3]


_STORE_FUZZ: dict[str, dict] = {}


# ----------------------------------------------------------------- rp_cmd: the validator

RP_BAD = [
    ((9100, 2002, [7001]), "unknown command 9100 for robot 2002 (known: 9001 move"),
    ((0, 2002, []), "unknown command 0"),
    ((9001, 2003, [7001]), "move (9001): unknown robot id 2003: this planner drives 2002 "
                           "smartpal5_1, 2006 kxp"),
    ((9001, -1, [7001]), "unknown robot id -1"),
    ((9001, 2002, []), "move (9001): no argument: expected an entity id, or -1 followed by x"),
    ((9002, 2002, []), "grasp (9002): expected one argument, an object id; got 0"),
    ((9003, 2006, []), "give (9003): expected one argument, a person id; got 0"),
    ((9001, 2002, [0.0] * 100000), f"move (9001): arg has 100000 values; at most {MAX_ARGS}"),
    ((9007, 2002, [7001.0] * (MAX_ARGS + 1)), f"arg has {MAX_ARGS + 1} values"),
    ((9001, 2002, [math.nan]), "move (9001): arg[0] = nan is not finite"),
    ((9001, 2002, [-1, 1.0, math.inf, 0.0]), "arg[2] = inf is not finite"),
    ((9002, 2002, [-math.inf]), "grasp (9002): arg[0] = -inf is not finite"),
    ((9001, 2002, [-1]), "got 0 value(s) after -1 (x, y, theta missing)"),
    ((9001, 2002, [-1, 4.0]), "got 1 value(s) after -1 (y, theta missing)"),
    ((9001, 2002, [-1, 4.0, 1.0]), "got 2 value(s) after -1 (theta missing)"),
    ((9001, 2002, [-1, 4.0, 1.0, 0.0, 9.0]), "got 4 value(s) after -1 (1 value(s) too many)"),
    ((9001, 2002, [6010, 7001]), "expected one entity id (or -1 x y theta), got 2 arguments"),
    ((9001, 2002, [6010.5]), "arg[0] = 6010.5 is not an entity id"),
    ((9001, 2002, [42.0]), "arg[0] = 42.0 is not an entity id (an integer 1000..9999)"),
    ((9002, 2002, [1001]), "grasp (9002): arg[0] = 1001 is not an object id (7xxx)"),
    ((9003, 2002, [7001]), "give (9003): arg[0] = 7001 is not a person id (1xxx)"),
    ((9007, 2002, [7001, 1e12]), "sensing (9007): arg[1] = 1000000000000.0 is not an entity"),
]


@pytest.mark.parametrize("call, needle", RP_BAD, ids=[str(c[:2]) for c, _ in RP_BAD])
def test_rp_cmd_validator_names_what_is_wrong(call, needle):
    problem = check_rp_cmd(*call, ROBOTS, COMMANDS)
    assert problem is not None and needle in problem, problem


@pytest.mark.parametrize("call", [
    (9001, 2002, [6010]), (9001, 2006, [-1, 4.7, 0.55, 0.0]), (9001, 2002, [7001.0]),
    (9002, 2002, [7001]), (9003, 2006, [1001]), (9006, 2002, [7001]), (9006, 2002, []),
    (9007, 2002, []), (9007, 2002, [7001, 6019, 1001]), (9004, 2002, [6010]),
])
def test_rp_cmd_validator_passes_well_formed_requests(call):
    assert check_rp_cmd(*call, ROBOTS, COMMANDS) is None


@pytest.mark.parametrize("call, needle", [
    (("9001", 2002, [7001]), "unknown command '9001' for robot 2002"),
    ((9001, 2002.0, [7001]), "unknown robot id 2002.0"),
    ((9001, 2002, "7001"), "arg must be a list of numbers, got str"),
    ((9001, 2002, None), "arg must be a list of numbers, got NoneType"),
    ((9001, 2002, ["7001"]), "arg[0] = '7001' is not a number"),
    ((9001, 2002, [True]), "arg[0] = True is not a number"),
    ((9001, 2002, [10 ** 400]), "is not finite"),
])
def test_rp_cmd_validator_names_wrong_types(call, needle):
    problem = check_rp_cmd(*call, ROBOTS, COMMANDS)
    assert problem is not None and needle in problem, problem


# ----------------------------------------------------------------- rp_cmd: the node's handler

class _FakeCore:
    """RobotPlanning's execute, recorded: what a request that passed the validator reaches."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def execute(self, command, robot_id, args):
        from tms_rp.commands import Outcome

        self.calls.append((command, robot_id, list(args)))
        return Outcome(1, [1.0], "")


class _FakePub:
    def __init__(self) -> None:
        self.sent: list = []

    def publish(self, msg) -> None:
        self.sent.append(msg)


def _handler():
    """RpNode.handle on a stub node: profiles, trip meter, a fake core and event publisher."""
    from tms_rp.node import RpNode
    from tms_rp.trip import TripMeter

    node = object.__new__(RpNode)
    node.profiles = {rid: SimpleNamespace(id=rid, name=name) for rid, name in ROBOTS.items()}
    node.trips, node.core, node.event_pub = TripMeter(), _FakeCore(), _FakePub()
    return node


def _rp_req(command, robot_id, args):
    from tms_msg_rp.srv import rp_cmdRequest

    return rp_cmdRequest(command=command, robot_id=robot_id, arg=list(args))


def test_rp_cmd_handler_rejects_before_the_core_and_still_reports(rospy_node):
    node = _handler()
    for call, needle in RP_BAD:
        resp = node.handle(_rp_req(*call))
        assert resp.result == 0 and needle in resp.message, (call, resp.message)
        assert node.event_pub.sent[-1].message == resp.message  # recorded like any call
    assert node.core.calls == []  # nothing reached planning: no DB, no robot
    ok = node.handle(_rp_req(9001, 2002, [6010]))
    assert ok.result == 1 and node.core.calls == [(9001, 2002, [6010.0])]


_RP_ARGS = st.one_of(
    st.lists(st.floats(), max_size=6),
    st.lists(st.sampled_from([7001.0, 6010.0, 1001.0, -1.0, 2002.0, 6019.0, 0.5]), max_size=5),
    st.builds(lambda t: [-1.0, *t], st.lists(st.floats(-10, 10), max_size=5)),
    st.sampled_from([[0.0] * 100000, [7001.0] * (MAX_ARGS + 1), [7001.0] * MAX_ARGS]))
_ROBOT = st.sampled_from(sorted(ROBOTS))
_POSE = st.floats(-10, 10)
# requests as the scheduler sends them (a fair share of the inputs are well-formed)
_RP_WELL_FORMED = st.one_of(
    st.tuples(st.just(9001), _ROBOT, st.sampled_from([[6010.0], [7001.0], [1001.0], [2006.0]])),
    st.tuples(st.just(9001), _ROBOT, st.builds(lambda x, y, t: [-1.0, x, y, t],
                                               _POSE, _POSE, _POSE)),
    st.tuples(st.just(9002), _ROBOT, st.sampled_from([[7001.0], [7002.0]])),
    st.tuples(st.just(9003), _ROBOT, st.just([1001.0])),
    st.tuples(st.just(9006), _ROBOT, st.lists(st.floats(-1e6, 1e6), max_size=2)),
    st.tuples(st.just(9007), _ROBOT, st.lists(st.sampled_from([7001.0, 6019.0, 1001.0]),
                                              max_size=3)))
_RP_CALLS = st.one_of(_RP_WELL_FORMED, st.tuples(
    st.one_of(st.sampled_from(sorted(COMMANDS) + [9100, 0, -1]), _I32),
    st.one_of(st.sampled_from([2002, 2006, 2002, 2006, 2003, 0, -1]), _I32),
    _RP_ARGS))


# ----------------------------------------------------------------- ts_req: the validator

def _ts(**fields):
    base = dict(rostime=0, task_id=8001, robot_id=2002, object_id=CHIPSTAR, user_id=USER,
                place_id=0, priority=0, run_timeout=0.0, timeout_subtask_ids=[],
                timeout_seconds=[])
    base.update(fields)
    return base


TS_BAD = [
    (_ts(task_id=7001), "task_id 7001 is not a task id: use 8000..8999"),
    (_ts(task_id=-8001), "task_id -8001 is not a task id"),
    (_ts(task_id=2 ** 31 - 1), "task_id 2147483647 is not a task id"),
    (_ts(robot_id=-1), "robot_id -1 is not a robot id: use 2000..2999 (0 = let the system"),
    (_ts(robot_id=7001), "robot_id 7001 is not a robot id"),
    (_ts(robot_id=99999), "robot_id 99999 is not a robot id"),
    (_ts(object_id=1001), "object_id 1001 is not an object id: use 7000..7999"),
    (_ts(object_id=-7001), "object_id -7001 is not an object id"),
    (_ts(user_id=7001), "user_id 7001 is not a person id: use 1000..1999"),
    (_ts(place_id=42), "place_id 42 is not an entity id: use 1000..9999"),
    (_ts(run_timeout=math.nan), "run_timeout = nan must be 0 (the database's deadline) or > 0"),
    (_ts(run_timeout=math.inf), "run_timeout = inf must be"),
    (_ts(run_timeout=-1.0), "run_timeout = -1.0 must be"),
    (_ts(run_timeout=1e9), "run_timeout = 1000000000.0 must be 0 (the database's deadline) or "
                           "> 0 and <= 86400 s"),
    (_ts(timeout_subtask_ids=[9001, 9002], timeout_seconds=[1.0]),
     "timeout_subtask_ids has 2 entries but timeout_seconds has 1"),
    (_ts(timeout_subtask_ids=[], timeout_seconds=[5.0]),
     "timeout_subtask_ids has 0 entries but timeout_seconds has 1"),
    (_ts(timeout_subtask_ids=[9001], timeout_seconds=[math.nan]),
     "timeout_seconds[0] = nan must be > 0 and <= 86400 s"),
    (_ts(timeout_subtask_ids=[9001, 9002], timeout_seconds=[5.0, -2.0]),
     "timeout_seconds[1] = -2.0 must be > 0"),
    (_ts(timeout_subtask_ids=[9001], timeout_seconds=[0.0]), "timeout_seconds[0] = 0.0 must be"),
    (_ts(timeout_subtask_ids=[9001], timeout_seconds=[1e12]), "timeout_seconds[0] = 1000000000000"),
    (_ts(timeout_subtask_ids=[5], timeout_seconds=[1.0]),
     "timeout_subtask_ids[0] = 5 is not a subtask id (9001..9999)"),
    (_ts(timeout_subtask_ids=[9001, 9001], timeout_seconds=[1.0, 2.0]),
     "timeout_subtask_ids[1] = 9001 is given twice (also at [0])"),
    (_ts(timeout_subtask_ids=[9001] * 100000, timeout_seconds=[1.0] * 100000),
     f"timeout_subtask_ids has 100000 entries; at most {MAX_OVERRIDES}"),
    (_ts(timeout_subtask_ids=[], timeout_seconds=[1.0] * (MAX_OVERRIDES + 1)),
     f"timeout_seconds has {MAX_OVERRIDES + 1} entries"),
]


@pytest.mark.parametrize("req, needle", TS_BAD, ids=[n[:40] for _, n in TS_BAD])
def test_ts_req_validator_names_the_field_and_value(req, needle):
    problem = check_ts_req(req)
    assert problem is not None and needle in problem, problem


@pytest.mark.parametrize("req, needle", [
    (_ts(task_id="8001"), "task_id = '8001' is not an integer id"),
    (_ts(robot_id=2002.0), "robot_id = 2002.0 is not an integer id"),
    (_ts(priority=2 ** 31), "priority = 2147483648 must be an integer in -2147483648.."),
    (_ts(priority=1.5), "priority = 1.5 must be an integer"),
    (_ts(run_timeout="10"), "run_timeout = '10' is not a number of seconds"),
    (_ts(timeout_subtask_ids="9001", timeout_seconds="1"), "timeout_subtask_ids must be a list"),
    (_ts(timeout_subtask_ids=[9001.0], timeout_seconds=[1.0]), "timeout_subtask_ids[0] = 9001.0"),
    (_ts(timeout_subtask_ids=[9001], timeout_seconds=[True]), "timeout_seconds[0] = True"),
])
def test_ts_req_validator_names_wrong_types(req, needle):
    problem = check_ts_req(req)
    assert problem is not None and needle in problem, problem


def test_ts_req_validator_leaves_the_rest_to_the_database_checks():
    for req in (_ts(), _ts(robot_id=0), _ts(task_id=0), _ts(task_id=8999),
                _ts(run_timeout=30.0, timeout_subtask_ids=[9001, 9003], timeout_seconds=[5, 9.5]),
                _ts(priority=-(2 ** 31)), _ts(place_id=5001), _ts(robot_id=2101)):
        assert check_ts_req(req) is None, req
    # the existing checks keep their messages: task_id 0 and unknown ids are the DB's business
    assert check_ts_req({"task_id": 0}) is None


# ----------------------------------------------------------------- hypothesis: ts_req ROS-free

class _Lookup:
    """The seeded DB as prepare() sees it."""

    DEFS = {8001: ("task", "get_object", "9001$oid 9002$oid + 9003$uid +"),
            8002: ("task", "patrol", "9001$rid 9006$oid 9007$oid | +"),
            8005: ("task", "simple_task", "9001$oid +"),
            8006: ("task", "broken", "9001$oid + +"),
            2002: ("robot", "smartpal5_1", ""), 2006: ("robot", "kxp", ""),
            7001: ("object", "chipstar_red", ""), 1001: ("person", "person_1", ""),
            6010: ("furniture", "shelf", ""), 5001: ("space", "room", "")}

    def definition(self, entity_id):
        d = self.DEFS.get(entity_id)
        return None if d is None else {"type": d[0], "name": d[1], "etcdata": d[2]}

    def subtask_names(self):
        return {9001: "move", 9002: "grasp", 9003: "give", 9006: "random_move", 9007: "sensing"}

    def subtask_deadlines(self):
        return {9001: 180.0, 9002: 90.0, 9003: 120.0}


_TS_IDS = _mostly(st.sampled_from([9001, 9002, 9003]),
                  st.one_of(st.sampled_from([9006, 9007, 9004, 5]), _I32), 3)
_TS_SECS = _mostly(st.one_of(st.sampled_from([1.0, 30.0, 86400.0]), st.floats(1.0, 86400)),
                   st.one_of(st.floats(), st.sampled_from([0.0, -1.0, 1e9])), 3)


def _pick(good: list, bad: list) -> st.SearchStrategy:
    """Mostly a good value, sometimes a known bad one, sometimes any int32."""
    return _mostly(st.sampled_from(good), st.one_of(st.sampled_from(bad), _I32), 8)


@st.composite
def _ts_requests(draw):
    n = draw(st.sampled_from([0, 0, 0, 1, 2, 3]))
    ids = draw(st.lists(_TS_IDS, min_size=n, max_size=n))
    secs = draw(_mostly(st.lists(_TS_SECS, min_size=n, max_size=n),
                        st.lists(_TS_SECS, max_size=4), 3))
    if draw(st.integers(0, 30)) == 30:
        ids, secs = [9001] * 100000, [1.0] * 100000
    return dict(
        rostime=0,
        task_id=draw(_pick([8001, 8002, 8005], [8006, 8999, 0, 7001])),
        robot_id=draw(_pick([2002, 2006], [2999, 0, 7001, -1])),
        object_id=draw(_pick([7001], [7999, 0, 1001])),
        user_id=draw(_pick([1001, 0], [1999, 7001])),
        place_id=draw(_pick([0, 5001, 6010], [42])),
        priority=draw(_pick([0, 1, -1], [2 ** 31 - 1])),
        run_timeout=draw(_mostly(st.sampled_from([0.0, 0.0, 30.0]),
                                 st.one_of(st.floats(), st.sampled_from([-1.0, 1e9])), 3)),
        timeout_subtask_ids=ids, timeout_seconds=secs)


def test_hypothesis_ts_req_is_accepted_or_rejected_with_a_message():
    """check_ts_req then prepare (what TaskMaster.request does before it queues): every input
    is either prepared or rejected with a RequestError; nothing else is raised."""
    counts = dict(inputs=0, valid=0, rejected=0, crashes=0, hangs=0)
    failures: list = []
    lookup = _Lookup()

    @settings(max_examples=figures.count(150, 3000), deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(_ts_requests())
    def one(req):
        counts["inputs"] += 1
        try:
            problem = check_ts_req(req)
            if problem is None:
                ts_prepare.prepare(req, lookup)
        except ts_prepare.RequestError as exc:
            problem = str(exc)
        except Exception as exc:  # noqa: BLE001 - the property: nothing else
            counts["crashes"] += 1
            failures.append((req, repr(exc)))
            return
        counts["valid" if problem is None else "rejected"] += 1
        if problem is not None and not problem.strip():
            failures.append((req, "empty message"))

    one()
    figures.record("fuzz", "ts_req requests (ROS-free)", **counts)
    assert counts["valid"] > 0 and counts["rejected"] > 0, counts
    assert failures == [], [(str(r)[:200], e) for r, e in failures[:3]]


@pytest.mark.parametrize("req, needle", TS_BAD[:6] + TS_BAD[-4:],
                         ids=[n[:40] for _, n in TS_BAD[:6] + TS_BAD[-4:]])
def test_task_master_rejects_a_malformed_request_before_anything_else(req, needle):
    """TaskMaster.request on a master that has nothing (no DB, scheduler, journal): a malformed
    request is answered from the check alone, so nothing was asked, queued or journalled."""
    got = TaskMaster.request(SimpleNamespace(), SimpleNamespace(**req))
    assert (got.result, got.run_id) == (0, 0) and needle in got.message, got.message
    assert got.robot_id == (req["robot_id"] if -(2 ** 31) <= req["robot_id"] < 2 ** 31 else 0)


# ----------------------------------------------------------------- over ROS: the real nodes

NODE_NAMES = ("bad_input_db", "bad_input_ts", "bad_input_rp")


@pytest.fixture(scope="module")
def nodes(rospy_node, tmp_path_factory):
    """tms_db_manager, tms_ts_master (robot selection off) and tms_rp (no simulator, services
    under /bad_input_rp), started together; an rp_cmd double serves the scheduler's runs."""
    tmp = tmp_path_factory.mktemp("bad_input")
    db_path = tmp / "db.sqlite"
    procs = []
    rp = RpCmdDouble("/rp_cmd")
    try:
        procs.append(rosrun("tms_db", "tms_db_manager", name="bad_input_db",
                            params={"db_path": db_path}, log=tmp / "db.log"))
        procs.append(rosrun("tms_ts", "tms_ts_master", name="bad_input_ts",
                            params={"artifact_dir": tmp / "artifacts", "robot_selection": False,
                                    "service_wait_timeout": 2.0, "introspection": False},
                            log=tmp / "ts.log"))
        procs.append(rosrun("tms_rp", "tms_rp_node", "rp_cmd:=/bad_input_rp/rp_cmd",
                            "tms_rp/estimate:=/bad_input_rp/estimate",
                            "tms_rp/stop:=/bad_input_rp/stop", name="bad_input_rp",
                            log=tmp / "rp.log"))
        for service in ("/tms_db/journal_read", "/tms_ts_master", "/bad_input_rp/rp_cmd"):
            try:
                rospy_node.wait_for_service(service, timeout=60)
            except rospy_node.ROSException:
                logs = "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-1500:]}"
                                 for p in sorted(tmp.glob("*.log")))
                raise AssertionError(f"{service} not served within 60 s\n{logs}") from None
        status = StatusLog(rospy_node)
        status.wait_connected()
        yield SimpleNamespace(tmp=tmp, db_path=db_path, db_log=tmp / "db.log", rp=rp,
                              status=status)
        status.close()
    finally:
        rp.shutdown()
        stoppers = [threading.Thread(target=stop_process, args=(proc,)) for proc in procs]
        for t in stoppers:  # together: each has its own bound (SIGINT, then SIGKILL)
            t.start()
        for t in stoppers:
            t.join(60)
        for name in NODE_NAMES:  # private params persist on the session's master
            if rospy_node.has_param(f"/{name}"):
                rospy_node.delete_param(f"/{name}")


def file_snapshot(db_path, skip=(6020, 3005)) -> dict[str, list[tuple]]:
    """The DB file's definitions, current and history rows (the marker's rows left out)."""
    conn = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True, timeout=10)
    try:
        out = {}
        for table in ("definitions", "current", "history"):
            rows = conn.execute(f"SELECT * FROM {table} ORDER BY {TABLES[table]}").fetchall()
            cols = [d[0] for d in conn.execute(f"SELECT * FROM {table} LIMIT 0").description]
            i_id, i_sensor = cols.index("id"), cols.index("sensor")
            out[table] = [r for r in rows if (r[i_id], r[i_sensor]) != skip]
        return out
    finally:
        conn.close()


def _call(fn, *args, bound: float = CALL_BOUND, **kw):
    """fn(*args) in a thread, bounded: (True, result or exception) or (False, None) if hung."""
    box: dict = {}

    def run():
        try:
            box["out"] = fn(*args, **kw)
        except Exception as exc:  # noqa: BLE001 - handed to the caller
            box["out"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(bound)
    return ("out" in box), box.get("out")


TOPIC_BAD = [
    ([{"id": 2002, "x": math.nan}], "record 0 (id 2002): field 'x' = nan is not finite"),
    ([{"id": 7001, "state": 2, "place": 2006}, {"id": 2006, "ry": math.inf}],
     "record 1 (id 2006): field 'ry' = inf is not finite"),
    ([{"id": 42}], "record 0 (id 42): field 'id' = 42 out of range"),
    ([{"id": -7001}], "field 'id' = -7001 out of range"),
    ([{"id": 100042, "name": "x"}], "field 'id' = 42 out of range"),
    ([{"id": 2002, "type": "object"}], "field 'type' = 'object' does not fit id 2002"),
    ([{"id": 2002, "sensor": 3999}], "field 'sensor' = 3999 is not a defined sensor"),
    ([{"id": 2002, "name": "n" * 300}], "field 'name' is 300 bytes long; the limit is 256"),
    ([{"id": 2002, "etcdata": "e" * 70000}], "field 'etcdata' is 70000 bytes long"),
    ([{"id": 2002, "note": "a\x00"}], "field 'note' contains a NUL character at position 1"),
    ([{"id": 106098, "name": "box", "etcdata": "kxp;1.0,abc,0"}],
     "pose of 'kxp' is not numbers: '1.0,abc,0'"),
    ([{"id": 2002, "sensor": 3001, "x": 1.0}] * (MAX_BATCH + 1),
     f"a batch of {MAX_BATCH + 1} records; at most {MAX_BATCH}"),
]


def _tmsdb(rec: dict):
    from tms_msg_db.msg import Tmsdb

    return Tmsdb(**rec)


def test_bad_writes_on_the_topic_are_rejected_and_the_db_file_is_unchanged(rospy_node, nodes):
    from tms_msg_db.msg import TmsdbStamped
    from tms_msg_db.srv import TmsdbGetData

    pub = rospy_node.Publisher("tms_db_data", TmsdbStamped, queue_size=100)
    reader = rospy_node.ServiceProxy("/tms_db_reader", TmsdbGetData)
    try:
        wait_for(lambda: pub.get_num_connections() > 0, 10, what="tms_db_data subscriber")
        before = file_snapshot(nodes.db_path)
        for batch, _ in TOPIC_BAD:
            pub.publish(TmsdbStamped(tmsdb=[_tmsdb(r) for r in batch]))
        # one publisher's messages are handled in order: once the marker is in, all were
        pub.publish(TmsdbStamped(tmsdb=[_tmsdb({"id": 6020, "sensor": 3005, "x": 0.25})]))
        wait_for(lambda: [r.x for r in reader(_tmsdb({"id": 6020, "sensor": 3005})).tmsdb]
                 == [0.25], 10, interval=0.05, what="the marker write")
        assert file_snapshot(nodes.db_path) == before
        log = wait_for(lambda: (t := nodes.db_log.read_text(errors="replace")).count(
            "rejected a batch") >= len(TOPIC_BAD) and t, 10, what="every rejection logged")
        for _, needle in TOPIC_BAD:
            assert needle in log, needle
        assert "from /tms_pytest" in log  # the writer is named
        # the node keeps serving, and SQL in a name is only a name
        evil = {"id": 107097, "name": SQL[0], "note": SQL[4], "etcdata": SQL[8]}
        pub.publish(TmsdbStamped(tmsdb=[_tmsdb(evil)]))
        rows = wait_for(lambda: reader(_tmsdb({"id": 107097})).tmsdb, 10, interval=0.05,
                        what="the definition with SQL in it")
        assert (rows[0].name, rows[0].note, rows[0].etcdata) == (SQL[0], SQL[4], SQL[8])
        after = file_snapshot(nodes.db_path)
        assert [r for r in after["definitions"] if r[0] != 7097] == before["definitions"]
        assert after["current"] == before["current"] and after["history"] == before["history"]
    finally:
        pub.unregister()
        reader.close()


def _journal(rospy_node):
    from tms_msg_db.srv import JournalRead

    proxy = rospy_node.ServiceProxy("/tms_db/journal_read", JournalRead)
    resp = proxy(run_id=0, state="", robot_id=0, limit=100000, events=True)
    assert resp.result == 1, resp.message
    return [(r.run_id, r.state) for r in resp.runs], len(resp.events), resp.max_run_id


def test_bad_journal_writes_over_ros_are_rejected_and_store_nothing(rospy_node, nodes):
    from tms_msg_db.msg import JournalEntry
    from tms_msg_db.srv import JournalWrite

    write = rospy_node.ServiceProxy("/tms_db/journal_write", JournalWrite)
    before = _journal(rospy_node)
    for entries, needle in [
            ([JournalEntry(kind="run", run_id=900, stamp=math.nan)], "'stamp' = nan"),
            ([JournalEntry(kind="run", run_id=900, task_id=8001),
              JournalEntry(kind="event", run_id=900, arg=[math.inf])], "entry 1 (run 900)"),
            ([JournalEntry(kind="run", run_id=900, arg=[0.0] * 1000)], "'arg' has 1000 values"),
            ([JournalEntry(kind="run", run_id=900, task_id=-1)], "'task_id' = -1 out of range"),
            ([JournalEntry(kind="run", run_id=900, request=SQL[0])], "not valid JSON"),
            ([JournalEntry(kind="x'; DROP TABLE runs; --", run_id=900)], "'kind' = "),
            ([JournalEntry(kind="run", run_id=0)], "'run_id' = 0 is not a run id")]:
        resp = write(entries=entries)
        assert resp.result == 0 and needle in resp.message and resp.stored == 0, resp.message
    assert _journal(rospy_node) == before


def _ts_call(rospy_node, **fields):
    from tms_msg_ts.srv import ts_req

    proxy = rospy_node.ServiceProxy("/tms_ts_master", ts_req)
    return proxy(**fields)


TS_ROS_BAD = [(req, needle) for req, needle in TS_BAD] + [
    (_ts(task_id=8999), "unknown task 8999"),             # in range: the DB says
    (_ts(robot_id=2999), "unknown robot 2999"),
    (_ts(object_id=7999), "unknown object 7999"),
    (_ts(task_id=0), "task_id is missing (0)"),
    (_ts(object_id=0), "needs object_id"),
    (_ts(robot_id=0), "robot_id is 0 and no robot selection is configured"),
    (_ts(timeout_subtask_ids=[9004], timeout_seconds=[3.0]), "the task has no subtask 9004"),
]


def test_bad_ts_requests_over_ros_are_rejected_and_nothing_is_queued(rospy_node, nodes):
    runs_before = _journal(rospy_node)
    statuses_before = set(nodes.status.status)
    for fields, needle in TS_ROS_BAD:
        done, resp = _call(_ts_call, rospy_node, **fields)
        assert done, f"no answer within {CALL_BOUND} s to {str(fields)[:200]}"
        assert not isinstance(resp, Exception), (str(fields)[:200], resp)
        assert resp.result == 0 and resp.run_id == 0, (str(fields)[:200], resp.message)
        assert needle in resp.message, (needle, resp.message)
        assert not resp.message.startswith("database error"), resp.message
    assert nodes.rp.calls == []
    # a valid request still runs; only it reaches the journal and the status topic
    ok = _ts_call(rospy_node, **_ts(task_id=8005, robot_id=2006))
    assert ok.result == 1, ok.message
    assert nodes.status.final(ok.run_id).state == "succeeded"
    assert set(nodes.status.status) - statuses_before == {ok.run_id}
    journalled = wait_for(lambda: (j := _journal(rospy_node))[2] == ok.run_id and
                          (ok.run_id, "succeeded") in j[0] and j, 10, what="the run journalled")
    assert [r for r in journalled[0] if r[0] != ok.run_id] == runs_before[0]


def test_bad_rp_cmd_to_the_real_node_is_rejected_without_db_or_robot(rospy_node, nodes):
    """The real tms_rp without a simulator, controllers or DB access for these requests: each
    rejection is exactly the validator's message (nothing was looked up or stopped; a stop
    without a controller would have added 'stopping the robot failed')."""
    from tms_msg_rp.srv import rp_cmd

    proxy = rospy_node.ServiceProxy("/bad_input_rp/rp_cmd", rp_cmd)
    for call, needle in RP_BAD:
        done, resp = _call(proxy, *call)
        assert done and not isinstance(resp, Exception), (call[:2], resp)
        assert resp.result == 0 and resp.message == check_rp_cmd(*call, ROBOTS, COMMANDS), \
            (call[:2], resp.message)
        assert needle in resp.message
    sensing = proxy(9007, 2002, [])  # well-formed: planning reads the robot's pose from the DB
    assert sensing.result == 1 and len(sensing.val) == 4, sensing.message


# ----------------------------------------------------------------- hypothesis over ROS

def test_hypothesis_ts_req_over_ros(rospy_node, nodes):
    """Random requests to the real scheduler: each answered (bounded) with result 1 and a run,
    or result 0, run 0 and a message that is not a database fault; the journal then holds
    exactly the accepted runs."""
    counts = dict(inputs=0, valid=0, rejected=0, crashes=0, hangs=0)
    failures: list = []
    accepted: set[int] = set()
    known_runs = {r for r, _ in _journal(rospy_node)[0]}

    @settings(max_examples=figures.count(40, 600), deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(_ts_requests())
    def one(req):
        counts["inputs"] += 1
        done, resp = _call(_ts_call, rospy_node, **req)
        if not done:
            counts["hangs"] += 1
            failures.append((req, "no answer"))
        elif isinstance(resp, Exception):
            counts["crashes"] += 1
            failures.append((req, repr(resp)))
        elif resp.result == 1 and resp.run_id:
            counts["valid"] += 1
            accepted.add(resp.run_id)
        elif resp.result == 0 and resp.run_id == 0 and resp.message.strip() and \
                not resp.message.startswith("database"):
            counts["rejected"] += 1
        else:
            failures.append((req, f"result {resp.result} run {resp.run_id}: {resp.message}"))

    one()
    figures.record("fuzz", "ts_req requests", **counts)
    assert failures == [], [(str(r)[:200], e) for r, e in failures[:3]]
    assert counts["rejected"] > 0, counts

    def journalled():
        runs = {r for r, _ in _journal(rospy_node)[0]} - known_runs
        return (runs,) if runs >= accepted else None

    assert wait_for(journalled, 20, interval=0.1, what="the accepted runs journalled") == \
        (accepted,)  # and not one rejected request


def test_hypothesis_rp_cmd(rospy_node, nodes):
    """Random rp_cmd requests: the handler passes the well-formed ones to planning and answers
    the rest result 0 with the validator's message; those also go to the real node, which
    must answer the same (bounded), and keeps serving."""
    from tms_msg_rp.srv import rp_cmd

    counts = dict(inputs=0, valid=0, rejected=0, crashes=0, hangs=0)
    failures: list = []
    node = _handler()
    proxy = rospy_node.ServiceProxy("/bad_input_rp/rp_cmd", rp_cmd, persistent=True)

    @settings(max_examples=figures.count(60, 1500), deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(_RP_CALLS)
    def one(call):
        counts["inputs"] += 1
        n_core = len(node.core.calls)
        try:
            problem = check_rp_cmd(*call, ROBOTS, COMMANDS)
            resp = node.handle(_rp_req(*call))
        except Exception as exc:  # noqa: BLE001 - the property: never raises
            counts["crashes"] += 1
            failures.append((call, repr(exc)))
            return
        reached = len(node.core.calls) > n_core
        if problem is None:
            counts["valid"] += 1
            if not (reached and resp.result == 1):
                failures.append((call, "well-formed but not passed to planning"))
            return
        counts["rejected"] += 1
        if reached or resp.result != 0 or resp.message != problem:
            failures.append((call, f"handler: {resp.result} {resp.message}"))
        done, real = _call(proxy, *call)
        if not done:
            counts["hangs"] += 1
            failures.append((call, "real node: no answer"))
        elif isinstance(real, Exception):
            counts["crashes"] += 1
            failures.append((call, f"real node: {real!r}"))
        elif real.result != 0 or real.message != problem:
            failures.append((call, f"real node: {real.result} {real.message}"))

    try:
        one()
    finally:
        proxy.close()
    figures.record("fuzz", "rp_cmd requests", **counts)
    assert failures == [], [(str(c)[:200], e) for c, e in failures[:3]]
    assert counts["valid"] > 0 and counts["rejected"] > 0, counts
    assert proxy_alive(rospy_node)


def proxy_alive(rospy_node) -> bool:
    from tms_msg_rp.srv import rp_cmd

    out = rospy_node.ServiceProxy("/bad_input_rp/rp_cmd", rp_cmd)(9001, 2003, [7001])
    return out.result == 0 and "unknown robot id 2003" in out.message
