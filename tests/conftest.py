"""Shared fixtures. Each pytest session (each worker of `make test`) runs its own ROS master on a
free port."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rosutil import Master, drop_params_since, master_up, param_names  # noqa: E402


@pytest.fixture(scope="session")
def ros_master():
    """A private roscore for the whole session; ROS_MASTER_URI points at it."""
    master = Master().start()
    old = os.environ.get("ROS_MASTER_URI")
    os.environ["ROS_MASTER_URI"] = master.uri
    os.environ["ROS_HOSTNAME"] = "127.0.0.1"
    yield master.uri
    master.stop()
    if old is None:
        os.environ.pop("ROS_MASTER_URI", None)
    else:
        os.environ["ROS_MASTER_URI"] = old


@pytest.fixture(scope="session")
def rospy_node(ros_master):
    """This test process as a rospy node (rospy allows one per process)."""
    import rospy

    rospy.init_node("tms_pytest", anonymous=True, disable_signals=True)
    yield rospy
    rospy.signal_shutdown("pytest session over")


@pytest.fixture(scope="module", autouse=True)
def _no_parameters_left_behind():
    """After each module, the parameters its launches and nodes left on the session's master
    are dropped: roslaunch never deletes its nodes' private parameters, and a later module's
    node of the same name would read them (a bridge told to reset a DB that is not there, a
    scheduler told to wait for a simulator)."""
    uri = os.environ.get("ROS_MASTER_URI", "")
    before = param_names(uri) if uri and master_up(uri) else None
    yield
    uri = os.environ.get("ROS_MASTER_URI", "")
    if uri and master_up(uri):
        drop_params_since(uri, before)
