"""Which moments to photograph: one frame per distinct subtask-event stamp, in arrival order.

ROS-free; the node ``tms_sim_camera`` feeds it SubtaskEvent stamps and renders what it yields.
"""
from __future__ import annotations

import threading
from collections import deque


class SnapshotQueue:
    """Stamps (int nanoseconds) waiting for a frame. Events sharing a stamp (one subtask ending as
    the next starts, in the same sim instant) share one frame; a stamp is never taken twice."""

    def __init__(self, remember: int = 10000) -> None:
        self._pending: deque[int] = deque()
        self._seen: deque[int] = deque(maxlen=remember)
        self._seen_set: set[int] = set()
        self._cond = threading.Condition()
        self._closed = False

    def offer(self, stamp_ns: int) -> bool:
        """Queue a stamp; False if it was already queued or taken."""
        with self._cond:
            if stamp_ns in self._seen_set:
                return False
            if len(self._seen) == self._seen.maxlen:
                self._seen_set.discard(self._seen[0])
            self._seen.append(stamp_ns)
            self._seen_set.add(stamp_ns)
            self._pending.append(stamp_ns)
            self._cond.notify()
            return True

    def take(self, timeout: float) -> int | None:
        """The oldest waiting stamp, or None after ``timeout`` s or once closed and empty."""
        with self._cond:
            if not self._pending and not self._closed:
                self._cond.wait(timeout)
            return self._pending.popleft() if self._pending else None

    def __len__(self) -> int:
        with self._cond:
            return len(self._pending)

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
