"""The task scheduler's side of the run journal: entries out to the DB, in order, never dropped,
and the recovery of runs after a restart. ROS-free.

Entries are dicts with the fields of ``tms_msg_db/JournalEntry``. :class:`JournalWriter` keeps
them in memory and a background thread hands them to ``sink(batch)`` (the DB's
``tms_db/journal_write``) in the order they were made, in batches gathered for up to
:data:`COALESCE` s (entries reach the DB that much later). When the DB is not there the batch stays
and is retried with backoff, so a DB restart loses nothing; a batch the DB rejects is retried
entry by entry, so one bad entry is logged and skipped while the others are stored.
"""
from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from datetime import UTC, datetime
from typing import Any

from tms_ts import clocks

_log = logging.getLogger("tms_ts.journal")

RESTARTED = "scheduler restarted"
# entries handed to the DB in one call
BATCH = 200
# how long the writer lets entries gather before a call (s): a run makes two entries a subtask,
# and one DB call each would cost the scheduler and the DB more than the subtask itself
COALESCE = 0.02
# backoff while the DB is unreachable (s)
RETRY_FIRST, RETRY_MAX = 0.1, 2.0
# entries kept in memory while the DB is away before each new one is also logged as a warning
WARN_BACKLOG = 100_000

# ts_req request fields kept in the journal (enough to re-prepare a queued run after a restart)
REQUEST_FIELDS = ("rostime", "task_id", "robot_id", "object_id", "user_id", "place_id",
                  "priority", "run_timeout", "timeout_subtask_ids", "timeout_seconds")


class Unavailable(Exception):
    """The sink could not be reached (retry later)."""


class Rejected(Exception):
    """The sink refused the batch (retrying the same batch will not help)."""


def now_iso() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds")


def iso_of(wall: float) -> str:
    """A wall-clock time (``time.time()``) as the journal's ISO 8601 UTC text; TypeError for
    a non-number, ValueError for one no date has (NaN, inf, beyond year 1..9999)."""
    seconds = clocks.real(wall, "wall", "a number of seconds since 1970")
    if not math.isfinite(seconds):
        raise ValueError(f"wall {seconds!r} is not a time")
    try:
        return datetime.fromtimestamp(seconds, UTC).isoformat(timespec="microseconds")
    except (OverflowError, OSError, ValueError):  # beyond datetime's years (or time_t)
        raise ValueError(f"wall {seconds!r} is outside the years datetime can show") from None


def request_json(request: Any, **extra: Any) -> str:
    """The request's fields as JSON text (plus ``extra``, e.g. the chosen robot)."""
    data: dict[str, Any] = {}
    for name in REQUEST_FIELDS:
        value = request.get(name) if isinstance(request, dict) else getattr(request, name, None)
        if value is None:
            continue
        if isinstance(value, list | tuple):
            value = list(value)
        data[name] = value
    data.update(extra)
    return json.dumps(data, sort_keys=True)


def parse_request(text: str) -> dict[str, Any]:
    """The request dict back from the journal (JSON only: nothing is evaluated)."""
    try:
        data = json.loads(text or "{}")
    except RecursionError:  # json's decoder recurses: arrays nested thousands deep
        raise ValueError("journalled request is nested too deep to be a request") from None
    if not isinstance(data, dict):
        raise ValueError("journalled request is not a JSON object")
    return data


class JournalWriter:
    """Ordered, lossless, asynchronous journal writes (see the module docstring)."""

    def __init__(self, sink: Callable[[list[dict]], None]) -> None:
        self._sink = sink
        self._queue: deque[dict] = deque()
        self._cond = threading.Condition()
        self._closed = False
        self._inflight = 0
        self.stored = 0
        self.skipped = 0
        self.retries = 0
        self._thread = threading.Thread(target=self._loop, name="tms_ts_journal", daemon=True)
        self._thread.start()

    def add(self, entry: dict) -> None:
        """Queue ``entry``; without a ``time`` it is stamped now (the text is made later, by
        the writer: formatting it costs the run's thread more than the rest of an entry)."""
        if "time" not in entry:
            entry["time"] = time.time()
        with self._cond:
            self._queue.append(entry)
            n = len(self._queue)
            if n >= WARN_BACKLOG:
                _log.warning("journal: %d entries waiting for the database", n)
            if n == 1 or n == BATCH:
                # wake the writer only when it waits for a first entry or a batch is full (a
                # wake-up an entry would take the interpreter from the run twice a subtask);
                # all waiters, so that a flush() waiting on the same condition cannot take it
                self._cond.notify_all()

    def backlog(self) -> int:
        with self._cond:
            return len(self._queue) + self._inflight

    def flush(self, timeout: float) -> bool:
        """Wait (bounded) until everything added so far is stored; True if it was."""
        end = time.monotonic() + timeout
        with self._cond:
            while self._queue or self._inflight:
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.05))
        return True

    def close(self, timeout: float = 2.0) -> bool:
        """Flush (bounded) and stop; True if nothing was left unstored."""
        ok = self.flush(timeout)
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join(0.5)
        if not ok:
            _log.error("journal: %d entries could not be stored before shutdown",
                       self.backlog())
        return ok

    def _loop(self) -> None:
        delay = RETRY_FIRST
        while True:
            with self._cond:
                while not self._queue and not self._closed:
                    self._cond.wait()
                if self._closed and not self._queue:
                    return
                if not self._closed and len(self._queue) < BATCH:
                    # let a batch gather: one DB call for many entries, not one an entry
                    end = time.monotonic() + COALESCE
                    while not self._closed and len(self._queue) < BATCH:
                        left = end - time.monotonic()
                        if left <= 0:
                            break
                        self._cond.wait(left)
                batch = [self._queue.popleft() for _ in range(min(BATCH, len(self._queue)))]
                self._inflight = len(batch)
            try:
                for entry in batch:
                    if isinstance(entry["time"], float):  # stamped by add(): the ISO text
                        entry["time"] = datetime.fromtimestamp(entry["time"], UTC).isoformat(
                            timespec="microseconds")
                self._store(batch)
                delay = RETRY_FIRST
            except Unavailable as exc:
                with self._cond:  # put it back in front, in order, and wait before retrying
                    self._queue.extendleft(reversed(batch))
                    self._inflight = 0
                    closed = self._closed
                self.retries += 1
                if self.retries == 1 or self.retries % 50 == 0:
                    _log.warning("journal: database unavailable (%s); %d entries kept, retrying",
                                 exc, self.backlog())
                if closed:
                    return
                with self._cond:
                    self._cond.wait(delay)
                delay = min(delay * 2, RETRY_MAX)
                continue
            with self._cond:
                self._inflight = 0
                self._cond.notify_all()

    def _store(self, batch: list[dict]) -> None:
        try:
            self._sink(batch)
            self.stored += len(batch)
            return
        except Rejected as exc:
            if len(batch) == 1:
                self.skipped += 1
                _log.error("journal: entry rejected by the database, skipped: %s (%s)",
                           exc, batch[0])
                return
        for entry in batch:  # isolate the bad entry; keep the good ones, in order
            self._store([entry])


def recover(unfinished: Iterable[dict], resubmit: Callable[[dict], str | None],
            end: Callable[[dict, str], None]) -> tuple[list[int], list[int]]:
    """Deal with the runs a previous scheduler left unfinished (journal rows, oldest first).

    A run that was running ends aborted (``end(row, RESTARTED)``: its robot must be stopped); a
    queued one is handed to ``resubmit(row)`` in its original order, which returns None when
    queued again or the reason it could not be (then it ends aborted with that reason).
    Returns (requeued run ids, aborted run ids).
    """
    requeued: list[int] = []
    aborted: list[int] = []
    rows, ids = list(unfinished), []
    for i, row in enumerate(rows):  # all checked before any is handled: none or all are
        if not isinstance(row, Mapping):
            raise TypeError(f"unfinished[{i}] is a {type(row).__name__}, not a journal row")
        try:
            ids.append(int(row["run_id"]))
        except (KeyError, TypeError, ValueError, OverflowError):
            raise ValueError(f"unfinished[{i}] has no run id (run_id "
                             f"{row.get('run_id')!r:.40})") from None
    for row, run_id in zip(rows, ids, strict=True):
        if row.get("state") == "queued":
            why = resubmit(row)
            if why is None:
                requeued.append(run_id)
                continue
            end(row, f"{RESTARTED}; could not queue it again: {why}")
        else:
            end(row, RESTARTED)
        aborted.append(run_id)
    return requeued, aborted
