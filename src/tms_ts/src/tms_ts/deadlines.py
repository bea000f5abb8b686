"""Deadlines of a run: per subtask type (from the DB, overridable per request) and for the whole
run, and the monitor that enforces them. ROS-free.

Deadlines are seconds of the run's clock: ROS time, which is sim time under the simulator, so a
move's deadline means the same at 1x and at 10x. A frozen simulator stops that clock; the wall
bound of each rp_cmd call (the ServiceState's ``call_timeout``) still ends the wait then.
"""
from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from tms_ts import clocks, rpn
from tms_ts.rpn import Parallel, Subtask

_log = logging.getLogger("tms_ts.deadlines")

# A subtask type without a deadline in the DB gets this one (s).
DEFAULT_SUBTASK_DEADLINE = 300.0
# Longest deadline accepted from a request (s): one day; beyond that it is a typo, not a plan.
MAX_DEADLINE = 86400.0


class DeadlineError(ValueError):
    """A deadline override that cannot be used; names the field and value."""


@dataclass
class Deadlines:
    """Resolved deadlines of one run: per subtask id, and for the run (seconds)."""

    per_type: dict[int, float] = field(default_factory=dict)
    run: float = 0.0

    def of(self, subtask_id: int) -> float:
        return self.per_type.get(subtask_id, DEFAULT_SUBTASK_DEADLINE)


def _check_seconds(value: Any, what: str) -> float:
    try:
        seconds = float(value)
    except OverflowError:  # an int beyond float64 (10**400)
        raise DeadlineError(f"{what} is beyond float64's range") from None
    except (TypeError, ValueError):
        raise DeadlineError(f"{what} {value!r:.60} is not a number of seconds") from None
    if not math.isfinite(seconds) or seconds <= 0 or seconds > MAX_DEADLINE:
        raise DeadlineError(f"{what} {value!r:.60} must be > 0 and <= {MAX_DEADLINE:g} s")
    return seconds


def _subtask_id(value: Any, what: str) -> int:
    """``int(value)`` (as before: the DB's and a request's ids), DeadlineError if it has none."""
    try:
        return int(value)
    except (TypeError, ValueError, OverflowError):  # OverflowError: int(inf)
        raise DeadlineError(f"{what} {value!r:.60} is not a subtask id") from None


def _db_seconds(subtask_id: Any, value: Any) -> float:
    """``float(value)`` (as before: the DB's deadline is taken as it is), DeadlineError if it
    has none."""
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        raise DeadlineError(f"db_deadlines[{subtask_id!r:.20}] is not a number of seconds") \
            from None


def critical_path(tree: rpn.Node, cost: Callable[[int, Subtask], float]) -> float:
    """Length of ``tree`` when a series takes the sum and a parallel block the maximum of its
    children; ``cost(index, leaf)`` gives a leaf's length, index in :func:`rpn.leaves` order.
    Iterative, so any depth."""
    index = {id(leaf): i for i, leaf in enumerate(rpn.leaves(tree))}
    if isinstance(tree, Subtask):
        return cost(index[id(tree)], tree)
    order: list[Any] = []
    todo = [tree]
    while todo:
        node = todo.pop()
        order.append(node)
        todo.extend(c for c in node.children if not isinstance(c, Subtask))
    length: dict[int, float] = {}
    for node in reversed(order):
        parts = [cost(index[id(c)], c) if isinstance(c, Subtask) else length.pop(id(c))
                 for c in node.children]
        length[id(node)] = (max(parts) if isinstance(node, Parallel) else sum(parts)) if parts \
            else 0.0
    return length[id(tree)]


def resolve(tree: rpn.Node, db_deadlines: dict[int, float], run_timeout: float = 0.0,
            override_ids: Sequence[int] = (), override_seconds: Sequence[float] = ()
            ) -> Deadlines:
    """The deadlines of a run of ``tree``.

    Per subtask id: the request's override, else the DB's, else
    :data:`DEFAULT_SUBTASK_DEADLINE`. The run: ``run_timeout`` if > 0, else the subtask
    deadlines along the tree's longest path (series add up, parallel blocks take the longest).
    """
    if not isinstance(tree, Subtask | rpn.Series | Parallel):
        raise TypeError(f"tree must be a task tree node, not {type(tree).__name__}")
    if not isinstance(db_deadlines, Mapping):
        raise TypeError(f"db_deadlines must be a mapping of subtask id -> seconds, "
                        f"not {type(db_deadlines).__name__}")
    for what, seq in (("timeout_subtask_ids", override_ids),
                      ("timeout_seconds", override_seconds)):
        if isinstance(seq, str | bytes) or not isinstance(seq, Sequence):
            raise TypeError(f"{what} must be a list, not {type(seq).__name__}")
    if len(override_ids) != len(override_seconds):
        raise DeadlineError(
            f"timeout_subtask_ids has {len(override_ids)} entries but timeout_seconds has "
            f"{len(override_seconds)}: give one deadline per subtask id")
    per_type = {_subtask_id(k, "db_deadlines key"): _db_seconds(k, v)
                for k, v in db_deadlines.items()}
    used = {leaf.subtask_id for leaf in rpn.leaves(tree)}
    for i, (sid, seconds) in enumerate(zip(override_ids, override_seconds, strict=True)):
        sid = _subtask_id(sid, f"timeout_subtask_ids[{i}]")
        if sid not in used:
            raise DeadlineError(f"timeout_subtask_ids[{i}] = {sid}: the task has no subtask "
                                f"{sid} (it uses {', '.join(map(str, sorted(used)))})")
        per_type[sid] = _check_seconds(seconds, f"timeout_seconds[{i}]")
    deadlines = Deadlines(per_type)
    if run_timeout:
        deadlines.run = _check_seconds(run_timeout, "run_timeout")
    else:
        deadlines.run = critical_path(tree, lambda _i, leaf: deadlines.of(leaf.subtask_id))
    return deadlines


class DeadlineMonitor:
    """Watches the deadlines of running subtasks and runs on ``clock`` (seconds).

    ``on_overrun(key, label, reason)`` is called once for each subtask (``label``) or run
    (``label`` None) that passes its deadline, from the monitor's thread. The thread polls every
    ``poll`` wall seconds while something is watched and sleeps otherwise; the clock is read,
    never assumed to advance with the wall clock (sim time may be faster, slower or stopped).
    """

    def __init__(self, clock: Callable[[], float],
                 on_overrun: Callable[[Any, str | None, str], None], poll: float = 0.02) -> None:
        self._clock, self._on_overrun, self._poll = clock, on_overrun, poll
        self._cond = threading.Condition()
        # (key, label or None) -> (deadline on the clock, seconds allowed, what)
        self._watched: dict[tuple[Any, str | None], tuple[float, float, str]] = {}
        self._closed = False
        self._thread: threading.Thread | None = None

    def watch(self, key: Any, label: str | None, seconds: float, what: str) -> None:
        """Start watching: ``seconds`` from now on the clock."""
        with self._cond:
            idle = not self._watched
            self._watched[(key, label)] = (self._clock() + seconds, seconds, what)
            if self._thread is None and not self._closed:
                self._thread = threading.Thread(target=self._loop, name="tms_ts_deadlines",
                                                daemon=True)
                self._thread.start()
            if idle:  # else it is polling and sees this at its next poll: no wake-up a subtask
                self._cond.notify()

    def unwatch(self, key: Any, label: str | None) -> None:
        with self._cond:
            self._watched.pop((key, label), None)

    def forget(self, key: Any) -> None:
        """Stop watching everything of ``key`` (the run ended)."""
        with self._cond:
            for k in [k for k in self._watched if k[0] == key]:
                del self._watched[k]

    def watched(self) -> int:
        with self._cond:
            return len(self._watched)

    def close(self, timeout: float = 1.0) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        if self._thread is not None:
            self._thread.join(timeout)

    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._watched and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                self._cond.wait(self._poll)
                now = self._clock()
                due = [(k, v) for k, v in self._watched.items() if now >= v[0]]
                for k, _ in due:
                    del self._watched[k]
            for (key, label), (_, seconds, what) in due:
                reason = (f"{what} exceeded its deadline of {seconds:g} s "
                          f"{clocks.name_of(self._clock)}")
                try:
                    self._on_overrun(key, label, reason)
                except Exception:  # noqa: BLE001 - the monitor must keep watching the others
                    _log.exception("deadline handler failed for %s %s", key, label)
