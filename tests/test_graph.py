"""tms_bringup.graph: a killed node's registrations are found and dropped; live nodes (rospy and
roscpp) are kept."""
from __future__ import annotations

import os
import signal

import rosgraph
from rosutil import rosrun, stop_process, wait_for

from tms_bringup.graph import forget_stale_nodes, stale_nodes


def _registered(master, name):
    try:
        master.lookupNode(name)
        return True
    except rosgraph.MasterError:
        return False


def test_a_killed_node_is_stale_and_dropped_a_live_one_is_kept(rospy_node, tmp_path):
    master = rosgraph.Master("/test_graph")
    live = rosrun("rostopic", "rostopic", "pub", "/graph_live", "std_msgs/Empty", "-r", "5",
                  name="graph_live", log=tmp_path / "live.log")
    dead = rosrun("rostopic", "rostopic", "pub", "/graph_dead", "std_msgs/Empty", "-r", "5",
                  name="graph_dead", log=tmp_path / "dead.log")
    try:
        for name in ("/graph_live", "/graph_dead"):
            wait_for(lambda n=name: _registered(master, n), 20, what=f"{name} registered")
        assert stale_nodes(master, names=["/graph_live", "/graph_dead"]) == []
        # rosout is roscpp, which has no getName: alive all the same
        assert _registered(master, "/rosout") and "/rosout" not in stale_nodes(master)
        os.killpg(dead.pid, signal.SIGKILL)
        dead.wait(5)
        assert _registered(master, "/graph_dead")  # a killed node does not unregister
        assert "/graph_dead" in forget_stale_nodes(master)
        assert not _registered(master, "/graph_dead")
        assert _registered(master, "/graph_live")
        assert "/graph_live" not in forget_stale_nodes(master)
    finally:
        stop_process(live)
        stop_process(dead)
