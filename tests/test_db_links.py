"""tms_db.links without ROS: reading getBusInfo answers and when to act on a missing link."""
from __future__ import annotations

import pytest

from tms_db.links import LinkWatch, linked

TOPIC = "/tms_db_data"
ME = "/tms_db_manager"


def test_linked_reads_outgoing_connections_to_the_subscriber():
    info = [[1, "/rosout", "o", "TCPROS", "/rosout", True, "..."],
            [2, "http://127.0.0.1:4000/", "i", "TCPROS", "/clock", True, "..."],
            [3, ME, "o", "TCPROS", TOPIC, True, "connection on port 4001"]]
    assert linked(info, TOPIC, ME)
    assert not linked(info[:2], TOPIC, ME)
    assert not linked([[3, ME, "i", "TCPROS", TOPIC, True]], TOPIC, ME)  # incoming: not it
    assert not linked([[3, "/other", "o", "TCPROS", TOPIC, True]], TOPIC, ME)
    assert not linked([[3, ME, "o", "TCPROS", TOPIC, False]], TOPIC, ME)  # roscpp: not connected
    assert not linked([[3, ME, "o"], [], None, "o", 7], TOPIC, ME)  # malformed: no link


def test_a_missing_link_is_nudged_after_grace_checks_then_subscribed_for_again():
    w = LinkWatch(grace=2)
    assert w.update(["/ic"]) == ([], [])
    assert w.update(["/ic", "/vicon"]) == (["/ic"], [])
    assert w.update(["/ic", "/vicon"]) == (["/vicon"], [])
    assert w.update(["/ic", "/vicon"]) == ([], ["/ic"])
    w.reset()
    assert w.update(["/ic"]) == ([], [])


def test_a_link_seen_again_resets_its_count():
    w = LinkWatch(grace=2)
    w.update(["/ic"])
    assert w.update([]) == ([], [])  # linked (or did not answer) this time
    assert w.update(["/ic"]) == ([], [])  # counting starts over
    assert w.update(["/ic"]) == (["/ic"], [])


def test_grace_must_be_a_positive_count():
    with pytest.raises(ValueError, match="grace must be at least 1"):
        LinkWatch(grace=0)
