"""From a task request to a bound task tree, checked against the database. ROS-free.

Everything that can be wrong with a request is found here, before anything starts, and reported
as a :class:`RequestError` naming the id, token or position.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from tms_ts import deadlines, rpn

# placeholder -> (request field, entity type it must name; None = any entity)
PLACEHOLDERS: dict[str, tuple[str, str | None]] = {
    "oid": ("object_id", "object"),
    "uid": ("user_id", "person"),
    "pid": ("place_id", None),
    "rid": ("robot_id", "robot"),
}
# request fields that name an entity, and the type that entity must have
ID_FIELDS: dict[str, str | None] = {
    "robot_id": "robot", "object_id": "object", "user_id": "person", "place_id": None}


class RequestError(ValueError):
    """A request that cannot run; the message says which part is wrong."""


class Lookup(Protocol):
    """What :func:`prepare` needs from the database."""

    def definition(self, entity_id: int) -> Any | None:
        """The ID-table row of ``entity_id`` (fields type, name, etcdata), or None."""

    def subtask_names(self) -> dict[int, str]:
        """Every subtask id in the database and its name."""

    # optional: ``subtask_deadlines() -> dict[int, float]``, the DB's deadline per subtask id;
    # ``subtasks() -> (names, deadlines)``, both from one read (then used instead of the two)


@dataclass
class PreparedTask:
    """A request that passed every check, ready to build and run."""

    task_id: int
    task_name: str
    robot_id: int
    rpn: str
    tree: Any
    names: dict[int, str]
    bindings: dict[str, float]
    candidates: list[Any] = field(default_factory=list)  # robot selection, when robot_id was 0
    deadlines: deadlines.Deadlines = field(default_factory=lambda: deadlines.Deadlines())


def field_of(record: Any, name: str, default: Any = None) -> Any:
    """Read ``name`` from a dict or a message."""
    if isinstance(record, dict):
        return record.get(name, default)
    return getattr(record, name, default)


def prepare(request: Any, lookup: Lookup,
            robot_chooser: Callable[..., tuple[int, list[Any]]] | None = None) -> PreparedTask:
    """Check ``request`` (a ts_req request or anything with its fields) and bind its task.

    With ``robot_id`` 0, ``robot_chooser(request, prepared, tree_for)`` picks the robot:
    ``tree_for(robot_id)`` is the task bound for that robot; it returns (robot id, candidates)
    or raises RequestError. Deadlines are resolved from the DB (``lookup.subtask_deadlines``)
    and the request's overrides.
    """
    task_id = int(field_of(request, "task_id", 0))
    if task_id == 0:
        raise RequestError("task_id is missing (0)")
    task = lookup.definition(task_id)
    if task is None or field_of(task, "type") != "task":
        raise RequestError(f"unknown task {task_id}: no task with that id in the database")
    task_name = field_of(task, "name", "") or f"task_{task_id}"
    text = field_of(task, "etcdata", "") or ""
    try:
        tree = rpn.parse(text)
    except rpn.RpnError as exc:
        raise RequestError(f"task {task_id} ({task_name}): {exc}") from None

    both = getattr(lookup, "subtasks", None)  # one DB read instead of two, when it can
    names, db_deadlines = both() if both is not None else (lookup.subtask_names(), None)
    try:
        rpn.check_subtasks(tree, set(names))
    except rpn.RpnError as exc:
        raise RequestError(f"task {task_id} ({task_name}): {exc}") from None

    for fname, etype in ID_FIELDS.items():
        value = int(field_of(request, fname, 0))
        if value == 0:
            continue
        entity = lookup.definition(value)
        if entity is None:
            raise RequestError(f"unknown {fname.replace('_id', '')} {value}: "
                               "no entity with that id in the database")
        if etype is not None and field_of(entity, "type") != etype:
            raise RequestError(f"{fname} {value} is a {field_of(entity, 'type')}, "
                               f"not a {etype}")

    robot_id = int(field_of(request, "robot_id", 0))
    prepared = PreparedTask(task_id, task_name, robot_id, text, tree, names, {})

    def bindings_for(rid: int) -> dict[str, float]:
        out: dict[str, float] = {}
        for ph in sorted(rpn.placeholders(tree)):
            fname, _ = PLACEHOLDERS[ph]
            value = rid if fname == "robot_id" else int(field_of(request, fname, 0))
            if value == 0:
                raise RequestError(f"task {task_id} ({task_name}) needs {fname} for placeholder "
                                   f"'{ph}', but the request leaves it 0")
            out[ph] = float(value)
        return out

    def tree_for(rid: int) -> rpn.Node:
        try:
            return rpn.bind(tree, bindings_for(rid))
        except rpn.RpnError as exc:
            raise RequestError(f"task {task_id} ({task_name}): {exc}") from None

    if robot_id == 0:
        if robot_chooser is None:
            raise RequestError("robot_id is 0 and no robot selection is configured: "
                               "name the robot that should do the task")
        # fail on the request's own gaps (a missing object id) before asking any robot
        bindings_for(-1)
        robot_id, prepared.candidates = robot_chooser(request, prepared, tree_for)
        prepared.robot_id = robot_id

    prepared.bindings = bindings_for(robot_id)
    prepared.tree = tree_for(robot_id)
    try:
        prepared.deadlines = deadlines.resolve(
            prepared.tree, _db_deadlines(lookup) if db_deadlines is None else db_deadlines,
            float(field_of(request, "run_timeout", 0.0) or 0.0),
            list(field_of(request, "timeout_subtask_ids", []) or []),
            list(field_of(request, "timeout_seconds", []) or []))
    except deadlines.DeadlineError as exc:
        raise RequestError(str(exc)) from None
    return prepared


def _db_deadlines(lookup: Lookup) -> dict[int, float]:
    get = getattr(lookup, "subtask_deadlines", None)
    return dict(get()) if get is not None else {}
