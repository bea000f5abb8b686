"""Timing control: the per-run counts of running and finished subtasks (paper §3.3, circle 7).

Every subtask reports its start and its end (ok, or an error with its message). A run is judged
complete only when all its subtasks ended normally and the counts agree: each expected subtask
started once and ended once, nothing is still running. Runs are keyed by run id, so concurrent
runs never mix their counts. ROS-free; the task scheduler node serves it as
``/tms_ts_state_control``.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

from tms_ts import clocks


class UnknownRun(KeyError, ValueError):
    """A run id the timing control has no counts for (a KeyError, as it always was, and a
    ValueError: a value the caller cannot use)."""


@dataclass
class Judgement:
    """The answer of :meth:`TimingControl.judge`."""

    ok: bool
    message: str
    running: int
    finished: int
    failed: int


@dataclass
class _RunCounts:
    total: int
    running: set[str] = field(default_factory=set)
    finished: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)
    started: set[str] = field(default_factory=set)
    inconsistencies: list[str] = field(default_factory=list)
    aborted: str = ""


class TimingControl:
    """Counts of running/finished subtasks per run; :meth:`judge` waits (bounded) for them."""

    def __init__(self) -> None:
        self._runs: dict[int, _RunCounts] = {}
        self._cond = threading.Condition()

    def open_run(self, run_id: int, total: int) -> None:
        """Start counting for ``run_id``, which must finish ``total`` subtasks."""
        with self._cond:
            self._runs[run_id] = _RunCounts(total=total)

    def close_run(self, run_id: int) -> None:
        """Forget a run once it has been reported."""
        with self._cond:
            self._runs.pop(run_id, None)

    def has_run(self, run_id: int) -> bool:
        with self._cond:
            return run_id in self._runs

    def started(self, run_id: int, label: str) -> None:
        """A subtask thread of ``run_id`` started."""
        with self._cond:
            counts = self._get(run_id)
            if label in counts.started:
                counts.inconsistencies.append(f"subtask '{label}' started twice")
            counts.started.add(label)
            counts.running.add(label)
            self._cond.notify_all()

    def ended(self, run_id: int, label: str, ok: bool, message: str = "") -> None:
        """A subtask of ``run_id`` ended normally (``ok``) or with an RP/RC error."""
        with self._cond:
            counts = self._get(run_id)
            if label not in counts.running:
                counts.inconsistencies.append(f"subtask '{label}' ended without running")
            counts.running.discard(label)
            if ok:
                counts.finished.append(label)
            else:
                counts.failed.append((label, message))
            self._cond.notify_all()

    def abort(self, run_id: int, message: str) -> None:
        """Mark the run as aborted from outside (a cancel, a dead executor)."""
        with self._cond:
            self._get(run_id).aborted = message or "aborted"
            self._cond.notify_all()

    def judge(self, run_id: int, timeout: float) -> Judgement:
        """Wait at most ``timeout`` s until the run's subtasks have all ended, then judge it
        (<= 0: judge at once)."""
        timeout = clocks.wait_bound(timeout)
        deadline = time.monotonic() + timeout
        with self._cond:
            if run_id not in self._runs:
                return Judgement(False, f"unknown run {run_id}", 0, 0, 0)
            while True:
                counts = self._runs[run_id]
                settled = not counts.running and (
                    counts.failed or counts.aborted
                    or len(counts.finished) + len(counts.failed) >= counts.total)
                remaining = deadline - time.monotonic()
                if settled or remaining <= 0:
                    return self._judgement(counts, settled, timeout)
                self._cond.wait(remaining)

    def _get(self, run_id: int) -> _RunCounts:
        try:
            return self._runs[run_id]
        except KeyError:
            raise UnknownRun(f"timing control has no run {run_id!s:.60}") from None

    @staticmethod
    def _judgement(c: _RunCounts, settled: bool, timeout: float) -> Judgement:
        running, finished, failed = len(c.running), len(c.finished), len(c.failed)
        if c.failed:
            label, msg = c.failed[0]
            message = f"subtask '{label}' failed: {msg}" if msg else f"subtask '{label}' failed"
            return Judgement(False, message, running, finished, failed)
        if c.aborted:
            return Judgement(False, c.aborted, running, finished, failed)
        if not settled:
            return Judgement(False, f"subtasks still running after {timeout:g} s: "
                             f"{', '.join(sorted(c.running))}", running, finished, failed)
        if c.inconsistencies:
            return Judgement(False, "; ".join(c.inconsistencies), running, finished, failed)
        if finished != c.total:
            return Judgement(False, f"counts disagree: {finished} of {c.total} subtasks finished",
                             running, finished, failed)
        return Judgement(True, f"all {c.total} subtasks ended normally", running, finished, failed)
