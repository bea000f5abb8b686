"""Every public function of the ROS-free cores, called with any value (issue 13 §9).

The contract (top-level README, "Bad input"): a public function or constructor of a ROS-free core
module, given input it cannot use, raises ``ValueError`` or ``TypeError`` -- its package's error
class where it has one (``RpnError``, ``DbError``, ``MapError``, ``SpecError`` ... all subclass
``ValueError``) -- and nothing else: no ``OverflowError`` from a number beyond float64's range, no
``KeyError``/``IndexError``/``AttributeError`` from a malformed container, no ``RecursionError``
from a nested one, no ``MemoryError`` or hang from an absurd size. A few modules document one more
error of their own (:data:`EXTRA_ERRORS`, e.g. ``BagError`` for a file that is not a bag).

The ROS-free core modules are found, not listed: every module under ``src/*/src/<pkg>/`` except
the ROS adapters of :data:`ROS_ADAPTERS`; :func:`test_every_core_module_imports_without_rospy`
checks in a fresh interpreter in which ``import rospy`` fails that each of them imports (and that
each adapter does need rospy, so the list stays true). Their public callables are found by
introspection: every public function and class defined in the module, and the public methods of
the classes :data:`INSTANCES` can build cheaply. Arguments come from the signature's type hints
(:func:`typed`): values of the hinted type with its edges (``10**400``, ``-0.0``, nan, inf,
2**63, bools for ints, 200 000-character and numeric strings, ...) mixed with any value at all
(:data:`ANY`: None, bytes, complex, nested and 5 000-deep lists, dicts, objects). Parameters that
are objects or callbacks (a DB, a room, a robot profile, a clock) get valid doubles
(:data:`DOUBLES`), the rest are fuzzed. What is left out, and why, is :data:`EXCLUDED`.

Two passes: :func:`test_each_argument_takes_every_edge_value` sets one argument at a time to each
edge value with the others plausible; the hypothesis pass draws whole argument lists.
``make test`` runs small counts, ``make faults`` (``TMS_FULL=1``) the full ones (figures.count).
"""
from __future__ import annotations

import argparse
import ast
import collections.abc as cabc
import dataclasses
import enum
import importlib
import inspect
import json
import math
import os
import subprocess
import sys
import types
import typing
from decimal import Decimal
from fractions import Fraction
from pathlib import Path

import figures
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

pytestmark = pytest.mark.fuzz

SRC = Path(__file__).resolve().parent.parent / "src"

# A ROS-free core is a module under src/*/src/<pkg>/ with no ``import rospy`` anywhere in it (an
# AST check: a module that imports rospy only inside a function, like tms_bringup.demo, is a ROS
# program too) that does not import it through another package either:
INDIRECT_ROS = {"tms_bringup.graph": "imports rosnode, which imports rospy"}


def imports_rospy(path: Path) -> bool:
    """True if the module has an ``import rospy`` / ``from rospy... import`` statement."""
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                 else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
        if any(n == "rospy" or n.startswith("rospy.") for n in names):
            return True
    return False


SMALL, FULL = 12, 200
EXAMPLES = figures.count(SMALL, FULL)


def core_modules() -> list[str]:
    """Every ROS-free core module (see above), sorted."""
    found = []
    for pkg in sorted(SRC.glob("*/src/*/__init__.py")):
        for f in sorted(pkg.parent.glob("*.py")):
            name = f"{pkg.parent.name}.{f.stem}"
            if f.stem != "__init__" and name not in INDIRECT_ROS and not imports_rospy(f):
                found.append(name)
    return found


# ------------------------------------------------------------------------ the guard

_BLOCKED_IMPORT = r"""
import importlib, json, sys

class NoRospy:
    def find_spec(self, name, path=None, target=None):
        if name == "rospy" or name.startswith("rospy."):
            raise ImportError("rospy is not available here")

sys.meta_path.insert(0, NoRospy())
failed = {}
for name in json.loads(sys.argv[1]):
    try:
        importlib.import_module(name)
    except Exception as exc:
        failed[name] = f"{type(exc).__name__}: {exc}"
print(json.dumps(failed))
"""


def test_every_core_module_imports_without_rospy():
    """Each ROS-free core imports in an interpreter where ``import rospy`` fails; each module of
    INDIRECT_ROS does fail there (else it is a core, and belongs to this fuzz)."""
    cores, indirect = core_modules(), sorted(INDIRECT_ROS)
    assert len(cores) > 40, cores
    out = subprocess.run([sys.executable, "-c", _BLOCKED_IMPORT, json.dumps(cores + indirect)],
                         capture_output=True, text=True, timeout=120, check=True)
    failed = json.loads(out.stdout.strip().splitlines()[-1])
    assert {m: failed[m] for m in cores if m in failed} == {}
    assert [m for m in indirect if m not in failed] == [], "no longer needs rospy: a core"


# ------------------------------------------------------------------------ values

class DeepList(list):
    """A list nested ``depth`` deep; its repr stays short (a falsifying example is printable)."""

    def __init__(self, depth: int) -> None:
        inner: list = []
        for _ in range(depth - 1):
            inner = [inner]
        super().__init__([inner])
        self.depth = depth

    def __repr__(self) -> str:
        return f"<list nested {self.depth} deep>"


class DeepDict(dict):
    def __init__(self, depth: int) -> None:
        inner: dict = {}
        for _ in range(depth - 1):
            inner = {"a": inner}
        super().__init__(a=inner)
        self.depth = depth

    def __repr__(self) -> str:
        return f"<dict nested {self.depth} deep>"


class Huge(str):
    """A long string with a short repr."""

    def __repr__(self) -> str:
        return f"<{len(self)} chars {str.__repr__(self[:12])}...>"


class HugeBytes(bytes):
    def __repr__(self) -> str:
        return f"<{len(self)} bytes {bytes.__repr__(self[:12])}...>"


BIG = 10 ** 400  # beyond float64: float(BIG), math.isfinite(BIG), BIG * 0.5 raise OverflowError
INT_EDGES = [0, 1, -1, 2 ** 31 - 1, 2 ** 31, -2 ** 31 - 1, 2 ** 63, -2 ** 63 - 1, 2 ** 64,
             10 ** 18, 2 ** 1024, BIG, -BIG, True, False]
FLOAT_EDGES = [0.0, -0.0, 1.0, math.nan, -math.nan, math.inf, -math.inf, 1e308, -1e308,
               5e-324, 1.7976931348623157e308, 1e-300, 2.0 ** 53 + 1, BIG, -BIG, 2 ** 1024,
               10 ** 18, True]
TEXT_EDGES = ["", " ", "0", "-0", "1", "nan", "NaN", "inf", "-inf", "1e999", "-1e999", "1e-400",
              "0x10", "1_000", " 1 ", "None", "[]", "{}", "\x00", "\ud800", "a\nb", "é" * 300,
              Huge("9" * 5000), Huge("1" + "0" * 400), Huge("x" * 200_000), Huge("[" * 5000),
              Huge("9001$oid " * 3000 + "+ " * 2999), "9001$oid +", "9001$1e999 +",
              f"9001${BIG} +", "deadline;1e999", "capabilities;9001,99999999999999999999",
              "approach;smartpal5_1:1e999,0,0", "1001", "person_1", "チップスター"]
BYTES_EDGES = [b"", b"\x00", b"\xff\xfe", HugeBytes(b"\x89PNG" + b"\x00" * 100_000)]
# made afresh for each call: a function may keep or change what it is given
OTHER = [lambda: None, object, lambda: 1j, lambda: complex(math.inf, math.nan),
         lambda: Decimal("nan"), lambda: Decimal("1e9999"), lambda: Fraction(1, 3),
         lambda: Ellipsis, lambda: type, lambda: print, frozenset, lambda: range(3),
         lambda: DeepList(5000), lambda: DeepDict(5000), lambda: [BIG], lambda: [math.nan] * 3,
         lambda: {"id": BIG}, lambda: (BIG, BIG, BIG), lambda: {"x": math.inf, "y": -0.0},
         lambda: [[1, 2]] * 3, lambda: {1: {2: {3: None}}}]

_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(), st.sampled_from(INT_EDGES),
    st.floats(), st.sampled_from(FLOAT_EDGES), st.text(max_size=20), st.sampled_from(TEXT_EDGES),
    st.binary(max_size=20), st.sampled_from(BYTES_EDGES), st.complex_numbers(),
    st.sampled_from(OTHER).map(lambda make: make()))
_hashable = st.one_of(st.none(), st.booleans(), st.integers(), st.sampled_from(INT_EDGES),
                      st.floats(), st.text(max_size=10), st.binary(max_size=5))
ANY = st.recursive(
    _scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.tuples(inner, inner),
                            st.dictionaries(_hashable, inner, max_size=3),
                            st.frozensets(_hashable, max_size=3)),
    max_leaves=6)

INTS = st.one_of(st.integers(-3, 12000), st.integers(), st.sampled_from(INT_EDGES),
                 st.sampled_from([1.5, math.nan, math.inf, 1e300, "1", None]))
FLOATS = st.one_of(st.floats(-10, 10), st.floats(), st.integers(-100, 100),
                   st.sampled_from(FLOAT_EDGES), st.sampled_from(["1.0", None, 1j]))
TEXTS = st.one_of(st.text(max_size=30), st.sampled_from(TEXT_EDGES),
                  st.from_regex(r"[0-9$a-z+| .e-]{0,40}", fullmatch=True))
# values of the type only (for a dataclass's fields): an int stands for a float, as in hints
INTS_STRICT = st.one_of(st.integers(-3, 12000), st.integers(), st.sampled_from(INT_EDGES))
FLOATS_STRICT = st.one_of(st.floats(-10, 10), st.floats(), st.integers(-100, 100),
                          st.sampled_from(FLOAT_EDGES))
BOOLS = st.one_of(st.booleans(), st.sampled_from([0, 1, 2, -1, None, "true", "", 1.0]))
BYTES = st.one_of(st.binary(max_size=40), st.sampled_from(BYTES_EDGES))

# files a path argument may name, made by the ``workdir`` fixture in the test's own directory
# (the calls run there, so a relative path a function writes lands in it)
FILES = {"empty": b"", "garbage": bytes(range(256)) * 8, "bad.yaml": b"room: [\n",
         "list.yaml": b"- 1\n- 2\n", "deep.yaml": b"[" * 3000 + b"]" * 3000,
         "big.yaml": b"room: {size: [1e999, 1e999]}\n", "text.log": b"no bag here\n",
         "fake.bag": b"#ROSBAG V2.0\n" + b"\x00" * 64}
PATH_NAMES = ["missing", "missing.bag", "missing/deeper.yaml", "dir", "dir/", ".", "", *FILES]
PATH_OBJECTS = st.sampled_from(PATH_NAMES).map(Path)
PATHS = st.one_of(st.sampled_from(PATH_NAMES), PATH_OBJECTS,
                  st.sampled_from(["\x00", "a\x00b", Huge("p" * 5000), None, 1, b"empty"]))
# parameters that name a file or directory to read or write: never arbitrary text, which could
# name a file outside the test's directory
PATH_PARAMS = {"path", "out", "out_dir", "db_path", "seed_path", "log", "log_path", "bag", "work",
               "run_dir", "name_or_path", "spec", "bags"}


def _callback(result: object) -> typing.Callable:
    def callback(*args, **kwargs):
        return result
    return callback


class RpDb:
    """tms_rp.interfaces.Db over a real Store (the node's adapter does the same over ROS)."""

    def __init__(self, store) -> None:
        self.store = store

    def definition(self, id):
        return self.store.definition(id)

    def current(self, id, sensor=0):
        rows = self.store.current(id, sensor)
        return rows[0] if rows else None

    def by_type(self, type):
        return self.store.by_type(type)

    def write(self, records):
        self.store.write(list(records))


class TsLookup:
    """tms_ts.prepare.Lookup and tms_ts.master.Lookup over a real Store."""

    def __init__(self, store) -> None:
        self.store = store

    def definition(self, entity_id):
        return self.store.definition(entity_id)

    def subtask_names(self):
        return {9001: "move", 9002: "grasp", 9003: "give", 9004: "open", 9005: "close",
                9006: "random_move", 9007: "sensing"}

    def subtask_deadlines(self):
        return {9001: 180.0, 9002: 90.0, 9003: 120.0}

    def robots(self):
        from tms_ts.selection import RobotInfo
        return [RobotInfo(2002, "smartpal5_1", None), RobotInfo(2006, "kxp", frozenset({9001}))]


class Controller:
    """A robot controller that does every motion at once."""

    def move_relative(self, dx, dy, dth): pass
    def turn(self, angle): pass
    def drive(self, distance): pass
    def arm(self, joints): pass
    def gripper(self, open): pass
    def stop(self): pass


class Clock:
    def now(self):
        return 0.0

    def sleep(self, seconds):
        pass


class Sim:
    def attach(self, robot, link, obj, max_distance): pass
    def detach(self, obj, to_body=""): pass


class Poses:
    def pose(self, robot_id):
        return (1.0, 1.0, 0.0)


class Doubles:
    """Valid objects for parameters that are objects, built once (the DB is a seeded SQLite)."""

    def __init__(self) -> None:
        from tms_bringup.markers import parse_world
        from tms_db.store import Store
        from tms_rp.grid_map import room_from_spec
        from tms_rp.robots import profile
        from tms_sim.describe import describe_scenario
        from tms_sim.spec import load_scenario, load_world
        from tms_ts import rpn
        from tms_ur.cli import VocabularySource
        from tms_ur.text import Vocabulary

        self.store = Store(":memory:")
        self.world_spec = load_world()
        self.scenario = load_scenario("default", self.world_spec)
        self.room = room_from_spec(self.world_spec)
        self.grid = self.room.grid(0.3)
        self.profile = profile(2002)
        self.markers_world = parse_world(json.dumps(describe_scenario()))
        self.vocabulary = Vocabulary(self.store.by_type("robot") + self.store.by_type("object")
                                     + self.store.by_type("person"))
        self.source = VocabularySource(self.vocabulary)
        self.trees = [rpn.parse(t) for t in ("9001$oid 9002$oid + 9003$uid +",
                                             "9001$7001 9006$1 9007$2 | +", "9001$-1$1$2$0.5 +")]
        self.by_name = {
            "Db": RpDb(self.store), "Lookup": TsLookup(self.store), "Store": self.store,
            "Room": self.room, "GridMap": self.grid, "RobotProfile": self.profile,
            "Vocabulary": self.vocabulary, "NameSource": self.source, "WorldSpec": self.world_spec,
            "ScenarioSpec": self.scenario, "World": self.markers_world, "Controller": Controller(),
            "Clock": Clock(), "Sim": Sim(), "Poses": Poses(),
            "Generator": np.random.default_rng(0), "Logger": None, "Event": None,
        }

    def for_class(self, cls: type) -> st.SearchStrategy | None:
        name = cls.__name__
        if issubclass(cls, BaseException):
            return st.one_of(st.builds(ValueError, ANY), st.builds(KeyError, ANY),
                             st.builds(OSError), st.builds(RuntimeError, TEXTS, TEXTS))
        if name == "SimWorld":
            if "SimWorld" not in self.by_name:
                from tms_sim.world import SimWorld
                self.by_name["SimWorld"] = SimWorld()
            return st.just(self.by_name["SimWorld"])
        if name in self.by_name:
            value = self.by_name[name]
            return st.just(value)
        if name in ("Node", "Subtask", "Series", "Parallel"):
            return st.sampled_from(self.trees)
        return None


_DOUBLES: Doubles | None = None


def doubles() -> Doubles:
    global _DOUBLES
    if _DOUBLES is None:
        _DOUBLES = Doubles()
    return _DOUBLES


# ------------------------------------------------------------------------ hints to strategies

def resolve(annotation: object, namespace: dict) -> object:
    """The annotation as a type (string annotations evaluated in the module); Any if unknown."""
    if annotation is inspect.Parameter.empty:
        return typing.Any
    if isinstance(annotation, str):
        try:
            return eval(annotation, {**vars(typing), **vars(cabc), **namespace})  # noqa: S307
        except Exception:  # noqa: BLE001 - a name only imported under TYPE_CHECKING
            pass
        try:
            return _load(annotation)  # a dotted name (HINTS)
        except (ValueError, ImportError, AttributeError):
            return typing.Any
    return annotation


# hints a signature leaves out, by function
HINTS = {"describe": {"world": "tms_sim.world.SimWorld"}}

_SEQUENCES = {list, tuple, cabc.Sequence, cabc.Iterable, cabc.Collection, cabc.MutableSequence,
              cabc.Iterator}
_MAPPINGS = {dict, cabc.Mapping, cabc.MutableMapping}
_SETS = {set, frozenset, cabc.Set, cabc.MutableSet}


_PLAIN = {bool, int, float, str, bytes, Path, os.PathLike, np.ndarray, type(None), object,
          typing.Any}


def is_plain(tp: object) -> bool:
    """Made of builtin types only (no project class, no callback): any value may stand in."""
    if tp in _PLAIN:
        return True
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType) or origin in _SEQUENCES | _MAPPINGS | _SETS:
        return all(is_plain(a) for a in args if a is not Ellipsis)
    return tp in _SEQUENCES | _MAPPINGS | _SETS


def needs_double(tp: object, seen: frozenset = frozenset()) -> str | None:
    """The name of a class in ``tp`` that is an object this test has no valid double for."""
    if is_plain(tp) or tp in seen:
        return None
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is cabc.Callable or tp is cabc.Callable:
        return None
    if args:
        return next((n for a in args if a is not Ellipsis
                     for n in [needs_double(a, seen)] if n), None)
    if not inspect.isclass(tp):
        return None
    if doubles().for_class(tp) is not None or issubclass(tp, enum.Enum):
        return None
    if dataclasses.is_dataclass(tp) or _is_namedtuple(tp):
        params = _params(tp) or {}
        return next((n for h, _ in params.values()
                     for n in [needs_double(h, seen | {tp})] if n), None)
    return tp.__name__


def typed(tp: object, depth: int = 0, strict: bool = False) -> st.SearchStrategy:
    """Values of type ``tp`` including its edges; for a plain type now and then any value at
    all. One of our classes gets an instance (a double, or a dataclass of fuzzed fields).
    ``strict``: only values of the type (a dataclass's fields: what its annotations promise)."""
    s = _typed(tp, depth, strict)
    return st.one_of(s, s, s, ANY) if is_plain(tp) and not strict else s


def _typed(tp: object, depth: int, strict: bool) -> st.SearchStrategy:  # noqa: C901
    if tp is typing.Any or tp is object:
        return ANY
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if depth > 3:
        return st.just(plain(tp))
    if origin in (typing.Union, types.UnionType):
        return st.one_of([_typed(a, depth + 1, strict) for a in args])
    scalars = {bool: (BOOLS, st.booleans()), int: (INTS, INTS_STRICT),
               float: (FLOATS, FLOATS_STRICT), str: (TEXTS, TEXTS), bytes: (BYTES, BYTES),
               Path: (PATHS, PATH_OBJECTS), os.PathLike: (PATHS, PATH_OBJECTS)}
    if tp in scalars:
        return scalars[tp][strict]
    if tp is type(None):
        return st.none()
    if tp is np.ndarray:
        return hnp.arrays(st.sampled_from([np.uint8, np.float64, np.int64, np.bool_]),
                          hnp.array_shapes(min_dims=0, max_dims=4, max_side=6))
    if origin in _SEQUENCES or tp in _SEQUENCES:
        if origin is tuple and args and args[-1] is not Ellipsis:
            return st.tuples(*[typed(a, depth + 1, strict) for a in args])
        item = typed(args[0], depth + 1, strict) if args else ANY
        return st.one_of(st.lists(item, max_size=5), st.lists(item, max_size=5).map(tuple))
    if origin in _MAPPINGS or tp in _MAPPINGS:
        k, v = args if len(args) == 2 else (typing.Any, typing.Any)
        return st.dictionaries(_hashable_of(k), typed(v, depth + 1, strict), max_size=4)
    if origin in _SETS or tp in _SETS:
        items = st.frozensets(_hashable_of(args[0] if args else typing.Any), max_size=5)
        return items.map(set) if (origin or tp) is set else items
    if origin is cabc.Callable or tp is cabc.Callable:
        result = args[-1] if args else typing.Any
        return st.just(_callback(plain(result)))
    if inspect.isclass(tp):
        found = doubles().for_class(tp)
        if found is not None:
            return found
        if issubclass(tp, enum.Enum):
            return st.sampled_from(list(tp))
        if dataclasses.is_dataclass(tp) or _is_namedtuple(tp):
            return _built(tp, depth + 1)
    return st.just(plain(tp))


def _hashable_of(tp: object) -> st.SearchStrategy:
    if tp is int:
        return st.one_of(st.integers(), st.sampled_from(INT_EDGES))
    if tp is str:
        return st.one_of(st.text(max_size=15), st.sampled_from(
            [t for t in TEXT_EDGES if len(t) < 100]))
    if tp is float:
        return st.one_of(st.floats(), st.sampled_from(FLOAT_EDGES))
    return _hashable


def _is_namedtuple(tp: type) -> bool:
    return issubclass(tp, tuple) and hasattr(tp, "_fields")


def _built(cls: type, depth: int) -> st.SearchStrategy:
    """``cls`` (a dataclass or NamedTuple) from fuzzed fields."""
    params = _params(cls)
    if params is None:
        return ANY
    fields = {p: typed(t, depth, strict=True) for p, (t, _) in params.items()}
    return st.fixed_dictionaries(fields).map(lambda kw: _construct(cls, kw))


def _construct(cls: type, kw: dict) -> object:
    try:
        return cls(**kw)
    except (ValueError, TypeError):  # a dataclass that checks its fields: pass it raw
        obj = object.__new__(cls) if not _is_namedtuple(cls) else cls(*kw.values())
        for k, v in kw.items():
            object.__setattr__(obj, k, v)
        return obj


def plain(tp: object, depth: int = 0) -> object:
    """A plausible value of ``tp``: what a callback returns, what a non-fuzzed argument gets."""
    if depth > 4 or tp is typing.Any or tp is object or tp is type(None):
        return None
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        return plain(next((a for a in args if a is not type(None)), type(None)), depth + 1)
    simple = {bool: False, int: 1, float: 1.0, str: "x", bytes: b"x", Path: Path("missing"),
              os.PathLike: Path("missing"), np.ndarray: np.zeros((2, 2, 3), np.uint8)}
    if tp in simple:
        return simple[tp]
    if origin is tuple and args and args[-1] is not Ellipsis:
        return tuple(plain(a, depth + 1) for a in args)
    if origin in _SEQUENCES or tp in _SEQUENCES:
        return [] if origin is not tuple else ()
    if origin in _MAPPINGS or tp in _MAPPINGS:
        return {}
    if origin in _SETS or tp in _SETS:
        return (origin if origin in (set, frozenset) else frozenset)()
    if origin is cabc.Callable or tp is cabc.Callable:
        return _callback(plain(args[-1] if args else None, depth + 1))
    if inspect.isclass(tp):
        d = doubles()
        if tp.__name__ in d.by_name:
            return d.by_name[tp.__name__]
        if tp.__name__ in ("Node", "Subtask", "Series", "Parallel"):
            return d.trees[0]
        if issubclass(tp, enum.Enum):
            return next(iter(tp))
        if dataclasses.is_dataclass(tp) or _is_namedtuple(tp):
            params = _params(tp) or {}
            kw = {p: plain(t, depth + 1) for p, (t, has_default) in params.items()
                  if not has_default}
            try:
                return tp(**kw)
            except Exception:  # noqa: BLE001 - a dataclass that checks its fields
                return None
    return None


def _params(fn: object) -> dict[str, tuple[object, bool]] | None:
    """{name: (resolved type, has a default)} of what ``fn`` takes (self and *args left out)."""
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return None
    target = fn.__init__ if inspect.isclass(fn) else fn
    module = sys.modules.get(getattr(fn, "__module__", ""), None)
    namespace = dict(vars(module)) if module else {}
    if inspect.isclass(fn):
        namespace.update(vars(fn))
    out = {}
    for name, p in sig.parameters.items():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        hint = resolve(HINTS.get(getattr(fn, "__qualname__", ""), {}).get(name, p.annotation),
                       namespace)
        if hint is typing.Any and target is not fn and dataclasses.is_dataclass(fn):
            hint = resolve(fn.__annotations__.get(name, typing.Any), namespace)
        out[name] = (hint, p.default is not inspect.Parameter.empty)
    return out


# ------------------------------------------------------------------------ what is called

# left out, and why (a name is a module, a function, a class or Class.method). Also left out
# without a listing: every ``main`` (a command line: it runs the program, and its contract for bad
# arguments is argparse's exit status 2), every callable that takes ``rospy`` (it drives a live
# ROS graph), and every callable with a parameter that is an object without a double here
# (:func:`unfuzzable`; pytest shows each as skipped with the reason).
EXCLUDED = {
    "tms_bringup.recorder_node": "the recorder node: it talks to the master and starts "
                                 "`rosbag record`",
    "tms_sim.restart.forget_stale_registration": "unregisters names at the live master of "
                                                 "ROS_MASTER_URI",
    "tms_sim.restart.MasterParam": "reads and sets parameters at the live master",
    "tms_sim.world.SimWorld.close": "the world is shared by the SimWorld methods' tests",
}

# documented errors other than ValueError / TypeError, by module
EXTRA_ERRORS: dict[str, tuple[str, ...]] = {
    "tms_bringup.bagdata": ("tms_bringup.bagdata.BagError",),  # not a bag: named, repairable
    "tms_bringup.report": ("tms_bringup.bagdata.BagError",),
}

# functions that start processes or PyBullet: fewer examples
SLOW = {"tms_bringup.recording.repair_one", "tms_bringup.recording.repair_active",
        "tms_bringup.report.build_report"}


# classes whose public methods are fuzzed too, on an instance made by :func:`instance_of` (a
# double, or the constructor with plausible arguments); the other classes' methods need a live
# process, thread, socket or controller (a Recorder, a BaseController ...), or are thin
METHOD_CLASSES = [
    "tms_bringup.markers.World", "tms_bringup.markers.StatusBoard", "tms_db.journal.Journal",
    "tms_db.store.Store", "tms_rc.motion.BaseLimits", "tms_rc.motion.GoTo",
    "tms_rc.motion.GoRelative", "tms_rc.motion.Turn", "tms_rc.motion.Drive",
    "tms_rp.grid_map.Rect", "tms_rp.grid_map.Disc", "tms_rp.grid_map.GridMap",
    "tms_rp.grid_map.Room", "tms_rp.planner.Footprint", "tms_rp.robots.DriveModel",
    "tms_rp.robots.RobotProfile", "tms_rp.trip.TripMeter", "tms_sim.sensors.OdometryModel",
    "tms_sim.sensors.ViconModel", "tms_sim.snapshots.SnapshotQueue", "tms_sim.spec.WorldSpec",
    "tms_sim.world.SimWorld", "tms_ss.ic.Cabinet", "tms_ss.vicon.Batcher",
    "tms_ts.deadlines.Deadlines", "tms_ts.status_memory.StatusMemory",
    "tms_ts.timing.TimingControl", "tms_ur.cli.VocabularySource", "tms_ur.text.Vocabulary",
]


def _load(dotted: str) -> object:
    """The module attribute ``dotted`` names, or for ``module.Class.method`` the method of an
    instance of a METHOD_CLASSES class."""
    module, _, name = dotted.rpartition(".")
    if module in METHOD_CLASSES:
        return getattr(instance_of(_load(module)), name)
    return getattr(importlib.import_module(module), name)


_INSTANCES: dict[type, object] = {}


def instance_of(cls: type) -> object:
    """One instance of ``cls`` for this test: a double, or made with plausible arguments."""
    if cls not in _INSTANCES:
        found = doubles().by_name.get(cls.__name__)
        if found is None:
            params = _params(cls) or {}
            found = cls(**{p: plain(h) for p, (h, has_default) in params.items()
                           if not has_default})
        _INSTANCES[cls] = found
    return _INSTANCES[cls]


def _excluded(name: str) -> bool:
    return any(name == x or name.startswith(x + ".") for x in EXCLUDED)


def public_callables() -> list[str]:
    """Dotted names of every public function and class defined in a ROS-free core module."""
    found = []
    for module_name in core_modules():
        if _excluded(module_name):
            continue
        module = importlib.import_module(module_name)
        for name, obj in vars(module).items():
            dotted = f"{module_name}.{name}"
            if (name.startswith("_") or name == "main"
                    or getattr(obj, "__module__", None) != module_name or _excluded(dotted)):
                continue
            if inspect.isfunction(obj):
                found.append(dotted)
            elif (inspect.isclass(obj) and not getattr(obj, "_is_protocol", False)
                  and not issubclass(obj, BaseException)):  # an error class takes anything
                found.append(dotted)
                if dotted in METHOD_CLASSES:
                    found.extend(f"{dotted}.{m}" for m, v in vars(obj).items()
                                 if not m.startswith("_") and callable(getattr(obj, m))
                                 and not isinstance(v, property | type)
                                 and not _excluded(f"{dotted}.{m}"))
    return found


def allowed(fn: object) -> tuple[type[BaseException], ...]:
    """ValueError, TypeError, the module's EXTRA_ERRORS, and OSError for a function that is
    given a file or directory (the file system's refusal: missing, a directory, name too long)."""
    extra = tuple(_load(e) for e in EXTRA_ERRORS.get(fn.__module__, ()))
    if any(is_path(n, h) for n, (h, _) in (_params(fn) or {}).items()):
        extra += (OSError,)
    return (ValueError, TypeError, *extra)


OMIT = object()

NO_MASTER = "http://127.0.0.1:9/"  # the discard port: a function that looks for a master finds none
CALL_BOUND = 10.0  # s: a call that has not returned by then counts as a hang
PATH_PARAMS |= {"active", "folder", "bag_path", "target"}


def is_path(name: str, hint: object) -> bool:
    """A parameter that names a file or directory (by its name; a str, Path or Any)."""
    return name in PATH_PARAMS and is_plain(hint)
_PATH_ANY = st.one_of(PATHS, PATHS, ANY.filter(lambda v: not isinstance(v, str | bytes | Path)))

# arguments that must not be fuzzed freely: the default of network's ``env`` is os.environ
OVERRIDES: dict[str, dict[str, st.SearchStrategy]] = {
    "tms_bringup.network.find_library": {"env": st.dictionaries(TEXTS, TEXTS, max_size=4)},
    "tms_bringup.network.configure": {"env": st.dictionaries(
        st.sampled_from(["ROS_MASTER_URI", "ROS_IP", "ROS_HOSTNAME", "LD_PRELOAD", "X"]),
        TEXTS, max_size=4)},
}
NEVER_OMIT = {"tms_bringup.network.find_library": {"env"},
              "tms_bringup.network.configure": {"env"}}


class Hang(Exception):
    pass


MEMORY_BOUND = 2 << 30  # bytes of address space a call may add: beyond it, MemoryError


def _address_space() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")


class bounded:
    """Raise :class:`Hang` in this thread if the block runs longer than ``seconds`` (SIGALRM),
    then give pytest-timeout's own alarm back; MemoryError beyond MEMORY_BOUND more memory (an
    absurd size must fail the test, not take the shared machine's memory)."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds

    def __enter__(self):
        import resource
        import signal
        import time

        self.old_limit = resource.getrlimit(resource.RLIMIT_AS)
        resource.setrlimit(resource.RLIMIT_AS,
                           (_address_space() + MEMORY_BOUND, self.old_limit[1]))

        def on_alarm(signum, frame):
            raise Hang(f"no return within {self.seconds} s")

        self.start = time.monotonic()
        self.old_timer = signal.getitimer(signal.ITIMER_REAL)
        self.old_handler = signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, self.seconds)
        return self

    def __exit__(self, *exc):
        import resource
        import signal
        import time

        signal.setitimer(signal.ITIMER_REAL, 0)
        resource.setrlimit(resource.RLIMIT_AS, self.old_limit)
        signal.signal(signal.SIGALRM, self.old_handler)
        left = self.old_timer[0] - (time.monotonic() - self.start)
        if self.old_timer[0] > 0:
            signal.setitimer(signal.ITIMER_REAL, max(left, 0.001), self.old_timer[1])
        return False


def call(fn: typing.Callable, kwargs: dict, ok: tuple[type[BaseException], ...]) -> str | None:
    """None if ``fn(**kwargs)`` returned or raised one of ``ok``; else what it raised."""
    kwargs = {k: v for k, v in kwargs.items() if v is not OMIT}
    before, streams = children(), _streams()
    got = None
    try:
        with bounded(CALL_BOUND):
            fn(**kwargs)
    except ok:
        pass
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # noqa: BLE001 - anything else breaks the contract
        text = str(exc).splitlines()[0][:200] if str(exc) else ""
        got = f"{type(exc).__name__}: {text}"
    left = children() - before
    for pid in left:  # a process it started and did not end: end it, and say so
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass
    if _streams() != streams:  # e.g. open(True) is open(1): closing it closes standard output
        for fd in (0, 1, 2):
            os.dup2(_SAVED[fd], fd)
        got = f"closed or replaced standard input/output/error ({got})"
    if left:
        got = f"left {len(left)} process(es) running ({got})"
    return got


def children() -> set[int]:
    """Pids of this process's live children."""
    found = set()
    for f in Path(f"/proc/{os.getpid()}/task").glob("*/children"):
        try:
            found.update(int(p) for p in f.read_text().split())
        except OSError:
            continue
    return found


_SAVED = {fd: os.dup(fd) for fd in (0, 1, 2)}


def _streams() -> list[tuple[int, int] | None]:
    out = []
    for fd in (0, 1, 2):
        try:
            s = os.fstat(fd)
            out.append((s.st_dev, s.st_ino))
        except OSError:
            out.append(None)
    return out


def namespaces(module: types.ModuleType) -> st.SearchStrategy:
    """What the module's own ``build_parser()`` makes of fuzzed command lines."""
    parser = module.build_parser()
    options = [s for a in parser._actions for s in a.option_strings if s not in ("-h", "--help")]
    token = st.one_of(st.sampled_from(options), TEXTS.filter(lambda s: "\x00" not in s),
                      st.sampled_from(["8001", "0", "-1", "2002", "1e999", "nan", "-0",
                                       str(BIG), "9" * 30, "get_object", "me", "-"]))

    def parse(argv: list[str]) -> argparse.Namespace:
        try:
            with open(os.devnull, "w", errors="replace") as sink:
                old = sys.stderr
                sys.stderr = sink
                try:
                    return parser.parse_args(argv)
                finally:
                    sys.stderr = old
        except SystemExit:  # argparse's own error: the command line never reaches the function
            return argparse.Namespace(**{a.dest: a.default for a in parser._actions})
    return st.lists(token, max_size=8).map(parse)


def _long(lo: float, hi: float) -> typing.Callable[[object], bool]:
    def test(v: object) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool) and lo < v <= hi
    return test


# valid values that take long by design, left out of the hypothesis pass only (the edge pass
# still sets each SWEEP value): a wait of up to 1e6 s is take's contract, and step(n) runs n
# physics steps (~10 000 a second), up to MAX_STEPS; CALL_BOUND would call either a hang
LONG_VALID: dict[str, dict[str, typing.Callable[[object], bool]]] = {
    # judge waits up to its timeout for the subtasks of a run an earlier call started
    "tms_ts.timing.TimingControl.judge": {"timeout": _long(1.0, 1e10)},
    "tms_sim.snapshots.SnapshotQueue.take": {"timeout": _long(0.05, 1e6)},
    "tms_sim.world.SimWorld.step": {"n": _long(5000, 10**6)},
}


def _arg_strategy(dotted: str, name: str, hint: object) -> st.SearchStrategy:
    if name in OVERRIDES.get(dotted, {}):
        return OVERRIDES[dotted][name]
    if hint is argparse.Namespace:
        return namespaces(importlib.import_module(dotted.rsplit(".", 1)[0]))
    if is_path(name, hint):
        return _PATH_ANY
    long = LONG_VALID.get(dotted, {}).get(name)
    return typed(hint).filter(lambda v: not long(v)) if long else typed(hint)


def arguments(dotted: str, fn: object) -> st.SearchStrategy:
    """Whole argument dicts for ``fn``; a parameter with a default is sometimes left out."""
    params = _params(fn) or {}
    strategies = {}
    for name, (hint, has_default) in params.items():
        s = _arg_strategy(dotted, name, hint)
        if has_default and name not in NEVER_OMIT.get(dotted, ()):
            s = st.one_of(st.just(OMIT), s)
        strategies[name] = s
    return st.fixed_dictionaries(strategies)


# what each argument in turn is set to by the edge pass (made afresh for each call)
SWEEP = [lambda: BIG, lambda: -BIG, lambda: 2 ** 1024, lambda: 2 ** 63, lambda: -0.0,
         lambda: math.nan, lambda: math.inf, lambda: -math.inf, lambda: 1e308, lambda: True,
         lambda: None, lambda: "", lambda: "1e999", lambda: "\x00",
         lambda: Huge("x" * 200_000), lambda: b"", list, lambda: [BIG], lambda: DeepList(5000),
         dict, lambda: DeepDict(5000), object, lambda: 1j]


def edge_calls(dotted: str, fn: object) -> typing.Iterator[dict]:
    """One plain argument at a time set to each SWEEP value, the others plausible."""
    params = _params(fn) or {}
    for name, (hint, _) in params.items():
        if not is_plain(hint) or name in OVERRIDES.get(dotted, {}):
            continue
        for make in SWEEP:
            value = make()
            if is_path(name, hint) and isinstance(value, str | bytes):
                continue
            yield {**_plausible(dotted, params), name: value}


def _plausible(dotted: str, params: dict) -> dict:
    out = {}
    for name, (hint, has_default) in params.items():
        if has_default and name not in NEVER_OMIT.get(dotted, ()):
            out[name] = OMIT
        elif is_path(name, hint):
            out[name] = "missing"
        else:
            out[name] = {} if name in OVERRIDES.get(dotted, {}) else plain(hint)
    return out


def unfuzzable(fn: object) -> str | None:
    """Why ``fn`` is skipped: it drives ROS through the rospy it is given, or a parameter is an
    object this test has no double for."""
    params = _params(fn)
    if params is None:
        return "no signature"
    if "rospy" in params:
        return "drives a live ROS graph through the rospy it is given"
    for name, (hint, _) in params.items():
        if hint is argparse.Namespace and hasattr(inspect.getmodule(fn), "build_parser"):
            continue  # parsed from fuzzed command lines by the module's own parser
        missing = needs_double(hint)
        if missing:
            return f"parameter {name!r} is a {missing}, an object without a double here"
    return None


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """The directory the calls run in, holding the files PATHS names."""
    d = tmp_path_factory.mktemp("fuzz_cores")
    for name, data in FILES.items():
        (d / name).write_bytes(data)
    (d / "dir").mkdir()
    old, old_master = os.getcwd(), os.environ.get("ROS_MASTER_URI")
    os.chdir(d)
    os.environ["ROS_MASTER_URI"] = NO_MASTER
    yield d
    os.chdir(old)
    if old_master is None:
        os.environ.pop("ROS_MASTER_URI", None)
    else:
        os.environ["ROS_MASTER_URI"] = old_master


CALLABLES = public_callables()
doubles()  # built before any call (and its memory bound)


def sweep(dotted: str) -> dict[str, str]:
    """{what broke the contract: the first arguments that did} over :func:`edge_calls`."""
    fn = _load(dotted)
    ok = allowed(fn)
    bad: dict[str, str] = {}
    for kwargs in edge_calls(dotted, fn):
        got = call(fn, kwargs, ok)
        if got:
            shown = {k: v for k, v in kwargs.items() if v is not OMIT}
            bad.setdefault(got, repr(shown)[:300])
    return bad


@pytest.mark.parametrize("dotted", CALLABLES)
def test_each_argument_takes_every_edge_value(dotted, workdir):
    fn = _load(dotted)
    if unfuzzable(fn):
        pytest.skip(unfuzzable(fn))
    assert sweep(dotted) == {}


@pytest.mark.parametrize("dotted", CALLABLES)
def test_hypothesis_any_arguments(dotted, workdir):
    fn = _load(dotted)
    if unfuzzable(fn):
        pytest.skip(unfuzzable(fn))
    ok = allowed(fn)
    n = 3 if dotted in SLOW else EXAMPLES

    # make test draws the same examples on every clone (a failure there is reproducible, and
    # a long shrink cannot surprise CI); make faults draws new ones each time
    @settings(max_examples=n, deadline=None, database=None, derandomize=not figures.full(),
              suppress_health_check=list(HealthCheck))
    @given(arguments(dotted, fn))
    def run(kwargs):
        got = call(fn, kwargs, ok)
        assert got is None, got

    run()
