"""First check of a ``ts_req`` request, before the database is asked anything. ROS-free.

:func:`check_ts_req` finds what is wrong with the request's own fields: an id outside the range
of its entity type, a priority outside int32, a deadline that is not a finite number of seconds
in range, override lists of different lengths, too long or naming a subtask id twice. The message
names the field (and index) and the value. Whether an id in range exists, and what the task's
subtasks are, is checked afterwards against the DB by :func:`tms_ts.prepare.prepare`.
"""
from __future__ import annotations

import math
from typing import Any

from tms_ts.deadlines import MAX_DEADLINE
from tms_ts.prepare import field_of

__all__ = ["ID_RANGES", "MAX_OVERRIDES", "check_ts_req", "request_robot_id"]

INT32_MIN, INT32_MAX = -(2 ** 31), 2 ** 31 - 1
# Longest timeout_subtask_ids / timeout_seconds: one entry per subtask type a task uses, and a
# task with more than this many types is not one anybody writes.
MAX_OVERRIDES = 100
SUBTASK_MIN, SUBTASK_MAX = 9001, 9999
# request field -> (what it names, lowest, highest); 0 is always allowed (not given / choose)
ID_RANGES: dict[str, tuple[str, int, int]] = {
    "task_id": ("a task id", 8000, 8999),
    "robot_id": ("a robot id", 2000, 2999),
    "object_id": ("an object id", 7000, 7999),
    "user_id": ("a person id", 1000, 1999),
    "place_id": ("an entity id", 1000, 9999),
}
_ZERO_MEANS = {"task_id": "missing", "robot_id": "let the system choose"}


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _seconds(value: Any, what: str, zero_ok: bool) -> str | None:
    """Why ``value`` is not a usable deadline in seconds, or None."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return f"{what} = {value!r} is not a number of seconds"
    try:
        seconds = float(value)
    except OverflowError:
        seconds = math.inf
    if zero_ok and seconds == 0:
        return None
    if not math.isfinite(seconds) or seconds <= 0 or seconds > MAX_DEADLINE:
        zero = "0 (the database's deadline) or " if zero_ok else ""
        return f"{what} = {value!r} must be {zero}> 0 and <= {MAX_DEADLINE:g} s"
    return None


def _sequence(req: Any, name: str) -> tuple[list[Any] | None, str | None]:
    value = field_of(req, name, None)
    if value is None:
        return [], None
    if isinstance(value, str | bytes | dict) or not hasattr(value, "__len__"):
        return None, f"{name} must be a list, got {type(value).__name__}"
    if len(value) > MAX_OVERRIDES:
        return None, f"{name} has {len(value)} entries; at most {MAX_OVERRIDES}"
    return list(value), None


def check_ts_req(req: Any) -> str | None:
    """Why the ts_req request ``req`` (a message, or a dict of its fields) cannot be accepted,
    or None if its fields are well-formed. Fields left out count as 0 / empty."""
    for name, (what, lo, hi) in ID_RANGES.items():
        value = field_of(req, name, 0)
        if value is None:
            value = 0
        if not _is_int(value):
            return f"{name} = {value!r} is not an integer id"
        if value != 0 and not lo <= value <= hi:
            zero = _ZERO_MEANS.get(name, "not given")
            return f"{name} {value} is not {what}: use {lo}..{hi} (0 = {zero})"
    priority = field_of(req, "priority", 0)
    if priority is not None and (not _is_int(priority) or not INT32_MIN <= priority <= INT32_MAX):
        return f"priority = {priority!r} must be an integer in {INT32_MIN}..{INT32_MAX}"
    run_timeout = field_of(req, "run_timeout", 0.0)
    problem = _seconds(0.0 if run_timeout is None else run_timeout, "run_timeout", zero_ok=True)
    if problem:
        return problem
    ids, problem = _sequence(req, "timeout_subtask_ids")
    if problem:
        return problem
    seconds, problem = _sequence(req, "timeout_seconds")
    if problem:
        return problem
    assert ids is not None and seconds is not None
    if len(ids) != len(seconds):
        return (f"timeout_subtask_ids has {len(ids)} entries but timeout_seconds has "
                f"{len(seconds)}: give one deadline per subtask id")
    seen: dict[int, int] = {}
    for i, (sid, secs) in enumerate(zip(ids, seconds, strict=True)):
        if not _is_int(sid) or not SUBTASK_MIN <= sid <= SUBTASK_MAX:
            return f"timeout_subtask_ids[{i}] = {sid!r} is not a subtask id " \
                   f"({SUBTASK_MIN}..{SUBTASK_MAX})"
        if sid in seen:
            return f"timeout_subtask_ids[{i}] = {sid} is given twice (also at [{seen[sid]}])"
        seen[sid] = i
        problem = _seconds(secs, f"timeout_seconds[{i}]", zero_ok=False)
        if problem:
            return problem
    return None


def request_robot_id(req: Any) -> int:
    """The request's robot_id for a rejection's response (0 if it is not an int32)."""
    value = field_of(req, "robot_id", 0)
    return value if _is_int(value) and INT32_MIN <= value <= INT32_MAX else 0
