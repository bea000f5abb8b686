"""Task strings of ROS-TMS: Reverse Polish Notation over subtask blocks. Pure Python.

A task string such as ``9001$oid 9002$oid + 9003$uid +`` is read left to right: a subtask block
(``id$arg$arg...``) is pushed, ``+`` joins the two operands before it in series, ``|`` in
parallel. Tokens are separated by whitespace (as ``str.split()`` sees it). The result is a tree
of :class:`Subtask`, :class:`Series` and :class:`Parallel`.

Same-kind nesting is flattened (a series of series is one series), other nesting is kept.
Everything here is iterative and linear in the length of the string, so no input reaches
Python's recursion limit or takes more than linear time.

Limits (:data:`LIMITS`; each breach is an :class:`RpnError` naming the limit and the token
where it was crossed, e.g. ``token 131 '|': nesting deeper than 64 levels ...``):

``MAX_DEPTH`` = 64
    levels of series/parallel blocks inside one another. SMACH runs nested containers
    recursively: a preempt (cancel, deadline) walks the whole chain in one thread and is lost
    silently (smach catches the RecursionError) beyond about 600 levels; 64 keeps a wide margin
    and is far beyond any real task.
``MAX_SUBTASKS`` = 10 000
    subtask blocks in one task (building and emitting such a task takes about 1 s and 80 MB).
``MAX_PARALLEL`` = 100
    subtasks that can run at the same time (the widest point of the parallel blocks): each
    runs in a thread of its own with its own rp_cmd connection.
``MAX_TOKENS`` = 20 000 (2 x MAX_SUBTASKS)
    tokens in the string; enough for every task within MAX_SUBTASKS.
``MAX_TOKEN_CHARS`` = 1024
    characters in one token.
``MAX_ARGS`` = 32
    arguments in one subtask block.

:data:`NO_LIMITS` lifts all of them (for tools that only analyse a tree); the builder and
emitter always apply :data:`LIMITS`.
"""
from __future__ import annotations

import math
import re
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Union

from tms_ts import clocks

__all__ = [
    "LIMITS", "MAX_ARGS", "MAX_DEPTH", "MAX_PARALLEL", "MAX_SUBTASKS", "MAX_TOKENS",
    "MAX_TOKEN_CHARS", "NO_LIMITS", "PLACEHOLDERS", "SUBTASK_ID_MIN", "SUBTASK_ID_MAX", "Limits",
    "Node", "Parallel", "RpnError", "Series", "Subtask", "bind", "check_limits", "check_subtasks",
    "format_number", "leaves", "measure", "parse", "placeholders", "to_rpn", "token_of",
]

# argument placeholders filled from the request: object, user, place, robot
PLACEHOLDERS = frozenset(("oid", "uid", "pid", "rid"))
SUBTASK_ID_MIN, SUBTASK_ID_MAX = 9001, 9999
SERIES_OP, PARALLEL_OP = "+", "|"

MAX_DEPTH = 64  # levels of series/parallel blocks (see the module docstring for why)
MAX_SUBTASKS = 10_000
MAX_PARALLEL = 100  # subtasks running at the same time
MAX_TOKENS = 2 * MAX_SUBTASKS
MAX_TOKEN_CHARS = 1024
MAX_ARGS = 32

_TOKENS = re.compile(r"\S+").finditer  # the same separators as str.split()
# one optional fraction group (not '\d+\.?\d*'): no backtracking blow-up on long digit runs
_NUMBER = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII).fullmatch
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
class Limits:
    """Bounds on one task string; None lifts a bound. The defaults are the module's MAX_*."""

    depth: int | None = MAX_DEPTH
    subtasks: int | None = MAX_SUBTASKS
    parallel: int | None = MAX_PARALLEL
    tokens: int | None = MAX_TOKENS
    token_chars: int | None = MAX_TOKEN_CHARS
    args: int | None = MAX_ARGS

    def __post_init__(self) -> None:
        _check_limits_fields(self)


def _check_limits_fields(limits: object) -> None:
    """RpnError unless ``limits`` is a :class:`Limits` whose bounds are None or ints >= 0 (a
    Limits can be forged past its constructor, so :func:`check_limits` asks again)."""
    if not isinstance(limits, Limits):
        raise RpnError(f"limits must be an rpn.Limits, not {type(limits).__name__}")
    for name in _LIMIT_NAMES:
        value = getattr(limits, name, None)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                  or value < 0):
            negative = isinstance(value, int) and not isinstance(value, bool)
            got = "a negative integer" if negative else type(value).__name__
            raise RpnError(f"limits.{name} must be None or an integer >= 0, not {got}")


_LIMIT_NAMES = tuple(f.name for f in fields(Limits))
LIMITS = Limits()
NO_LIMITS = Limits(None, None, None, None, None, None)


@dataclass(frozen=True, slots=True)
class Subtask:
    """One subtask block: ``subtask_id`` with its arguments (a str argument is a placeholder).

    ``position`` (1-based token index in the parsed string) and ``token`` (its text as written)
    are for messages only and do not take part in equality.
    """

    subtask_id: int
    args: tuple[float | str, ...]
    position: int = field(default=0, compare=False)
    token: str = field(default="", compare=False, repr=False)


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
    """A container under construction on the parse stack (mutable, merged in place).

    ``depth`` counts block levels (a subtask is 0), ``width`` the subtasks that run at once,
    ``op`` the position of the operator that last changed it.
    """

    __slots__ = ("parallel", "children", "first", "depth", "width", "op")

    def __init__(self, parallel: bool, children: deque, first: int, depth: int, width: int,
                 op: int) -> None:
        self.parallel, self.children, self.first = parallel, children, first
        self.depth, self.width, self.op = depth, width, op


def _depth(item: Subtask | _Group) -> int:
    return 0 if isinstance(item, Subtask) else item.depth


def _width(item: Subtask | _Group) -> int:
    return 1 if isinstance(item, Subtask) else item.width


def format_number(value: float) -> str:
    """A number as it is written in a task string: integral values without '.0'; else repr.
    TypeError for a non-number, ValueError for one beyond float64's range."""
    value = clocks.real(value, "format_number: value")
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


def _operand(token: str, position: int, limits: Limits) -> Subtask:
    if limits.token_chars is not None and len(token) > limits.token_chars:
        raise RpnError(f"token is {len(token)} characters long, more than "
                       f"{limits.token_chars} (rpn.MAX_TOKEN_CHARS)", token, position)
    if "$" not in token:
        if token.isascii() and token.isdigit():
            raise RpnError("subtask block needs at least one argument (e.g. 9001$oid)",
                           token, position)
        raise RpnError("unknown token: neither a subtask block (id$arg...) nor an operator "
                       "('+' series, '|' parallel)", token, position)
    if limits.args is not None and token.count("$") > limits.args:
        raise RpnError(f"subtask block has {token.count('$')} arguments, more than "
                       f"{limits.args} (rpn.MAX_ARGS)", token, position)
    parts = token.split("$")
    head = parts[0]
    if not head:
        raise RpnError("subtask block has no subtask id before '$'", token, position)
    if not (head.isascii() and head.isdigit()):
        raise RpnError(f"subtask id {_show(head)} is not an integer", token, position)
    # a long digit run is out of range anyway (and int() refuses over 4300 digits)
    subtask_id = int(head) if len(head) <= 9 else None
    if subtask_id is None or not SUBTASK_ID_MIN <= subtask_id <= SUBTASK_ID_MAX:
        shown = _show(head) if subtask_id is None else subtask_id
        raise RpnError(f"subtask id {shown} is outside {SUBTASK_ID_MIN}-{SUBTASK_ID_MAX}",
                       token, position)
    args = tuple(_argument(a, i, token, position) for i, a in enumerate(parts[1:], 1))
    return Subtask(subtask_id, args, position, token)


def _first(item: Subtask | _Group) -> int:
    return item.position if isinstance(item, Subtask) else item.first


def _join(parallel: bool, left: Subtask | _Group, right: Subtask | _Group,
          op: int) -> _Group:
    """Join two stack items, flattening same-kind groups (merging the smaller into the larger,
    so a long chain costs O(n log n) at worst instead of O(n^2)); keeps depth and width."""
    # a one-child series (from the one-operand '+') only marks a one-subtask task: unwrap it
    if isinstance(left, _Group) and not left.parallel and len(left.children) == 1:
        left = left.children[0]
    if isinstance(right, _Group) and not right.parallel and len(right.children) == 1:
        right = right.children[0]
    left_same = isinstance(left, _Group) and left.parallel == parallel
    right_same = isinstance(right, _Group) and right.parallel == parallel
    # width: children of a parallel block run together, those of a series one after another
    combine = int.__add__ if parallel else max
    if left_same and right_same:
        depth, width = max(left.depth, right.depth), combine(left.width, right.width)
        if len(left.children) >= len(right.children):
            left.children.extend(right.children)
            group = left
        else:
            right.children.extendleft(reversed(left.children))
            right.first = left.first
            group = right
    elif left_same:
        left.children.append(right)
        depth, width = max(left.depth, 1 + _depth(right)), combine(left.width, _width(right))
        group = left
    elif right_same:
        right.children.appendleft(left)
        right.first = _first(left)
        depth, width = max(right.depth, 1 + _depth(left)), combine(right.width, _width(left))
        group = right
    else:
        return _Group(parallel, deque((left, right)), _first(left),
                      1 + max(_depth(left), _depth(right)), combine(_width(left), _width(right)),
                      op)
    group.depth, group.width, group.op = depth, width, op
    return group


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


def _check_group(group: _Group, token: str, position: int, limits: Limits) -> None:
    """Raise when the block just formed at operator ``token`` crosses a limit."""
    if limits.depth is not None and group.depth > limits.depth:
        raise RpnError(f"nesting deeper than {limits.depth} levels of series/parallel blocks "
                       "(rpn.MAX_DEPTH)", token, position)
    if limits.parallel is not None and group.width > limits.parallel:
        raise RpnError(f"more than {limits.parallel} subtasks would run at the same time "
                       "(rpn.MAX_PARALLEL)", token, position)


def parse(text: str, known_ids: set[int] | None = None, *, limits: Limits = LIMITS) -> Node:
    """Parse a task string into a tree; :class:`RpnError` names the offending token.

    ``9001$oid +`` (one operand and ``+``) is a series of one; a lone subtask block is a
    one-subtask task. With ``known_ids`` every subtask id must also be one of them. ``limits``
    bounds the string (see the module docstring); reading stops at the first token over one.
    """
    if not isinstance(text, str):
        raise RpnError(f"task string must be a str, not {type(text).__name__}")
    seen: list[str] = []  # token texts so far, for the 'left over' message
    stack: list[Subtask | _Group] = []
    push, pop = stack.append, stack.pop
    subtasks = 0
    for position, match in enumerate(_TOKENS(text), 1):
        token = match.group()
        if limits.tokens is not None and position > limits.tokens:
            raise RpnError(f"more than {limits.tokens} tokens (rpn.MAX_TOKENS)", token, position)
        seen.append(token)
        if token == SERIES_OP or token == PARALLEL_OP:
            parallel = token == PARALLEL_OP
            if len(stack) >= 2:
                right = pop()
                group = _join(parallel, pop(), right, position)
                _check_group(group, token, position, limits)
                push(group)
            elif len(stack) == 1 and not parallel:
                top = pop()
                if isinstance(top, _Group) and not top.parallel:
                    push(top)  # already a series
                else:
                    # a series of one; checked at the end, as a later join unwraps it again
                    push(_Group(False, deque((top,)), _first(top), 1 + _depth(top), _width(top),
                                position))
            elif parallel:
                raise RpnError(f"operator '|' needs two operands, the stack holds {len(stack)}",
                               token, position)
            else:
                raise RpnError("operator '+' needs an operand, the stack is empty",
                               token, position)
        else:
            subtasks += 1
            if limits.subtasks is not None and subtasks > limits.subtasks:
                raise RpnError(f"more than {limits.subtasks} subtasks (rpn.MAX_SUBTASKS)",
                               token, position)
            push(_operand(token, position, limits))
    if not stack:
        raise RpnError("task string is empty (no tokens)")
    if len(stack) > 1:
        shown = ", ".join(_describe(item) for item in stack[:5])
        more = ", ..." if len(stack) > 5 else ""
        first = _first(stack[0])
        raise RpnError(f"{len(stack)} operands left over: {shown}{more}; join them with '+' "
                       "(series) or '|' (parallel)", seen[first - 1], first)
    root = stack[0]
    if isinstance(root, _Group):
        _check_group(root, seen[root.op - 1], root.op, limits)
    tree = _freeze(root)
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
                           token_of(leaf), leaf.position)


def measure(node: Node) -> tuple[int, int, int]:
    """(depth, width, subtasks) of a tree, as :data:`LIMITS` counts them (iterative)."""
    if isinstance(node, Subtask):
        return 0, 1, 1
    if not isinstance(node, Series | Parallel):
        raise RpnError(f"not a task tree node: {type(node).__name__}")
    order: list[Series | Parallel] = []
    todo = [node]
    count = 0
    while todo:
        item = todo.pop()
        order.append(item)
        for c in item.children:
            if isinstance(c, Subtask):
                count += 1
            elif isinstance(c, Series | Parallel):
                todo.append(c)
            else:
                raise RpnError(f"not a task tree node: {type(c).__name__}")
    size: dict[int, tuple[int, int]] = {}  # id -> (depth, width), children before parents
    for item in reversed(order):
        kids = [(0, 1) if isinstance(c, Subtask) else size.pop(id(c)) for c in item.children]
        depth = 1 + max((d for d, _ in kids), default=0)
        widths = [w for _, w in kids]
        width = sum(widths) if isinstance(item, Parallel) else max(widths, default=0)
        size[id(item)] = (depth, width)
    depth, width = size[id(node)]
    return depth, width, count


def check_limits(node: Node, limits: Limits = LIMITS) -> None:
    """Raise :class:`RpnError` when a tree (parsed or made by hand) crosses ``limits``.

    The error names the first subtask of the block that crosses the limit (its token and
    position when it came from a task string).
    """
    _check_limits_fields(limits)
    depth, width, count = measure(node)
    if ((limits.depth is None or depth <= limits.depth)
            and (limits.parallel is None or width <= limits.parallel)
            and (limits.subtasks is None or count <= limits.subtasks)):
        return
    if limits.subtasks is not None and count > limits.subtasks:
        leaf = leaves(node)[limits.subtasks]
        raise RpnError(f"more than {limits.subtasks} subtasks (rpn.MAX_SUBTASKS)",
                       token_of(leaf), leaf.position)
    if limits.depth is not None and depth > limits.depth:
        # the first block below the limit, found top-down
        todo: list[tuple[Node, int]] = [(node, 1)]
        while todo:
            item, level = todo.pop()
            if level > limits.depth:
                inside = leaves(item)  # empty only for a hand-made empty block
                raise RpnError(f"nesting deeper than {limits.depth} levels of series/parallel "
                               "blocks (rpn.MAX_DEPTH)",
                               token_of(inside[0]) if inside else "",
                               inside[0].position if inside else 0)
            todo.extend((c, level + 1) for c in reversed(item.children)
                        if not isinstance(c, Subtask))
    # the widest point: the outermost parallel block over the limit (a block is never wider
    # than the parallel blocks around it, so one within the limit need not be entered)
    todo2: list[Node] = [node]
    while todo2:
        item = todo2.pop()
        if isinstance(item, Parallel):
            if measure(item)[1] > limits.parallel:
                leaf = leaves(item)[0]
                raise RpnError(f"more than {limits.parallel} subtasks would run at the same "
                               "time (rpn.MAX_PARALLEL)", token_of(leaf), leaf.position)
        elif isinstance(item, Series):
            todo2.extend(reversed(item.children))
    # no parallel block over it: the limit is below one subtask at a time (parallel=0)
    inside = leaves(node)
    raise RpnError(f"more than {limits.parallel} subtasks would run at the same time "
                   "(rpn.MAX_PARALLEL)", token_of(inside[0]) if inside else "",
                   inside[0].position if inside else 0)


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
    if not isinstance(node, Subtask | Series | Parallel):
        raise RpnError(f"not a task tree node: {type(node).__name__}")
    if not isinstance(values, Mapping):
        raise RpnError(f"placeholder values must be a mapping (oid, uid, pid, rid -> number), "
                       f"not {type(values).__name__}")
    checked: dict[str, float] = {}
    for name in placeholders(node):
        value = values.get(name)
        if value is None:
            continue  # reported with its token below
        try:
            number = clocks.real(value, name)
        except (TypeError, ValueError):  # not a number, or beyond float64: said below
            number = math.nan
        if not math.isfinite(number):
            leaf = next(s for s in leaves(node) if name in s.args)
            raise RpnError(f"value {value!r} for placeholder {name!r} is not a finite number",
                           token_of(leaf), leaf.position)
        checked[name] = number

    def fill(leaf: Subtask) -> Subtask:
        if not any(isinstance(a, str) for a in leaf.args):
            return leaf
        args = []
        for a in leaf.args:
            if isinstance(a, str):
                if a not in checked:
                    raise RpnError(f"placeholder {a!r} has no value", token_of(leaf),
                                   leaf.position)
                a = checked[a]
            args.append(a)
        return Subtask(leaf.subtask_id, tuple(args), leaf.position, leaf.token)

    return _map_leaves(node, fill)


def token_of(leaf: Subtask) -> str:
    """The leaf's token as written in its task string (canonical form for hand-made leaves)."""
    if not isinstance(leaf, Subtask):
        raise RpnError(f"not a subtask block: {type(leaf).__name__}")
    return leaf.token or _token(leaf)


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
