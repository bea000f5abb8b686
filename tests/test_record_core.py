"""ROS-free parts of recording and replay: DB state from writes, comparison, snapshot stamps,
the trip meter, the room description that goes into the bag."""
from __future__ import annotations

import math
import threading

import pytest

from tms_bringup.dbstate import apply_writes, compare, read_state
from tms_db.store import DbError, Store, blank_record
from tms_rp.trip import TripMeter
from tms_sim.describe import describe_scenario
from tms_sim.snapshots import SnapshotQueue


def pose(id_, sensor, x, y, ry=0.0, **kw):
    return blank_record(id=id_, sensor=sensor, x=x, y=y, ry=ry, **kw)


def test_apply_writes_keeps_the_last_write_per_id_and_sensor():
    state, rejected = apply_writes([[pose(2002, 3001, 1.0, 1.0)], [pose(2002, 3001, 2.0, 1.5)],
                                    [pose(2002, 3003, 2.1, 1.4)]])
    assert rejected == 0
    assert (state[(2002, 3001)]["x"], state[(2002, 3001)]["y"]) == (2.0, 1.5)
    assert state[(2002, 3003)]["x"] == 2.1


def test_apply_writes_skips_a_rejected_batch_whole():
    good = [pose(2002, 3001, 1.0, 1.0)]
    bad = [pose(2002, 3001, 9.0, 9.0), pose(2002, 3001, float("nan"), 0.0)]
    state, rejected = apply_writes([good, bad])
    assert rejected == 1
    assert state[(2002, 3001)]["x"] == 1.0


def test_compare_within_and_beyond_tolerance():
    exp, _ = apply_writes([[pose(2002, 3001, 1.0, 1.0, 0.5)]])
    near, _ = apply_writes([[pose(2002, 3001, 1.0005, 1.0, 0.5 + math.radians(0.05))]])
    far, _ = apply_writes([[pose(2002, 3001, 1.003, 1.0, 0.5)]])
    turned, _ = apply_writes([[pose(2002, 3001, 1.0, 1.0, 0.5 + math.radians(0.3))]])
    assert compare(exp, near).ok
    assert compare(exp, near).max_position_error == pytest.approx(0.0005, abs=1e-9)
    out = compare(exp, far)
    assert not out.ok and "position off by 3.00 mm" in out.mismatches[0]
    assert not compare(exp, turned).ok
    assert "missing" in compare(exp, {}).mismatches[0]


def test_compare_angles_wrap_and_exact_fields():
    exp, _ = apply_writes([[pose(7001, 3001, 1.0, 1.0, math.pi - 1e-4, place=2002)]])
    wrapped, _ = apply_writes([[pose(7001, 3001, 1.0, 1.0, -math.pi + 1e-4, place=2002)]])
    moved, _ = apply_writes([[pose(7001, 3001, 1.0, 1.0, math.pi - 1e-4, place=1001)]])
    assert compare(exp, wrapped).ok
    out = compare(exp, moved)
    assert not out.ok and "place 1001, expected 2002" in out.mismatches[0]


def test_read_state_of_a_db_file(tmp_path):
    db = tmp_path / "db.sqlite"
    store = Store(str(db))
    store.write([pose(2006, 3001, 3.0, 2.0)])
    store.close()
    assert read_state(db)[(2006, 3001)]["x"] == 3.0
    with pytest.raises(DbError, match="no such database"):
        read_state(tmp_path / "none.sqlite")


def test_snapshot_queue_one_frame_per_distinct_stamp():
    q = SnapshotQueue()
    assert q.offer(100) and q.offer(200)
    assert not q.offer(100)  # the next subtask started in the same instant: same frame
    assert [q.take(0.1), q.take(0.1), q.take(0.01)] == [100, 200, None]
    assert not q.offer(200)  # taken already


def test_snapshot_queue_take_is_bounded_and_close_wakes_it():
    q = SnapshotQueue()
    got = []
    t = threading.Thread(target=lambda: got.append(q.take(30.0)))
    t.start()
    q.close()
    t.join(5.0)
    assert not t.is_alive() and got == [None]


def test_trip_meter_sums_planar_hops_and_ignores_jumps():
    m = TripMeter(max_hop=0.5)
    for x in (0.0, 0.1, 0.2, 0.3):
        m.add("r", x, 0.0)
    m.add("r", 0.3, 0.4)
    m.add("r", 5.0, 5.0)  # lost and found elsewhere: not driven
    m.add("r", float("nan"), 0.0)
    assert m.reading("r") == pytest.approx(0.7)
    assert m.reading("other") == 0.0


def test_room_description_of_a_scenario():
    d = describe_scenario("kxp_fetch")
    assert d["scenario"] == "kxp_fetch" and d["room"] == {"id": 5001, "size": [8.0, 4.5]}
    assert d["vicon_subjects"] == {"smartpal5_1": 2002, "kxp": 2006, "wagon": 6019,
                                   "person_1": 1001}
    shelf = next(f for f in d["furniture"] if f["name"] == "shelf")
    assert shelf["id"] == 6010 and shelf["static"] and len(shelf["size"]) == 3
    assert {r["name"]: r["id"] for r in d["robots"]} == {"smartpal5_1": 2002, "kxp": 2006}


def test_vicon_until_counts_frames_stamped_before_a_status():
    from tms_bringup.metrics import vicon_until

    tracks = {"a": [(0.01 * k, 0.0, 0.0, 0.0) for k in range(1, 11)], "b": []}
    # a frame stamped at the status's own instant (0.05) is published after that status
    assert vicon_until(tracks, 0.05) == {"a": 4, "b": 0}
    assert vicon_until(tracks, 1.0) == {"a": 10, "b": 0}


@pytest.mark.parametrize("case", ["missing", "empty", "foreign", "active", "truncated", "dir"])
def test_replay_says_what_is_wrong_with_a_bag(tmp_path, case, capsys):
    from bagfixture import write_chatter_bag, write_run_bag

    from tms_bringup.replay import main

    bag = tmp_path / "x.bag"
    if case == "empty":
        bag.write_bytes(b"")
    elif case == "foreign":
        write_chatter_bag(bag)
    elif case == "active":
        bag = tmp_path / "x.bag.active"
        bag.write_bytes(b"#ROSBAG V2.0\n")
    elif case == "truncated":
        write_run_bag(bag)
        data = bag.read_bytes()
        bag.write_bytes(data[: len(data) // 2])
    elif case == "dir":
        bag = tmp_path
    assert main([str(bag)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("replay: ") and str(bag) in err and "Traceback" not in err
    expected = {"missing": "no such file", "empty": "empty file", "foreign": "no ROS-TMS topics",
                "active": "not closed", "truncated": "not a readable ROS 1 bag",
                "dir": "a directory"}[case]
    assert expected in err, err
