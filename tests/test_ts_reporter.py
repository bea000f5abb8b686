"""tms_ts_master's status topic and the subscriber that is already waiting for it.

A subscriber that is there before the scheduler starts (``rostopic echo``, the launch's
recorder, a test's status log) connects the moment ``tms_ts/task_status`` is advertised, and
rospy calls the topic's SubscribeListener from that connection's thread at once. If the listener
raises, rospy drops the connection and never makes it again: that subscriber hears nothing of
the scheduler for its whole life. No master here: a publisher double that connects a subscriber
inside its own constructor is the earliest that can happen.
"""
from __future__ import annotations

import threading

import pytest

from tms_ts import node
from tms_ts.scheduler import Run

BOUND = 10.0  # s: a hang guard, never a margin a test passes by


class EagerPublisher:
    """A rospy.Publisher double: a subscriber connects while it is being made."""

    made: list[EagerPublisher] = []

    def __init__(self, name, data_class, queue_size=None, subscriber_listener=None) -> None:
        self.name = name
        self.sent: list = []
        self.peer: list = []  # what the subscriber that connected at once was sent, to it alone
        self.got = threading.Condition()
        if subscriber_listener is not None:
            # as rospy's connection thread does: an exception here loses the subscriber
            subscriber_listener.peer_subscribe(name, self.publish, self._to_peer)
        EagerPublisher.made.append(self)

    def _to_peer(self, msg) -> None:
        with self.got:
            self.peer.append(msg)
            self.got.notify_all()

    def publish(self, msg) -> None:
        with self.got:
            self.sent.append(msg)
            self.got.notify_all()

    def wait(self, what, count: int) -> list:
        with self.got:
            assert self.got.wait_for(lambda: len(getattr(self, what)) >= count, BOUND), \
                f"{self.name}: {len(getattr(self, what))} of {count} messages ({what})"
            return list(getattr(self, what))


@pytest.fixture
def reporter(monkeypatch):
    EagerPublisher.made.clear()
    monkeypatch.setattr(node.rospy, "Publisher", EagerPublisher)
    rep = node.RosReporter()
    yield rep
    rep.out.close()


def test_a_subscriber_waiting_before_the_topic_exists_is_served(reporter):
    status_pub = next(p for p in EagerPublisher.made if p.name == "tms_ts/task_status")
    run = Run(run_id=1, task_id=8001, robot_id=2002, task_name="get_object")
    reporter.status(run, "queued", [], 0, 3, "queued", at=(1.0, 1.0))
    sent = status_pub.wait("sent", 1)
    assert [(m.run_id, m.state) for m in sent] == [(1, "queued")]
    # the snapshot it was sent on connecting was empty: nothing had happened yet
    assert status_pub.peer == []


def test_a_subscriber_connecting_later_is_sent_the_kept_statuses(reporter):
    run = Run(run_id=4, task_id=8001, robot_id=2002, task_name="get_object")
    reporter.status(run, "running", ["move"], 0, 3, "move started", at=(2.0, 2.0))
    status_pub = next(p for p in EagerPublisher.made if p.name == "tms_ts/task_status")
    status_pub.wait("sent", 1)
    late = []
    node.LateSubscriber(reporter).peer_subscribe("tms_ts/task_status", status_pub.publish,
                                                 late.append)
    reporter.out.close()  # publishes what is queued (the snapshot call), then stops
    assert [(m.run_id, m.state, m.message) for m in late] == [(4, "running", "move started")]
