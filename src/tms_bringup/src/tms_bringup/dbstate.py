"""The DB state a run leaves behind, rebuilt from its recorded writes, and compared (ROS-free).

A bag holds every write sent to ``tms_db_data``; applying them in order to a fresh store seeded
like the original gives the current state the original run left. ``compare`` then checks a
replayed DB against it, pose to ``pos_tol`` m and ``ang_tol`` rad, other state fields exactly.
"""
from __future__ import annotations

import math
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tms_db.store import DbError, Store

Key = tuple[int, int]  # (id, sensor)
POSITION = ("x", "y", "z")
ANGLES = ("rr", "rp", "ry")
EXACT = ("place", "state")


def apply_writes(batches: Iterable[list[dict[str, Any]]], seed_path: str | None = "",
                 ) -> tuple[dict[Key, dict[str, Any]], int]:
    """Apply write batches in order to a fresh store; (current state, batches rejected).

    A batch the store rejects is skipped whole, as the DB node did when it was sent.
    """
    with tempfile.TemporaryDirectory(prefix="tms_dbstate_") as tmp:
        store = Store(str(Path(tmp) / "state.sqlite"), seed_path)
        rejected = 0
        try:
            for batch in batches:
                try:
                    store.write(list(batch))
                except DbError:
                    rejected += 1
            return store.current_all(), rejected
        finally:
            store.close()


def read_state(db_path: str | Path) -> dict[Key, dict[str, Any]]:
    """The current state held in an SQLite file of tms_db (opened without seeding)."""
    path = Path(db_path)
    if not path.is_file():
        raise DbError(f"{path}: no such database file")
    store = Store(str(path), None)
    try:
        return store.current_all()
    finally:
        store.close()


@dataclass
class Comparison:
    """How a DB state compares with the expected one."""

    compared: int = 0
    max_position_error: float = 0.0  # m
    max_angle_error: float = 0.0  # rad
    mismatches: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.mismatches

    def summary(self) -> str:
        head = (f"{self.compared} (id, sensor) states compared; largest differences "
                f"{self.max_position_error * 1000:.3f} mm, "
                f"{math.degrees(self.max_angle_error):.4f} deg")
        if self.ok:
            return head + ": the DB state equals the original run's"
        return head + f"; {len(self.mismatches)} differ:\n  " + "\n  ".join(self.mismatches)


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def compare(expected: dict[Key, dict[str, Any]], actual: dict[Key, dict[str, Any]],
            pos_tol: float = 0.001, ang_tol: float = math.radians(0.1),
            sensors: Iterable[int] | None = None) -> Comparison:
    """Compare the states of every key of ``expected`` (only ``sensors``, if given): both map
    (id, sensor) to records as :func:`apply_writes` gives them; TypeError/ValueError if not."""
    try:
        return _compare(expected, actual, pos_tol, ang_tol, sensors)
    except (AttributeError, KeyError, IndexError) as exc:  # not (id, sensor) -> record
        raise TypeError(f"compare: states must map (id, sensor) to DB records "
                        f"({type(exc).__name__})") from exc
    except (OverflowError, RecursionError) as exc:
        raise ValueError(f"compare: a number beyond float64 ({type(exc).__name__})") from exc


def _compare(expected: dict[Key, dict[str, Any]], actual: dict[Key, dict[str, Any]],
             pos_tol: float, ang_tol: float, sensors: Iterable[int] | None) -> Comparison:
    wanted = set(sensors) if sensors is not None else None
    out = Comparison()
    for key in sorted(expected):
        if wanted is not None and key[1] not in wanted:
            continue
        exp = expected[key]
        out.compared += 1
        got = actual.get(key)
        label = f"{exp.get('name') or key[0]} ({key[0]}, sensor {key[1]})"
        if got is None:
            out.mismatches.append(f"{label}: missing in the replayed DB")
            continue
        dpos = math.dist([exp[k] for k in POSITION], [got[k] for k in POSITION])
        dang = max(_angle_diff(exp[k], got[k]) for k in ANGLES)
        out.max_position_error = max(out.max_position_error, dpos)
        out.max_angle_error = max(out.max_angle_error, dang)
        problems = []
        if dpos > pos_tol:
            problems.append(f"position off by {dpos * 1000:.2f} mm")
        if dang > ang_tol:
            problems.append(f"orientation off by {math.degrees(dang):.3f} deg")
        for k in EXACT:
            if exp[k] != got[k]:
                problems.append(f"{k} {got[k]!r}, expected {exp[k]!r}")
        if problems:
            out.mismatches.append(f"{label}: {'; '.join(problems)}")
    return out
