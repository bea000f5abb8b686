"""Numbers of a task run from its recorded messages: pure functions, no I/O, no ROS.

Inputs are the plain records of :mod:`tms_bringup.bagdata` (anything with the same attribute
names will do): task statuses, subtask events, VICON tracks ``[(t, x, y, yaw), ...]`` per
subject, and the /tms_sim/world dict.
"""
from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["FINAL_STATES", "UNFINISHED", "RunSummary", "SubtaskSpan", "assign_rows",
           "path_length", "robot_names", "run_summaries"]

FINAL_STATES = ("succeeded", "aborted", "preempted")
UNFINISHED = "unfinished"
_EPS = 1e-9  # s; a subtask starting the instant another ends may share its row


def path_length(track: Sequence[tuple[float, ...]], t0: float, t1: float) -> float:
    """Metres travelled in the plane: the sum of the hops between consecutive samples
    ``(t, x, y, ...)`` with ``t0 <= t <= t1``. ``track`` must be sorted by t."""
    if not track or t1 < t0:
        return 0.0
    lo = bisect.bisect_left(track, t0, key=lambda p: p[0])
    hi = bisect.bisect_right(track, t1, key=lambda p: p[0])
    total = 0.0
    for a, b in zip(track[lo:hi - 1], track[lo + 1:hi], strict=True):
        total += math.hypot(b[1] - a[1], b[2] - a[2])
    return total


def vicon_until(tracks: Mapping[str, Sequence[tuple[float, ...]]], t: float) -> dict[str, int]:
    """VICON samples per subject stamped before ``t`` (the bridge publishes a frame stamped at
    a status's own instant after that status, so such a frame is not in the status's count)."""
    return {s: sum(1 for p in track if p[0] < t - 1e-6) for s, track in tracks.items()}


@dataclass
class SubtaskSpan:
    """One subtask of a run from its start to its end; ``row`` separates parallel subtasks."""

    label: str
    subtask_id: int
    start: float
    end: float
    outcome: str
    message: str = ""
    row: int = 0

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass
class RunSummary:
    """A task run: who, what, how it ended, how long, how far the robot went.

    ``path_length`` is None when the bag has no VICON track of the robot."""

    run_id: int
    task_id: int
    task_name: str
    robot_id: int
    robot: str
    outcome: str
    message: str
    start: float
    end: float
    duration: float
    path_length: float | None
    subtasks: list[SubtaskSpan] = field(default_factory=list)

    @property
    def rows(self) -> int:
        """How many timeline rows the run's subtasks need (1 when it has none)."""
        return max((s.row for s in self.subtasks), default=0) + 1


def robot_names(world: Mapping[str, Any] | None) -> dict[int, str]:
    """Robot id -> name from the world's robots (then its VICON subject table)."""
    names: dict[int, str] = {}
    if not world:
        return names
    for subject, ident in (world.get("vicon_subjects") or {}).items():
        if isinstance(ident, int) and 2000 <= ident <= 2999:
            names[ident] = str(subject)
    for r in world.get("robots") or []:
        if isinstance(r, Mapping) and isinstance(r.get("id"), int) and r.get("name"):
            names[r["id"]] = str(r["name"])
    return names


def assign_rows(spans: list[SubtaskSpan]) -> None:
    """Greedy interval partitioning: in order of start, each span takes the lowest row that is
    free by then, so overlapping (parallel) subtasks get rows of their own. Sets ``row``."""
    row_ends: list[float] = []
    for span in sorted(spans, key=lambda s: s.start):  # stable: start order among equals
        for row, end in enumerate(row_ends):
            if end <= span.start + _EPS:
                span.row, row_ends[row] = row, span.end
                break
        else:
            span.row = len(row_ends)
            row_ends.append(span.end)


def _spans(events: Iterable[Any], run_end: float) -> list[SubtaskSpan]:
    """Pair each subtask's start with its end event; a start without an end is unfinished at
    ``run_end``, an end without a start began ``duration`` s before it."""
    spans: list[SubtaskSpan] = []
    open_: dict[str, SubtaskSpan] = {}
    for ev in events:
        if ev.event == "started":
            span = SubtaskSpan(ev.label, ev.subtask_id, ev.stamp, math.nan, UNFINISHED)
            open_[ev.label] = span
            spans.append(span)
            continue
        span = open_.pop(ev.label, None)
        if span is None:
            span = SubtaskSpan(ev.label, ev.subtask_id, ev.stamp - max(ev.duration, 0.0),
                               math.nan, UNFINISHED)
            spans.append(span)
        span.end, span.outcome, span.message = ev.stamp, ev.event, ev.message
    for span in spans:
        if math.isnan(span.end):
            span.end = max(run_end, span.start)
    spans.sort(key=lambda s: s.start)
    assign_rows(spans)
    return spans


def run_summaries(statuses: Iterable[Any], events: Iterable[Any],
                  vicon: Mapping[str, Sequence[tuple[float, ...]]],
                  world: Mapping[str, Any] | None, until: float | None = None
                  ) -> list[RunSummary]:
    """One :class:`RunSummary` per run id seen in ``statuses`` or ``events`` (both in stamp
    order), ordered by start. A run without a final status is "unfinished" and ends at
    ``until`` (the end of the recording) if given, else at its last message."""
    by_run_status: dict[int, list[Any]] = {}
    by_run_events: dict[int, list[Any]] = {}
    for st in statuses:
        by_run_status.setdefault(st.run_id, []).append(st)
    for ev in events:
        by_run_events.setdefault(ev.run_id, []).append(ev)
    names = robot_names(world)
    out: list[RunSummary] = []
    for run_id in set(by_run_status) | set(by_run_events):
        sts, evs = by_run_status.get(run_id, []), by_run_events.get(run_id, [])
        first = sts[0] if sts else evs[0]
        final = next((s for s in reversed(sts) if s.state in FINAL_STATES), None)
        running = next((s for s in sts if s.state == "running"), None)
        start = (running or first).stamp
        if final is not None:
            end, outcome, message = final.stamp, final.state, final.message
        else:
            last = max([s.stamp for s in sts] + [e.stamp for e in evs])
            end = until if until is not None and until >= last else last
            outcome, message = UNFINISHED, sts[-1].message if sts else ""
        robot_id = int(first.robot_id)
        robot = names.get(robot_id, "")
        track = vicon.get(robot) if robot else None
        out.append(RunSummary(
            run_id=run_id, task_id=int(first.task_id),
            task_name=str(getattr(first, "task_name", "") or ""), robot_id=robot_id,
            robot=robot, outcome=outcome, message=message, start=start, end=end,
            duration=end - start,
            path_length=path_length(track, start, end) if track else None,
            subtasks=_spans(evs, end)))
    out.sort(key=lambda r: (r.start, r.run_id))
    return out
