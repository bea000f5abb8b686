"""How long the DB node keeps serving after it is asked to stop (ROS-free).

A Ctrl-C of ``roslaunch`` signals every node at once. The task scheduler's last act is to
journal the end of each run it was executing ("task scheduler shut down"); a DB node that
stopped at the signal would miss it, and the next scheduler would journal the run as "scheduler
restarted", unlike what the status topic said. So the DB node, once signalled, serves on for a
grace: until no journal write has come (or been in progress) for ``idle`` seconds, counted from
the signal, and at most ``limit`` seconds after it. Then it shuts down.

:class:`ShutdownGrace` holds that rule; the node calls :meth:`~ShutdownGrace.writing` around
each journal write, :meth:`~ShutdownGrace.begin` on the signal and :meth:`~ShutdownGrace.wait`
before it tears itself down.
"""
from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Iterator

__all__ = ["DEFAULT_IDLE", "DEFAULT_LIMIT", "MAX_LIMIT", "ShutdownGrace"]

# wall s the grace lasts at most: the scheduler journals its ends within tens of ms of the
# signal, and roslaunch's escalation (SIGTERM after 15 s, SIGKILL 2 s later) is far off
DEFAULT_LIMIT = 2.0
# wall s without a journal write that end the grace early: a few hundred ms, more than a
# signalled scheduler takes to send its ends (measured ~50 ms on a busy 2-core machine)
DEFAULT_IDLE = 0.5
MAX_LIMIT = 60.0  # a grace is short: longer would run into roslaunch's SIGTERM


def _seconds(name: str, value: object, high: float) -> float:
    """``value`` as seconds in [0, high]; TypeError / ValueError naming ``name`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{name} must be a number of seconds, got {type(value).__name__}")
    # compared before float(): an int beyond float64's range compares exactly, never overflows
    if not (isinstance(value, int) or math.isfinite(value)) or not 0 <= value <= high:
        raise ValueError(f"{name} must be seconds in [0, {high:g}], got {value!r}")
    return float(value)


class ShutdownGrace:
    """The grace between a stop request and the shutdown (see the module docstring).

    ``limit`` and ``idle`` are wall seconds (0 <= idle <= limit <= :data:`MAX_LIMIT`);
    ``clock`` is monotonic seconds. TypeError / ValueError name a bad argument. Thread-safe.
    """

    def __init__(self, limit: float = DEFAULT_LIMIT, idle: float = DEFAULT_IDLE,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.limit = _seconds("limit", limit, MAX_LIMIT)
        self.idle = _seconds("idle", idle, self.limit)
        if not callable(clock):
            raise TypeError(f"clock must be callable, got {type(clock).__name__}")
        self._clock = clock
        self._cond = threading.Condition()
        self._began: float | None = None
        self._last = -math.inf  # end of the latest write
        self._inflight = 0
        self.writes = 0  # writes that ended after begin()

    @contextlib.contextmanager
    def writing(self) -> Iterator[None]:
        """Around one write: the grace does not end while it runs, and ``idle`` counts from
        its end."""
        with self._cond:
            self._inflight += 1
        try:
            yield
        finally:
            with self._cond:
                self._inflight -= 1
                self._last = self._clock()
                if self._began is not None:
                    self.writes += 1
                self._cond.notify_all()

    def begin(self) -> bool:
        """The stop request: the grace starts now. True the first time, False after (a
        repeated signal does not start it over)."""
        with self._cond:
            if self._began is not None:
                return False
            self._began = self._clock()
            self._cond.notify_all()
            return True

    @property
    def began(self) -> float | None:
        """Clock time of :meth:`begin`, None before it."""
        return self._began

    def left(self) -> float:
        """Seconds until the grace ends (0 once it has; ``limit`` before :meth:`begin`)."""
        with self._cond:
            return self._left(self._clock())

    def _left(self, now: float) -> float:
        if self._began is None:
            return self.limit
        hard = self._began + self.limit - now
        if self._inflight:
            return max(0.0, hard)
        quiet = max(self._began, self._last) + self.idle - now
        return max(0.0, min(hard, quiet))

    def wait(self) -> float:
        """Block until the grace is over (it begins now if it has not); the seconds it lasted
        from :meth:`begin`. Bounded by ``limit``."""
        self.begin()
        with self._cond:
            while True:
                left = self._left(self._clock())
                if left <= 0:
                    return self._clock() - self._began
                self._cond.wait(left)  # a write's end wakes it: the deadline may have moved
