"""tms_db.grace: how long a signalled DB node serves on (ROS-free; the node's use of it is in
test_db_node.py, a launch's Ctrl-C in test_faults_system.py)."""
from __future__ import annotations

import math
import threading
import time

import pytest

from tms_db.grace import DEFAULT_IDLE, DEFAULT_LIMIT, MAX_LIMIT, ShutdownGrace


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_the_grace_ends_once_no_write_came_for_idle_seconds_at_most_limit_after_it_began():
    clock = Clock()
    g = ShutdownGrace(limit=2.0, idle=0.5, clock=clock)
    assert g.left() == 2.0 and g.began is None  # not begun: the whole grace is ahead
    assert g.begin() is True and g.begin() is False  # a repeated signal does not restart it
    assert g.began == 100.0 and g.left() == 0.5  # idle counts from the signal
    clock.t = 100.3
    with g.writing():  # a write in progress holds it up to the limit
        clock.t = 101.0
        assert g.left() == pytest.approx(1.0)
    assert g.left() == pytest.approx(0.5) and g.writes == 1  # idle from the write's end
    clock.t = 101.4
    with g.writing():
        pass
    assert g.left() == pytest.approx(0.5)
    clock.t = 101.8
    with g.writing():
        pass
    assert g.left() == pytest.approx(0.2)  # the limit comes before the idle time
    clock.t = 102.0
    assert g.left() == 0.0 and g.writes == 3


def test_a_write_before_the_signal_counts_toward_idle_not_as_a_write_in_the_grace():
    clock = Clock()
    g = ShutdownGrace(limit=2.0, idle=0.5, clock=clock)
    with g.writing():
        pass
    clock.t = 100.2
    g.begin()
    assert g.left() == pytest.approx(0.5) and g.writes == 0


def test_wait_returns_after_the_last_write_plus_idle_and_before_the_limit():
    g = ShutdownGrace(limit=30.0, idle=0.05)
    inside, release, ended = threading.Event(), threading.Event(), []

    def writer() -> None:
        with g.writing():
            inside.set()
            release.wait(10.0)
            ended.append(time.monotonic())  # the write ends after this

    t = threading.Thread(target=writer)
    t.start()
    inside.wait(10.0)
    got = []
    waiter = threading.Thread(target=lambda: got.append(g.wait()))
    waiter.start()
    release.set()
    t.join(10.0)
    waiter.join(35.0)  # a hang guard: the limit is 30 s
    assert got, "wait() did not return"
    assert time.monotonic() >= ended[0] + 0.05  # it waited for the write, then idle
    assert got[0] < 30.0 and g.writes == 1  # it ended early: no write came after
    assert g.left() == 0.0


def test_wait_begins_the_grace_itself_and_zero_seconds_end_it_at_once():
    g = ShutdownGrace(limit=0.0, idle=0.0)
    assert g.wait() >= 0.0 and g.began is not None
    assert (ShutdownGrace().limit, ShutdownGrace().idle) == (DEFAULT_LIMIT, DEFAULT_IDLE)


@pytest.mark.parametrize("kwargs, error, words", [
    ({"limit": "2"}, TypeError, "limit must be a number of seconds, got str"),
    ({"limit": None}, TypeError, "limit must be a number"),
    ({"limit": True}, TypeError, "limit must be a number"),
    ({"idle": 1j}, TypeError, "idle must be a number"),
    ({"limit": math.nan}, ValueError, "limit must be seconds in [0, 60], got nan"),
    ({"limit": math.inf}, ValueError, "limit must be seconds"),
    ({"limit": 10 ** 400}, ValueError, "limit must be seconds"),
    ({"limit": MAX_LIMIT + 1}, ValueError, "limit must be seconds in [0, 60]"),
    ({"idle": -0.1}, ValueError, "idle must be seconds in [0, 2]"),
    ({"idle": 3.0}, ValueError, "idle must be seconds in [0, 2], got 3.0"),
    ({"clock": 5}, TypeError, "clock must be callable"),
])
def test_bad_arguments_are_named(kwargs, error, words):
    with pytest.raises(error) as exc:
        ShutdownGrace(**kwargs)
    assert words in str(exc.value)
