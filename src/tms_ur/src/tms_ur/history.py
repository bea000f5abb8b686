"""ROS-free parts of ``rosrun tms_ur history``: arguments and the tables of past runs.

The runs come from the DB's journal (``tms_db/journal_read``) as dicts with the fields of
``tms_msg_db/JournalRun`` and ``JournalEntry``.
"""
from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping, Sequence
from datetime import datetime
from typing import Any

from tms_ts.clocks import SIM, WALL, is_sim_stamp, seconds, span
from tms_ts.journal import RESTARTED

STATES = ("queued", "running", "succeeded", "aborted", "preempted", "unfinished")
DEFAULT_LIMIT = 20
MESSAGE_WIDTH = 60


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rosrun tms_ur history",
        description="List past task runs from the journal in the ROS-TMS database, newest "
                    "first; with --run, one run and its events.")
    p.add_argument("--run", type=int, default=0, metavar="ID", help="show this run's events")
    p.add_argument("--robot", type=int, default=0, metavar="ID", help="only this robot's runs")
    p.add_argument("--state", choices=STATES, default="",
                   help="only runs in this state (unfinished = queued or running)")
    p.add_argument("--limit", type=int, default=DEFAULT_LIMIT, metavar="N",
                   help=f"at most N runs (default {DEFAULT_LIMIT})")
    p.add_argument("--json", action="store_true", help="print JSON lines instead of a table")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="seconds to wait for the database (default 5)")
    return p


def check_args(args: argparse.Namespace) -> None:
    if args.run < 0:
        raise ValueError(f"--run {args.run}: run ids are positive")
    if args.limit <= 0:
        raise ValueError(f"--limit {args.limit}: give a positive number of runs")
    if not 0 < args.timeout <= 3600:
        raise ValueError(f"--timeout {args.timeout}: give seconds in (0, 3600]")


_RUN_FIELDS = {"run_id": int, "task_id": int, "robot_id": int, "priority": int,
               "task_name": str, "state": str, "message": str, "request": str,
               "submitted": str, "started": str, "ended": str, "submitted_stamp": float,
               "started_stamp": float, "ended_stamp": float}
_EVENT_FIELDS = {"event": str, "state": str, "label": str, "message": str, "stamp": float}


def _checked(record: Any, kinds: dict[str, type], what: str) -> dict[str, Any]:
    """``record`` if it is a mapping whose known fields have their journal types (floats as
    finite-or-not float64 numbers); TypeError / ValueError naming the field otherwise."""
    if not isinstance(record, Mapping):
        raise TypeError(f"{what}: a mapping of journal fields, not {type(record).__name__}")
    for name, kind in kinds.items():
        if name not in record:
            continue
        value = record[name]
        if kind is float:
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if ok and isinstance(value, int) and abs(value) > 2 ** 1023:
                raise ValueError(f"{what}: field {name!r} is beyond float64's range")
        else:
            ok = isinstance(value, kind) and not (kind is int and isinstance(value, bool))
        if not ok:
            raise TypeError(f"{what}: field {name!r} must be {kind.__name__}, not "
                            f"{type(value).__name__}")
    return dict(record)


def _when(iso: str) -> str:
    if not iso:
        return "-"
    try:
        return datetime.fromisoformat(iso).strftime("%Y-%m-%d %H:%M:%S")
    except ValueError:
        return iso[:19]


def _wall_seconds(start_iso: str, end_iso: str) -> float:
    """Seconds between two of the journal's ISO wall times (NaN if either is missing)."""
    try:
        return (datetime.fromisoformat(end_iso) - datetime.fromisoformat(start_iso)) \
            .total_seconds()
    except (TypeError, ValueError):
        return float("nan")


def _sim(run: dict[str, Any]) -> bool:
    """Whether the run's ROS stamps are sim time (a simulator's clock, not the wall clock)."""
    stamp = run.get("submitted_stamp") or run.get("started_stamp") or 0.0
    return not math.isnan(stamp) and is_sim_stamp(stamp)


def _duration(run: dict[str, Any]) -> str:
    """The run's duration from its start to its end, on both clocks: the same instants as its
    final status and its message (``89.0 s sim (29.9 s wall)``; ``29.9 s wall`` without sim)."""
    start, end = float(run.get("started_stamp") or 0), float(run.get("ended_stamp") or 0)
    wall = _wall_seconds(run.get("started", ""), run.get("ended", ""))
    if str(run.get("message", "")).startswith(RESTARTED) and start:
        # ended by the next scheduler: its end is on another clock (a relaunched simulator
        # starts its time over), so only the wall time to that end says anything
        return f"{seconds(wall, WALL)} (until the restart)"
    if start and end and end >= start:
        return span(end - start, wall, _sim(run))
    return "-"


def _candidate(c: Any, clock: str) -> str:
    """One robot of the journalled robot choice (JSON the scheduler wrote), one line."""
    try:
        verdict = (f"cost {seconds(c.get('cost', 0), clock)} = "
                   f"{seconds(c.get('waiting', 0), clock)} waiting + "
                   f"{seconds(c.get('duration', 0), clock)}, "
                   f"{float(c.get('path_length', 0)):.2f} m"
                   if c.get("capable") else f"not capable: {_short(c.get('message', ''))}")
        return f"{int(c.get('robot_id', 0))} {_short(c.get('name', ''))}: {verdict}"
    except (AttributeError, TypeError, ValueError, OverflowError):
        return "(a candidate the journal holds in another form)"


def _short(text: str, width: int = MESSAGE_WIDTH) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= width else text[:width - 3] + "..."


def runs_table(runs: Sequence[dict[str, Any]]) -> str:
    """One line per run: id, submitted, task, robot, state, duration (sim and wall), message.
    TypeError / ValueError for a run that is not a journal run."""
    if not isinstance(runs, Sequence) or isinstance(runs, str | bytes):
        raise TypeError(f"runs: a sequence of journal runs, not {type(runs).__name__}")
    if not runs:
        return "no runs in the journal match"
    rows = [("run", "submitted", "task", "robot", "state", "took", "message")]
    for r in (_checked(r, _RUN_FIELDS, "run") for r in runs):
        rows.append((str(r.get("run_id", "")), _when(r.get("submitted", "")),
                     f"{r.get('task_id', '')} {r.get('task_name', '')}".strip(),
                     str(r.get("robot_id", "")), str(r.get("state", "")), _duration(r),
                     _short(r.get("message", ""))))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True))
                     .rstrip() for row in rows)


def run_details(run: dict[str, Any], events: Sequence[dict[str, Any]]) -> str:
    """One run: its fields, its request, and every event in order. TypeError / ValueError
    for a run or an event that is not the journal's."""
    run = _checked(run, _RUN_FIELDS, "run")
    if not isinstance(events, Sequence) or isinstance(events, str | bytes):
        raise TypeError(f"events: a sequence of journal entries, not {type(events).__name__}")
    events = [_checked(e, _EVENT_FIELDS, "event") for e in events]
    lines = [f"run {run.get('run_id')}: task {run.get('task_id')} {run.get('task_name', '')} "
             f"on robot {run.get('robot_id')}, priority {run.get('priority', 0)}: "
             f"{run.get('state')}" + (f" - {run['message']}" if run.get("message") else ""),
             f"  submitted {_when(run.get('submitted', ''))}, started "
             f"{_when(run.get('started', ''))}, ended {_when(run.get('ended', ''))}, took "
             f"{_duration(run)}"]
    try:
        request = json.loads(run.get("request") or "{}")
    except (ValueError, RecursionError):  # not the JSON the scheduler writes
        request = {}
    cands = request.get("candidates") if isinstance(request, dict) else None
    if cands and isinstance(cands, list):
        lines.append("  robot selection:")
        clock = SIM if _sim(run) else WALL  # estimates are the robot's time: ROS time
        for c in cands:
            lines.append(f"    {_candidate(c, clock)}")
    lines.append("  events:")
    for e in events:
        what = e.get("event") or e.get("state") or ""
        where = f" {e['label']}" if e.get("label") else ""
        msg = f": {_short(e['message'], 100)}" if e.get("message") else ""
        lines.append(f"    {float(e.get('stamp') or 0):10.3f}  {what}{where}{msg}")
    return "\n".join(lines)
