"""tms_db.journal without ROS: the task-run journal on both engines (SQLite file, PostgreSQL).

Semantics as in tms_msg_db/JournalEntry.msg, JournalRun.msg, JournalWrite.srv, JournalRead.srv.
"""
from __future__ import annotations

import json
import math
import threading

import pytest

from tms_db.journal import ENTRY_FIELDS, RUN_FIELDS, Journal, check_entries
from tms_db.store import DbError, Store

pytest_plugins = ["pgserver"]

T0, T1, T2 = "2015-06-01T10:00:00.000000Z", "2015-06-01T10:00:01.500000Z", "2015-06-01T10:00:09Z"
REQUEST = json.dumps({"task_id": 8001, "robot_id": 2002, "object_id": 7001, "user_id": 1001,
                      "deadlines": {"9001": 60}})


@pytest.fixture
def store(db_location):
    s = Store(db_location, None)  # the journal needs no seed
    yield s
    s.close()


@pytest.fixture
def journal(store):
    return Journal(store)


def run(run_id, **fields):
    return {"kind": "run", "run_id": run_id, **fields}


def event(run_id, **fields):
    return {"kind": "event", "run_id": run_id, **fields}


def snapshot(journal):
    runs, events, top = journal.read(limit=10000, events=True)
    return runs, events, top


# ----------------------------------------------------------------- one run from request to outcome

def test_a_run_from_request_to_outcome(journal):
    assert journal.write([run(1, task_id=8001, task_name="get_object", robot_id=2002,
                              priority=3, state="queued", request=REQUEST, time=T0, stamp=10.0,
                              message="accepted")]) == 1
    journal.write([event(1, state="running", time=T1, stamp=11.5, message="started")])
    journal.write([event(1, label="move", subtask_id=9001, arg=[7001], state="",
                         message="move: succeeded", stamp=20.0),
                   event(1, label="grasp", subtask_id=9002, arg=[7001.0], stamp=25.0,
                         message="grasp: succeeded"),
                   event(1, state="succeeded", time=T2, stamp=30.25, message="task done")])
    runs, events, top = journal.read(run_id=1, events=True)
    assert top == 1
    assert runs == [{
        "run_id": 1, "task_id": 8001, "task_name": "get_object", "robot_id": 2002, "priority": 3,
        "state": "succeeded", "message": "accepted", "request": REQUEST,
        "submitted": T0, "started": T1, "ended": T2,
        "submitted_stamp": 10.0, "started_stamp": 11.5, "ended_stamp": 30.25}]
    assert [e["message"] for e in events] == ["started", "move: succeeded", "grasp: succeeded",
                                              "task done"]
    assert [e["state"] for e in events] == ["running", "", "", "succeeded"]
    move = events[1]
    assert set(move) == set(ENTRY_FIELDS)
    assert (move["kind"], move["run_id"], move["label"], move["subtask_id"]) == (
        "event", 1, "move", 9001)
    assert move["arg"] == [7001.0] and isinstance(move["arg"][0], float)
    assert move["time"].endswith("Z") and move["time"][:4].isdigit()  # filled when stored
    assert events[0]["time"] == T1 and events[3]["stamp"] == 30.25
    assert set(runs[0]) == set(RUN_FIELDS)


def test_run_upsert_keeps_what_is_not_given(journal):
    journal.write([run(5, task_id=8005, task_name="simple_task", robot_id=2006, priority=2,
                       request=REQUEST, message="queued")])
    journal.write([run(5, message="waiting for kxp"),  # 0 / '' fields keep the old values
                   run(5, robot_id=2002, task_name="simple_task_2")])
    [r], _, _ = journal.read(run_id=5)
    assert (r["task_id"], r["task_name"], r["robot_id"], r["priority"], r["request"]) == (
        8005, "simple_task_2", 2002, 2, REQUEST)
    assert r["message"] == "waiting for kxp"
    assert r["state"] == "queued"  # a new run without a state is queued
    assert r["submitted"].endswith("Z") and r["started"] == "" and r["ended"] == ""
    assert (r["submitted_stamp"], r["started_stamp"], r["ended_stamp"]) == (0.0, 0.0, 0.0)


def test_state_times_are_set_by_the_first_transition_only(journal):
    journal.write([run(2, state="queued", time=T0, stamp=1.0)])
    journal.write([run(2, state="running", time=T1, stamp=2.0)])
    journal.write([run(2, state="running", time=T2, stamp=3.0)])  # again: keeps the start
    journal.write([run(2, state="aborted", time=T2, stamp=4.0, message="rp failed")])
    [r], _, _ = journal.read(run_id=2)
    assert (r["submitted"], r["started"], r["ended"]) == (T0, T1, T2)
    assert (r["submitted_stamp"], r["started_stamp"], r["ended_stamp"]) == (1.0, 2.0, 4.0)
    assert (r["state"], r["message"]) == ("aborted", "rp failed")


def test_a_run_created_running_or_cancelled_while_queued(journal):
    journal.write([run(3, state="running", time=T0, stamp=5.0),
                   run(4, state="queued", time=T0), event(4, state="preempted", time=T1)])
    runs, _, _ = journal.read()
    by_id = {r["run_id"]: r for r in runs}
    assert (by_id[3]["submitted"], by_id[3]["started"], by_id[3]["ended"]) == (T0, T0, "")
    assert by_id[3]["started_stamp"] == 5.0
    assert (by_id[4]["state"], by_id[4]["started"], by_id[4]["ended"]) == ("preempted", "", T1)


def test_states_only_move_forward(journal):
    journal.write([run(6, state="running", time=T0), event(6, state="succeeded", time=T1)])
    before = snapshot(journal)
    for entry in (run(6, state="aborted"), event(6, state="preempted", message="late")):
        with pytest.raises(DbError) as err:
            journal.write([entry])
        assert "entry 0 (run 6): field 'state'" in str(err.value)
        assert "has ended 'succeeded' already, it cannot end differently" in str(err.value)
    assert snapshot(journal) == before
    # a state the run has passed (a replay) leaves it where it is; the event is still logged
    journal.write([run(6, state="queued"), event(6, state="running", message="replayed"),
                   run(6, state="succeeded", message="confirmed")])
    [r], events, _ = journal.read(run_id=6, events=True)
    assert (r["state"], r["started"], r["ended"], r["message"]) == (
        "succeeded", T0, T1, "confirmed")
    assert [e["message"] for e in events] == ["", "replayed"]
    journal.write([run(14, state="running"), run(14, state="queued")])
    assert journal.read(run_id=14)[0][0]["state"] == "running"


# ----------------------------------------------------------------- retries and atomicity

def test_a_retried_batch_changes_nothing(journal):
    batch = [run(7, task_id=8001, state="queued", request=REQUEST),
             event(7, state="running", stamp=1.0, message="started"),
             event(7, label="move", subtask_id=9001, arg=[7001], stamp=2.0, message="ok")]
    assert journal.write(batch) == 3
    first = snapshot(journal)
    assert journal.write(batch) == 3  # e.g. after a timeout whose batch was stored
    assert snapshot(journal) == first
    assert len(first[1]) == 2
    journal.write([event(7, state="succeeded", stamp=3.0)])
    ended = snapshot(journal)
    journal.write(batch)  # even a late replay of an earlier batch changes nothing
    assert snapshot(journal) == ended and ended[0][0]["state"] == "succeeded"


def test_events_differing_in_time_or_stamp_are_kept(journal):
    journal.write([run(8)])
    journal.write([event(8, message="retrying", stamp=1.0)])
    journal.write([event(8, message="retrying", stamp=2.0)])
    journal.write([event(8, message="retrying", stamp=2.0, time=T1)])
    journal.write([event(8, message="retrying", stamp=2.0)])  # identical to the second
    _, events, _ = journal.read(run_id=8, events=True)
    assert [(e["stamp"], e["time"] == T1) for e in events] == [(1.0, False), (2.0, False),
                                                                (2.0, True)]


def test_a_bad_entry_rejects_the_whole_batch(journal):
    journal.write([run(9, state="queued")])
    before = snapshot(journal)
    batch = [run(10, state="queued"), event(9, state="running"),
             event(11, message="for a run nobody created")]
    with pytest.raises(DbError) as err:
        journal.write(batch)
    assert str(err.value).startswith("entry 2 (run 11): an event for run 11, which was never "
                                     "created")
    assert snapshot(journal) == before
    with pytest.raises(DbError, match=r"entry 1 \(run 9\): field 'stamp' = nan is not finite"):
        journal.write([run(10), event(9, stamp=math.nan)])
    assert snapshot(journal) == before


def test_an_event_may_follow_its_run_in_the_same_batch(journal):
    journal.write([run(12, state="queued"), event(12, state="running", message="go")])
    [r], events, _ = journal.read(run_id=12, events=True)
    assert r["state"] == "running" and [e["message"] for e in events] == ["go"]


BAD_ENTRIES = [
    ({"kind": "log", "run_id": 1}, "entry 0 (run 1): field 'kind' = 'log' is neither 'run'"),
    ({"run_id": 1}, "field 'kind' = '' is neither"),
    ({"kind": "run", "run_id": 0}, "entry 0 (run 0): field 'run_id' = 0 is not a run id"),
    ({"kind": "run"}, "entry 0: field 'run_id' = 0"),
    ({"kind": "run", "run_id": 2 ** 32}, "is not a run id (1..4294967295)"),
    ({"kind": "run", "run_id": -1}, "is not a run id"),
    ({"kind": "run", "run_id": "5"}, "entry 0: field 'run_id' must be an integer, got '5'"),
    ({"kind": "run", "run_id": True}, "field 'run_id' must be an integer"),
    ({"kind": "run", "run_id": 1, "state": "done"}, "field 'state' = 'done' is not a state"),
    ({"kind": "run", "run_id": 1, "state": "QUEUED"}, "'QUEUED' is not a state"),
    ({"kind": "run", "run_id": 1, "stamp": math.nan}, "field 'stamp' = nan is not finite"),
    ({"kind": "run", "run_id": 1, "stamp": math.inf}, "field 'stamp' = inf is not finite"),
    ({"kind": "run", "run_id": 1, "stamp": -1.0}, "field 'stamp' = -1.0 is negative"),
    ({"kind": "run", "run_id": 1, "stamp": "now"}, "field 'stamp' must be a number"),
    ({"kind": "run", "run_id": 1, "message": "m" * 65537},
     "field 'message' is 65537 bytes long; the limit is 65536"),
    ({"kind": "run", "run_id": 1, "task_name": "n" * 257}, "field 'task_name' is 257 bytes"),
    ({"kind": "event", "run_id": 1, "label": "l" * 300}, "field 'label' is 300 bytes"),
    ({"kind": "run", "run_id": 1, "message": "a\x00b"}, "field 'message' contains a NUL"),
    ({"kind": "run", "run_id": 1, "task_name": "\udcff"}, "not valid Unicode text"),
    ({"kind": "run", "run_id": 1, "request": "{task_id: 8001}"},
     "field 'request' is not valid JSON"),
    ({"kind": "run", "run_id": 1, "request": "[8001]"}, "'request' must be a JSON object"),
    ({"kind": "run", "run_id": 1, "request": '{"x": NaN}'}, "NaN is not a JSON number"),
    ({"kind": "run", "run_id": 1, "request": "r" * 70000}, "field 'request' is 70000 bytes"),
    ({"kind": "run", "run_id": 1, "time": "yesterday"}, "field 'time' = 'yesterday' is not an"),
    ({"kind": "run", "run_id": 1, "time": 5}, "field 'time' must be a string"),
    ({"kind": "run", "run_id": 1, "task_id": 7001}, "field 'task_id' = 7001 out of range"),
    ({"kind": "run", "run_id": 1, "robot_id": 1001}, "'robot_id' = 1001 out of range: 0 or "
                                                    "2000..2999"),
    ({"kind": "event", "run_id": 1, "subtask_id": 8001}, "'subtask_id' = 8001 out of range"),
    ({"kind": "run", "run_id": 1, "priority": 2 ** 31}, "'priority' = 2147483648 is out of"),
    ({"kind": "run", "run_id": 1, "priority": 1.5}, "'priority' must be an integer"),
    ({"kind": "event", "run_id": 1, "arg": "7001"}, "field 'arg' must be a list of numbers"),
    ({"kind": "event", "run_id": 1, "arg": [1.0, math.inf]}, "arg[1] = inf is not finite"),
    ({"kind": "event", "run_id": 1, "arg": [True]}, "arg[0] must be a number"),
    ({"kind": "event", "run_id": 1, "arg": [0.0] * 65}, "'arg' has 65 values; the limit is 64"),
    ({"kind": "run", "run_id": 1, "colour": "red"}, "entry 0 (run 1): unknown field(s) colour"),
    ("run 1", "entry 0: not a journal entry"),
]


@pytest.mark.parametrize("entry, needle", BAD_ENTRIES)
def test_bad_entries_are_rejected_with_index_and_field(journal, entry, needle):
    journal.write([run(1, state="queued", message="before")])
    before = snapshot(journal)
    with pytest.raises(DbError) as err:
        journal.write([entry])
    assert needle in str(err.value)
    assert snapshot(journal) == before
    # the same check runs without a database (the ROS client checks before sending)
    with pytest.raises(DbError) as err:
        check_entries([run(1), entry])
    assert needle.replace("entry 0", "entry 1") in str(err.value)


@pytest.mark.parametrize("entries, needle", [
    ("entries", "expected a list of entries, got str"),
    ({"kind": "run", "run_id": 1}, "expected a list of entries, got dict"),
    (None, "got NoneType"),
    ([{"kind": "run", "run_id": k + 1} for k in range(10001)], "10001 entries in one batch"),
])
def test_bad_batches_are_rejected(journal, entries, needle):
    with pytest.raises(DbError) as err:
        journal.write(entries)
    assert needle in str(err.value)
    assert snapshot(journal) == ([], [], 0)


def test_strings_are_stored_literally(journal):
    evil = "x'); DROP TABLE runs; --"
    request = json.dumps({"note": "'; DELETE FROM run_events; --", "名前": "チップスター"},
                         ensure_ascii=False)
    journal.write([run(13, task_name=evil, message="' OR '1'='1", request=request),
                   event(13, label=evil, message="%s %(x)s ? $1")])
    [r], [e], _ = journal.read(run_id=13, events=True)
    assert (r["task_name"], r["message"], r["request"]) == (evil, "' OR '1'='1", request)
    assert (e["label"], e["message"]) == (evil, "%s %(x)s ? $1")
    assert journal.read(run_id=1) == ([], [], 13)  # the tables are still there


def test_the_largest_ids_and_empty_batches(journal):
    assert journal.write([]) == 0
    top = 2 ** 32 - 1
    journal.write([run(top, task_id=8999, robot_id=2999, priority=-(2 ** 31)),
                   event(top, subtask_id=9999, arg=[-1e308, 1e-308])])
    [r], [e], got_top = journal.read(run_id=top, events=True)
    assert got_top == top and r["priority"] == -(2 ** 31)
    assert e["arg"] == [-1e308, 1e-308]


# ----------------------------------------------------------------- reading

def fill(journal):
    """Runs 1..6: 1 succeeded, 2 aborted, 3 queued (kxp), 4 running, 5 queued, 6 preempted."""
    journal.write([run(1, robot_id=2002, state="running"), event(1, state="succeeded"),
                   run(2, robot_id=2006, state="running"), event(2, state="aborted"),
                   run(3, robot_id=2006, state="queued"),
                   run(4, robot_id=2002, state="running"),
                   run(5, robot_id=2002, state="queued"),
                   run(6, robot_id=2006, state="queued"), event(6, state="preempted")])


def ids(result):
    return [r["run_id"] for r in result[0]]


def test_read_filters_and_order(journal):
    fill(journal)
    assert ids(journal.read()) == [6, 5, 4, 3, 2, 1]  # newest first
    assert ids(journal.read(state="unfinished")) == [3, 4, 5]  # oldest first
    assert ids(journal.read(state="queued")) == [5, 3]
    assert ids(journal.read(state="aborted")) == [2]
    assert ids(journal.read(robot_id=2006)) == [6, 3, 2]
    assert ids(journal.read(robot_id=2006, state="unfinished")) == [3]
    assert ids(journal.read(run_id=4)) == [4]
    assert ids(journal.read(run_id=4, state="queued")) == []  # filters combine
    assert ids(journal.read(run_id=99)) == []
    assert ids(journal.read(limit=2)) == [6, 5]
    assert ids(journal.read(state="unfinished", limit=2)) == [3, 4]
    runs, events, top = journal.read()
    assert events == [] and top == 6
    _, events, _ = journal.read(robot_id=2006, events=True)
    assert [(e["run_id"], e["state"]) for e in events] == [(2, "aborted"), (6, "preempted")]
    assert journal.stats() == {"runs": 6, "unfinished": 3, "max_run_id": 6}


def test_read_limit_defaults_to_100(journal):
    journal.write([run(k, state="queued") for k in range(1, 131)])
    assert ids(journal.read()) == list(range(130, 30, -1))
    assert ids(journal.read(state="unfinished")) == list(range(1, 101))
    assert len(ids(journal.read(limit=130))) == 130
    assert len(ids(journal.read(state="unfinished", limit=1_000_000))) == 130


def test_events_come_in_write_order_across_runs(journal):
    journal.write([run(1), run(2)])
    journal.write([event(2, message="a"), event(1, message="b")])
    journal.write([event(1, message="c"), event(2, message="d")])
    _, events, _ = journal.read(events=True)
    assert [(e["run_id"], e["message"]) for e in events] == [(2, "a"), (1, "b"), (1, "c"),
                                                             (2, "d")]


@pytest.mark.parametrize("kwargs, needle", [
    ({"state": "bogus"}, "state 'bogus' is not '' (any), 'unfinished' or one of queued"),
    ({"state": None}, "state None"),
    ({"limit": 2 ** 32}, "limit 4294967296 must be 0 (= 100) to 4294967295"),
    ({"limit": -1}, "limit -1"),
    ({"run_id": -1}, "run_id -1 must be 0 (any) or 1..4294967295"),
    ({"run_id": "1"}, "run_id '1'"),
    ({"robot_id": 2 ** 40}, "robot_id"),
    ({"events": "yes"}, "events 'yes' must be true or false"),
])
def test_bad_reads_name_what_is_wrong(journal, kwargs, needle):
    with pytest.raises(DbError) as err:
        journal.read(**kwargs)
    assert needle in str(err.value)


# ----------------------------------------------------------------- restarts and sharing

def test_the_journal_survives_a_restart(db_location):
    with Store(db_location, None) as s:
        j = Journal(s)
        fill(j)
        j.write([event(4, label="move", subtask_id=9001, arg=[6010], message="move: running")])
    with Store(db_location, None) as s:  # e.g. tms_db_manager killed and started again
        j = Journal(s)
        runs, _, top = j.read(state="unfinished")
        assert [(r["run_id"], r["state"]) for r in runs] == [(3, "queued"), (4, "running"),
                                                             (5, "queued")]
        assert top == 6
        # what TS does on its restart: runs that were executing end aborted
        j.write([run(4, message="scheduler restarted"),
                 event(4, state="aborted", message="scheduler restarted")])
        assert ids(j.read(state="unfinished")) == [3, 5]  # queued runs keep their order
        [r], events, _ = j.read(run_id=4, events=True)
        assert (r["state"], r["message"]) == ("aborted", "scheduler restarted")
        assert r["ended"] and [e["message"] for e in events][-2:] == ["move: running",
                                                                      "scheduler restarted"]


def test_two_connections_share_the_journal(db_location):
    # two hosts on one PostgreSQL database, or two processes on one SQLite file
    with Store(db_location, None) as a, Store(db_location, None) as b:
        ja, jb = Journal(a), Journal(b)
        ja.write([run(1, state="queued", request=REQUEST)])
        jb.write([event(1, state="running")])
        [r], _, top = ja.read(run_id=1)
        assert (r["state"], r["request"], top) == ("running", REQUEST, 1)


def test_concurrent_writers_lose_nothing(journal):
    errors = []

    def writer(k):
        try:
            base = 1000 * (k + 1)
            for n in range(10):
                journal.write([run(base + n, state="queued"),
                               event(base + n, state="running", message=f"{k}/{n}")])
        except Exception as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert not errors
    runs, events, _ = journal.read(limit=1000, events=True)
    assert len(runs) == 40 and len(events) == 40
    assert all(r["state"] == "running" and r["started"] for r in runs)
