"""The simulated room's state as DB records (tms_sim.db_state), without ROS: what the bridge
stores with tms_db/reset_state at its start, and the DB that results from a stale one."""
from __future__ import annotations

import math

import pytest

from tms_db.store import Store
from tms_sim.db_state import world_records
from tms_sim.spec import load_scenario
from tms_sim.world import SimWorld


@pytest.fixture(scope="module")
def kxp_room():
    world = SimWorld(None, load_scenario("kxp_fetch"))
    yield world
    world.close()


def test_every_entity_of_the_world_is_reset_as_its_sensors_see_it(kxp_room):
    ids, records = world_records(kxp_room)
    spec = kxp_room.world
    # robots, movable furniture, objects and the person of the world file
    assert ids == sorted([r.id for r in spec.robots] + [6019] + [o.id for o in spec.objects]
                         + [1001])
    by_key = {(r["id"], r["sensor"]): r for r in records}
    assert len(by_key) == len(records)
    # VICON subjects (sensor 3001) at the scenario's poses, as tms_ss_vicon writes them
    kxp = by_key[(2006, 3001)]
    assert (kxp["x"], kxp["y"], kxp["ry"], kxp["place"], kxp["state"]) == (4.70, 0.80, 0.0,
                                                                          5001, 1)
    assert by_key[(2002, 3001)]["y"] == pytest.approx(3.95)
    person = by_key[(1001, 3001)]
    assert (person["x"], person["y"]) == (1.25, 3.00) and person["z"] == pytest.approx(1.6)
    assert person["ry"] == pytest.approx(-math.pi / 4)
    assert (by_key[(6019, 3001)]["x"], by_key[(6019, 3001)]["y"]) == (2.0, 2.0)
    # objects as the intelligent cabinet (3002) sees them: the chipstar on the small table
    chip = by_key[(7001, 3002)]
    assert (chip["place"], chip["state"]) == (6003, 1)
    assert {r["id"] for r in records if r["sensor"] == 3002} == {o.id for o in spec.objects}
    with pytest.raises(TypeError, match="world must be a tms_sim.world.SimWorld, got dict"):
        world_records({"world": spec})


def test_a_stale_db_follows_the_room_after_the_reset(kxp_room, tmp_path):
    """What a relaunch on the DB of a finished fetch gives: the room, and the journal kept."""
    from tms_db.journal import Journal

    store = Store(str(tmp_path / "db.sqlite"))
    journal = Journal(store)
    journal.write([{"kind": "run", "run_id": 1, "task_id": 8001, "state": "succeeded"}])
    # the last run left the chipstar with the user, KXP beside them, the cabinet's row stale
    store.write([{"id": 7001, "x": 1.5, "y": 2.8, "z": 1.0, "place": 1001, "state": 1},
                 {"id": 7001, "sensor": 3002, "x": 6.7, "y": 2.56, "z": 0.57},
                 {"id": 2006, "sensor": 3001, "x": 1.9, "y": 2.6, "place": 5001, "state": 1},
                 {"id": 2006, "sensor": 3003, "x": 1.95, "y": 2.6, "place": 5001, "state": 1}])
    ids, records = world_records(kxp_room)
    got = store.reset_state(ids, records, source="/tms_sim_bridge", reason="test")
    assert got["stored"] == len(records) and got["epoch"] == 1
    [chip] = store.current(7001)
    assert (chip["sensor"], chip["place"], chip["state"]) == (3002, 6003, 1)
    assert [(r["sensor"], r["x"]) for r in store.current(2006)] == [(3001, 4.7)]
    assert [r["run_id"] for r in journal.read()[0]] == [1]
    store.close()
