"""tms_ts.rpn: task strings in Reverse Polish Notation -> trees, and back."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tms_ts import rpn
from tms_ts.rpn import Parallel, RpnError, Series, Subtask


def S(sid: int, *args) -> Subtask:  # noqa: N802 - short constructor for expected trees
    return Subtask(sid, tuple(float(a) if not isinstance(a, str) else a for a in args))


# the task rows of the original DB (SPEC section 2)
SPEC_TASKS = {
    8001: ("9001$oid 9002$oid + 9003$uid +",
           Series((S(9001, "oid"), S(9002, "oid"), S(9003, "uid")))),
    8002: ("9001$rid 9006$oid 9007$oid | +",
           Series((S(9001, "rid"), Parallel((S(9006, "oid"), S(9007, "oid")))))),
    8003: ("9006$oid 9007$oid |", Parallel((S(9006, "oid"), S(9007, "oid")))),
    8004: ("9001$-1$5.5$2.0$-1.5708 9001$-1$2.0$3.0$1.5708 + 9001$-1$5.5$2.0$-1.5708 +",
           Series((S(9001, -1, 5.5, 2.0, -1.5708), S(9001, -1, 2.0, 3.0, 1.5708),
                   S(9001, -1, 5.5, 2.0, -1.5708)))),
    8005: ("9001$oid +", Series((S(9001, "oid"),))),
}


@pytest.mark.parametrize("task_id", sorted(SPEC_TASKS))
def test_spec_tasks_parse(task_id):
    text, expected = SPEC_TASKS[task_id]
    tree = rpn.parse(text)
    assert tree == expected
    assert rpn.parse(rpn.to_rpn(tree)) == tree


def test_float_arguments_are_kept_exactly():
    tree = rpn.parse(SPEC_TASKS[8004][0])
    first = rpn.leaves(tree)[0]
    assert first.args == (-1.0, 5.5, 2.0, -1.5708)
    assert all(isinstance(a, float) for a in first.args)
    assert rpn.leaves(rpn.parse("9001$0.1$1e-3$-2.5E2$.5$7."))[0].args == (
        0.1, 0.001, -250.0, 0.5, 7.0)


def test_positions_are_token_indices():
    tree = rpn.parse("9001$oid 9002$oid + 9003$uid +")
    assert [s.position for s in rpn.leaves(tree)] == [1, 2, 4]


def test_repeated_whitespace_is_tolerated():
    assert rpn.parse("  9001$oid \t 9002$oid\n+   9003$uid  + ") == SPEC_TASKS[8001][1]


def test_single_operand_forms():
    assert rpn.parse("9001$oid") == S(9001, "oid")
    assert rpn.parse("9001$oid +") == Series((S(9001, "oid"),))
    assert rpn.to_rpn(rpn.parse("9001$oid +")) == "9001$oid +"
    assert rpn.to_rpn(rpn.parse("9001$oid")) == "9001$oid"
    # one-operand '+' of a parallel block: a series holding the block
    assert rpn.parse("9006$1 9007$1 | +") == Series((Parallel((S(9006, 1), S(9007, 1))),))


def test_flattening_same_kind_and_keeping_other_nesting():
    a, b, c, d = (S(9001 + i, i) for i in range(4))
    toks = "9001$0 9002$1 9003$2 9004$3".split()
    assert rpn.parse(f"{toks[0]} {toks[1]} {toks[2]} + +") == Series((a, b, c))
    assert rpn.parse(f"{toks[0]} {toks[1]} + {toks[2]} {toks[3]} + +") == Series((a, b, c, d))
    assert rpn.parse(f"{toks[0]} {toks[1]} | {toks[2]} {toks[3]} | |") == Parallel((a, b, c, d))
    assert rpn.parse(f"{toks[0]} {toks[1]} + {toks[2]} {toks[3]} + |") == Parallel(
        (Series((a, b)), Series((c, d))))
    # series-in-parallel-in-series ... nested as written
    assert rpn.parse(f"{toks[0]} {toks[1]} | {toks[2]} + {toks[3]} |") == Parallel(
        (Series((Parallel((a, b)), c)), d))
    # a one-operand '+' inside a bigger expression adds no level
    assert rpn.parse(f"{toks[0]} + {toks[1]} |") == Parallel((a, b))
    assert rpn.parse(f"{toks[0]} {toks[1]} | + {toks[2]} |") == Parallel((a, b, c))


def alternating(depth: int) -> str:
    """A task nested ``depth`` levels deep: series and parallel blocks alternate."""
    return "9001$0 " + " ".join(f"9002${i} {'+' if i % 2 else '|'}" for i in range(depth))


def test_deep_nesting_has_no_recursion_limit():
    # the parser itself is iterative: without limits it reads far beyond Python's recursion
    # limit (the default limits refuse this depth, see test_depth_limit)
    depth = 3000
    text = alternating(depth)
    tree = rpn.parse(text, limits=rpn.NO_LIMITS)
    assert len(rpn.leaves(tree)) == depth + 1
    assert rpn.to_rpn(tree) == text
    bound = rpn.bind(tree, {})
    assert rpn.to_rpn(bound) == text
    node, levels = tree, 0
    while not isinstance(node, Subtask):
        node, levels = node.children[0], levels + 1
    assert levels == depth
    assert rpn.measure(tree) == (depth, depth // 2 + 1, depth + 1)


def test_long_string_no_fixed_stack():
    n = rpn.MAX_SUBTASKS  # the longest task the limits allow
    right_heavy = " ".join(f"9001${i}" for i in range(n)) + " +" * (n - 1)
    tree = rpn.parse(right_heavy)
    assert isinstance(tree, Series) and len(tree.children) == n
    assert [s.args[0] for s in rpn.leaves(tree)] == [float(i) for i in range(n)]
    chain = "9001$0 " + " ".join(f"9002${i} |" for i in range(1, n))
    tree = rpn.parse(chain, limits=rpn.NO_LIMITS)
    assert isinstance(tree, Parallel) and len(tree.children) == n


# ------------------------------------------------------------------------------- limits

def test_depth_limit():
    assert rpn.measure(rpn.parse(alternating(rpn.MAX_DEPTH)))[0] == rpn.MAX_DEPTH == 64
    with pytest.raises(RpnError) as err:
        rpn.parse(alternating(10_000))
    # pair i ends at token 2i + 3 and makes the tree i + 1 deep: 65 levels at pair 64
    assert (err.value.position, err.value.token) == (131, "|")
    assert str(err.value).startswith("token 131 '|': nesting deeper than 64 levels")
    assert "rpn.MAX_DEPTH" in str(err.value)


def test_depth_limit_counts_the_series_of_one_at_the_root():
    deepest = "9001$0 " + " ".join(f"9002${i} {'|' if i % 2 else '+'}"
                                   for i in range(rpn.MAX_DEPTH))  # a parallel block at the top
    assert rpn.measure(rpn.parse(deepest))[0] == rpn.MAX_DEPTH
    with pytest.raises(RpnError, match="nesting deeper") as err:
        rpn.parse(deepest + " +")  # a series around it: one level more
    assert err.value.position == 2 * rpn.MAX_DEPTH + 2 and err.value.token == "+"
    # ... unless a later join unwraps that series of one again
    assert rpn.measure(rpn.parse(deepest + " + 9003$1 |"))[0] == rpn.MAX_DEPTH


def test_size_limits():
    with pytest.raises(RpnError) as err:
        rpn.parse("9001$1 " * 100_000)
    assert err.value.position == rpn.MAX_SUBTASKS + 1 and "more than 10000 subtasks" in str(
        err.value)
    with pytest.raises(RpnError) as err:
        rpn.parse("9001$1 " + "+ " * 100_000)
    assert err.value.position == rpn.MAX_TOKENS + 1 and err.value.token == "+"
    assert "more than 20000 tokens" in str(err.value)


def test_parallel_limit():
    widest = "9001$0 " + " ".join(f"9002${i} |" for i in range(1, rpn.MAX_PARALLEL))
    assert rpn.measure(rpn.parse(widest))[1] == rpn.MAX_PARALLEL
    with pytest.raises(RpnError) as err:
        rpn.parse(widest + " 9003$1 |")
    assert err.value.position == 2 * rpn.MAX_PARALLEL + 1 and err.value.token == "|"
    assert "more than 100 subtasks would run at the same time" in str(err.value)
    # in series they do not run together: no limit but the number of subtasks
    two = f"{widest} {widest} +"
    assert rpn.measure(rpn.parse(two))[1] == rpn.MAX_PARALLEL
    # widths add up across nested blocks
    with pytest.raises(RpnError, match="at the same time"):
        rpn.parse(f"{widest} 9004$1 9005$1 + |")


@pytest.mark.parametrize(("text", "part"), [
    ("9001$" + "$".join(["1"] * 33), "33 arguments, more than 32"),
    ("9001$" + "$".join(["1"] * 10_000), "characters long, more than 1024"),
    ("9001$" + "1" * 1_000_000, "1000005 characters long"),
    ("9" * 900 + "$1", "is outside 9001-9999"),
])
def test_long_tokens_are_refused(text, part):
    with pytest.raises(RpnError) as err:
        rpn.parse(text)
    assert err.value.position == 1 and err.value.token == text
    assert part in str(err.value) and len(str(err.value)) < 300


def test_long_digit_runs_without_limits_stay_linear():
    # int() refuses over 4300 digits and the old number pattern backtracked quadratically
    with pytest.raises(RpnError, match="is outside"):
        rpn.parse("9" * 5000 + "$1", limits=rpn.NO_LIMITS)
    with pytest.raises(RpnError, match="is not a number"):
        rpn.parse("9001$" + "1" * 200_000 + "x", limits=rpn.NO_LIMITS)
    digits = "0." + "1" * 5000
    assert rpn.leaves(rpn.parse("9001$" + digits, limits=rpn.NO_LIMITS))[0].args == (
        float(digits),)


def test_check_limits_on_hand_made_trees():
    leaf = Subtask(9001, (1.0,))
    deep: rpn.Node = leaf
    for _ in range(rpn.MAX_DEPTH + 1):  # same-kind nesting is not flattened by hand
        deep = Series((deep,))
    with pytest.raises(RpnError, match="nesting deeper than 64"):
        rpn.check_limits(deep)
    rpn.check_limits(deep.children[0])
    with pytest.raises(RpnError, match="at the same time"):
        rpn.check_limits(Series((leaf, Parallel((leaf,) * 101))))
    with pytest.raises(RpnError, match="more than 10000 subtasks"):
        rpn.check_limits(Series((leaf,) * 10_001))
    with pytest.raises(RpnError, match="not a task tree node"):
        rpn.check_limits(Series(("9001$1",)))  # type: ignore[arg-type]
    empty: rpn.Node = Series(())
    for _ in range(rpn.MAX_DEPTH):
        empty = Parallel((empty,))
    with pytest.raises(RpnError, match="nesting deeper"):
        rpn.check_limits(empty)


def test_placeholders_and_bind():
    tree = rpn.parse("9001$rid 9006$oid 9007$oid | + 9003$uid$pid +")
    assert rpn.placeholders(tree) == {"rid", "oid", "uid", "pid"}
    bound = rpn.bind(tree, {"rid": 2002, "oid": 7001.0, "uid": 1001, "pid": 5001})
    assert rpn.placeholders(bound) == set()
    assert [s.args for s in rpn.leaves(bound)] == [
        (2002.0,), (7001.0,), (7001.0,), (1001.0, 5001.0)]
    assert all(isinstance(a, float) for s in rpn.leaves(bound) for a in s.args)
    assert rpn.to_rpn(bound) == "9001$2002 9006$7001 9007$7001 | + 9003$1001$5001 +"
    assert [s.position for s in rpn.leaves(bound)] == [1, 2, 3, 6]


def test_bind_missing_value_names_placeholder_and_token():
    tree = rpn.parse("9001$oid 9002$oid + 9003$uid +")
    with pytest.raises(RpnError) as err:
        rpn.bind(tree, {"oid": 7001})
    assert err.value.token == "9003$uid" and err.value.position == 4
    assert "'uid'" in str(err.value) and "token 4" in str(err.value)


@pytest.mark.parametrize("value", [math.nan, math.inf, "7001", True])
def test_bind_rejects_non_numbers(value):
    with pytest.raises(RpnError) as err:
        rpn.bind(rpn.parse("9001$oid +"), {"oid": value})
    assert "'oid'" in str(err.value) and err.value.position == 1


def test_errors_after_parsing_quote_the_token_as_written():
    tree = rpn.parse("9001$oid 9010$2.50 +")
    with pytest.raises(RpnError) as err:
        rpn.check_subtasks(tree, {9001})
    assert err.value.token == "9010$2.50" and err.value.position == 2
    with pytest.raises(RpnError) as err:
        rpn.bind(rpn.parse("9001$1.0 9003$uid +"), {})
    assert err.value.token == "9003$uid"


def test_check_subtasks_and_known_ids():
    tree = rpn.parse("9001$oid 9010$oid +")
    rpn.check_subtasks(tree, {9001, 9010})
    with pytest.raises(RpnError) as err:
        rpn.check_subtasks(tree, {9001, 9002})
    assert err.value.token == "9010$oid" and err.value.position == 2
    assert "9010" in str(err.value)
    with pytest.raises(RpnError) as err:
        rpn.parse("9001$oid 9010$oid +", known_ids={9001})
    assert err.value.position == 2


def test_leaves_in_execution_order():
    tree = rpn.parse("9001$1 9002$2 | 9003$3 + 9004$4 9005$5 + |")
    assert [s.subtask_id for s in rpn.leaves(tree)] == [9001, 9002, 9003, 9004, 9005]


ERRORS = [
    # text, token, position, part of the message
    ("", "", 0, "empty"),
    ("   \t ", "", 0, "empty"),
    ("9001", "9001", 1, "subtask block needs at least one argument"),
    ("9001$oid 9002 +", "9002", 2, "needs at least one argument"),
    ("foo", "foo", 1, "unknown token"),
    ("9001$oid 9002$oid * ", "*", 3, "unknown token"),
    ("9001$oid 9002$oid ++", "++", 3, "unknown token"),
    ("+", "+", 1, "needs an operand"),
    ("|", "|", 1, "needs two operands"),
    ("9001$oid |", "|", 2, "needs two operands, the stack holds 1"),
    ("9001$oid 9002$oid + + |", "|", 5, "needs two operands"),
    ("9001$oid 9002$oid", "9001$oid", 1, "2 operands left over"),
    ("9001$1 9002$2 9003$3 +", "9001$1", 1, "2 operands left over"),
    ("9001$1 9002$2 9003$3", "9001$1", 1, "3 operands left over"),
    ("8001$oid +", "8001$oid", 1, "outside 9001-9999"),
    ("9001$oid 10000$oid +", "10000$oid", 2, "outside 9001-9999"),
    ("9000$1", "9000$1", 1, "outside"),
    ("$5 +", "$5", 1, "no subtask id"),
    ("9x$1", "9x$1", 1, "not an integer"),
    ("9001.0$1", "9001.0$1", 1, "not an integer"),
    ("9001$", "9001$", 1, "argument 1 is empty"),
    ("9001$1$$2", "9001$1$$2", 1, "argument 2 is empty"),
    ("9001$xid", "9001$xid", 1, "unknown placeholder 'xid'"),
    ("9001$OID", "9001$OID", 1, "unknown placeholder 'OID'"),
    ("9001$oid 9002$1-2 +", "9002$1-2", 2, "not a number"),
    ("9001$1_000", "9001$1_000", 1, "not a number"),
    ("9001$nan", "9001$nan", 1, "not a finite number"),
    ("9001$-inf", "9001$-inf", 1, "not a finite number"),
    ("9001$Infinity", "9001$Infinity", 1, "not a finite number"),
    ("9001$1e999", "9001$1e999", 1, "not a finite number"),
]


@pytest.mark.parametrize(("text", "token", "position", "part"), ERRORS)
def test_errors_name_token_and_position(text, token, position, part):
    with pytest.raises(RpnError) as err:
        rpn.parse(text)
    exc = err.value
    assert isinstance(exc, ValueError)
    assert exc.token == token
    assert exc.position == position
    assert part in str(exc)
    if position:
        assert f"token {position} {token!r}" in str(exc)


def test_non_string_input():
    with pytest.raises(RpnError, match="must be a str"):
        rpn.parse(None)  # type: ignore[arg-type]


def test_huge_token_is_shortened_in_the_message():
    with pytest.raises(RpnError) as err:
        rpn.parse("9001$" + "x" * 10_000)
    assert len(str(err.value)) < 300
    assert err.value.token.startswith("9001$xxx")


# ---------------------------------------------------------------------------- properties

_numbers = st.floats(allow_nan=False, allow_infinity=False) | st.integers(-10**6, 10**6).map(
    float)
_args = st.lists(st.sampled_from(sorted(rpn.PLACEHOLDERS)) | _numbers, min_size=1, max_size=4)
_leaf = st.builds(lambda sid, args: Subtask(sid, tuple(args)), st.integers(9001, 9999), _args)


def _make(kind, children):
    flat = []
    for c in children:  # the canonical form flattens same-kind children
        flat.extend(c.children if type(c) is kind else (c,))
    return kind(tuple(flat))


def _extend(children):
    group = st.lists(children, min_size=2, max_size=4)
    return group.map(lambda cs: _make(Series, cs)) | group.map(lambda cs: _make(Parallel, cs))


_nested = st.recursive(_leaf, _extend, max_leaves=30)
# at the root also a series of one (the one-operand '+' form) around a leaf or a parallel block
_trees = _nested | _leaf.map(lambda s: Series((s,))) | _nested.filter(
    lambda t: isinstance(t, Parallel)).map(lambda p: Series((p,)))


@settings(max_examples=200, deadline=None)
@given(_trees)
def test_round_trip(tree):
    text = rpn.to_rpn(tree)
    parsed = rpn.parse(text)
    assert parsed == tree
    assert rpn.to_rpn(parsed) == text
    assert rpn.leaves(parsed) == rpn.leaves(tree)
    # positions point at the subtask's own token
    tokens = text.split()
    for leaf in rpn.leaves(parsed):
        assert rpn.parse(tokens[leaf.position - 1]) == leaf


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from(["+", "|", "9001$oid", "9002$1.5", "9003", "x", "9001$", "$",
                                 "9001$nan", "8000$1", "9001$-1$2$3$0.5"]), max_size=12))
def test_token_soup_gives_tree_or_rpn_error(tokens):
    text = " ".join(tokens)
    try:
        tree = rpn.parse(text)
    except RpnError as exc:
        assert 0 <= exc.position <= len(tokens)
        if exc.position:
            assert exc.token == tokens[exc.position - 1]
        return
    assert rpn.parse(rpn.to_rpn(tree)) == tree
