"""Which moments to photograph: one frame per distinct subtask-event stamp (or stamp and robot,
for a camera that follows the acting robot), in arrival order.

ROS-free; the node ``tms_sim_camera`` feeds it SubtaskEvent stamps and renders what it yields.
"""
from __future__ import annotations

import threading
from collections import deque
from collections.abc import Hashable


class SnapshotQueue:
    """Keys waiting for a frame: stamps (int nanoseconds), or (stamp, robot id) pairs. Events
    sharing a key (one subtask ending as the next starts, in the same sim instant) share one
    frame; a key is never taken twice."""

    def __init__(self, remember: int = 10000) -> None:
        """``remember``: how many keys (1..10**7) are kept to refuse a second frame."""
        if isinstance(remember, bool) or not isinstance(remember, int):
            raise TypeError(f"SnapshotQueue: remember must be an int, got "
                            f"{type(remember).__name__}")
        if not 1 <= remember <= 10**7:
            raise ValueError(f"SnapshotQueue: remember {remember} must lie in 1..10**7")
        self._pending: deque[Hashable] = deque()
        self._seen: deque[Hashable] = deque(maxlen=remember)
        self._seen_set: set[Hashable] = set()
        self._cond = threading.Condition()
        self._closed = False

    def offer(self, key: Hashable) -> bool:
        """Queue a key; False if it was already queued or taken."""
        with self._cond:
            if key in self._seen_set:
                return False
            if len(self._seen) == self._seen.maxlen:
                self._seen_set.discard(self._seen[0])
            self._seen.append(key)
            self._seen_set.add(key)
            self._pending.append(key)
            self._cond.notify()
            return True

    def take(self, timeout: float) -> Hashable | None:
        """The oldest waiting key, or None after ``timeout`` s (0..1e6) or once closed and
        empty."""
        if isinstance(timeout, bool) or not isinstance(timeout, int | float):
            raise TypeError(f"SnapshotQueue.take: timeout must be a number of seconds, got "
                            f"{type(timeout).__name__}")
        if not 0 <= timeout <= 1e6:  # also NaN; a wait must have a bound
            raise ValueError("SnapshotQueue.take: timeout must lie in 0..1e6 s")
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
