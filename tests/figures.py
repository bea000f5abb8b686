"""Figures reported by the fault, fuzz and load suites, and the counts they run at.

A test calls :func:`record` with what it measured (a fault's detection time and outcome, a fuzz
run's counts, a load run's memory); when ``$TMS_FIGURES`` names a file the figure is appended to it
as one JSON line, which ``tests/bench/faults_table.py`` prints as the table of ``make faults``.
Without it, ``record`` does nothing, so ``make test`` writes no files.

:func:`count` picks the size of a heavy test: the small count under ``make test``, the full one
when ``$TMS_FULL`` is 1 (``make faults``).
"""
from __future__ import annotations

import json
import os
import time


def full() -> bool:
    """True when the heavy suites run at their full counts (``make faults``)."""
    return os.environ.get("TMS_FULL", "") == "1"


def count(small: int, full_count: int) -> int:
    """``full_count`` under ``make faults``, ``small`` otherwise."""
    return full_count if full() else small


def record(kind: str, name: str, **values: object) -> None:
    """Append one figure: ``kind`` is fault, fuzz or load; ``name`` the case; values are JSON."""
    path = os.environ.get("TMS_FIGURES")
    if not path:
        return
    row = {"kind": kind, "name": name, "time": time.time(), **values}
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(row, default=str) + "\n")
