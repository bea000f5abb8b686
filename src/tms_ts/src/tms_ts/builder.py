"""From a bound task tree to a SMACH state machine of rp_cmd ServiceStates.

The layout (labels, nesting, transitions) is computed once by :func:`plan`, which the script
emitter shares, so a built machine and an emitted script have exactly the same structure.

Labels: a subtask's label is its DB name (``move``), made unique across the whole machine
(``move``, ``move_2``, ...); containers are ``series``/``parallel`` numbered the same way; a
subtask id without a name gets ``subtask_<id>``. Series transitions follow the paper's script:
``succeeded`` goes to the next state, the last state's ``succeeded``/``aborted`` end the series;
outcomes not listed fall through to the container outcome of the same name (smach's implicit
terminal transitions), so an abort or preempt anywhere ends the series with that outcome.
"""
from __future__ import annotations

import gc
import math
import re
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from tms_ts import clocks, rpn
from tms_ts.containers import OUTCOMES, parallel, series
from tms_ts.rpn import Parallel, RpnError, Series, Subtask
from tms_ts.smach_compat import smach

__all__ = ["Block", "Machine", "Plan", "build", "plan", "series_transitions"]

INT32_MAX = 2**31 - 1
MAX_LABEL = 40  # characters of a DB name kept in a label (labels end up in generated code)
# smach's construction stack is global and not safe across threads: one build at a time
_BUILD_LOCK = threading.RLock()


@dataclass
class Block:
    """One container of the layout; ``children`` are (label, Subtask or Block) in order."""

    parallel: bool
    label: str | None  # None for the root series
    children: list[tuple[str, Subtask | Block]] = field(default_factory=list)


@dataclass
class Plan:
    """The layout of a machine: ``blocks`` in pre-order (``blocks[0]`` is the root series)."""

    blocks: list[Block]
    labels: list[str]
    leaves: dict[str, Subtask]

    @property
    def root(self) -> Block:
        return self.blocks[0]


@dataclass
class Machine:
    """A built task: ``sm`` the root StateMachine, leaf ``labels`` in order, ``leaves`` label ->
    Subtask, ``total`` the number of subtasks."""

    sm: Any
    labels: list[str]
    leaves: dict[str, Subtask]
    total: int


def _base_label(name: str | None, subtask_id: int) -> str:
    # labels become smach paths and Python literals: keep them to identifier characters
    text = re.sub(r"[^A-Za-z0-9_]+", "_", str(name or "")).strip("_")[:MAX_LABEL]
    return text or f"subtask_{subtask_id}"


class _Labeller:
    """Unique labels across one machine; the container outcomes are never labels."""

    def __init__(self) -> None:
        self.used: set[str] = set(OUTCOMES)
        self.next: dict[str, int] = {}

    def __call__(self, base: str) -> str:
        if base not in self.used:
            self.used.add(base)
            return base
        n = self.next.get(base, 2)
        while f"{base}_{n}" in self.used:
            n += 1
        self.next[base] = n + 1
        label = f"{base}_{n}"
        self.used.add(label)
        return label


def _check_leaf(leaf: Subtask) -> None:
    sid, args = leaf.subtask_id, leaf.args
    if (type(sid) is int and rpn.SUBTASK_ID_MIN <= sid <= rpn.SUBTASK_ID_MAX and args
            and all(type(a) is float and math.isfinite(a) for a in args)):
        return  # the usual case, checked cheaply
    token = leaf.token or "$".join([str(sid)] + [str(a) for a in args])
    if isinstance(sid, bool) or not isinstance(sid, int) or not (
            rpn.SUBTASK_ID_MIN <= sid <= rpn.SUBTASK_ID_MAX):
        raise RpnError(f"subtask id {sid!r} is outside "
                       f"{rpn.SUBTASK_ID_MIN}-{rpn.SUBTASK_ID_MAX}", token, leaf.position)
    if not args:
        raise RpnError("subtask block needs at least one argument", token, leaf.position)
    for i, a in enumerate(args, 1):
        if isinstance(a, str):
            raise RpnError(f"argument {i}: placeholder {a!r} is not bound (bind the request's "
                           "values before building)", token, leaf.position)
        if isinstance(a, bool) or not isinstance(a, int | float) or not math.isfinite(a):
            raise RpnError(f"argument {i} {a!r} is not a finite number", token, leaf.position)


def plan(tree: rpn.Node, names: dict[int, str]) -> Plan:
    """Lay ``tree`` out as containers with unique labels (iterative).

    The root is always a series: a lone subtask or a parallel block becomes its only child.
    Raises :class:`~tms_ts.rpn.RpnError` for unbound placeholders, bad ids, empty blocks and
    trees over :data:`tms_ts.rpn.LIMITS` (SMACH executes and preempts nested containers
    recursively, so depth is bounded here even for trees made by hand); TypeError for
    ``names`` that is not a mapping.
    """
    if not isinstance(tree, Subtask | Series | Parallel):
        raise RpnError(f"not a task tree node: {type(tree).__name__}")
    if not isinstance(names, Mapping):
        raise TypeError(f"names must be a mapping of subtask id -> name, "
                        f"not {type(names).__name__}")
    rpn.check_limits(tree)
    label = _Labeller()
    root = Block(False, None)
    top = tree.children if isinstance(tree, Series) else (tree,)
    if not top:
        raise RpnError("the task has no subtasks (empty series)")
    blocks = [root]
    labels: list[str] = []
    leaves: dict[str, Subtask] = {}
    todo: list[tuple[rpn.Node, Block]] = [(child, root) for child in reversed(top)]
    while todo:
        node, parent = todo.pop()
        if isinstance(node, Subtask):
            _check_leaf(node)
            name = label(_base_label(names.get(node.subtask_id), node.subtask_id))
            parent.children.append((name, node))
            labels.append(name)
            leaves[name] = node
        elif isinstance(node, Series | Parallel):
            kind = isinstance(node, Parallel)
            if not node.children:
                raise RpnError(f"empty {'parallel' if kind else 'series'} block")
            block = Block(kind, label("parallel" if kind else "series"))
            parent.children.append((block.label, block))
            blocks.append(block)
            todo.extend((child, block) for child in reversed(node.children))
        else:
            raise RpnError(f"not a task tree node: {type(node).__name__}")
    return Plan(blocks, labels, leaves)


def series_transitions(labels: list[str], index: int) -> dict[str, str]:
    """Transitions of the ``index``-th state of a series with these child labels."""
    if isinstance(labels, str | bytes) or not isinstance(labels, Sequence):
        raise TypeError(f"labels must be a list of labels, not {type(labels).__name__}")
    if isinstance(index, bool) or not isinstance(index, int):
        raise TypeError(f"index must be an integer, not {type(index).__name__}")
    if not 0 <= index < len(labels):
        shown = index if abs(index) <= INT32_MAX else "beyond int32"
        raise ValueError(f"index {shown} is not a state of a series of {len(labels)}")
    if index + 1 < len(labels):
        return {"succeeded": labels[index + 1]}
    return {"succeeded": "succeeded", "aborted": "aborted"}


def build(tree: rpn.Node, robot_id: int, names: dict[int, str], *, service_name: str = "rp_cmd",
          observer: Any = None, wait_timeout: float | None = 5.0,
          call_timeout: float | None = 60.0) -> Machine:
    """Build the SMACH machine of a bound task tree for ``robot_id``.

    ``names`` maps subtask ids to DB names (for labels). Every leaf becomes
    ``ServiceState(service_name, rp_cmd, request=rp_cmdRequest(id, robot_id, [args]))``.
    """
    from tms_msg_rp.srv import rp_cmd, rp_cmdRequest
    from tms_ts.service_state import ServiceState

    if isinstance(robot_id, bool) or not isinstance(robot_id, int) or not (
            0 <= robot_id <= INT32_MAX):
        raise ValueError(f"robot_id {robot_id!r} is not a valid id")
    if not isinstance(service_name, str) or not service_name:
        raise ValueError(f"service_name {service_name!r:.60} is not a service name")
    for what, value in (("wait_timeout", wait_timeout), ("call_timeout", call_timeout)):
        # what ServiceState accepts (None: no bound), checked here so that a bad one is a
        # ValueError/TypeError (ServiceState raises smach's InvalidStateError, or OverflowError
        # for 10**400)
        seconds = 0.0 if value is None else clocks.real(value, what, "a number of seconds")
        if math.isnan(seconds) or seconds < 0:
            raise ValueError(f"{what} {seconds!r} must be a number of seconds >= 0 or None")

    def leaf_state(label: str, leaf: Subtask) -> Any:
        request = rp_cmdRequest(leaf.subtask_id, robot_id, [float(a) for a in leaf.args])
        return ServiceState(service_name, rp_cmd, request=request, observer=observer,
                            label=label, wait_timeout=wait_timeout, call_timeout=call_timeout)

    with _BUILD_LOCK:
        # many small objects: the cyclic GC would rescan them again and again (doubling the
        # build time of a long task); nothing built here is garbage
        gc_was_enabled = gc.isenabled()
        gc.disable()
        try:
            return _construct(plan(tree, names), leaf_state)
        finally:
            if gc_was_enabled:
                gc.enable()


def _construct(layout: Plan, leaf_state: Callable[[str, Subtask], Any]) -> Machine:
    made: dict[int, Any] = {}
    # children before parents, each container opened on its own (no deep `with` nesting)
    for block in reversed(layout.blocks):
        container = parallel() if block.parallel else series()
        states = [(lbl, leaf_state(lbl, c) if isinstance(c, Subtask) else made.pop(id(c)))
                  for lbl, c in block.children]
        with container:
            if block.parallel:
                for lbl, state in states:
                    smach.Concurrence.add(lbl, state)
            else:
                order = [lbl for lbl, _ in states]
                for i, (lbl, state) in enumerate(states):
                    smach.StateMachine.add(lbl, state,
                                           transitions=series_transitions(order, i))
        made[id(block)] = container
    return Machine(made[id(layout.root)], layout.labels, layout.leaves, len(layout.labels))
