"""Distance a robot's base travelled, from its stream of ground-truth (VICON) poses."""
from __future__ import annotations

import math
import sys
import threading


class TripMeter:
    """A thread-safe odometer per robot: planar metres summed over consecutive poses.

    ``reading(robot)`` is monotonic; the distance of an interval is the difference of two
    readings. Jumps larger than ``max_hop`` (a subject lost and found elsewhere) are not counted.
    """

    def __init__(self, max_hop: float = 0.5) -> None:
        self.max_hop = max_hop
        self._last: dict[str, tuple[float, float]] = {}
        self._total: dict[str, float] = {}
        self._lock = threading.Lock()

    def add(self, robot: str, x: float, y: float) -> None:
        # not math.isfinite: that raises OverflowError for an int beyond float64
        if not (abs(x) <= sys.float_info.max and abs(y) <= sys.float_info.max):
            return
        with self._lock:
            last = self._last.get(robot)
            self._last[robot] = (x, y)
            if last is not None:
                hop = math.hypot(x - last[0], y - last[1])
                if hop <= self.max_hop:
                    self._total[robot] = self._total.get(robot, 0.0) + hop

    def reading(self, robot: str) -> float:
        with self._lock:
            return self._total.get(robot, 0.0)
