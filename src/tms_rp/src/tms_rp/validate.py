"""First check of an ``rp_cmd`` request, before anything is looked up or moved. ROS-free.

:func:`check_rp_cmd` finds what is wrong with the request itself (unknown robot or command, an
argument list of the wrong size or with NaN/inf, an explicit pose missing x, y or theta) and
says which field, position and value; the request is then answered ``result 0`` without
touching the DB or the robot. What needs the DB (does 7099 exist, is the object placed) stays
with :class:`tms_rp.commands.RobotPlanning`.
"""
from __future__ import annotations

import math
import reprlib
from collections.abc import Collection, Mapping
from typing import Any

from tms_rp.robots import GIVE, GRASP, MOVE, SENSING, SUBTASK_NAMES

__all__ = ["COMMANDS", "MAX_ARGS", "check_rp_cmd"]

# Most arguments of one rp_cmd: the journal keeps at most 64 per subtask event, and no subtask
# takes more than a handful (sensing: one id per entity to look at).
MAX_ARGS = 64
# the subtask ids robot planning knows, with their names (a robot may still not support one)
COMMANDS: Mapping[int, str] = SUBTASK_NAMES
EXPLICIT_POSE = -1.0  # move's first argument for "-1 x y theta"
ID_MIN, ID_MAX = 1000, 9999

# subtask -> (what its one argument must be, the id thousand it must lie in; 0 = any entity)
_ONE_ID = {GRASP: ("an object id", 7), GIVE: ("a person id", 1)}


def _label(command: int) -> str:
    name = SUBTASK_NAMES.get(command)
    return f"{name} ({command})" if name else f"command {command}"


def _known(items: Mapping[int, Any] | Collection[int]) -> str:
    def text(v: Any) -> str:
        return v if isinstance(v, str) else reprlib.repr(v)

    if isinstance(items, Mapping):
        return ", ".join(f"{text(k)} {text(v)}" for k, v in sorted(items.items()))
    return ", ".join(text(k) for k in sorted(items))


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _entity_id(value: float, position: int, what: str = "an entity id", kind: int = 0
               ) -> str | None:
    """Why ``value`` (arg[position]) is not an id of the given thousand, or None."""
    if value != math.floor(value) or not ID_MIN <= value <= ID_MAX:
        return f"arg[{position}] = {value!r} is not {what} (an integer {ID_MIN}..{ID_MAX})"
    if kind and int(value) // 1000 != kind:
        return f"arg[{position}] = {int(value)} is not {what} ({kind}xxx)"
    return None


def check_rp_cmd(command: Any, robot_id: Any, args: Any,
                 known_robots: Mapping[int, Any] | Collection[int],
                 known_commands: Mapping[int, Any] | Collection[int]) -> str | None:
    """Why the request ``(command, robot_id, args)`` cannot run, or None if it may.

    ``known_robots`` / ``known_commands`` are the ids this planner serves (a mapping's values,
    e.g. names, are listed in the message). The message begins with the command and names the
    field (``robot_id``, ``command``, ``arg[i]``) and its value.
    """
    # reprlib: a value nested 5000 deep has no repr (RecursionError); this one is cut short
    what = _label(command) if _is_int(command) else f"command {reprlib.repr(command)}"
    if not _is_int(robot_id) or robot_id not in known_robots:
        return f"{what}: unknown robot id {reprlib.repr(robot_id)}: this planner drives " \
               f"{_known(known_robots) or 'no robot'}"
    if not _is_int(command) or command not in known_commands:
        return f"unknown command {reprlib.repr(command)} for robot {robot_id} (known: " \
               f"{_known(known_commands) or 'none'})"
    if isinstance(args, str | bytes) or not hasattr(args, "__len__"):
        return f"{what}: arg must be a list of numbers, got {type(args).__name__}"
    if len(args) > MAX_ARGS:
        return f"{what}: arg has {len(args)} values; at most {MAX_ARGS}"
    values: list[float] = []
    for i, a in enumerate(args):
        if isinstance(a, bool) or not isinstance(a, int | float):
            return f"{what}: arg[{i}] = {reprlib.repr(a)} is not a number"
        try:
            v = float(a)
        except OverflowError:  # an int too big for a float
            v = math.inf
        if not math.isfinite(v):
            return f"{what}: arg[{i}] = {a!r} is not finite"
        values.append(v)
    problem = _check_arity(command, values)
    return f"{what}: {problem}" if problem else None


def _check_arity(command: int, args: list[float]) -> str | None:
    """The arguments each subtask takes (see tms_rp.goals and tms_rp.commands)."""
    if command == MOVE:
        if not args:
            return "no argument: expected an entity id, or -1 followed by x, y, theta"
        if args[0] == EXPLICIT_POSE:
            if len(args) != 4:
                missing = ("x", "y", "theta")[len(args) - 1:]
                detail = f"{', '.join(missing)} missing" if missing else \
                    f"{len(args) - 4} value(s) too many"
                return f"an explicit pose is -1 followed by x, y, theta: got {len(args) - 1} " \
                       f"value(s) after -1 ({detail})"
            return None
        if len(args) != 1:
            return f"expected one entity id (or -1 x y theta), got {len(args)} arguments"
        return _entity_id(args[0], 0)
    if command in _ONE_ID:
        what, kind = _ONE_ID[command]
        if len(args) != 1:
            return f"expected one argument, {what}; got {len(args)}"
        return _entity_id(args[0], 0, what, kind)
    if command == SENSING:  # any number of entity ids (none: the robot itself)
        for i, a in enumerate(args):
            problem = _entity_id(a, i)
            if problem:
                return problem
    return None
