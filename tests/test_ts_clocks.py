"""ROS-free: durations name their clock (tms_ts.clocks), and what a late subscriber of the
task status is sent (tms_ts.status_memory)."""
from __future__ import annotations

import math
import time

import pytest

from tms_ts import clocks
from tms_ts.status_memory import StatusMemory


def test_a_span_names_sim_and_wall_and_a_wall_only_one_says_wall():
    assert clocks.span(89.04, 29.86, sim=True) == "89.0 s sim (29.9 s wall)"
    assert clocks.span(29.86, 29.87, sim=False) == "29.9 s wall"  # ROS time is the wall clock
    assert clocks.span(0.1234, 0.05, sim=True, digits=2) == "0.12 s sim (0.05 s wall)"
    assert clocks.span(12.0, math.nan, sim=True) == "12.0 s sim"  # no wall figure known
    assert clocks.span(12.0, math.nan, sim=False) == "12.0 s wall"
    assert clocks.seconds(600, clocks.WALL, None) == "600 s wall"
    assert clocks.seconds(-1.0, clocks.SIM) == "-" and clocks.seconds(math.nan, clocks.SIM) == "-"
    with pytest.raises(ValueError, match="clock: use 'sim' or 'wall'"):
        clocks.seconds(1.0, "ros")
    # any value a caller can pass: a documented error, never another
    for bad in ("1", None, True, [1.0], complex(1, 1)):
        with pytest.raises(TypeError, match="a number of seconds"):
            clocks.span(bad, 1.0, sim=True)
    with pytest.raises(ValueError, match="float64's range"):
        clocks.seconds(10 ** 400, clocks.WALL)
    with pytest.raises(TypeError, match="sim: True or False"):
        clocks.span(1.0, 1.0, sim="yes")
    assert clocks.seconds(math.inf, clocks.SIM) == "-"


def test_a_clock_says_whether_it_is_sim_time():
    sim = clocks.NamedClock(lambda: 42.0, clocks.SIM)
    assert sim() == 42.0 and clocks.name_of(sim) == clocks.SIM
    assert clocks.name_of(clocks.NamedClock(time.time, clocks.WALL)) == clocks.WALL
    assert clocks.name_of(time.monotonic) == clocks.WALL  # a plain clock is the wall clock
    with pytest.raises(ValueError, match="clock name"):
        clocks.NamedClock(time.time, "ros")
    assert clocks.is_sim_stamp(89.0) and not clocks.is_sim_stamp(1.7e9)
    assert not clocks.is_sim_stamp(0.0)  # no stamp at all


def test_the_memory_keeps_every_unfinished_run_and_the_last_ended_ones():
    mem = StatusMemory(keep_ended=2)
    for run_id in (1, 2, 3, 4):
        mem.note(run_id, "queued", f"{run_id} queued")
    mem.note(1, "running", "1 running")
    for run_id in (1, 2, 3):
        mem.note(run_id, "succeeded", f"{run_id} succeeded")
    # 4 is still queued; of the ended ones the last two; oldest change first
    assert mem.snapshot() == ["4 queued", "2 succeeded", "3 succeeded"]
    mem.note(3, "aborted", "3 aborted")  # a second final status replaces the first
    assert mem.snapshot() == ["4 queued", "2 succeeded", "3 aborted"] and len(mem) == 3
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="keep_ended"):
            StatusMemory(bad)
    assert StatusMemory(0).snapshot() == []
