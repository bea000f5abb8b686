"""tms_ss cores without ROS: subject map, quaternions, batching, the intelligent cabinet."""
from __future__ import annotations

import math
from types import SimpleNamespace as NS

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tms_db.store import Store
from tms_ss.ic import Cabinet, object_records
from tms_ss.vicon import (
    DEFAULT_SUBJECTS,
    SENSOR_IC,
    SENSOR_ODOM,
    SENSOR_VICON,
    Batcher,
    ConfigError,
    compose_planar,
    parse_subjects,
    pose_record,
    quaternion_to_rpy,
)


def test_default_subjects_are_valid():
    assert parse_subjects(DEFAULT_SUBJECTS) == {"smartpal5_1": 2002, "kxp": 2006, "wagon": 6019,
                                                "person_1": 1001}


@pytest.mark.parametrize("value, match", [
    ({}, "non-empty map"),
    ([("kxp", 2006)], "non-empty map"),
    ({"bad name": 2006}, "subject 'bad name' is not a valid ROS name"),
    ({"kxp": "2006"}, "kxp: id '2006' is not an integer"),
    ({"kxp": True}, "kxp: id True is not an integer"),
    ({"cam": 3001}, "cam: id 3001 is not a person"),
    ({"room": 5001}, "room: id 5001 is not"),
    ({"kxp": 20060}, "kxp: id 20060"),
    ({"a": 2006, "b": 2006}, "b: id 2006 already used by a"),
])
def test_bad_subject_maps_are_named(value, match):
    with pytest.raises(ConfigError, match=match):
        parse_subjects(value)


def quat_from_rpy(r, p, y):
    cr, sr = math.cos(r / 2), math.sin(r / 2)
    cp, sp = math.cos(p / 2), math.sin(p / 2)
    cy, sy = math.cos(y / 2), math.sin(y / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def test_quaternion_to_rpy_known_values():
    assert quaternion_to_rpy(0, 0, 0, 1) == (0.0, 0.0, 0.0)
    r, p, y = quaternion_to_rpy(0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4))
    assert (r, p, y) == (pytest.approx(0), pytest.approx(0), pytest.approx(math.pi / 2))
    # not normalised: same orientation
    assert quaternion_to_rpy(0, 0, 2 * math.sin(0.3), 2 * math.cos(0.3))[2] == pytest.approx(0.6)
    with pytest.raises(ValueError, match="no orientation"):
        quaternion_to_rpy(0, 0, 0, 0)


angles = st.floats(-math.pi + 1e-3, math.pi - 1e-3)


@given(angles, st.floats(-1.5, 1.5), angles)
def test_quaternion_round_trip(r, p, y):
    got = quaternion_to_rpy(*quat_from_rpy(r, p, y))
    assert got == (pytest.approx(r, abs=1e-6), pytest.approx(p, abs=1e-6),
                   pytest.approx(y, abs=1e-6))


def test_compose_planar_places_odometry_in_the_room():
    x, y, th = compose_planar((5.5, 1.5, math.pi), (1.0, 0.5, 0.5))
    assert (x, y) == (pytest.approx(4.5), pytest.approx(1.0))
    assert th == pytest.approx(math.pi + 0.5 - 2 * math.pi)


def rec(x=1.0, y=2.0, ry=0.0, place=5001, ident=2002):
    return pose_record(ident, SENSOR_VICON, x, y, 0.0, 0.0, 0.0, ry, place=place)


def test_batcher_policy():
    b = Batcher(period=0.1, max_age=1.0, min_move=0.001)
    assert b.due(0.0)
    b.offer("a", rec())
    b.offer("b", rec(ident=2006))
    assert [r["id"] for r in b.flush(0.0)] == [2002, 2006]  # first records are written
    assert not b.due(0.05)
    assert b.due(0.1)
    b.offer("a", rec(x=1.0005))  # below min_move: not written
    b.offer("b", rec(x=1.01, ident=2006))  # moved
    assert [r["id"] for r in b.flush(0.1)] == [2006]
    b.offer("a", rec(ry=0.01))  # turned
    assert [r["ry"] for r in b.flush(0.2)] == [0.01]
    b.offer("a", rec(ry=0.01, place=6010))  # another field changed
    assert [r["place"] for r in b.flush(0.3)] == [6010]
    assert b.flush(0.4) == []  # nothing new measured: nothing written
    b.offer("a", rec(ry=0.01, place=6010))
    assert b.flush(1.0) == []  # unchanged and written 0.7 s ago
    b.offer("a", rec(ry=0.01, place=6010))
    assert len(b.flush(1.3)) == 1  # unchanged but 1 s old: refreshed
    # b has not been measured since 0.1: not rewritten as if it were seen
    assert all(r["id"] != 2006 for r in b.flush(5.0))


def test_batcher_ignores_non_finite_and_restarts_on_clock_jump():
    b = Batcher()
    assert not b.offer("a", rec(x=float("nan")))
    assert b.flush(0.0) == []
    b.offer("a", rec())
    b.flush(10.0)
    assert not b.due(9.95)  # another topic's slightly older stamp: not a jump
    b.offer("a", rec())
    assert b.flush(9.95) == []
    assert b.due(1.0)  # the clock went back: a new simulation run
    b.offer("a", rec())
    assert len(b.flush(1.0)) == 1  # rewritten although unchanged: the schedule restarted
    with pytest.raises(ConfigError, match="period"):
        Batcher(period=0.0)
    with pytest.raises(ConfigError, match="min_move"):
        Batcher(min_move=-1.0)


def obj(oid, fid, x=4.15, y=1.95, z=0.9, held="", q=(0.0, 0.0, 0.0, 1.0)):
    return NS(id=oid, furniture_id=fid, held_by=held,
              pose=NS(position=NS(x=x, y=y, z=z), orientation=NS(x=q[0], y=q[1], z=q[2], w=q[3])))


def test_ic_says_present_on_furniture_and_absent_elsewhere():
    records, problems = object_records([
        obj(7001, 6010), obj(7002, 0, held="smartpal5_1"), obj(7003, 0, z=0.0),
        obj(7004, 6010, held="kxp"), obj(7006, 6003, x=6.8, y=3.0, z=0.5)])
    assert problems == []
    # held (even above furniture) or on the floor: absent from the cabinet, place 0, state 0
    assert [(r["id"], r["place"], r["state"], r["sensor"]) for r in records] == [
        (7001, 6010, 1, SENSOR_IC), (7002, 0, 0, SENSOR_IC), (7003, 0, 0, SENSOR_IC),
        (7004, 0, 0, SENSOR_IC), (7006, 6003, 1, SENSOR_IC)]
    assert (records[4]["x"], records[4]["y"], records[4]["z"]) == (6.8, 3.0, 0.5)


def test_ic_retracts_an_object_that_left_its_furniture_where_it_last_saw_it():
    cabinet = Cabinet()
    [on_table], _ = cabinet.records([obj(7001, 6003, x=6.7, y=2.56, z=0.57)])
    assert (on_table["place"], on_table["state"]) == (6003, 1)
    # grasped and carried: absent, at the pose where it stood, however the hand moves
    for x in (6.6, 6.0, 5.0):
        [gone], _ = cabinet.records([obj(7001, 0, x=x, y=2.0, z=0.9, held="kxp")])
        assert (gone["place"], gone["state"]) == (0, 0)
        assert (gone["x"], gone["y"], gone["z"]) == (6.7, 2.56, 0.57)
    # back on furniture: present again, where it is now
    [back], _ = cabinet.records([obj(7001, 6010, x=4.2, y=1.9, z=0.8)])
    assert (back["place"], back["state"], back["x"]) == (6010, 1, 4.2)
    # an object first seen off furniture keeps the pose it had then
    [held], _ = cabinet.records([obj(7002, 0, x=1.0, y=1.0, z=1.0, held="person_1")])
    [still], _ = cabinet.records([obj(7002, 0, x=2.0, y=2.0, z=1.0, held="person_1")])
    assert (held["x"], still["x"], still["state"]) == (1.0, 1.0, 0)


def test_the_cabinet_s_rows_never_disagree_with_a_hand_over_in_the_db(tmp_path):
    """The records of a fetch, in the order the DB gets them: no two current rows place the
    chipstar in two places, and the cabinet says absent once it is gone."""
    store = Store(str(tmp_path / "db.sqlite"))
    cabinet = Cabinet()

    def placed():
        return {(r["place"], r["state"]) for r in store.current(7001) if r["state"] != 0}

    store.write(cabinet.records([obj(7001, 6003, x=6.7, y=2.56, z=0.57)])[0])
    assert placed() == {(6003, 1)}
    store.write(cabinet.records([obj(7001, 0, x=6.7, y=2.5, z=0.9, held="kxp")])[0])
    store.write([{"id": 7001, "x": 6.7, "y": 2.4, "z": 0.9, "place": 2006, "state": 2}])
    assert placed() == {(2006, 2)}
    store.write([{"id": 7001, "x": 6.5, "y": 1.4, "z": 1.0, "place": 1001, "state": 1}])
    store.write(cabinet.records([obj(7001, 0, x=6.5, y=1.4, z=1.0, held="person_1")])[0])
    assert placed() == {(1001, 1)}
    [ic] = store.current(7001, sensor=SENSOR_IC)
    assert (ic["state"], ic["place"]) == (0, 0)
    store.close()


def test_ic_reports_unusable_objects_by_id():
    _, problems = object_records([obj(2002, 6010), obj(7001, 5001), obj(7002, 6010, x=math.inf),
                                  obj(7003, 6010, q=(0, 0, 0, 0))])
    assert problems == [
        "object id 2002 is not an object id (7xxx)",
        "object 7001: furniture id 5001 is not a furniture id (6xxx)",
        "object 7002: position (inf, 1.95, 0.9) is not finite",
        "object 7003: quaternion (0, 0, 0, 0) has no orientation"]


def test_records_are_accepted_by_the_database(tmp_path):
    store = Store(str(tmp_path / "db.sqlite"))
    ic, _ = object_records([obj(7001, 6010)])
    batch = [rec(x=5.0, y=1.0, ry=3.0),
             pose_record(2002, SENSOR_ODOM, 5.1, 1.0, 0.0, 0, 0, 3.0),
             pose_record(6019, SENSOR_VICON, 2.0, 2.0, 0.0, 0, 0, 0.0),
             pose_record(1001, SENSOR_VICON, 6.5, 1.0, 1.6, 0, 0, math.pi), *ic]
    assert store.write(batch) == len(batch)
    [robot] = store.current(2002, sensor=SENSOR_VICON)
    assert (robot["x"], robot["type"], robot["name"], robot["place"]) == (
        5.0, "robot", "smartpal5_1", 5001)
    [chip] = store.current(7001, sensor=SENSOR_IC)
    assert (chip["place"], chip["state"], chip["name"]) == (6010, 1, "chipstar_red")
    store.close()
