"""tms_db.store without ROS: seed contents, reader conventions, write validation, persistence.

Every test taking ``db_location`` or ``store`` runs on both engines: an SQLite file and a fresh
database on a PostgreSQL server the session starts itself (tests/pgserver.py).
"""
from __future__ import annotations

import math
import sqlite3
import threading

import pytest

from tms_db.engine import parse_location, redact
from tms_db.store import (
    DbConnectionError,
    DbError,
    Store,
    approach_poses,
    capabilities_of,
    deadline_of,
    default_db_path,
    default_seed_path,
    parse_angle,
)

pytest_plugins = ["pgserver"]

SPEC_TASKS = {
    8001: ("get_object", "9001$oid 9002$oid + 9003$uid +"),
    8002: ("patrol", "9001$rid 9006$oid 9007$oid | +"),
    8003: ("test_task", "9006$oid 9007$oid |"),
    8004: ("generate_script_test",
           "9001$-1$5.5$2.0$-1.5708 9001$-1$2.0$3.0$1.5708 + 9001$-1$5.5$2.0$-1.5708 +"),
    8005: ("simple_task", "9001$oid +"),
}
SUBTASKS = {9001: "move", 9002: "grasp", 9003: "give", 9004: "open", 9005: "close",
            9006: "random_move", 9007: "sensing"}


@pytest.fixture
def store(db_location):
    s = Store(db_location)
    yield s
    s.close()


def pose(rec):
    return rec["x"], rec["y"], rec["ry"]


# ----------------------------------------------------------------- paths and seed contents

def test_default_paths(monkeypatch, tmp_path):
    monkeypatch.setenv("ROS_HOME", str(tmp_path))
    assert default_db_path() == str(tmp_path / "tms_db.sqlite")
    monkeypatch.delenv("ROS_HOME")
    assert default_db_path().endswith("/.ros/tms_db.sqlite")
    assert default_seed_path().endswith("src/tms_db/config/seed.yaml")


def test_store_creates_dirs_and_uses_wal(tmp_path):
    path = tmp_path / "a" / "b" / "db.sqlite"
    with Store(str(path)) as s:
        assert s.seed_stats["definitions"] > 40
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")} >= {
        "definitions", "current", "history"}
    conn.close()


def test_seed_has_every_spec_task_string_exactly(store):
    for tid, (name, rpn) in SPEC_TASKS.items():
        row = store.definition(tid)
        assert row is not None, tid
        assert (row["type"], row["name"], row["etcdata"]) == ("task", name, rpn)
    assert {r["id"]: r["name"] for r in store.by_type("subtask")} == SUBTASKS


def test_seed_entities_and_types(store):
    expected = {5001: "space", 3001: "sensor", 3002: "sensor", 3003: "sensor", 3005: "sensor",
                1001: "person", 2002: "robot", 2006: "robot", 6003: "furniture",
                6010: "furniture", 6011: "furniture", 7001: "object", 7002: "object",
                7003: "object", 7004: "object", 7006: "object"}
    for eid, etype in expected.items():
        assert store.definition(eid)["type"] == etype, eid
    assert store.definition(2002)["name"] == "smartpal5_1"
    assert store.definition(2006)["name"] == "kxp"
    assert store.definition(1001)["name"] == "person_1"
    assert store.definition(3001)["name"] == "vicon"
    furniture = {r["id"] for r in store.by_type("furniture")}
    assert furniture >= {6001, 6002, 6003, 6004, 6006, 6007, 6008, 6009, 6010, 6011, 6012, 6013,
                         6014, 6015, 6016, 6019, 6020, 6021}
    shelf = store.definition(6010)
    assert pose(shelf) == pytest.approx((4.15, 1.95, math.pi / 2))
    assert pose(store.definition(6004)) == pytest.approx((6.80, 0.20, math.pi))
    assert pose(store.definition(6007)) == pytest.approx((4.00, 2.65, -math.pi / 2))


def test_seed_approach_poses(store):
    shelf = store.definition(6010)["etcdata"]
    assert shelf == "smartpal5_1;4.9,1.65,3.14159;kxp;5.16,1.883,3.14159"
    big = approach_poses(store.definition(6011)["etcdata"])
    assert set(big) == {"smartpal5_1", "kxp"}
    assert big["smartpal5_1"] == pytest.approx((1.90, 3.40, math.pi / 2), abs=1e-4)
    assert big["kxp"] == pytest.approx((2.10, 3.30, math.pi / 2), abs=1e-4)
    small = approach_poses(store.definition(6003)["etcdata"])
    assert set(small) == {"kxp", "smartpal5_1"}
    assert small["kxp"] == pytest.approx((6.70, 1.90, math.pi / 2), abs=1e-4)
    assert small["smartpal5_1"] == pytest.approx((6.50, 2.08, math.pi / 2), abs=1e-4)


def test_seed_objects_placed_on_furniture(store):
    red = store.current(7001)
    assert len(red) == 1
    assert (red[0]["place"], red[0]["state"], red[0]["tag"]) == (6010, 1, "snack;red")
    for oid in (7002, 7003, 7004, 7006):
        cur = store.current(oid)[0]
        assert cur["state"] == 1
        assert store.definition(cur["place"])["type"] == "furniture", oid


def test_seed_aliases_in_note(store):
    assert store.definition(2002)["note"] == "SmartPalV;SmartPal V;SmartPal;スマートパル"
    assert store.definition(2006)["note"] == "KXP;ケーエックスピー"
    assert store.definition(7001)["note"] == "chipstar;chipstar red;チップスター;チップスター赤"
    assert store.definition(1001)["note"] == "me;I;user;私;わたし;僕"
    assert store.definition(6010)["note"] == "shelf;棚"
    assert store.definition(8001)["note"] == "bring;fetch;get;持ってきて;取ってきて;とってきて"
    assert store.definition(8002)["note"] == "patrol;巡回"
    assert store.definition(8005)["note"] == "go to;move to;行って"


# ----------------------------------------------------------------- reader conventions

def test_read_id_plus_100000_is_the_id_table(store):
    rows = store.read({"id": 108001})
    assert len(rows) == 1 and rows[0]["id"] == 8001 and rows[0]["etcdata"] == SPEC_TASKS[8001][1]
    assert store.read({"id": 108999}) == []


def test_read_id_is_current_data_latest_first(store):
    store.write([{"id": 2002, "sensor": 3001, "x": 1.0, "y": 2.0}])
    store.write([{"id": 2002, "sensor": 3003, "x": 1.1, "y": 2.1}])
    rows = store.read({"id": 2002})
    assert [r["sensor"] for r in rows] == [3003, 3001, 0]  # newest write first, seed last
    assert rows[0]["name"] == "smartpal5_1" and rows[0]["type"] == "robot"
    only = store.read({"id": 2002, "sensor": 3001})
    assert [(r["sensor"], r["x"]) for r in only] == [(3001, 1.0)]
    assert store.read({"id": 2002, "sensor": 3002}) == []


def test_read_by_name_matches_aliases_case_insensitively(store):
    for spoken in ("SmartPalV", "smartpal v", "SMARTPAL", "スマートパル", "smartpal5_1"):
        assert [r["id"] for r in store.read({"name": spoken})] == [2002], spoken
    assert [r["id"] for r in store.read({"name": "ChipStar"})] == [7001]
    assert [r["id"] for r in store.read({"name": "チップスター赤"})] == [7001]
    assert [r["id"] for r in store.read({"name": "chipstar red"})] == [7001]
    assert [r["id"] for r in store.read({"name": "持ってきて"})] == [8001]
    assert [r["id"] for r in store.read({"name": "私"})] == [1001]
    assert store.read({"name": "no such thing"}) == []


def test_by_name_merges_current_pose(store):
    store.write([{"id": 2006, "sensor": 3001, "x": 3.0, "y": 1.0, "ry": 0.5}])
    [kxp] = store.by_name("KXP")
    assert pose(kxp) == (3.0, 1.0, 0.5)
    assert kxp["sensor"] == 3001 and kxp["note"] == "KXP;ケーエックスピー"
    [task] = store.by_name("patrol")  # no state: the plain definition
    assert task["etcdata"] == SPEC_TASKS[8002][1] and task["time"] == ""


def test_read_by_type_and_place(store):
    robots = store.read({"type": "robot"})
    assert [r["id"] for r in robots] == [2002, 2006]
    assert [r["id"] for r in store.read({"place": 6010})] == [7001, 7004]
    store.write([{"id": 7001, "state": 2, "place": 2002}])  # grasped by SmartPal
    assert [r["id"] for r in store.read({"place": 6010})] == [7004]
    assert [r["id"] for r in store.read({"place": 2002})] == [7001]


# ----------------------------------------------------------------- an object is in one place

def locating(store, oid):
    """(sensor, place, state) of every current row of ``oid`` that locates it (state != 0)."""
    return sorted((r["sensor"], r["place"], r["state"]) for r in store.current(oid)
                  if r["state"] != 0)


def test_the_latest_write_locating_an_object_wins(store):
    # the seed has the chipstar on the shelf (sensor 0); the cabinet sees it on the small table
    store.write([{"id": 7001, "sensor": 3002, "x": 6.7, "y": 2.56, "z": 0.57, "place": 6003,
                  "state": 1}])
    assert locating(store, 7001) == [(3002, 6003, 1)]
    seed_row = store.current_all()[(7001, 0)]  # (sensor 0 in a read means every sensor)
    assert (seed_row["state"], seed_row["place"], seed_row["x"]) == (0, 0, 4.25)  # pose kept
    # robot planning grasps it: the cabinet's row no longer places it on the table
    store.write([{"id": 7001, "x": 6.7, "y": 2.4, "z": 0.9, "place": 2006, "state": 2}])
    assert locating(store, 7001) == [(0, 2006, 2)]
    assert store.current(7001, sensor=3002)[0]["state"] == 0
    # ... and hands it over; the cabinet retracts its own row too (state 0 locates nothing)
    store.write([{"id": 7001, "x": 6.5, "y": 1.4, "z": 1.0, "place": 1001, "state": 1}])
    store.write([{"id": 7001, "sensor": 3002, "x": 6.7, "y": 2.56, "z": 0.57}])
    assert locating(store, 7001) == [(0, 1001, 1)]
    # the current data is the row that locates it, though the cabinet wrote later
    first = store.current(7001)[0]
    assert (first["sensor"], first["place"], first["state"]) == (0, 1001, 1)
    [merged] = store.by_name("chipstar")
    assert (merged["sensor"], merged["place"], merged["state"]) == (0, 1001, 1)
    assert 7001 in [r["id"] for r in store.by_place(1001)]
    assert 7001 not in [r["id"] for r in store.by_place(6003)] + \
        [r["id"] for r in store.by_place(0)]
    # the person puts it back on the table: the cabinet's sighting outdates planning's row
    store.write([{"id": 7001, "sensor": 3002, "x": 6.7, "y": 2.56, "z": 0.57, "place": 6003,
                  "state": 1}])
    assert locating(store, 7001) == [(3002, 6003, 1)]
    assert [r["id"] for r in store.by_place(6003)][:1] == [7001]
    # the history keeps what each sensor said, in order
    said = [(r["sensor"], r["place"], r["state"]) for r in reversed(store.history(7001))]
    assert said == [(0, 6010, 1), (3002, 6003, 1), (0, 2006, 2), (0, 1001, 1), (3002, 0, 0),
                    (3002, 6003, 1)]


def test_rows_that_agree_are_kept_and_other_entities_are_not_touched(store):
    # two sensors placing the object in the same place agree: both rows stay
    store.write([{"id": 7004, "sensor": 3002, "x": 4.21, "y": 2.1, "place": 6010, "state": 1}])
    assert locating(store, 7004) == [(0, 6010, 1), (3002, 6010, 1)]
    # robots are seen by several sensors at once, each with its own pose: nothing is outdated
    store.write([{"id": 2002, "sensor": 3001, "x": 1.0, "place": 5001, "state": 1}])
    store.write([{"id": 2002, "sensor": 3003, "x": 1.1, "place": 5002, "state": 1}])
    assert {r["sensor"]: r["state"] for r in store.current(2002)} == {3001: 1, 3003: 1, 0: 0}


def test_reset_state_replaces_the_current_rows_of_the_entities_given(store):
    from tms_db.journal import Journal

    journal = Journal(store)
    journal.write([{"kind": "run", "run_id": 1, "task_id": 8001, "state": "queued"}])
    store.write([{"id": 7001, "place": 1001, "state": 1},
                 {"id": 2006, "sensor": 3001, "x": 6.0, "y": 1.5, "place": 5001, "state": 1},
                 {"id": 2006, "sensor": 3003, "x": 6.1, "y": 1.5, "place": 5001, "state": 1},
                 {"id": 2002, "sensor": 3001, "x": 3.0, "y": 3.0, "place": 5001, "state": 1}])
    before = len(store.history(7001))
    got = store.reset_state(
        [2002, 2006, 7001],
        [{"id": 2006, "sensor": 3001, "x": 4.7, "y": 0.8, "place": 5001, "state": 1},
         {"id": 7001, "sensor": 3002, "x": 6.7, "y": 2.56, "z": 0.57, "place": 6003,
          "state": 1}],
        source="/tms_sim_bridge", reason="scenario default started")
    # 7001: seed + planning's row; 2006: seed, VICON, odometry; 2002: seed, VICON
    assert got == {"removed": 2 + 3 + 2 - 1, "stored": 2, "epoch": 1}
    assert [(r["sensor"], r["place"], r["state"]) for r in store.current(7001)] == [
        (3002, 6003, 1)]
    assert [(r["sensor"], r["x"]) for r in store.current(2006)] == [(3001, 4.7)]
    assert store.current(2002) == []  # not in this room: no current row
    assert store.current(1001)  # not given: untouched
    assert store.definition(2002)["name"] == "smartpal5_1"  # the ID table is kept
    assert len(store.history(7001)) == before + 1  # the history is kept, the reset added to it
    runs, _, top = journal.read()
    assert [r["run_id"] for r in runs] == [1] and top == 1  # the journal is kept
    last = store.last_reset()
    assert (last["epoch"], last["source"], last["reason"], last["entities"]) == (
        1, "/tms_sim_bridge", "scenario default started", 3)
    assert store.reset_state([], [])["epoch"] == 2


@pytest.mark.parametrize("ids, records, needle", [
    ([42], [], "ids[0] = 42 is not an entity id"),
    ([True], [], "ids[0] = True"),
    ("7001", [], "ids must be a list"),
    ([], [{"id": 107001, "name": "x"}], "a reset stores data"),
    ([], [{"id": 7001, "sensor": 3999}], "'sensor' = 3999 is not a defined sensor"),
    ([7001], [{"id": 7001, "x": math.nan}], "reset record 1 (id 7001): field 'x' = nan"),
    ([], [{"id": 7001, "colour": "red"}], "unknown field(s) colour"),
])
def test_a_bad_reset_is_rejected_and_changes_nothing(store, ids, records, needle):
    store.write([{"id": 7001, "place": 1001, "state": 1}])
    before = store.current_all()
    with pytest.raises(DbError) as err:
        store.reset_state(ids, [{"id": 2006, "sensor": 3001, "x": 1.0}, *records])
    assert needle in str(err.value)
    assert store.current_all() == before and store.last_reset() is None


@pytest.mark.parametrize("query, needle", [
    ({}, "empty query"),
    ({"id": 42}, "42 out of range"),
    ({"id": -5}, "-5 out of range"),
    ({"id": 100000}, "100000 out of range"),
    ({"id": 100500}, "100500 out of range"),
    ({"id": 12345}, "12345 out of range"),
    ({"type": "spaceship"}, "unknown type 'spaceship'"),
    ({"id": 2002, "sensor": 17}, "sensor 17"),
    ({"colour": "red"}, "colour"),
    ({"id": "2002"}, "'id' must be an integer"),
])
def test_bad_queries_name_what_is_wrong(store, query, needle):
    with pytest.raises(DbError) as err:
        store.read(query)
    assert needle in str(err.value)


# ----------------------------------------------------------------- writing

def test_write_data_updates_current_and_history(store):
    assert store.write([{"id": 6019, "sensor": 3001, "x": 2.5, "y": 2.0}]) == 1
    assert store.write([{"id": 6019, "sensor": 3001, "x": 2.6, "y": 2.0,
                         "time": "2015-06-01T10:00:00Z"}]) == 1
    cur = store.current(6019, 3001)
    assert len(cur) == 1 and cur[0]["x"] == 2.6 and cur[0]["time"] == "2015-06-01T10:00:00Z"
    hist = store.history(6019, 3001)
    assert [h["x"] for h in hist] == [2.6, 2.5]
    assert hist[1]["time"].endswith("Z") and hist[1]["time"][:4].isdigit()
    assert all(h["sensor"] == 3001 for h in hist)
    all_sensors = store.history(6019)
    assert [h["sensor"] for h in all_sensors] == [3001, 3001, 0]  # the seed is history too
    assert len(store.history(6019, limit=1)) == 1


def test_definition_write_adds_a_task(store):
    rpn = "9001$oid 9002$oid + 9003$uid +"
    store.write([{"id": 108006, "name": "bring_tea", "etcdata": rpn, "note": "tea;お茶持ってきて"}])
    row = store.definition(8006)
    assert (row["type"], row["name"], row["etcdata"]) == ("task", "bring_tea", rpn)
    assert [r["id"] for r in store.by_name("お茶持ってきて")] == [8006]
    assert store.current(8006) == []  # a definition is not data


@pytest.mark.parametrize("record, needle", [
    ({"id": 2002, "x": float("nan")}, "'x' = nan is not finite"),
    ({"id": 2002, "ry": float("inf")}, "'ry' = inf is not finite"),
    ({"id": 2002, "weight": -float("inf")}, "'weight' = -inf"),
    ({"id": 999}, "'id' = 999 out of range"),
    ({"id": 10000}, "'id' = 10000 out of range"),
    ({"id": 0}, "'id' = 0 out of range"),
    ({"id": 2002, "type": "object"}, "'type' = 'object' does not fit id 2002"),
    ({"id": 107009, "type": "robot", "name": "cup"}, "'type' = 'robot' does not fit id 7009"),
    ({"id": 2002, "sensor": 3004}, "'sensor' = 3004 is not a defined sensor"),
    ({"id": 2002, "sensor": 2006}, "'sensor' = 2006"),
    ({"id": 2002, "state": 1.5}, "'state' must be an integer"),
    ({"id": 2002, "place": "6010"}, "'place' must be an integer"),
    ({"id": 2002, "name": 7}, "'name' must be a string"),
    ({"id": 2002, "etcdata": None}, "'etcdata' must be a string"),
    ({"id": 2002, "x": "1.0"}, "'x' must be a number"),
    ({"id": 2002, "speed": 1.0}, "unknown field(s) speed"),
    ({"id": 108007, "etcdata": "9001$oid +"}, "definition needs a name"),
])
def test_bad_writes_are_rejected_with_a_clear_message(store, record, needle):
    before = store.history(2002)
    with pytest.raises(DbError) as err:
        store.write([record])
    assert needle in str(err.value)
    assert "record 0" in str(err.value)
    assert store.history(2002) == before


def test_mixed_batch_is_all_or_nothing(store):
    before_7001 = store.current(7001)
    good = {"id": 7001, "state": 2, "place": 2002}
    new_def = {"id": 107010, "name": "cup"}
    bad = {"id": 2002, "x": float("nan")}
    with pytest.raises(DbError) as err:
        store.write([good, new_def, bad])
    assert "record 2 (id 2002)" in str(err.value)
    assert store.current(7001) == before_7001
    assert store.definition(7010) is None
    assert len(store.history(7001)) == 1
    assert store.write([good, new_def]) == 2
    assert store.current(7001)[0]["place"] == 2002
    assert store.definition(7010)["type"] == "object"


def test_sensor_defined_in_same_batch_is_accepted(store):
    assert store.write([{"id": 103010, "name": "kinect"}, {"id": 2002, "sensor": 3010}]) == 2
    assert store.current(2002, 3010)[0]["sensor"] == 3010


def test_sql_injection_looking_names_are_stored_literally(store):
    evil = "x'); DROP TABLE definitions; --"
    store.write([{"id": 107011, "name": evil, "note": "' OR '1'='1"}])
    assert store.definition(7011)["name"] == evil
    assert [r["id"] for r in store.by_name(evil)] == [7011]
    assert [r["id"] for r in store.by_name("' OR '1'='1")] == [7011]
    assert store.definition(8001) is not None  # the table is still there
    assert store.by_name("%") == [] and store.by_name("*") == []


# ----------------------------------------------------------------- persistence and seed sync

SMALL_SEED = """
sensor:
  - {id: 3001, name: vicon}
robot:
  - {id: 2002, name: smartpal5_1, x: 5.5, y: 1.5, ry: pi}
task:
  - {id: 8005, name: simple_task, etcdata: "9001$oid +"}
"""


def test_restart_keeps_current_state_and_picks_up_new_seed_rows(tmp_path, db_location):
    db, seed = db_location, tmp_path / "seed.yaml"
    seed.write_text(SMALL_SEED, encoding="utf-8")
    with Store(db, str(seed)) as s:
        assert s.seed_stats == {"definitions": 3, "current": 1}
        s.write([{"id": 2002, "sensor": 3001, "x": 1.0, "y": 1.0}])
        s.write([{"id": 2002, "x": 2.0, "y": 2.0}])  # sensor 0 overwrites the seeded state
        s.write([{"id": 108009, "name": "user_task", "etcdata": "9006$oid +"}])
    seed.write_text(SMALL_SEED + '  - {id: 8010, name: new_task, etcdata: "9007$oid +"}\n'
                    "object:\n  - {id: 7001, name: chipstar_red, place: 6010, state: 1}\n",
                    encoding="utf-8")
    with Store(db, str(seed)) as s:
        assert s.seed_stats == {"definitions": 5, "current": 1}  # only 7001 is new
        assert [(r["sensor"], r["x"]) for r in s.current(2002)] == [(0, 2.0), (3001, 1.0)]
        assert s.definition(8010)["etcdata"] == "9007$oid +"
        assert s.definition(8009)["name"] == "user_task"  # a DB-written definition is kept
        assert s.current(7001)[0]["place"] == 6010
        assert len(s.history(2002)) == 3


def test_seed_wins_for_the_ids_it_lists(tmp_path, db_location):
    db, seed = db_location, tmp_path / "seed.yaml"
    seed.write_text(SMALL_SEED, encoding="utf-8")
    with Store(db, str(seed)) as s:
        s.write([{"id": 108005, "name": "renamed"}])
        assert s.definition(8005)["name"] == "renamed"
    with Store(db, str(seed)) as s:
        assert s.definition(8005)["name"] == "simple_task"


@pytest.mark.parametrize("text, needle", [
    ("robot:\n  - {id: 7001, name: x}\n", "7001 is a object id but sits in section 'robot'"),
    ("robots:\n  - {id: 2001, name: x}\n", "unknown section 'robots'"),
    ("robot:\n  - {name: x}\n", "row without 'id'"),
    ("robot:\n  - {id: 2001}\n", "needs a non-empty 'name'"),
    ("robot:\n  - {id: 2001, name: x, colour: red}\n", "unknown key(s) colour"),
    ("robot:\n  - {id: 2001, name: x, ry: half}\n", "field 'ry'"),
    ("robot:\n  - {id: 2001, name: x, x: .nan}\n", "'x' = nan is not finite"),
    ("robot:\n  - {id: 2001, name: a}\n  - {id: 2001, name: b}\n", "2001 is defined twice"),
    ("furniture:\n  - {id: 6001, name: a, approach: {kxp: [1, 2]}}\n", "must be [x, y, yaw]"),
    ("robot:\n  - {id: 2001, name: a, sensor: 3001, x: 1}\n", "'sensor' = 3001"),
    ("robot: [\n", "not valid YAML"),
])
def test_bad_seed_files_are_reported(tmp_path, db_location, text, needle):
    seed = tmp_path / "seed.yaml"
    seed.write_text(text, encoding="utf-8")
    with pytest.raises(DbError) as err:
        Store(db_location, str(seed))
    assert needle in str(err.value)
    assert str(seed) in str(err.value)


def test_missing_seed_file_and_no_seed(tmp_path, db_location):
    with pytest.raises(DbError, match="not found"):
        Store(db_location, str(tmp_path / "nope.yaml"))
    with Store(db_location, None) as s:
        assert s.seed_stats == {"definitions": 0, "current": 0}
        assert s.definition(8001) is None


def test_closed_store_raises(db_location):
    s = Store(db_location)
    s.close()
    with pytest.raises(DbError, match="closed"):
        s.definition(8001)


# ----------------------------------------------------------------- helpers

def test_approach_poses_parser():
    assert approach_poses("smartpal5_1;4.9,1.65,3.14159;kxp;5.16,1.883,3.14159") == {
        "smartpal5_1": (4.9, 1.65, 3.14159), "kxp": (5.16, 1.883, 3.14159)}
    assert approach_poses("") == {}
    assert approach_poses("kxp;1,2,3;") == {"kxp": (1.0, 2.0, 3.0)}
    for bad, needle in [("kxp", "pairs"), ("kxp;1,2", "3 finite"), ("kxp;a,b,c", "not numbers"),
                        ("kxp;1,2,nan", "3 finite"), (";1,2,3", "empty robot name")]:
        with pytest.raises(DbError) as err:
            approach_poses(bad)
        assert needle in str(err.value), bad


def test_parse_angle():
    assert parse_angle("pi") == math.pi
    assert parse_angle("-pi/2") == -math.pi / 2
    assert parse_angle("3*pi/4") == pytest.approx(3 * math.pi / 4)
    assert parse_angle(1) == 1.0 and parse_angle("0.5") == 0.5
    for bad in ("pie", "pi/0", True, None):
        with pytest.raises(ValueError):
            parse_angle(bad)


# ----------------------------------------------------------------- capabilities and deadlines

SPEC_CAPABILITIES = "capabilities;9001,9002,9003,9006,9007"
SPEC_DEADLINES = {9001: 180.0, 9002: 90.0, 9003: 120.0, 9004: 60.0, 9005: 60.0, 9006: 90.0,
                  9007: 15.0}


def test_seed_robot_capabilities_and_subtask_deadlines(store):
    for rid in (2002, 2006):
        row = store.definition(rid)
        assert row["etcdata"] == SPEC_CAPABILITIES, rid
        assert capabilities_of(row["etcdata"]) == {9001, 9002, 9003, 9006, 9007}
        assert not capabilities_of(row["etcdata"]) & {9004, 9005}  # neither opens nor closes
    for sid, seconds in SPEC_DEADLINES.items():
        row = store.definition(sid)
        assert row["etcdata"] == f"deadline;{int(seconds)}", sid
        assert deadline_of(row["etcdata"]) == seconds
    # the robots' current rows (seeded poses) carry the same etcdata
    assert store.current(2002)[0]["etcdata"] == SPEC_CAPABILITIES


def test_capabilities_and_deadline_parsers():
    assert capabilities_of("") is None and capabilities_of("kxp;1,2,3") is None
    assert capabilities_of("capabilities;") == frozenset()
    assert capabilities_of("capabilities;9001, 9007;") == {9001, 9007}
    assert capabilities_of("kxp;1,2,3;capabilities;9002") == {9002}
    assert deadline_of("") is None and deadline_of("size;8.0,4.5") is None
    assert deadline_of("deadline;15") == 15.0 and deadline_of("deadline;0.5") == 0.5
    for bad, needle in [
        ("capabilities", "key;value pairs"),
        ("capabilities;9001,x", "capability 1 = 'x' is not a subtask id"),
        ("capabilities;9001,,9002", "capability 1 = ''"),
        ("capabilities;8001", "capability 0 = 8001 is not a subtask id (9001..9999)"),
        ("capabilities;-9001", "'-9001' is not a subtask id"),
        ("capabilities;9001;capabilities;9002", "given twice"),
    ]:
        with pytest.raises(DbError) as err:
            capabilities_of(bad)
        assert needle in str(err.value), bad
    for bad in ("deadline;0", "deadline;-5", "deadline;nan", "deadline;inf", "deadline;soon",
                "deadline;"):
        with pytest.raises(DbError, match="must be a finite number of seconds > 0"):
            deadline_of(bad)
    with pytest.raises(DbError, match="etcdata must be a string"):
        capabilities_of(None)


def test_approach_poses_skip_reserved_keys():
    assert approach_poses("capabilities;9001,9002") == {}
    assert approach_poses("size;8.0,4.5") == {}
    assert approach_poses("kxp;1,2,3;capabilities;9001") == {"kxp": (1.0, 2.0, 3.0)}


@pytest.mark.parametrize("record, needle", [
    ({"id": 102002, "name": "smartpal5_1", "etcdata": "capabilities;9001,oops"},
     "record 0 (id 102002): field 'etcdata': etcdata 'capabilities;9001,oops': capability 1"),
    ({"id": 102006, "name": "kxp", "etcdata": "capabilities;1234"}, "(9001..9999)"),
    ({"id": 102006, "name": "kxp", "etcdata": "capabilities"}, "key;value pairs"),
    ({"id": 109001, "name": "move", "etcdata": "deadline;-1"}, "must be a finite number"),
    ({"id": 109001, "name": "move", "etcdata": "deadline;forever"}, "'forever'"),
])
def test_bad_capabilities_or_deadline_in_a_definition_write(store, record, needle):
    before = store.definition(record["id"] - 100000)
    with pytest.raises(DbError) as err:
        store.write([record])
    assert needle in str(err.value)
    assert store.definition(record["id"] - 100000) == before


def test_definition_writes_change_capabilities_and_deadlines(store):
    store.write([{"id": 102006, "name": "kxp", "etcdata": "capabilities;9001,9004,9005"},
                 {"id": 109007, "name": "sensing", "etcdata": "deadline;2.5"},
                 {"id": 102010, "name": "newbot"}])  # declares no capabilities: allowed
    assert capabilities_of(store.definition(2006)["etcdata"]) == {9001, 9004, 9005}
    assert deadline_of(store.definition(9007)["etcdata"]) == 2.5
    assert capabilities_of(store.definition(2010)["etcdata"]) is None


@pytest.mark.parametrize("text, needle", [
    ("robot:\n  - {id: 2001, name: r, capabilities: [9001, 8001]}\n", "8001 is not a subtask"),
    ("robot:\n  - {id: 2001, name: r, capabilities: 9001}\n", "must be a list of subtask ids"),
    ("robot:\n  - {id: 2001, name: r, capabilities: ['9001']}\n", "capabilities[0] must be"),
    ("robot:\n  - {id: 2001, name: r, capabilities: [9001], etcdata: x}\n",
     "give either 'capabilities' or 'etcdata'"),
    ("robot:\n  - {id: 2001, name: r, etcdata: 'capabilities;x'}\n", "field 'etcdata'"),
    ("robot:\n  - {id: 2001, name: r, deadline: 5}\n", "'deadline' is for subtask rows"),
    ("subtask:\n  - {id: 9001, name: move, capabilities: [9001]}\n", "for robot rows"),
    ("subtask:\n  - {id: 9001, name: move, deadline: 0}\n", "finite number of seconds > 0"),
    ("subtask:\n  - {id: 9001, name: move, deadline: .inf}\n", "'deadline'"),
    ("subtask:\n  - {id: 9001, name: move, deadline: soon}\n", "number of seconds"),
    ("subtask:\n  - {id: 9001, name: move, etcdata: 'deadline;-3'}\n", "field 'etcdata'"),
])
def test_bad_capabilities_and_deadlines_in_the_seed(tmp_path, text, needle):
    seed = tmp_path / "seed.yaml"
    seed.write_text(text, encoding="utf-8")
    with pytest.raises(DbError) as err:
        Store(":memory:", str(seed))
    assert needle in str(err.value) and str(seed) in str(err.value)


def test_seed_capabilities_combine_with_approach_poses(tmp_path):
    seed = tmp_path / "seed.yaml"
    seed.write_text("robot:\n  - {id: 2001, name: r, capabilities: [9007, 9001, 9001],"
                    " approach: {kxp: [1, 2, pi]}}\n"
                    "subtask:\n  - {id: 9001, name: move, deadline: 2.5}\n", encoding="utf-8")
    with Store(":memory:", str(seed)) as s:
        etc = s.definition(2001)["etcdata"]
        assert etc == "kxp;1.0,2.0,3.14159;capabilities;9001,9007"
        assert capabilities_of(etc) == {9001, 9007}
        assert approach_poses(etc) == {"kxp": (1.0, 2.0, 3.14159)}
        assert s.definition(9001)["etcdata"] == "deadline;2.5"


# ----------------------------------------------------------------- limits of stored values

@pytest.mark.parametrize("record, needle", [
    ({"id": 2002, "note": "a\x00b"}, "field 'note' contains a NUL character at position 1"),
    ({"id": 2002, "tag": "\ud800"}, "field 'tag' is not valid Unicode text"),
    ({"id": 2002, "etcdata": "x" * 65537}, "field 'etcdata' is 65537 bytes long; the limit is"),
    ({"id": 2002, "name": "あ" * 21846}, "field 'name' is 65538 bytes long"),
    ({"id": 2002, "place": 2 ** 31}, "field 'place' = 2147483648 is out of the int32 range"),
    ({"id": 2002, "state": -(2 ** 31) - 1}, "field 'state' = -2147483649 is out of the int32"),
    ({"id": 2002, "x": 10 ** 400}, "field 'x' = 1000"),
    ({"id": 2 ** 70}, "out of the int32 range"),
])
def test_values_no_engine_can_store_are_rejected(store, record, needle):
    before = store.history(2002)
    with pytest.raises(DbError) as err:
        store.write([record])
    assert needle in str(err.value) and "record 0" in str(err.value)
    assert store.history(2002) == before


def test_values_round_trip_exactly(store):
    x, note = 0.1 + 0.2, "x" * 65536
    store.write([{"id": 6019, "sensor": 3001, "x": x, "y": -0.0, "ry": math.pi, "state": -7,
                  "place": 2 ** 31 - 1, "note": note, "tag": "タグ;'\";--"}])
    [row] = store.current(6019, 3001)
    assert (row["x"], row["ry"], row["state"], row["place"]) == (x, math.pi, -7, 2 ** 31 - 1)
    assert row["note"] == note and row["tag"] == "タグ;'\";--"
    assert isinstance(row["x"], float) and isinstance(row["state"], int)


def test_history_limit_is_bounded(store):
    with pytest.raises(DbError, match="above the maximum"):
        store.history(2002, limit=10 ** 9)


# ----------------------------------------------------------------- engines and sharing

def test_database_locations():
    assert parse_location("/tmp/x.sqlite") == ("sqlite", "/tmp/x.sqlite")
    assert parse_location("rel/x.sqlite") == ("sqlite", "rel/x.sqlite")
    assert parse_location(":memory:") == ("sqlite", ":memory:")
    assert parse_location("sqlite:///tmp/x.sqlite") == ("sqlite", "/tmp/x.sqlite")
    url = "postgresql://tms@db.example:5433/tms?sslmode=require"
    assert parse_location(url) == ("postgresql", url)
    assert parse_location("postgres://h/db")[0] == "postgresql"
    for bad, needle in [("", "empty"), ("   ", "empty"), (None, "must be a path or URL"),
                        ("sqlite://host/x", "sqlite:///absolute"), ("sqlite://rel", "three"),
                        ("mysql://u:pw@h/db", "unknown scheme 'mysql'")]:
        with pytest.raises(DbError) as err:
            parse_location(bad)
        assert needle in str(err.value), bad
        assert "pw" not in str(err.value)
    assert redact("postgresql://tms:s3cret@h:5432/db") == "postgresql://tms:***@h:5432/db"
    assert redact("postgresql://h/db?password=s3cret&sslmode=require") == (
        "postgresql://h/db?password=***&sslmode=require")
    assert redact("postgresql://tms@h/db") == "postgresql://tms@h/db"


def test_sqlite_url_is_the_same_file_as_the_path(tmp_path):
    path = tmp_path / "shared.sqlite"
    with Store(str(path)) as s:
        s.write([{"id": 6019, "sensor": 3001, "x": 1.25}])
    with Store(f"sqlite://{path}", None) as s:
        assert (s.engine_name, s.path) == ("sqlite", str(path))
        assert s.current(6019, 3001)[0]["x"] == 1.25


def test_postgres_connection_refused_names_the_url_without_password():
    from rosutil import free_port

    url = f"postgresql://tms:s3cret@127.0.0.1:{free_port()}/tms"
    with pytest.raises(DbConnectionError) as err:
        Store(url)
    text = str(err.value)
    assert text.startswith("cannot connect to PostgreSQL database postgresql://tms:***@127.0.0.1")
    assert "s3cret" not in text and "refused" in text


def test_postgres_missing_database_is_a_clear_error(pg_server):
    url = pg_server.url("no_such_db")
    with pytest.raises(DbConnectionError) as err:
        Store(url)
    assert url in str(err.value) and 'database "no_such_db" does not exist' in str(err.value)


def test_postgres_store_reconnects_after_the_server_drops_it(pg_server):
    db_location = pg_server.create_schema()
    with Store(db_location) as s:
        with s.lock:
            pid = s.engine.execute("SELECT pg_backend_pid() AS pid").fetchone()["pid"]
        pg_server.execute("postgres", f"SELECT pg_terminate_backend({int(pid)})")
        with pytest.raises(DbConnectionError) as err:
            s.definition(8001)
        assert "lost the connection to PostgreSQL database" in str(err.value)
        assert db_location in str(err.value)
        assert s.definition(8001)["name"] == "get_object"  # the next call reconnects
        s.write([{"id": 6019, "x": 0.5}])
        assert s.current(6019)[0]["x"] == 0.5
    pg_server.drop_schema(db_location)


def test_two_connections_share_one_database(db_location):
    # two hosts on one PostgreSQL database, or two processes on one SQLite file
    with Store(db_location) as a, Store(db_location) as b:
        assert b.seed_stats["current"] == 0  # a seeded it already
        a.write([{"id": 6019, "sensor": 3001, "x": 2.5}])
        assert b.current(6019, 3001)[0]["x"] == 2.5
        b.write([{"id": 108006, "name": "from_b", "etcdata": "9001$oid +"}])
        assert a.definition(8006)["name"] == "from_b"


def test_threads_share_one_store(store):
    errors = []

    def writer(k):
        try:
            for n in range(20):
                store.write([{"id": 6019, "sensor": 3001, "x": float(k * 100 + n)}])
                store.current(7001)
        except Exception as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert not errors
    assert len(store.history(6019, 3001)) == 80
