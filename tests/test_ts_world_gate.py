"""The task scheduler's readiness gate (tms_ts.world_gate): tms_ts_master advertises its services
only once the world is in the DB (a tms_msg_db/WorldState on ~world_topic), or after
~world_timeout with an error logged."""
from __future__ import annotations

from types import SimpleNamespace as NS

import pytest
from rosutil import rosrun, stop_process, wait_for

from tms_ts.world_gate import DEFAULT_TIMEOUT, describe, gate_params


def params(**given):
    return lambda name, default: given.get(name.lstrip("~"), default)


def test_gate_params_and_their_errors():
    assert gate_params(params()) == ("", DEFAULT_TIMEOUT)
    assert gate_params(params(world_topic=" /tms_sim/world_ready ", world_timeout=5)) == (
        "/tms_sim/world_ready", 5.0)
    for bad, needle in (({"world_topic": 3}, "~world_topic = 3"),
                        ({"world_timeout": 0}, "~world_timeout = 0"),
                        ({"world_timeout": float("nan")}, "~world_timeout = nan"),
                        ({"world_timeout": True}, "~world_timeout = True"),
                        ({"world_timeout": "10"}, "~world_timeout = '10'")):
        with pytest.raises(ValueError, match=needle.replace("(", r"\(")):
            gate_params(params(**bad))


def test_describe_names_who_reset_the_db():
    msg = NS(epoch=3, source="/tms_sim_bridge", reason="scenario default started", entities=9,
             records=9, header=NS(stamp=NS(to_sec=lambda: 12.5)))
    assert describe(msg) == ("the DB holds the world: state reset 3 by /tms_sim_bridge "
                             "(scenario default started), 9 entities, 9 current rows, at "
                             "12.500 s")
    with pytest.raises(TypeError, match="not a tms_msg_db/WorldState"):
        describe("epoch 3")


def _registered(master, kind: str, name: str) -> bool:
    import rosgraph

    try:
        (master.lookupService if kind == "service" else master.lookupNode)(name)
        return True
    except rosgraph.MasterError:
        return False


def _subscribed(master, topic: str, node: str) -> bool:
    _, subs, _ = master.getSystemState()
    return any(t == topic and node in nodes for t, nodes in subs)


def test_tms_ts_master_serves_only_once_the_world_is_in_the_db(rospy_node, tmp_path):
    import rosgraph

    from tms_msg_db.msg import WorldState

    master = rosgraph.Master("/gate_test")
    waiting = rosrun("tms_ts", "tms_ts_master", "__ns:=/gate_a", log=tmp_path / "a.log",
                     params={"world_topic": "/gate_a/world_ready", "journal": "false",
                             "artifact_dir": str(tmp_path / "a")})
    # nobody announces a world here: it serves after its bound, saying why
    late = rosrun("tms_ts", "tms_ts_master", "__ns:=/gate_b", log=tmp_path / "b.log",
                  params={"world_topic": "/gate_b/world_ready", "world_timeout": 1.0,
                          "journal": "false", "artifact_dir": str(tmp_path / "b")})
    pub = None
    try:
        # up and waiting: registered, subscribed to the topic, no service advertised
        wait_for(lambda: _subscribed(master, "/gate_a/world_ready", "/gate_a/tms_ts_master"),
                 30, what="tms_ts_master waiting on /gate_a/world_ready")
        assert not _registered(master, "service", "/gate_a/tms_ts_master")
        assert "waiting up to 60 s for the world" in (tmp_path / "a.log").read_text()
        pub = rospy_node.Publisher("/gate_a/world_ready", WorldState, queue_size=1, latch=True)
        pub.publish(WorldState(source="/test", reason="room ready", epoch=7, entities=2,
                               records=2))
        wait_for(lambda: _registered(master, "service", "/gate_a/tms_ts_master"), 30,
                 what="/gate_a/tms_ts_master advertised after the world")
        assert "the DB holds the world: state reset 7 by /test (room ready)" in (
            tmp_path / "a.log").read_text()
        wait_for(lambda: _registered(master, "service", "/gate_b/tms_ts_master"), 30,
                 what="/gate_b/tms_ts_master advertised after its bound")
        assert "no world on /gate_b/world_ready within 1 s: serving anyway" in (
            tmp_path / "b.log").read_text()
    finally:
        if pub is not None:
            pub.unregister()
        stop_process(waiting)
        stop_process(late)
