"""What a late subscriber of ``/tms_ts/task_status`` is sent when it connects. ROS-free.

Statuses are published at every change only, so a subscriber that connects between changes (a
``rostopic echo``, a client that re-subscribes after a master restart) would see nothing until
the next one. :class:`StatusMemory` keeps the latest status of every run that has not ended and
of the last ``keep_ended`` that did; the node sends those to each new subscriber alone.

Latching would not do: a latched topic keeps one message, the last published, which is one run's
status, while several runs are queued and running at once.
"""
from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Any

FINAL = ("succeeded", "aborted", "preempted")
DEFAULT_KEEP_ENDED = 20


class StatusMemory:
    """The latest status of each unfinished run and of the last ``keep_ended`` ended runs, in
    the order they last changed. Thread-safe."""

    def __init__(self, keep_ended: int = DEFAULT_KEEP_ENDED) -> None:
        if not isinstance(keep_ended, int) or isinstance(keep_ended, bool) or keep_ended < 0:
            raise ValueError(f"keep_ended {keep_ended!r}: give a whole number >= 0")
        self.keep_ended = keep_ended
        self._latest: OrderedDict[int, tuple[str, Any]] = OrderedDict()
        self._ended: list[int] = []  # ended run ids, oldest end first
        self._lock = threading.Lock()

    def note(self, run_id: int, state: str, status: Any) -> None:
        """``status`` (any object: the node keeps the message) is now run ``run_id``'s latest."""
        with self._lock:
            previous = self._latest.pop(run_id, None)
            if previous is not None and previous[0] in FINAL:
                self._ended.remove(run_id)
            self._latest[run_id] = (state, status)
            if state in FINAL:
                self._ended.append(run_id)
                while len(self._ended) > self.keep_ended:
                    del self._latest[self._ended.pop(0)]

    def snapshot(self) -> list[Any]:
        """Every kept status, the one changed longest ago first."""
        with self._lock:
            return [status for _, status in self._latest.values()]

    def __len__(self) -> int:
        with self._lock:
            return len(self._latest)
