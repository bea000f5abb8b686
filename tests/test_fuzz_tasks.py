"""Fuzzed task strings (issue 6): the parser, the builder, the emitter and tms_ts_master take any
input without a crash, a hang or a recursion error; the documented limits hold; no task string
can put code into the emitted script.

The property every input must satisfy (:func:`through_the_pipeline`): ``rpn.parse`` either raises
exactly :class:`RpnError` whose ``token`` is the token at its ``position`` (``str.split()`` of the
input), or it gives a tree that binds, builds (a SMACH machine), emits and compiles, and the
emitted script holds only the parsed values (:func:`check_script`). Hypothesis draws token soups
and well-formed trees; the deep (10 000 levels) and huge (100 000 tokens) inputs are explicit.
``make test`` runs the small counts, ``make faults`` the full ones (figures.count).
"""
from __future__ import annotations

import ast
import math
import random
import re
import threading
from pathlib import Path

import figures
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from rosutil import wait_for

from tms_ts import builder, emitter, rpn
from tms_ts.rpn import Parallel, RpnError, Series, Subtask
from tms_ts.smach_compat import route_smach_logs_to_logging

pytestmark = pytest.mark.fuzz
route_smach_logs_to_logging()

# the DB's subtasks (tms_db seed) and a request's values for the placeholders
NAMES = {9001: "move", 9002: "grasp", 9003: "give", 9004: "open", 9005: "close",
         9006: "random_move", 9007: "sensing"}
ROBOT, OBJECT, USER, PLACE = 2002, 7001, 1001, 5001
VALUES = {"oid": float(OBJECT), "uid": float(USER), "pid": float(PLACE), "rid": float(ROBOT)}
BOUND = 30.0  # s, bound on every wait for a machine or a run

SOUP_N = figures.count(300, 5000)
TREES_N = figures.count(120, 3000)
SYSTEM_N = figures.count(40, 400)


def _settings(n: int):
    return settings(max_examples=n, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much])


class Tally:
    """Counts of one suite, recorded as its fuzz figure when the suite passed."""

    def __init__(self, name: str) -> None:
        self.name, self.inputs, self.valid, self.rejected = name, 0, 0, 0

    def add(self, outcome: str) -> None:
        self.inputs += 1
        if outcome == "valid":
            self.valid += 1
        else:
            self.rejected += 1

    def record(self) -> None:
        assert self.inputs > 0
        figures.record("fuzz", self.name, inputs=self.inputs, valid=self.valid,
                       rejected=self.rejected, crashes=0, hangs=0)


TALLIES: dict[str, Tally] = {}


def tally(name: str) -> Tally:
    TALLIES[name] = Tally(name)
    return TALLIES[name]


# ------------------------------------------------------------------------ the property

def assert_names_its_token(exc: BaseException, text: str) -> None:
    """``exc`` is exactly an RpnError naming the token at its position, with a short message."""
    assert type(exc) is RpnError, f"{type(exc).__name__}: {exc}"
    tokens = text.split()
    assert 0 <= exc.position <= len(tokens), (exc.position, len(tokens))
    if exc.position:
        assert exc.token == tokens[exc.position - 1], (exc.position, exc.token[:80])
        assert str(exc).startswith(f"token {exc.position} ")
    else:
        assert exc.token == ""
    assert exc.reason and len(str(exc)) < 1000


def same_number(a: float, b: float) -> bool:
    """Equal, sign of zero included."""
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


TASK_CONSTANTS = ("TASK_ID", "TASK_NAME", "TASK_STRING", "ROBOT_ID", "SERVICE", "LABELS")


def script_parts(module: ast.Module) -> tuple[dict, list[str], list[ast.stmt]]:
    """(task constants, AST dumps of every fixed part, the task's statements in build())."""
    constants: dict = {}
    fixed: list[str] = []
    body: list[ast.stmt] = []
    for node in module.body:
        target = (node.targets[0].id if isinstance(node, ast.Assign) and len(node.targets) == 1
                  and isinstance(node.targets[0], ast.Name) else None)
        if target in TASK_CONSTANTS:
            assert target not in constants, f"{target} assigned twice"
            constants[target] = ast.literal_eval(node.value)  # a literal, nothing else
        elif isinstance(node, ast.FunctionDef) and node.name == "build":
            head, body, tail = node.body[:2], node.body[2:-2], node.body[-2:]
            fixed.append(ast.dump(node.args))
            fixed.extend(ast.dump(n) for n in head + tail)
        else:
            fixed.append(ast.dump(node))
    assert set(constants) == set(TASK_CONSTANTS), sorted(constants)
    return constants, fixed, body


_REFERENCE = script_parts(ast.parse(emitter.emit(rpn.parse("9001$1"), 1, NAMES, task_id=1)))[1]
_VAR = re.compile(r"sm|seq_\d+|par_\d+").fullmatch


def _shape(ok: bool, node: ast.AST) -> None:
    assert ok, f"unexpected code in build(): {ast.unparse(node)[:200]}"


def _name(node: ast.AST, *ids: str) -> str:
    """``node`` is a plain Name (one of ``ids``, or a container variable); its id."""
    _shape(isinstance(node, ast.Name) and (node.id in ids if ids else bool(_VAR(node.id))),
           node)
    return node.id


def _attr(node: ast.AST, dotted: str) -> None:
    """``node`` is exactly the attribute chain ``dotted`` (e.g. smach.StateMachine.add)."""
    *outer, last = dotted.split(".")
    _shape(isinstance(node, ast.Attribute) and node.attr == last, node)
    if len(outer) == 1:
        _name(node.value, outer[0])
    else:
        _attr(node.value, ".".join(outer))


def _constant(node: ast.AST, kind: type) -> object:
    _shape(isinstance(node, ast.Constant) and type(node.value) is kind and node.kind is None,
           node)
    return node.value


def _number(node: ast.AST) -> float:
    """A number literal as the emitter writes one: 7001, 0.5, 1e+300 or -(any of them)."""
    if isinstance(node, ast.UnaryOp):
        _shape(isinstance(node.op, ast.USub), node)
        return -_number(node.operand)
    _shape(isinstance(node, ast.Constant) and type(node.value) in (int, float), node)
    return float(node.value)


def _call(node: ast.AST, nargs: int, keywords: tuple[str, ...]) -> ast.Call:
    _shape(isinstance(node, ast.Call) and len(node.args) == nargs
           and tuple(k.arg for k in node.keywords) == keywords, node)
    return node


def build_body(body: list[ast.stmt]) -> tuple[dict[str, tuple], set[str]]:
    """Read build()'s task statements, accepting nothing but the emitter's fixed shapes:
    ``var = containers.series()|parallel()`` and ``with var:`` blocks of
    ``smach.StateMachine.add(label, state, transitions={...})`` /
    ``smach.Concurrence.add(label, state)``, a state being a container variable or
    ``ServiceState(service, rp_cmd, request = rp_cmdRequest(int, int, [numbers]))``.
    Returns ({leaf label: (subtask id, robot id, args)}, every string literal)."""
    requests: dict[str, tuple] = {}
    strings: set[str] = set()
    for stmt in body:
        if isinstance(stmt, ast.Assign):
            _shape(len(stmt.targets) == 1 and stmt.type_comment is None, stmt)
            _name(stmt.targets[0])
            ctor = _call(stmt.value, 0, ())
            _shape(ctor.func.attr in ("series", "parallel") if isinstance(
                ctor.func, ast.Attribute) else False, stmt)
            _attr(ctor.func, f"containers.{ctor.func.attr}")
            continue
        _shape(isinstance(stmt, ast.With) and len(stmt.items) == 1
               and stmt.items[0].optional_vars is None and stmt.type_comment is None, stmt)
        _name(stmt.items[0].context_expr)
        for expr in stmt.body:
            _shape(isinstance(expr, ast.Expr) and isinstance(expr.value, ast.Call), expr)
            add = expr.value
            series = isinstance(add.func, ast.Attribute) and isinstance(
                add.func.value, ast.Attribute) and add.func.value.attr == "StateMachine"
            _call(add, 2, ("transitions",) if series else ())
            _attr(add.func, "smach.StateMachine.add" if series else "smach.Concurrence.add")
            label = _constant(add.args[0], str)
            strings.add(label)
            if series:
                trans = add.keywords[0].value
                _shape(isinstance(trans, ast.Dict) and None not in trans.keys, trans)
                strings.update(_constant(k, str) for k in trans.keys)
                strings.update(_constant(v, str) for v in trans.values)
            state = add.args[1]
            if isinstance(state, ast.Name):
                _name(state)
                continue
            _call(state, 2, ("request",))
            _name(state.func, "ServiceState")
            strings.add(_constant(state.args[0], str))
            _name(state.args[1], "rp_cmd")
            req = _call(state.keywords[0].value, 3, ())
            _name(req.func, "rp_cmdRequest")
            _shape(isinstance(req.args[2], ast.List), req)
            requests[label] = (_constant(req.args[0], int), _constant(req.args[1], int),
                               [_number(a) for a in req.args[2].elts])
    return requests, strings


def check_script(source: str, bound: rpn.Node, text: str, names: dict[int, str] = NAMES,
                 robot_id: int = ROBOT, task_id: int = 8100, task_name: str = "fuzz",
                 service: str = "rp_cmd") -> None:
    """The emitted script compiles and is the template plus parsed values only: every fixed
    part equals the reference script's, the task constants are literals with exactly the
    expected values, and build()'s task statements have only the emitter's shapes, whose
    literals are the labels, the service and each subtask's parsed numbers."""
    module = ast.parse(source)
    compile(module, "fuzz_task.py", "exec")
    constants, fixed, body = script_parts(module)
    assert fixed == _REFERENCE, "the script's fixed parts differ from the template"
    layout = builder.plan(bound, names)
    assert constants == {"TASK_ID": task_id, "TASK_NAME": task_name,
                         "TASK_STRING": " ".join(text.split()), "ROBOT_ID": robot_id,
                         "SERVICE": service, "LABELS": layout.labels}
    requests, strings = build_body(body)
    allowed = set(layout.labels) | {b.label for b in layout.blocks if b.label}
    allowed |= {"succeeded", "aborted", service}
    assert strings <= allowed, sorted(strings - allowed)[:5]
    assert set(requests) == set(layout.leaves)
    for label, leaf in layout.leaves.items():
        sid, rid, args = requests[label]
        assert (sid, rid) == (leaf.subtask_id, robot_id)
        assert len(args) == len(leaf.args) and all(
            same_number(a, b) for a, b in zip(args, leaf.args, strict=True)), (args, leaf.args)


def through_the_pipeline(text: str) -> str:
    """'rejected' (an RpnError naming its token) or 'valid' (bound, built, emitted, compiled and
    checked); any other exception fails the test."""
    try:
        tree = rpn.parse(text)
    except Exception as exc:  # noqa: BLE001 - asserted to be exactly RpnError
        assert_names_its_token(exc, text)
        return "rejected"
    depth, width, count = rpn.measure(tree)
    assert depth <= rpn.MAX_DEPTH and width <= rpn.MAX_PARALLEL and count <= rpn.MAX_SUBTASKS
    assert rpn.parse(rpn.to_rpn(tree)) == tree
    # from here on nothing may fail: a parsed tree always binds, builds, emits and compiles
    bound = rpn.bind(tree, VALUES)
    machine = builder.build(bound, ROBOT, NAMES)
    assert machine.total == count == len(machine.labels)
    source = emitter.emit(bound, ROBOT, NAMES, task_id=8100, task_name="fuzz", rpn=text)
    check_script(source, bound, text)
    return "valid"


# ------------------------------------------------------------------------------ strategies

_ids = st.one_of(st.integers(8990, 10010).map(str), st.sampled_from(
    ["9001", "09001", "9999", "10000", "0", "-9001", "+9001", "9001.0", "9e3", "\uff19001",
     "", "9" * 40]))
_number_texts = st.one_of(
    st.floats().map(repr), st.floats().map(lambda f: f"{f:g}"), st.floats().map(str),
    st.integers(-10**25, 10**25).map(str),
    st.sampled_from(["nan", "-nan", "NaN", "inf", "-inf", "Infinity", "1e309", "-1e309",
                     "1e-400", "-0", "+0", "-0.0", "0.0", ".5", "5.", "+.5e-3", "1e", "e5",
                     "1.2.3", "--1", "0x10", "1_0", "\u0661", "\u00bd", "1e+308", "1j"]))
_placeholders = st.one_of(
    st.sampled_from(sorted(rpn.PLACEHOLDERS)),
    st.sampled_from(["OID", "xid", "robot", "oid ", "o-id", "__import__", "None", "True"]),
    st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,6}", fullmatch=True))
_args = st.one_of(_number_texts, _placeholders, st.text(max_size=4))
_blocks = st.builds(lambda head, args: "$".join([head, *args]), _ids,
                    st.lists(_args, max_size=5))
_operators = st.sampled_from(["+", "|", "+", "|", "++", "||", "+|", "*", "-", "&", "$", "$$"])
_tokens = st.one_of(_blocks, _blocks, _blocks, _operators, _operators, st.text(max_size=8))
_seps = st.sampled_from([" ", " ", "  ", "\t", "\n", "\r\n", "\x0b", "\x0c", "\x1f", "\x85",
                         "\u2028", "\u3000", "\u00a0"])
# mostly well-formed pieces, so that some soups parse and go all the way through
_good_blocks = st.builds(lambda sid, args: "$".join([str(sid), *args]), st.integers(9001, 9007),
                         st.lists(st.sampled_from(["oid", "uid", "pid", "rid", "-1", "0.5",
                                                   "1e3", "-0", "7001"]), min_size=1,
                                  max_size=3))
_near_tokens = st.one_of(_good_blocks, _good_blocks, st.sampled_from(["+", "|", "+", "|"]),
                         _tokens)
SOUP = st.one_of(
    st.lists(st.tuples(_tokens, _seps), max_size=25).map(
        lambda pairs: "".join(t + s for t, s in pairs)),
    st.lists(_near_tokens, max_size=15).map(" ".join),
    st.text(max_size=40))


# well-formed trees: known ids (and now and then one the DB does not have), numbers or
# placeholders as arguments, same-kind children flattened as the parser does
_arg_values = st.one_of(st.sampled_from(sorted(rpn.PLACEHOLDERS)),
                        st.floats(allow_nan=False, allow_infinity=False),
                        st.integers(-10**6, 10**6).map(float), st.just(-0.0))
_leaves = st.builds(lambda sid, args: Subtask(sid, tuple(args)),
                    st.integers(9001, 9007) | st.integers(9001, 9999),
                    st.lists(_arg_values, min_size=1, max_size=5))


def _make(kind, children):
    flat = []
    for c in children:
        flat.extend(c.children if type(c) is kind else (c,))
    return kind(tuple(flat))


def _groups(children):
    group = st.lists(children, min_size=2, max_size=4)
    return group.map(lambda cs: _make(Series, cs)) | group.map(lambda cs: _make(Parallel, cs))


# built once: a strategy made inside a draw is validated again on every draw
_TREES = {n: st.recursive(_leaves, _groups, max_leaves=n) for n in (12, 30)}
_REPLACEMENTS = _tokens.filter(lambda t: t.strip() and not any(c.isspace() for c in t))


@st.composite
def tree_texts(draw, max_leaves: int = 30) -> tuple[str, rpn.Node, bool]:
    """(text, tree, intact): a tree's task string with random whitespace, sometimes mutated
    (a token dropped, doubled, swapped or replaced), which makes near-miss errors."""
    tree = draw(_TREES[max_leaves])
    tokens = rpn.to_rpn(tree).split()
    intact = True
    if len(tokens) > 1 and draw(st.integers(0, 2)) == 0:
        intact = False
        i = draw(st.integers(0, len(tokens) - 1))
        how = draw(st.sampled_from(["drop", "double", "swap", "replace"]))
        if how == "drop":
            del tokens[i]
        elif how == "double":
            tokens.insert(i, tokens[i])
        elif how == "swap":
            j = draw(st.integers(0, len(tokens) - 1))
            tokens[i], tokens[j] = tokens[j], tokens[i]
        else:
            tokens[i] = draw(_REPLACEMENTS)
    seps = draw(st.lists(_seps, min_size=len(tokens) + 1, max_size=len(tokens) + 1))
    text = seps[0] + "".join(t + s for t, s in zip(tokens, seps[1:], strict=True))
    return text, tree, intact


# ------------------------------------------------------------------ parser-level suites

@pytest.mark.timeout(figures.count(150, 1500))  # a hang fails the suite
def test_token_soup_never_crashes():
    seen = tally("parser+builder+emitter: token soup")

    @_settings(SOUP_N)
    @given(SOUP)
    def prop(text):
        seen.add(through_the_pipeline(text))

    prop()
    seen.record()


@pytest.mark.timeout(figures.count(150, 2400))
def test_random_trees_never_crash_and_round_trip():
    seen = tally("parser+builder+emitter: random trees")

    @_settings(TREES_N)
    @given(tree_texts())
    def prop(case):
        text, tree, intact = case
        outcome = through_the_pipeline(text)
        if intact:
            assert outcome == "valid" and rpn.parse(text) == tree
        seen.add(outcome)

    prop()
    assert seen.valid > 0 and seen.rejected > 0
    seen.record()


def alternating(depth: int, root: str = "+") -> str:
    """A task ``depth`` levels deep, series and parallel alternating, ``root`` outermost."""
    ops = ("+", "|") if (depth % 2 == 1) == (root == "+") else ("|", "+")
    return "9001$0 " + " ".join(f"9002${i} {ops[i % 2]}" for i in range(depth))


def _soup_100k(seed: int) -> str:
    rng = random.Random(seed)
    pool = ["9001$oid", "9002$1.5", "9003$-1$2$3$0.5", "+", "|", "+", "|", "9050$1", "x"]
    return " ".join(rng.choice(pool) for _ in range(100_000))


WIDEST = "9001$0 " + " ".join(f"9002${i} |" for i in range(1, rpn.MAX_PARALLEL))
# (name, input, None for valid or (position, token, part of the message))
EXPLICIT = [
    ("10 000 levels", lambda: alternating(10_000), (131, "|", "nesting deeper than 64 levels")),
    ("10 000 levels, parallel outermost", lambda: alternating(10_000, "|"),
     (131, "+", "nesting deeper than 64 levels")),
    ("64 levels, series outermost", lambda: alternating(64), None),
    ("64 levels, parallel outermost", lambda: alternating(64, "|"), None),
    ("65 levels through a series of one", lambda: alternating(64, "|") + " +",
     (130, "+", "nesting deeper")),
    ("100 000 tokens in series", lambda: " ".join(
        ["9001$0"] + [f"9001${i} +" for i in range(1, 50_000)]),
     (20_000, "9001$10000", "more than 10000 subtasks")),
    ("100 000 operands", lambda: " ".join(f"9001${i}" for i in range(100_000)),
     (10_001, "9001$10000", "more than 10000 subtasks")),
    ("100 000 '+' after one operand", lambda: "9001$1" + " +" * 99_999,
     (20_001, "+", "more than 20000 tokens")),
    ("100 000 '|'", lambda: " ".join(["|"] * 100_000), (1, "|", "needs two operands")),
    ("100 000 tokens of soup", lambda: _soup_100k(6), "any"),
    ("100 000 tokens of soup (2)", lambda: _soup_100k(7), "any"),
    ("10 000 subtasks in series (the limit)", lambda: " ".join(
        ["9001$-1$0.5$2$0"] + [f"9002${i}.25 +" for i in range(1, 10_000)]), None),
    ("19 999 '+' (the token limit)", lambda: "9001$1" + " +" * 19_999, None),
    ("100 subtasks at once (the limit)", lambda: WIDEST, None),
    ("101 subtasks at once", lambda: WIDEST + " 9003$1 |",
     (201, "|", "more than 100 subtasks would run at the same time")),
    ("10 000 arguments", lambda: "9001$" + "$".join(["1.5"] * 10_000),
     (1, None, "characters long, more than 1024")),
    ("33 arguments", lambda: "9001$" + "$".join(["1"] * 33) + " +",
     (1, None, "33 arguments, more than 32")),
    ("32 arguments", lambda: "9001$" + "$".join(["1"] * 32) + " +", None),
    ("1 MB token", lambda: "9001$" + "7" * 1_000_000, (1, None, "characters long")),
    ("1 MB of whitespace", lambda: " \t\n" * 350_000, (0, "", "empty")),
    ("a 1000-digit id", lambda: "9" * 1000 + "$1", (1, None, "outside 9001-9999")),
    ("10 000 '('", lambda: "(" * 10_000, (1, None, "characters long")),
    ("100 '('", lambda: "(" * 100, (1, None, "unknown token")),
    ("10 000 nested brackets as tokens", lambda: " ".join(["(9001$1"] * 5000 + [")"] * 5000),
     (1, "(9001$1", "subtask id")),
]


@pytest.mark.timeout(120)
def test_deep_and_huge_inputs():
    seen = tally("parser+builder+emitter: deep and huge inputs")
    for name, make, expected in EXPLICIT:
        text = make()
        outcome = through_the_pipeline(text)
        seen.add(outcome)
        if expected == "any":
            continue
        if expected is None:
            assert outcome == "valid", name
            continue
        position, token, part = expected
        with pytest.raises(RpnError) as err:
            rpn.parse(text)
        assert err.value.position == position, (name, err.value.position, str(err.value))
        assert token is None or err.value.token == token, (name, err.value.token[:60])
        assert part in str(err.value), (name, str(err.value))
    seen.record()


def test_tree_over_the_limits_without_the_parser_is_refused_by_builder_and_emitter():
    # NO_LIMITS lets tools read any tree; building and emitting one still apply the limits
    for text, part in [(alternating(200), "nesting deeper"),
                       (WIDEST + " 9003$1 |", "at the same time")]:
        tree = rpn.bind(rpn.parse(text, limits=rpn.NO_LIMITS), VALUES)
        with pytest.raises(RpnError, match=part):
            builder.build(tree, ROBOT, NAMES)
        with pytest.raises(RpnError, match=part):
            emitter.emit(tree, ROBOT, NAMES)


def run_bounded(sm) -> str | None:
    box: dict = {}
    worker = threading.Thread(target=lambda: box.setdefault("outcome", sm.execute()),
                              daemon=True)
    worker.start()
    worker.join(BOUND)
    assert not worker.is_alive(), f"the machine did not end within {BOUND} s"
    return box.get("outcome")


def test_machine_at_the_depth_limit_runs_and_preempts(rospy_node):
    from doubles.rp_double import RpCmdDouble

    name = "/fuzz_tasks/rp_cmd_depth"
    with RpCmdDouble(name) as rp:
        for root in ("+", "|"):  # a parallel block outermost adds the builder's root series
            tree = rpn.bind(rpn.parse(alternating(rpn.MAX_DEPTH, root)), VALUES)
            assert rpn.measure(tree)[0] == rpn.MAX_DEPTH
            m = builder.build(tree, ROBOT, NAMES, service_name=name, wait_timeout=5.0,
                              call_timeout=10.0)
            rp.clear()
            assert run_bounded(m.sm) == "succeeded"
            assert len(rp.calls) == m.total == rpn.MAX_DEPTH + 1
        # a preempt walks all 64 levels down to the innermost subtask (9001$0, the first token)
        rp.delay = {9001: BOUND}
        rp.clear()
        m = builder.build(tree, ROBOT, NAMES, service_name=name, wait_timeout=5.0,
                          call_timeout=BOUND)
        box: dict = {}
        worker = threading.Thread(target=lambda: box.setdefault("outcome", m.sm.execute()),
                                  daemon=True)
        worker.start()
        wait_for(lambda: any(c.command == 9001 for c in rp.in_flight()), 10,
                 what="the innermost subtask's call")
        m.sm.request_preempt()
        worker.join(10)
        assert not worker.is_alive(), "the preempt did not reach the innermost subtask"
        assert box["outcome"] == "preempted"
        # what waits in a series behind the innermost subtask never started (9002$i is the
        # operand of the i-th operator: run in parallel beside the inner block, or after it)
        ops = alternating(rpn.MAX_DEPTH, "|").split()[2::2]
        parallel = {(0.0,)} | {(float(i),) for i, op in enumerate(ops) if op == "|"}
        started = {c.arg for c in rp.calls}
        assert (9001, (0.0,)) in {(c.command, c.arg) for c in rp.calls}
        assert started <= parallel, sorted(started - parallel)


# ------------------------------------------------------------------------------ injection

def _payloads(sentinel: Path) -> list[str]:
    cmd = f"__import__('os').system('touch {sentinel}')"
    opn = f"open({str(sentinel)!r},'w')"
    return [
        f"9001$1 {cmd} +", f"9001${cmd} +", f"9001$1$'); {cmd} #", f'9001$1"""\n{cmd}\n"""',
        f"9001$oid\n{cmd}\n+", f"9001$1\\\n{cmd}", f"9001${{{cmd}}}", "9001${0.__class__}",
        "9001${oid}", f"9001$1e5#{cmd}", "9001$1.0j", "9001$0x1F", "9001$1_000",
        f"9001$oid;{opn}", f"{cmd}$1 +", f"9001$1 9002$2 + # {cmd}", f"9001$1 + \r{cmd}",
        f"9001$1 + \x0c{cmd}", f"9001$1 + \u2028{cmd}", "9001$rid$uid$pid$oid'",
        f"9001$1 +\x00{cmd}", "'''+'''", "9001$1 ''' +",
        "9001$-1$5.5$2.0$-1.5708);import os;os.system('x')#", "9001$1 + \\", "9001$1\\n +",
        "9001$%s +", "9001${!r} +", "9001$1 + ;", f"9001$1 + ${cmd}", f"9001$oid+{cmd}",
        f"9001$1 |{cmd}", f"9001$uid\t+\t{opn}", "9001$1 + \ud800", "9001$1 + \x1b[2J",
    ]


# parseable strings with every kind of whitespace Python might treat as a line break
NASTY_BUT_VALID = [
    "9001$1\r\n9002$2\x0c+\u2028 9003$3\x85+",
    "\t9001$oid\x0b+\u3000",
    "9001$rid\r9006$oid\n9007$oid\x1c|\x1d+\x1e",
    "9001$-1$5.5$2.0$-1.5708\u00a0+",
    "9001$-0$+0$-.5e-3$1E+300 +",
]


def test_injection_attempts_are_refused_or_reach_the_script_only_as_values(tmp_path):
    sentinel = tmp_path / "injected"
    seen = tally("emitter: injection attempts")
    for text in _payloads(sentinel):
        with pytest.raises(RpnError) as err:
            rpn.parse(text)
        assert_names_its_token(err.value, text)
        seen.add("rejected")
    for text in NASTY_BUT_VALID:
        assert through_the_pipeline(text) == "valid"
        seen.add("valid")
    # text that the scheduler does paste in (the DB's task and subtask names, the task string
    # when it parsed) only ever lands in string constants and sanitised comments
    evil = f'x"""\n{_payloads(sentinel)[0]}  # \'\'\' \\ {{0}} \r\x0c\u2028'
    names = {sid: evil + str(sid) for sid in NAMES}
    for text in NASTY_BUT_VALID:
        bound = rpn.bind(rpn.parse(text), VALUES)
        source = emitter.emit(bound, ROBOT, names, task_id=8100, task_name=evil, rpn=text)
        check_script(source, bound, text, names=names, task_name=evil)
        namespace = {"__name__": "fuzz_injected"}
        exec(compile(source, str(tmp_path / "task.py"), "exec"), namespace)  # noqa: S102
        assert namespace["TASK_NAME"] == evil
        sm = namespace["build"]()
        assert sorted(sm.get_children()) == sorted(
            label for label, _ in builder.plan(bound, names).root.children)
        for line in source.splitlines():
            if line.lstrip().startswith("#"):  # printable ASCII, no quote, no backslash
                assert re.fullmatch(r"[ -~]*", line) and not set(line) & set("'\"\\"), line
    assert not sentinel.exists(), "an emitted script ran injected code"
    seen.record()


# --------------------------------------------------------------------- through tms_ts_master

FUZZ_TASK = 8290  # the task row each fuzzed string is written to
STORABLE = st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00")
SYSTEM_SOUP = st.one_of(
    SOUP.filter(lambda t: "\x00" not in t and not any(0xD800 <= ord(c) <= 0xDFFF for c in t)),
    st.text(STORABLE, max_size=30))
SYSTEM_INPUTS = st.one_of(SYSTEM_SOUP, tree_texts(max_leaves=12).map(lambda case: case[0]))


@pytest.fixture(scope="module")
def system(rospy_node, tmp_path_factory):
    from tms_system import TmsSystem

    sys_ = TmsSystem(tmp_path_factory.mktemp("fuzz_tms"), "service_wait_timeout:=1.0").start()
    yield sys_
    sys_.stop()


@pytest.fixture(scope="module")
def status_log(system, rospy_node):
    from tms_system import StatusLog

    log = StatusLog(rospy_node)
    log.wait_connected()
    yield log
    log.close()


@pytest.fixture(scope="module")
def rp(system, rospy_node):
    from doubles.rp_double import RpCmdDouble

    server = RpCmdDouble("/rp_cmd")
    yield server
    server.shutdown()


def expected_rejection(text: str) -> str | None:
    """The RpnError text tms_ts_master must answer with, or None when the task must run."""
    try:
        tree = rpn.parse(text)
        rpn.check_subtasks(tree, set(NAMES))
    except RpnError as exc:
        return str(exc)
    return None


def _calls(calls) -> list[tuple]:
    return sorted((c.command, c.robot_id, tuple(c.arg)) for c in calls)


@pytest.mark.timeout(figures.count(170, 1200))
def test_fuzzed_task_rows_through_tms_ts_master(rospy_node, system, status_log, rp):
    from tms_system import request, write_task

    seen = tally("tms_ts_master: fuzzed task rows")

    def valid_request_still_runs() -> None:
        resp = request(rospy_node, 8005, ROBOT, OBJECT)
        assert resp.result == 1, resp.message
        final = status_log.final(resp.run_id, timeout=BOUND)
        assert final.state == "succeeded", final.message

    # about 1 in 10 generated strings is a runnable task: at make test's count a run could draw
    # none (seen once), so each branch also gets an explicit example
    @_settings(SYSTEM_N)
    @given(SYSTEM_INPUTS)
    @example("9001$oid 9002$oid 9003$uid + + ")
    @example("9001$oid |")
    def prop(text):
        write_task(rospy_node, FUZZ_TASK, "fuzz", text)
        before = len(rp.calls)
        resp = request(rospy_node, FUZZ_TASK, ROBOT, OBJECT, USER, PLACE)
        reason = expected_rejection(text)
        if reason is not None:
            assert resp.result == 0 and resp.run_id == 0, resp.message
            assert f"task {FUZZ_TASK}" in resp.message and reason in resp.message, (
                resp.message, reason)
            assert len(rp.calls) == before  # nothing ran
            valid_request_still_runs()
            seen.add("rejected")
            return
        assert resp.result == 1, resp.message
        final = status_log.final(resp.run_id, timeout=BOUND)
        assert final.state == "succeeded", final.message
        bound = rpn.bind(rpn.parse(text), VALUES)
        leaves = rpn.leaves(bound)
        assert final.done == final.total == len(leaves)
        assert _calls(rp.calls[before:]) == sorted(
            (leaf.subtask_id, ROBOT, tuple(leaf.args)) for leaf in leaves)
        # the script the node saved for the run holds only the parsed values
        (script,) = system.artifact_dir.glob(f"run_{resp.run_id:04d}_*.py")
        check_script(script.read_text(), bound, text, task_id=FUZZ_TASK)
        seen.add("valid")

    prop()
    assert seen.valid > 0 and seen.rejected > 0
    seen.record()
