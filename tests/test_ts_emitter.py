"""tms_ts.emitter and scripts/generate_script: the task as a standalone SMACH script."""
from __future__ import annotations

import ast
import importlib.util
import math
import os
import subprocess
import sys
import textwrap

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tms_ts import builder, emitter, rpn
from tms_ts.smach_compat import route_smach_logs_to_logging, smach

NAMES = {9001: "move", 9002: "grasp", 9003: "give", 9004: "open", 9005: "close",
         9006: "random_move", 9007: "sensing"}
VALUES = {"oid": 7001, "uid": 1001, "pid": 5001, "rid": 2002}
RPN_8001 = "9001$oid 9002$oid + 9003$uid +"
CLI_TIMEOUT = 60  # s, a bound on each subprocess

route_smach_logs_to_logging()

# the script excerpt printed in the paper (SPEC section 2)
PAPER_EXCERPT = """\
smach.StateMachine.add('move',
    ServiceState('rp_cmd', rp_cmd, request = rp_cmdRequest(9001, 2002, [7001])),
    transitions={'succeeded':'grasp'})
smach.StateMachine.add('grasp',
    ServiceState('rp_cmd', rp_cmd, request = rp_cmdRequest(9002, 2002, [7001])),
    transitions={'succeeded':'give'})
smach.StateMachine.add('give',
    ServiceState('rp_cmd', rp_cmd, request = rp_cmdRequest(9003, 2002, [1001])),
    transitions={'succeeded':'succeeded', 'aborted':'aborted'})
"""


def bound(text: str) -> rpn.Node:
    return rpn.bind(rpn.parse(text), VALUES)


def emit_8001(**kw) -> str:
    return emitter.emit(bound(RPN_8001), 2002, NAMES, task_id=8001, task_name="get_object",
                        rpn=RPN_8001, **kw)


def load(source: str, path, name: str = "emitted_task"):
    """Import an emitted script as a module (so its main does not run)."""
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def structure(sm) -> list:
    """Everything that defines a machine: containers, labels, transitions, leaf requests."""
    out = []
    todo = [("", sm)]
    while todo:
        path, container = todo.pop(0)
        kids = container.get_children()
        out.append((path, type(container).__name__, list(kids),
                    getattr(container, "_transitions", None)))
        for label, state in kids.items():
            if isinstance(state, smach.Container):
                todo.append((f"{path}/{label}", state))
            else:
                req = state._request
                out.append((f"{path}/{label}", type(state).__name__, state.label,
                            state._service_name, req.command, req.robot_id, list(req.arg),
                            state.wait_timeout, state.call_timeout, state.observer))
    return out


def seeded_tasks() -> list[dict]:
    from tms_db.store import Store, default_seed_path

    with Store(":memory:", seed_path=default_seed_path()) as store:
        return store.by_type("task")


# ------------------------------------------------------------------------------- emit

def test_paper_excerpt_for_8001():
    source = emit_8001()
    body = textwrap.dedent(source.split("    with sm:\n", 1)[1].split("    _label_leaves")[0])
    assert body == PAPER_EXCERPT
    for line in PAPER_EXCERPT.splitlines():
        assert line.strip() in source
    assert "containers.series()" in source
    assert "from tms_ts.service_state import ServiceState" in source


def test_float_args_printed_to_round_trip():
    text = "9001$-1$5.5$2.0$-1.5708 9001$-1$2.0$3.0$1.5708 + 9001$-1$5.5$2.0$-1.5708 +"
    source = emitter.emit(bound(text), 2002, NAMES, task_id=8004, rpn=text)
    assert "rp_cmdRequest(9001, 2002, [-1, 5.5, 2, -1.5708])" in source
    assert "rp_cmdRequest(9001, 2002, [-1, 2, 3, 1.5708])" in source
    assert emitter.literal_number(0.1 + 0.2) == repr(0.1 + 0.2)
    assert float(emitter.literal_number(1e300)) == 1e300
    assert emitter.literal_number(7001.0) == "7001"


def test_number_literals_are_exactly_the_parsed_values():
    for value in (-0.0, 0.0, 1e-320, -1e300, 0.1, 2.0**60, -7001.0):
        text = emitter.literal_number(value)
        back = ast.literal_eval(text)
        assert back == value and math.copysign(1, back) == math.copysign(1, value), text
    assert emitter.literal_number(-0.0) == "-0.0"
    source = emitter.emit(bound("9001$-0$-1.5 +"), 2002, NAMES)
    assert "rp_cmdRequest(9001, 2002, [-0.0, -1.5])" in source


@pytest.mark.parametrize("task", seeded_tasks(), ids=lambda t: f"{t['id']}_{t['name']}")
def test_every_seeded_task_compiles_and_matches_build(task, tmp_path):
    tree = bound(task["etcdata"])
    source = emitter.emit(tree, 2002, NAMES, task_id=task["id"], task_name=task["name"],
                          rpn=task["etcdata"])
    compile(source, f"task_{task['id']}.py", "exec")
    module = load(source, tmp_path / f"task_{task['id']}.py")
    observer = object()
    emitted = module.build(wait_timeout=2.5, call_timeout=9.0, observer=observer)
    built = builder.build(tree, 2002, NAMES, wait_timeout=2.5, call_timeout=9.0,
                          observer=observer)
    assert structure(emitted) == structure(built.sm)
    assert module.LABELS == built.labels
    assert module.TASK_ID == task["id"] and module.TASK_NAME == task["name"]
    assert module.TASK_STRING == task["etcdata"] and module.ROBOT_ID == 2002


def test_parallel_blocks_use_containers_parallel(tmp_path):
    text = "9001$rid 9001$1 9002$2 + 9003$3 | +"  # a series inside a parallel
    source = emitter.emit(bound(text), 2002, NAMES)
    assert "containers.parallel()" in source and "smach.Concurrence.add('series'," in source
    module = load(source, tmp_path / "nested.py")
    assert structure(module.build()) == structure(builder.build(bound(text), 2002, NAMES).sm)


def test_deep_nesting_compiles(tmp_path):
    # far more than Python's 20 statically nested blocks
    depth = rpn.MAX_DEPTH
    text = "9001$0 " + " ".join(f"9002${i} {'+' if i % 2 else '|'}" for i in range(depth))
    tree = rpn.parse(text)
    source = emitter.emit(tree, 2002, NAMES)
    compile(source, "deep.py", "exec")
    module = load(source, tmp_path / "deep.py")
    assert structure(module.build()) == structure(builder.build(tree, 2002, NAMES).sm)


def test_untrusted_text_cannot_inject_code(tmp_path):
    evil = 'x"""\nimport os; os._exit(3)  # \'\'\' \\'
    tree = bound("9001$oid +")
    source = emitter.emit(tree, 2002, {9001: evil}, task_id=8001, task_name=evil, rpn=evil)
    module_ast = ast.parse(source)
    plain = ast.parse(emitter.emit(tree, 2002, {9001: "move"}, task_id=8001, task_name="n",
                                   rpn="9001$oid +"))
    # same statements, nothing extra; the name survives only inside string constants
    assert [type(n).__name__ for n in module_ast.body] == [
        type(n).__name__ for n in plain.body]
    for line in source.splitlines():
        if line.lstrip().startswith("#"):
            assert '"' not in line and "'" not in line and "\\" not in line
    module = load(source, tmp_path / "evil.py")
    assert module.TASK_NAME == evil
    label = module.LABELS[0]
    assert label.replace("_", "").isalnum()


def test_emit_errors():
    with pytest.raises(rpn.RpnError, match="'oid'"):
        emitter.emit(rpn.parse("9001$oid +"), 2002, NAMES)
    with pytest.raises(ValueError, match="robot_id"):
        emitter.emit(bound("9001$oid +"), "2002", NAMES)  # type: ignore[arg-type]


_num = st.floats(allow_nan=False, allow_infinity=False, width=64)
_leaf = st.builds(lambda sid, args: rpn.Subtask(sid, tuple(args)), st.integers(9001, 9008),
                  st.lists(_num, min_size=1, max_size=5))


def _group(children):
    g = st.lists(children, min_size=2, max_size=3)
    return g.map(lambda cs: rpn.Series(tuple(cs))) | g.map(lambda cs: rpn.Parallel(tuple(cs)))


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.recursive(_leaf, _group, max_leaves=12))
def test_random_trees_compile_and_match_build(tmp_path, tree):
    source = emitter.emit(tree, 2003, NAMES, task_id=8100, task_name="random")
    compile(source, "random.py", "exec")
    module = load(source, tmp_path / "random_task.py", name="emitted_random")
    assert structure(module.build()) == structure(builder.build(tree, 2003, NAMES).sm)


def test_emitted_script_cli_without_rp_cmd(tmp_path, ros_master):
    path = tmp_path / "task_8001.py"
    path.write_text(emit_8001(service_name="/no_such_rp_cmd"))
    env = dict(os.environ, ROS_MASTER_URI=ros_master, ROS_HOME=str(tmp_path))
    help_run = subprocess.run([sys.executable, str(path), "--help"], capture_output=True,
                              text=True, timeout=CLI_TIMEOUT, env=env)
    assert help_run.returncode == 0 and "--wait-timeout" in help_run.stdout
    bad = subprocess.run([sys.executable, str(path), "--wait-timeout", "-1"],
                         capture_output=True, text=True, timeout=CLI_TIMEOUT, env=env)
    assert bad.returncode == 2
    run = subprocess.run([sys.executable, str(path), "--wait-timeout", "0.3"],
                         capture_output=True, text=True, timeout=CLI_TIMEOUT, env=env)
    assert run.returncode == 1, run.stderr
    assert run.stdout.strip().splitlines()[-1] == "aborted"


# ------------------------------------------------------------------- generate_script

def generate(*args: str, home) -> subprocess.CompletedProcess:
    env = dict(os.environ, ROS_HOME=str(home))  # no database file there: the seed is used
    return subprocess.run(["rosrun", "tms_ts", "generate_script", *args], capture_output=True,
                          text=True, timeout=CLI_TIMEOUT, env=env)


def core(source: str) -> str:
    return source.split("    with sm:\n", 1)[1].split("    _label_leaves")[0]


def test_generate_script_prints_the_paper_script(tmp_path):
    out = generate("--rpn", RPN_8001, "--robot", "2002", "--object", "7001", "--user", "1001",
                   home=tmp_path)
    assert out.returncode == 0, out.stderr
    assert textwrap.dedent(core(out.stdout)) == PAPER_EXCERPT
    compile(out.stdout, "generated.py", "exec")


def test_generate_script_task_from_db(tmp_path):
    out = generate("--task", "8001", "--robot", "2002", "--object", "7001", "--user", "1001",
                   home=tmp_path)
    assert out.returncode == 0, out.stderr
    assert textwrap.dedent(core(out.stdout)) == PAPER_EXCERPT
    assert "TASK_ID = 8001" in out.stdout and "TASK_NAME = 'get_object'" in out.stdout


def test_generate_script_reads_a_db_file_and_writes_a_file(tmp_path):
    from tms_db.store import Store

    db = tmp_path / "tms.sqlite"
    Store(str(db)).close()  # a database file seeded from the package seed
    target = tmp_path / "task_8003.py"
    out = generate("--task", "8003", "--robot", "2006", "--object", "7001", "--db", str(db),
                   "-o", str(target), home=tmp_path / "elsewhere")
    assert out.returncode == 0, out.stderr
    assert out.stdout == ""
    source = target.read_text()
    assert "smach.Concurrence.add('random_move'," in source
    assert "rp_cmdRequest(9007, 2006, [7001])" in source
    compile(source, str(target), "exec")


@pytest.mark.parametrize(("args", "parts"), [
    (["--rpn", "9001$oid 9002$oid |  |", "--robot", "2002", "--object", "7001"],
     ["token 4", "'|'"]),
    (["--rpn", "9001$oid 9002$xid +", "--robot", "2002", "--object", "7001"],
     ["token 2", "'9002$xid'", "xid"]),
    (["--rpn", "9001$oid 9003$uid +", "--robot", "2002", "--object", "7001"],
     ["token 2", "'uid'", "--user"]),
    (["--rpn", "9001$1 9055$1 +", "--robot", "2002"], ["token 2", "9055"]),
    (["--task", "8077", "--robot", "2002"], ["task 8077"]),
    (["--task", "8001", "--robot", "2002", "--db", "/nonexistent/x.sqlite"], ["not found"]),
    (["--rpn", "9001$1 +"], ["--robot"]),
    (["--rpn", "9001$1 +", "--robot", "abc"], ["'abc'"]),
])
def test_generate_script_bad_input(tmp_path, args, parts):
    out = generate(*args, home=tmp_path)
    assert out.returncode == 2
    assert out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert "Traceback" not in out.stderr
    for part in parts:
        assert part in lines[0]
