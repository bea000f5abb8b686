"""World and scenario files (sim_worlds/): YAML into plain dataclasses, with no PyBullet and no ROS.

Robot planning reads the same world file through ``load_world`` for its 2-D map, so what the map
sees and what the simulator builds cannot disagree. Format: sim_worlds/README.md.
"""
from __future__ import annotations

import ast
import math
import operator
import os
import reprlib
from dataclasses import dataclass, field
from numbers import Real  # not `import numbers`: numbers() is a function here
from pathlib import Path

import yaml


class SpecError(ValueError):
    """A world or scenario file that cannot be used; the message names the file and the field."""


def sim_worlds_dir() -> Path:
    """The sim_worlds/ directory: $TMS_SIM_WORLDS, else found above this source file or $TMS_WS."""
    env = os.environ.get("TMS_SIM_WORLDS")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "sim_worlds" / "worlds").is_dir():
            return parent / "sim_worlds"
    ws = os.environ.get("TMS_WS")
    if ws and (Path(ws) / "sim_worlds").is_dir():
        return Path(ws) / "sim_worlds"
    raise SpecError("cannot find the sim_worlds/ directory: set TMS_SIM_WORLDS")


def default_world_path() -> Path:
    """sim_worlds/worlds/tms_room.yaml."""
    return sim_worlds_dir() / "worlds" / "tms_room.yaml"


# ---------------------------------------------------------------- numbers and pi expressions

_OPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
        ast.Div: operator.truediv, ast.USub: operator.neg, ast.UAdd: operator.pos}


def _eval_expr(node: ast.AST) -> float:
    if isinstance(node, ast.Expression):
        return _eval_expr(node.body)
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float):
        return float(node.value)
    if isinstance(node, ast.Name) and node.id == "pi":
        return math.pi
    if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
        return _OPS[type(node.op)](_eval_expr(node.left), _eval_expr(node.right))
    if isinstance(node, ast.UnaryOp) and type(node.op) in _OPS:
        return _OPS[type(node.op)](_eval_expr(node.operand))
    raise ValueError("not a number")


def finite_float(value: object) -> float | None:
    """``value`` as a float if it is a finite real number (an int or float, a numpy scalar; not a
    bool, not an int beyond float64's range), else None. The number check of tms_sim's
    arguments: it never raises, so a caller names the argument in its own error."""
    if isinstance(value, float):  # the common case first: this is on the physics step's path
        return value if math.isfinite(value) else None
    if isinstance(value, bool) or not isinstance(value, Real):
        return None
    try:
        out = float(value)  # an int beyond float64 (10**400) overflows; a Fraction too
    except (OverflowError, ValueError, TypeError):
        return None
    return out if math.isfinite(out) else None


def number(value: object, where: str) -> float:
    """A finite float from a YAML number or a pi expression such as ``-pi/2``."""
    shown = reprlib.repr(value)  # cut short: a list nested 5000 deep has no repr at all
    if isinstance(value, bool):
        raise SpecError(f"{where}: {shown} is not a number")
    if isinstance(value, int | float):
        try:
            out = float(value)
        except OverflowError:  # an int beyond float64
            out = math.inf
    elif isinstance(value, str):
        try:
            out = _eval_expr(ast.parse(value.strip(), mode="eval"))
        except (SyntaxError, ValueError, ZeroDivisionError, OverflowError, RecursionError,
                MemoryError):  # MemoryError, RecursionError: ast.parse of "(((((...", 1e5 deep
            raise SpecError(f"{where}: {shown} is not a number or pi expression") from None
    else:
        raise SpecError(f"{where}: {shown} is not a number")
    if not math.isfinite(out):
        raise SpecError(f"{where}: {shown} is not finite")
    return out


def numbers(value: object, n: int, where: str, *, positive: bool = False) -> tuple[float, ...]:
    """A tuple of exactly ``n`` numbers."""
    if not isinstance(value, list | tuple) or len(value) != n:
        raise SpecError(f"{where}: expected a list of {n} numbers, got {reprlib.repr(value)}")
    out = tuple(number(v, f"{where}[{i}]") for i, v in enumerate(value))
    if positive and any(v <= 0 for v in out):
        raise SpecError(f"{where}: every value must be positive, got {reprlib.repr(value)}")
    return out


def _positive(value: object, where: str) -> float:
    v = number(value, where)
    if v <= 0:
        raise SpecError(f"{where}: must be positive, got {value!r}")
    return v


def _mapping(value: object, where: str) -> dict:
    if not isinstance(value, dict):
        raise SpecError(f"{where}: expected a mapping, got {type(value).__name__}")
    return value


def _check_keys(d: dict, allowed: set[str], where: str) -> None:
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise SpecError(f"{where}: unknown field(s) {', '.join(map(str, unknown))} "
                        f"(allowed: {', '.join(sorted(allowed))})")


def _required(d: dict, key: str, where: str) -> object:
    if key not in d:
        raise SpecError(f"{where}: missing field '{key}'")
    return d[key]


def _read_yaml(path: Path, what: str) -> dict:
    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except OSError as exc:
        raise SpecError(f"{what} file {path}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise SpecError(f"{what} file {path}: not valid YAML: {exc}") from None
    except RecursionError:  # PyYAML's composer recurses once per level of nesting
        raise SpecError(f"{what} file {path}: nested too deeply") from None
    if not isinstance(data, dict):
        raise SpecError(f"{what} file {path}: expected a mapping at the top level")
    return data


# ---------------------------------------------------------------- world

@dataclass(frozen=True)
class RoomSpec:
    """The space: an inner floor (width along x, depth along y) with its corner at (0, 0)."""

    id: int
    name: str
    size: tuple[float, float]
    wall_height: float
    wall_thickness: float
    floor_rgba: tuple[float, ...]
    wall_rgba: tuple[float, ...]


@dataclass(frozen=True)
class WallSpec:
    """One wall box; x, y its centre, size [sx, sy, sz]."""

    name: str
    x: float
    y: float
    yaw: float
    size: tuple[float, float, float]


@dataclass(frozen=True)
class FurnitureSpec:
    """A furniture box; its frame sits on the floor at (x, y), rotated by yaw."""

    id: int
    name: str
    size: tuple[float, float, float]
    x: float
    y: float
    yaw: float
    rgba: tuple[float, ...]
    surface: float  # height above the floor where objects stand
    static: bool = True
    mass: float = 0.0


@dataclass(frozen=True)
class Placement:
    """Where an object starts: on ``furniture`` (a name or id, or 'floor') at [x, y] in that
    furniture's frame (in the world frame for the floor), turned by yaw."""

    furniture: str
    at: tuple[float, float]
    yaw: float = 0.0


@dataclass(frozen=True)
class ObjectSpec:
    """A graspable object: an upright cylinder (radius, height) or a box (size)."""

    id: int
    name: str
    shape: str  # "cylinder" or "box"
    mass: float
    rgba: tuple[float, ...]
    radius: float = 0.0
    height: float = 0.0
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    place: Placement | None = None

    @property
    def half_height(self) -> float:
        """Half the object's height (its centre's height above what it stands on)."""
        return (self.height if self.shape == "cylinder" else self.size[2]) / 2.0


@dataclass(frozen=True)
class PersonSpec:
    """The user's body: a capsule with a VICON marker at head height and a hand point."""

    id: int
    name: str
    radius: float
    height: float
    marker_height: float
    hand: tuple[float, float, float]  # in the person's frame (x forward)
    reach: float
    rgba: tuple[float, ...]


@dataclass(frozen=True)
class RobotSpec:
    """A robot model: URDF (absolute path) and how its base is driven."""

    name: str
    id: int
    urdf: str
    drive: str  # "holonomic" or "differential"
    max_linear: float
    max_angular: float
    hands: tuple[str, ...] = ()
    home: dict[str, float] = field(default_factory=dict)

    @property
    def base_dof(self) -> int:
        """3 for an omnidirectional base (x, y, yaw), 2 for a differential one (forward, yaw)."""
        return 3 if self.drive == "holonomic" else 2


@dataclass(frozen=True)
class CameraSpec:
    """A named camera for rendering; fov is vertical, in degrees."""

    name: str
    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov: float = 60.0
    width: int = 640
    height: int = 480


@dataclass(frozen=True)
class WorldSpec:
    """Everything of a world file."""

    path: str
    room: RoomSpec
    walls: tuple[WallSpec, ...]
    furniture: tuple[FurnitureSpec, ...]
    objects: tuple[ObjectSpec, ...]
    person: PersonSpec | None
    robots: tuple[RobotSpec, ...]
    cameras: dict[str, CameraSpec]

    def furniture_named(self, key: str | int) -> FurnitureSpec | None:
        """The furniture with this name or id (an int or a numeric string), or None."""
        for f in self.furniture:
            if f.name == key or f.id == key or (isinstance(key, str) and key == str(f.id)):
                return f
        return None

    def object_named(self, key: str | int) -> ObjectSpec | None:
        """The object with this name or id, or None."""
        for o in self.objects:
            if o.name == key or o.id == key or (isinstance(key, str) and key == str(o.id)):
                return o
        return None

    def robot_named(self, name: str) -> RobotSpec | None:
        """The robot with this name, or None."""
        return next((r for r in self.robots if r.name == name), None)


def _rgba(value: object, where: str) -> tuple[float, ...]:
    vals = numbers(value, 4, where)
    if any(v < 0 or v > 1 for v in vals):
        raise SpecError(f"{where}: colour components must lie in [0, 1], got {value!r}")
    return vals


def _int_id(value: object, lo: int, hi: int, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise SpecError(f"{where}: id {value!r} must be an integer in {lo}..{hi}")
    return value


def _name(value: object, where: str) -> str:
    if not isinstance(value, str) or not value.strip() or any(c.isspace() for c in value):
        raise SpecError(f"{where}: name {value!r} must be a non-empty word")
    return value


def _room(d: object, where: str) -> RoomSpec:
    d = _mapping(d, where)
    _check_keys(d, {"id", "name", "size", "wall_height", "wall_thickness", "floor_rgba",
                    "wall_rgba"}, where)
    return RoomSpec(
        id=_int_id(d.get("id", 5001), 5000, 5999, where),
        name=str(d.get("name", "room")),
        size=numbers(_required(d, "size", where), 2, f"{where}.size", positive=True),
        wall_height=_positive(d.get("wall_height", 1.0), f"{where}.wall_height"),
        wall_thickness=_positive(d.get("wall_thickness", 0.1), f"{where}.wall_thickness"),
        floor_rgba=_rgba(d.get("floor_rgba", [0.8, 0.8, 0.8, 1.0]), f"{where}.floor_rgba"),
        wall_rgba=_rgba(d.get("wall_rgba", [0.9, 0.9, 0.9, 1.0]), f"{where}.wall_rgba"))


def _walls(room: RoomSpec) -> tuple[WallSpec, ...]:
    w, d = room.size
    t, h = room.wall_thickness, room.wall_height
    return (WallSpec("wall_south", w / 2, -t / 2, 0.0, (w + 2 * t, t, h)),
            WallSpec("wall_north", w / 2, d + t / 2, 0.0, (w + 2 * t, t, h)),
            WallSpec("wall_west", -t / 2, d / 2, 0.0, (t, d + 2 * t, h)),
            WallSpec("wall_east", w + t / 2, d / 2, 0.0, (t, d + 2 * t, h)))


def _furniture(d: object, where: str) -> FurnitureSpec:
    d = _mapping(d, where)
    _check_keys(d, {"id", "name", "size", "x", "y", "yaw", "rgba", "surface", "static", "mass"},
                where)
    fid = _int_id(_required(d, "id", where), 6000, 6999, where)
    where = f"{where} ({fid})"
    size = numbers(_required(d, "size", where), 3, f"{where}.size", positive=True)
    static = d.get("static", True)
    if not isinstance(static, bool):
        raise SpecError(f"{where}.static: expected true or false, got {static!r}")
    mass = number(d.get("mass", 0.0 if static else 10.0), f"{where}.mass")
    if not static and mass <= 0:
        raise SpecError(f"{where}.mass: a movable piece needs a positive mass, got {mass}")
    surface = number(d.get("surface", size[2]), f"{where}.surface")
    if not 0 <= surface <= size[2] + 1e-9:
        raise SpecError(f"{where}.surface: {surface} must lie within the box height {size[2]}")
    return FurnitureSpec(
        id=fid, name=_name(_required(d, "name", where), where), size=size,
        x=number(_required(d, "x", where), f"{where}.x"),
        y=number(_required(d, "y", where), f"{where}.y"),
        yaw=number(d.get("yaw", 0.0), f"{where}.yaw"),
        rgba=_rgba(d.get("rgba", [0.6, 0.6, 0.6, 1.0]), f"{where}.rgba"),
        surface=surface, static=static, mass=mass if not static else 0.0)


def _placement(d: dict, where: str) -> Placement:
    """place / at / yaw fields of an object entry (world file) or a scenario's object entry."""
    on = _required(d, "place", where)
    if isinstance(on, bool) or not isinstance(on, str | int):
        raise SpecError(f"{where}.place: {on!r} must be a furniture name or id, or 'floor'")
    return Placement(furniture=str(on), at=numbers(d.get("at", [0.0, 0.0]), 2, f"{where}.at"),
                     yaw=number(d.get("yaw", 0.0), f"{where}.yaw"))


def _object(d: object, where: str) -> ObjectSpec:
    d = _mapping(d, where)
    _check_keys(d, {"id", "name", "shape", "radius", "height", "size", "mass", "rgba", "place",
                    "at", "yaw"}, where)
    oid = _int_id(_required(d, "id", where), 7000, 7999, where)
    where = f"{where} ({oid})"
    shape = d.get("shape", "cylinder")
    common = dict(id=oid, name=_name(_required(d, "name", where), where),
                  mass=_positive(_required(d, "mass", where), f"{where}.mass"),
                  rgba=_rgba(d.get("rgba", [0.5, 0.5, 0.5, 1.0]), f"{where}.rgba"),
                  place=_placement(d, where) if "place" in d else None)
    if shape == "cylinder":
        return ObjectSpec(shape=shape, **common,
                          radius=_positive(_required(d, "radius", where), f"{where}.radius"),
                          height=_positive(_required(d, "height", where), f"{where}.height"))
    if shape == "box":
        return ObjectSpec(shape=shape, **common, size=numbers(
            _required(d, "size", where), 3, f"{where}.size", positive=True))
    raise SpecError(f"{where}.shape: {shape!r} is not 'cylinder' or 'box'")


def _person(d: object, where: str) -> PersonSpec:
    d = _mapping(d, where)
    _check_keys(d, {"id", "name", "radius", "height", "marker_height", "hand", "reach", "rgba"},
                where)
    height = _positive(d.get("height", 1.7), f"{where}.height")
    radius = _positive(d.get("radius", 0.2), f"{where}.radius")
    if 2 * radius >= height:
        raise SpecError(f"{where}: height {height} must exceed the diameter {2 * radius}")
    return PersonSpec(
        id=_int_id(_required(d, "id", where), 1000, 1999, where),
        name=_name(_required(d, "name", where), where), radius=radius, height=height,
        marker_height=_positive(d.get("marker_height", height - 0.1), f"{where}.marker_height"),
        hand=numbers(d.get("hand", [0.3, 0.0, 1.0]), 3, f"{where}.hand"),
        reach=_positive(d.get("reach", 0.6), f"{where}.reach"),
        rgba=_rgba(d.get("rgba", [0.95, 0.75, 0.6, 1.0]), f"{where}.rgba"))


def _robot(d: object, where: str, base: Path) -> RobotSpec:
    d = _mapping(d, where)
    _check_keys(d, {"name", "id", "urdf", "drive", "max_linear", "max_angular", "hands", "home"},
                where)
    name = _name(_required(d, "name", where), where)
    where = f"{where} ({name})"
    urdf = _required(d, "urdf", where)
    if not isinstance(urdf, str):
        raise SpecError(f"{where}.urdf: expected a file name, got {urdf!r}")
    path = (base / urdf).resolve()
    if not path.is_file():
        raise SpecError(f"{where}.urdf: no such file {path}")
    drive = d.get("drive", "holonomic")
    if drive not in ("holonomic", "differential"):
        raise SpecError(f"{where}.drive: {drive!r} is not 'holonomic' or 'differential'")
    hands = d.get("hands", [])
    if not isinstance(hands, list) or not all(isinstance(h, str) for h in hands):
        raise SpecError(f"{where}.hands: expected a list of link names, got {hands!r}")
    home = _mapping(d.get("home", {}) or {}, f"{where}.home")
    return RobotSpec(
        name=name, id=_int_id(_required(d, "id", where), 2000, 2999, where), urdf=str(path),
        drive=drive, max_linear=_positive(d.get("max_linear", 0.5), f"{where}.max_linear"),
        max_angular=_positive(d.get("max_angular", 1.0), f"{where}.max_angular"),
        hands=tuple(hands),
        home={str(k): number(v, f"{where}.home.{k}") for k, v in home.items()})


def _camera(name: str, d: object, where: str) -> CameraSpec:
    d = _mapping(d, where)
    _check_keys(d, {"eye", "target", "up", "fov", "width", "height"}, where)
    width, height = d.get("width", 640), d.get("height", 480)
    for key, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, int) or not 8 <= v <= 4096:
            raise SpecError(f"{where}.{key}: {v!r} must be an integer in 8..4096")
    fov = number(d.get("fov", 60.0), f"{where}.fov")
    if not 1 <= fov <= 170:
        raise SpecError(f"{where}.fov: {fov} must lie in 1..170 degrees")
    return CameraSpec(name=name, eye=numbers(_required(d, "eye", where), 3, f"{where}.eye"),
                      target=numbers(_required(d, "target", where), 3, f"{where}.target"),
                      up=numbers(d.get("up", [0, 0, 1]), 3, f"{where}.up"), fov=fov,
                      width=width, height=height)


def _unique(items: list, key: str, where: str) -> None:
    seen: set = set()
    for it in items:
        v = getattr(it, key)
        if v in seen:
            raise SpecError(f"{where}: duplicate {key} {v!r}")
        seen.add(v)


def _exists(p: Path, what: str, file: bool = False) -> bool:
    """``p.exists()`` (``p.is_file()``); a name the OS refuses (too long) is a SpecError."""
    try:
        return p.is_file() if file else p.exists()
    except OSError as exc:  # ENAMETOOLONG is not one of the errors pathlib turns into False
        raise SpecError(f"{what} {reprlib.repr(str(p))}: {exc.strerror or exc}") from None


def load_world(path: str | os.PathLike | None = None) -> WorldSpec:
    """Read a world file (default sim_worlds/worlds/tms_room.yaml); SpecError says what is wrong."""
    p = Path(path) if path else default_world_path()
    if p.suffix == "" and not _exists(p, "world"):  # a bare name: sim_worlds/worlds/<name>.yaml
        p = sim_worlds_dir() / "worlds" / f"{p}.yaml"
    data = _read_yaml(p, "world")
    src = str(p)
    _check_keys(data, {"room", "furniture", "objects", "person", "robots", "cameras"}, src)
    room = _room(_required(data, "room", src), f"{src}: room")
    furniture = [_furniture(f, f"{src}: furniture[{i}]")
                 for i, f in enumerate(data.get("furniture") or [])]
    objects = [_object(o, f"{src}: objects[{i}]") for i, o in enumerate(data.get("objects") or [])]
    robots = [_robot(r, f"{src}: robots[{i}]", p.parent)
              for i, r in enumerate(data.get("robots") or [])]
    for items, key, what in ((furniture, "id", "furniture"), (furniture, "name", "furniture"),
                             (objects, "id", "objects"), (objects, "name", "objects"),
                             (robots, "name", "robots"), (robots, "id", "robots")):
        _unique(items, key, f"{src}: {what}")
    person = _person(data["person"], f"{src}: person") if data.get("person") else None
    cams = _mapping(data.get("cameras") or {}, f"{src}: cameras")
    cameras = {str(k): _camera(str(k), v, f"{src}: cameras.{k}") for k, v in cams.items()}
    world = WorldSpec(path=src, room=room, walls=_walls(room), furniture=tuple(furniture),
                      objects=tuple(objects), person=person, robots=tuple(robots),
                      cameras=cameras)
    for o in objects:
        if o.place is not None:
            _check_placement(world, o.place, f"{src}: objects {o.name}")
    return world


def _check_placement(world: WorldSpec, place: Placement, where: str) -> None:
    if place.furniture != "floor" and world.furniture_named(place.furniture) is None:
        names = ", ".join(f.name for f in world.furniture)
        raise SpecError(f"{where}.place: no furniture {place.furniture!r} (known: floor, {names})")


# ---------------------------------------------------------------- scenario

@dataclass(frozen=True)
class ScenarioSpec:
    """Start state: robot poses (robots left out are not spawned), the person, movable furniture
    poses and object placements (objects left out keep their world-file default place)."""

    name: str
    path: str
    description: str
    world: str  # path of the world file
    robots: dict[str, tuple[float, float, float]]
    person: tuple[float, float, float] | None
    furniture: dict[str, tuple[float, float, float]]
    objects: dict[str, Placement]
    # the simulator's rates for this scenario (keys of RATE_KEYS, Hz); a node parameter wins
    rates: dict[str, float] = field(default_factory=dict)


# scenario `rates:` keys: physics steps per sim second, and the bridge's publishing rates
RATE_KEYS = ("physics", "vicon", "odom", "joint_state", "objects")


def scenario_names() -> list[str]:
    """Names of the scenario files under sim_worlds/scenarios."""
    return sorted(p.stem for p in (sim_worlds_dir() / "scenarios").glob("*.yaml"))


def scenario_path(name_or_path: str | os.PathLike) -> Path:
    """The file of a scenario given by name (sim_worlds/scenarios/<name>.yaml) or path."""
    if not isinstance(name_or_path, str | os.PathLike):  # str() would make a name of anything
        raise SpecError(f"a scenario is a name or a path, got {type(name_or_path).__name__}")
    text = os.fspath(name_or_path)
    if not text:
        raise SpecError("empty scenario name")
    p = Path(text)
    if p.suffix in (".yaml", ".yml") or os.sep in text:
        if not _exists(p, "scenario file", file=True):
            raise SpecError(f"scenario file {p} does not exist")
        return p
    p = sim_worlds_dir() / "scenarios" / f"{text}.yaml"
    if not _exists(p, "scenario", file=True):
        raise SpecError(f"unknown scenario {text!r} (known: {', '.join(scenario_names())}; "
                        "or give a path to a .yaml file)")
    return p


def _pose(value: object, where: str) -> tuple[float, float, float]:
    if isinstance(value, dict):
        value = value.get("pose")
    return numbers(value, 3, where)  # type: ignore[return-value]


def load_scenario(name_or_path: str | os.PathLike = "default",
                  world: WorldSpec | None = None) -> ScenarioSpec:
    """Read a scenario by name or path; checks its names against the world (loaded if not given)."""
    p = scenario_path(name_or_path)
    data = _read_yaml(p, "scenario")
    src = str(p)
    _check_keys(data, {"description", "world", "robots", "person", "furniture", "objects",
                       "rates"}, src)
    wname = data.get("world")
    if wname is None:
        wpath = world.path if world is not None else str(default_world_path())
    else:
        if not isinstance(wname, str):
            raise SpecError(f"{src}: world: expected a name or path, got {wname!r}")
        cand = (p.parent / wname)
        if cand.is_file():
            wpath = str(cand.resolve())
        elif wname.endswith((".yaml", ".yml")):
            raise SpecError(f"{src}: world: no such file {cand}")
        else:
            wpath = str(sim_worlds_dir() / "worlds" / f"{wname}.yaml")
    if world is None or Path(world.path).resolve() != Path(wpath).resolve():
        world = load_world(wpath)
    robots = {}
    for k, v in (_mapping(data.get("robots") or {}, f"{src}: robots")).items():
        if world.robot_named(str(k)) is None:
            raise SpecError(f"{src}: robots: unknown robot {k!r} (known: "
                            f"{', '.join(r.name for r in world.robots)})")
        robots[str(k)] = _pose(v, f"{src}: robots.{k}")
    person = _pose(data["person"], f"{src}: person") if data.get("person") is not None else None
    if person is not None and world.person is None:
        raise SpecError(f"{src}: person: the world {world.path} has no person")
    furniture = {}
    for k, v in (_mapping(data.get("furniture") or {}, f"{src}: furniture")).items():
        f = world.furniture_named(str(k))
        if f is None:
            raise SpecError(f"{src}: furniture: unknown furniture {k!r}")
        furniture[f.name] = _pose(v, f"{src}: furniture.{k}")
    objects = {}
    for k, v in (_mapping(data.get("objects") or {}, f"{src}: objects")).items():
        o = world.object_named(str(k))
        if o is None:
            raise SpecError(f"{src}: objects: unknown object {k!r} (known: "
                            f"{', '.join(o.name for o in world.objects)})")
        v = _mapping(v, f"{src}: objects.{k}")
        _check_keys(v, {"place", "at", "yaw"}, f"{src}: objects.{k}")
        place = _placement(v, f"{src}: objects.{k}")
        _check_placement(world, place, f"{src}: objects.{k}")
        objects[o.name] = place
    rates = {}
    given = _mapping(data.get("rates") or {}, f"{src}: rates")
    _check_keys(given, set(RATE_KEYS), f"{src}: rates")
    for k, v in given.items():
        rate = number(v, f"{src}: rates.{k}")
        lo = 10.0 if k == "physics" else 0.0
        if not lo <= rate <= 10000.0:
            raise SpecError(f"{src}: rates.{k}: {rate:g} must lie in {lo:g}..10000 Hz"
                            + (" (0 = off)" if k != "physics" else ""))
        rates[k] = rate
    desc = data.get("description", "")
    return ScenarioSpec(name=p.stem, path=src, description=str(desc), world=world.path,
                        robots=robots, person=person, furniture=furniture, objects=objects,
                        rates=rates)
