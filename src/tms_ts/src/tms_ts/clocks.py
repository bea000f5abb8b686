"""Durations that name their clock. ROS-free.

A run is timed on two clocks: ROS time (sim time under the simulator, which may run faster or
slower than the wall clock, or stop) and the wall clock. A figure without its clock misleads: a
fast-mode run takes 89 s of sim time in 30 s of wall time. Every duration the project prints,
publishes or reports goes through :func:`span` or :func:`seconds`, so it says which it is.
"""
from __future__ import annotations

import math
import numbers
import threading
from collections.abc import Callable

SIM, WALL = "sim", "wall"
# ROS stamps below this are sim time (a simulator's clock starts near 0), above it the wall
# clock (seconds since 1970): 1e8 s is more than three years of sim time, and 1973 as a date.
SIM_STAMP_LIMIT = 1e8


class NamedClock:
    """A clock (``() -> seconds``) that knows whether it is sim time or the wall clock."""

    def __init__(self, fn: Callable[[], float], name: str) -> None:
        if not callable(fn):
            raise TypeError(f"clock: a callable returning seconds, not {type(fn).__name__}")
        if not isinstance(name, str) or name not in (SIM, WALL):
            raise ValueError(f"clock name: use {SIM!r} or {WALL!r}")
        self._fn, self.clock_name = fn, name

    def __call__(self) -> float:
        return self._fn()


def name_of(clock: object) -> str:
    """``'sim'`` for a :class:`NamedClock` on sim time, else ``'wall'`` (plain clocks such as
    ``time.monotonic`` are the wall clock)."""
    return SIM if getattr(clock, "clock_name", WALL) == SIM else WALL


def real(value: object, what: str, kind: str = "a number") -> float:
    """``value`` as a float, NaN and infinities kept (the caller decides on those): TypeError
    for anything but a real number (a bool is not one, nor a numeric string), ValueError for
    one beyond float64's range (``10**400``, whose ``float()`` would raise OverflowError).
    ``what`` names the argument in the message, ``kind`` what it should be.

    The one number check of tms_ts's public functions."""
    if type(value) is float:
        return value  # the usual case, checked cheaply
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{what}: {kind}, not {type(value).__name__}")
    try:
        return float(value)
    except OverflowError:
        raise ValueError(f"{what}: beyond float64's range") from None


def wait_bound(value: object, what: str = "timeout") -> float:
    """``value`` as the seconds a wait may last: a finite number (<= 0 means at once) no larger
    than threading's longest wait; TypeError/ValueError otherwise (every wait has a bound)."""
    seconds = real(value, what, "a number of seconds")
    if not -threading.TIMEOUT_MAX <= seconds <= threading.TIMEOUT_MAX:  # NaN fails too
        raise ValueError(f"{what}: {seconds!r} s is not a bound for a wait")
    return seconds


def is_sim_stamp(stamp: float) -> bool:
    """Whether a ROS stamp (s) is sim time rather than wall-clock time (see SIM_STAMP_LIMIT)."""
    return 0.0 < real(stamp, "stamp", "a number of seconds") < SIM_STAMP_LIMIT


def _known(value: float) -> bool:
    return math.isfinite(value) and value >= 0


def seconds(value: float, clock: str, digits: int | None = 1) -> str:
    """``'89.0 s sim'`` / ``'29.9 s wall'`` (``digits`` None: as short as it goes, for bounds
    such as ``'600 s wall'``); ``'-'`` for an unknown (NaN, infinite, negative) value."""
    if not isinstance(clock, str) or clock not in (SIM, WALL):
        raise ValueError(f"clock: use {SIM!r} or {WALL!r}")
    if digits is not None and (isinstance(digits, bool) or not isinstance(digits, int)):
        raise TypeError(f"digits: a whole number or None, not {type(digits).__name__}")
    if digits is not None and not 0 <= digits <= 9:
        raise ValueError(f"digits {digits}: give 0..9")
    number = real(value, "duration", "a number of seconds")
    if not _known(number):
        return "-"
    return f"{number:g} s {clock}" if digits is None else f"{number:.{digits}f} s {clock}"


def span(ros_seconds: float, wall_seconds: float, sim: bool, digits: int = 1) -> str:
    """A run's or subtask's duration: ``'89.0 s sim (29.9 s wall)'`` under the simulator,
    ``'29.9 s wall'`` otherwise (ROS time is then the wall clock: one figure says it).
    An unknown wall figure (NaN: e.g. a bag from before it was published) is left out."""
    if not isinstance(sim, bool):
        raise TypeError(f"sim: True or False, not {type(sim).__name__}")
    ros = real(ros_seconds, "ros_seconds", "a number of seconds")
    wall = real(wall_seconds, "wall_seconds", "a number of seconds")
    if not sim:
        return seconds(wall if _known(wall) else ros, WALL, digits)
    text = seconds(ros, SIM, digits)
    return f"{text} ({seconds(wall, WALL, digits)})" if _known(wall) else text
