"""Task strings of ROS-TMS: Reverse Polish Notation over subtask blocks. Pure Python.

A task string such as ``9001$oid 9002$oid + 9003$uid +`` is read left to right: a subtask block
(``id$arg$arg...``) is pushed, ``+`` joins the two operands before it in series, ``|`` in
parallel. The result is a tree of :class:`Subtask`, :class:`Series` and :class:`Parallel`.

Same-kind nesting is flattened (a series of series is one series), other nesting is kept to any
depth. Everything here is iterative, so neither long nor deeply nested strings hit Python's
recursion limit, and parsing is linear in the number of tokens.
"""
from __future__ import annotations

import math
import numbers
import re
from collections import deque
from dataclasses import dataclass, field
from typing import Union

__all__ = [
    "PLACEHOLDERS", "SUBTASK_ID_MIN", "SUBTASK_ID_MAX", "Node", "Parallel", "RpnError", "Series",
    "Subtask", "bind", "check_subtasks", "format_number", "leaves", "parse", "placeholders",
    "to_rpn",
]

# argument placeholders filled from the request: object, user, place, robot
PLACEHOLDERS = frozenset(("oid", "uid", "pid", "rid"))
SUBTASK_ID_MIN, SUBTASK_ID_MAX = 9001, 9999
SERIES_OP, PARALLEL_OP = "+", "|"

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII).fullmatch
_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_]*", re.ASCII).fullmatch
_NON_FINITE = frozenset(("nan", "inf", "infinity"))
_SHOWN = 40  # characters of a token quoted in an error message


def _show(text: str) -> str:
    """A token quoted for a message, shortened so a huge token cannot flood a log line."""
    if len(text) > _SHOWN:
        text = text[:_SHOWN] + "..."
    return repr(text)


class RpnError(ValueError):
    """A task string (or a binding) that cannot be used; names the token and its position.

    ``position`` is the 1-based index of the token in the string (0 when the problem is the
    string as a whole), ``token`` its text, ``reason`` the message without the location.
    """

    def __init__(self, reason: str, token: str = "", position: int = 0) -> None:
        self.reason, self.token, self.position = reason, token, position
        where = f"token {position} {_show(token)}: " if position > 0 else ""
        super().__init__(where + reason)


@dataclass(frozen=True, slots=True)
class Subtask:
    """One subtask block: ``subtask_id`` with its arguments (a str argument is a placeholder).

    ``position`` (1-based token index in the parsed string) is for messages only and does not
    take part in equality.
    """

    subtask_id: int
    args: tuple[float | str, ...]
    position: int = field(default=0, compare=False)


@dataclass(frozen=True, slots=True)
class Series:
    """Children run one after the other."""

    children: tuple[Node, ...]


@dataclass(frozen=True, slots=True)
class Parallel:
    """Children run at the same time; done when all are done."""

    children: tuple[Node, ...]


Node = Union[Subtask, Series, Parallel]


class _Group:
    """A container under construction on the parse stack (mutable, merged in place)."""

    __slots__ = ("parallel", "children", "first")

    def __init__(self, parallel: bool, children: deque, first: int) -> None:
        self.parallel, self.children, self.first = parallel, children, first


def format_number(value: float) -> str:
    """A number as it is written in a task string: integral values without '.0'; else repr."""
    if value.is_integer() and abs(value) < 1e16:
        return str(int(value))
    return repr(float(value))


def _argument(text: str, index: int, token: str, position: int) -> float | str:
    if not text:
        raise RpnError(f"argument {index} is empty (two '$' in a row or a trailing '$')",
                       token, position)
    if text in PLACEHOLDERS:
        return text
    if _NUMBER(text):
        value = float(text)
        if not math.isfinite(value):
            raise RpnError(f"argument {index} {_show(text)} is out of range (not a finite number)",
                           token, position)
        return value
    if text.lower().lstrip("+-") in _NON_FINITE:
        raise RpnError(f"argument {index} {_show(text)} is not a finite number", token, position)
    if _WORD(text):
        raise RpnError(f"argument {index}: unknown placeholder {_show(text)} "
                       "(use oid, uid, pid, rid or a number)", token, position)
    raise RpnError(f"argument {index} {_show(text)} is not a number", token, position)


def _operand(token: str, position: int) -> Subtask:
    if "$" not in token:
        if token.isascii() and token.isdigit():
            raise RpnError("subtask block needs at least one argument (e.g. 9001$oid)",
                           token, position)
        raise RpnError("unknown token: neither a subtask block (id$arg...) nor an operator "
                       "('+' series, '|' parallel)", token, position)
    parts = token.split("$")
    head = parts[0]
    if not head:
        raise RpnError("subtask block has no subtask id before '$'", token, position)
    if not (head.isascii() and head.isdigit()):
        raise RpnError(f"subtask id {_show(head)} is not an integer", token, position)
    subtask_id = int(head)
    if not SUBTASK_ID_MIN <= subtask_id <= SUBTASK_ID_MAX:
        raise RpnError(f"subtask id {subtask_id} is outside {SUBTASK_ID_MIN}-{SUBTASK_ID_MAX}",
                       token, position)
    args = tuple(_argument(a, i, token, position) for i, a in enumerate(parts[1:], 1))
    return Subtask(subtask_id, args, position)


def _first(item: Subtask | _Group) -> int:
    return item.position if isinstance(item, Subtask) else item.first


def _join(parallel: bool, left: Subtask | _Group, right: Subtask | _Group) -> _Group:
    """Join two stack items, flattening same-kind groups (merging the smaller into the larger,
    so a long chain costs O(n log n) at worst instead of O(n^2))."""
    # a one-child series (from the one-operand '+') only marks a one-subtask task: unwrap it
    if isinstance(left, _Group) and not left.parallel and len(left.children) == 1:
        left = left.children[0]
    if isinstance(right, _Group) and not right.parallel and len(right.children) == 1:
        right = right.children[0]
    left_same = isinstance(left, _Group) and left.parallel == parallel
    right_same = isinstance(right, _Group) and right.parallel == parallel
    if left_same and right_same:
        if len(left.children) >= len(right.children):
            left.children.extend(right.children)
            return left
        right.children.extendleft(reversed(left.children))
        right.first = left.first
        return right
    if left_same:
        left.children.append(right)
        return left
    if right_same:
        right.children.appendleft(left)
        right.first = _first(left)
        return right
    return _Group(parallel, deque((left, right)), _first(left))


def _freeze(root: Subtask | _Group) -> Node:
    """Turn the parse result into frozen nodes, children before parents (no recursion)."""
    if isinstance(root, Subtask):
        return root
    order: list[_Group] = []
    todo = [root]
    while todo:
        group = todo.pop()
        order.append(group)
        todo.extend(c for c in group.children if isinstance(c, _Group))
    frozen: dict[int, Node] = {}
    for group in reversed(order):
        kids = tuple(frozen.pop(id(c)) if isinstance(c, _Group) else c for c in group.children)
        frozen[id(group)] = Parallel(kids) if group.parallel else Series(kids)
    return frozen[id(root)]


def _describe(item: Subtask | _Group) -> str:
    """A short description of a leftover stack item for the 'left over' message."""
    if isinstance(item, Subtask):
        return f"{_show(to_rpn(item))} (token {item.position})"
    kind = "parallel" if item.parallel else "series"
    return f"a {kind} block starting at token {item.first}"


def parse(text: str, known_ids: set[int] | None = None) -> Node:
    """Parse a task string into a tree; :class:`RpnError` names the offending token.

    ``9001$oid +`` (one operand and ``+``) is a series of one; a lone subtask block is a
    one-subtask task. With ``known_ids`` every subtask id must also be one of them.
    """
    if not isinstance(text, str):
        raise RpnError(f"task string must be a str, not {type(text).__name__}")
    tokens = text.split()
    if not tokens:
        raise RpnError("task string is empty (no tokens)")
    stack: list[Subtask | _Group] = []
    push, pop = stack.append, stack.pop
    for position, token in enumerate(tokens, 1):
        if token == SERIES_OP or token == PARALLEL_OP:
            parallel = token == PARALLEL_OP
            if len(stack) >= 2:
                right = pop()
                push(_join(parallel, pop(), right))
            elif len(stack) == 1 and not parallel:
                top = pop()
                if isinstance(top, _Group) and not top.parallel:
                    push(top)  # already a series
                else:
                    push(_Group(False, deque((top,)), _first(top)))
            elif parallel:
                raise RpnError(f"operator '|' needs two operands, the stack holds {len(stack)}",
                               token, position)
            else:
                raise RpnError("operator '+' needs an operand, the stack is empty",
                               token, position)
        else:
            push(_operand(token, position))
    if len(stack) > 1:
        shown = ", ".join(_describe(item) for item in stack[:5])
        more = ", ..." if len(stack) > 5 else ""
        first = stack[0]
        raise RpnError(f"{len(stack)} operands left over: {shown}{more}; join them with '+' "
                       "(series) or '|' (parallel)",
                       tokens[_first(first) - 1],
                       _first(first))
    tree = _freeze(stack[0])
    if known_ids is not None:
        check_subtasks(tree, known_ids)
    return tree


def leaves(node: Node) -> list[Subtask]:
    """The subtasks of ``node`` in reading (execution-start) order."""
    out: list[Subtask] = []
    todo = [node]
    while todo:
        item = todo.pop()
        if isinstance(item, Subtask):
            out.append(item)
        else:
            todo.extend(reversed(item.children))
    return out


def placeholders(node: Node) -> set[str]:
    """The placeholder names (oid, uid, pid, rid) used anywhere in ``node``."""
    return {a for leaf in leaves(node) for a in leaf.args if isinstance(a, str)}


def check_subtasks(node: Node, known: set[int]) -> None:
    """Raise :class:`RpnError` for the first subtask whose id is not in ``known``."""
    for leaf in leaves(node):
        if leaf.subtask_id not in known:
            raise RpnError(f"unknown subtask id {leaf.subtask_id}: not in the database",
                           to_rpn(leaf), leaf.position)


def _map_leaves(node: Node, fn) -> Node:
    """Rebuild ``node`` with every leaf replaced by ``fn(leaf)`` (children before parents)."""
    if isinstance(node, Subtask):
        return fn(node)
    order: list[Series | Parallel] = []
    todo = [node]
    while todo:
        item = todo.pop()
        order.append(item)
        todo.extend(c for c in item.children if not isinstance(c, Subtask))
    done: dict[int, Node] = {}
    for item in reversed(order):
        kids = tuple(fn(c) if isinstance(c, Subtask) else done.pop(id(c)) for c in item.children)
        done[id(item)] = type(item)(kids)
    return done[id(node)]


def bind(node: Node, values: dict[str, float]) -> Node:
    """Replace the placeholders by numbers from ``values`` (keys oid, uid, pid, rid).

    A placeholder without a (finite, numeric) value raises :class:`RpnError` naming it and its
    token.
    """
    checked: dict[str, float] = {}
    for name in placeholders(node):
        value = values.get(name)
        if value is None:
            continue  # reported with its token below
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
        number = float(value) if ok else math.nan
        if not math.isfinite(number):
            leaf = next(s for s in leaves(node) if name in s.args)
            raise RpnError(f"value {value!r} for placeholder {name!r} is not a finite number",
                           to_rpn(leaf), leaf.position)
        checked[name] = number

    def fill(leaf: Subtask) -> Subtask:
        if not any(isinstance(a, str) for a in leaf.args):
            return leaf
        args = []
        for a in leaf.args:
            if isinstance(a, str):
                if a not in checked:
                    raise RpnError(f"placeholder {a!r} has no value", to_rpn(leaf),
                                   leaf.position)
                a = checked[a]
            args.append(a)
        return Subtask(leaf.subtask_id, tuple(args), leaf.position)

    return _map_leaves(node, fill)


def _token(leaf: Subtask) -> str:
    return "$".join([str(leaf.subtask_id)]
                    + [a if isinstance(a, str) else format_number(a) for a in leaf.args])


def to_rpn(node: Node) -> str:
    """The canonical task string of ``node``: ``parse(to_rpn(t)) == t`` for parsed trees."""
    out: list[str] = []
    todo: list[Node | str] = [node]
    while todo:
        item = todo.pop()
        if isinstance(item, str):
            out.append(item)
        elif isinstance(item, Subtask):
            out.append(_token(item))
        else:
            op = PARALLEL_OP if isinstance(item, Parallel) else SERIES_OP
            kids = item.children
            if not kids:
                raise RpnError(f"empty {type(item).__name__.lower()} has no task string")
            # emits c1 c2 op c3 op ... cn op (a lone child gets its op too: 'c1 +')
            for child in reversed(kids[1:]):
                todo.append(op)
                todo.append(child)
            if len(kids) == 1:
                todo.append(op)
            todo.append(kids[0])
    return " ".join(out)
