"""2-D map of the room for path planning (ROS-free): exact obstacle shapes and an occupancy grid.

Obstacles are kept as exact shapes (oriented rectangles for walls and furniture, discs for
people). The grid (2 cm cells) stores each cell centre's clearance, i.e. its distance to the
nearest shape (capped at ``CAP``); a robot's occupancy is then "clearance <= its inflation",
so one map serves robots of any size and inflation is exact (no distance transform needed).
Exact footprint tests (a robot's rectangle at a pose, swept along a straight line or through a
turn) use the shapes themselves.
"""
from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

RESOLUTION = 0.02  # m per cell
WALL_THICKNESS = 0.10  # m, walls synthesised around the room
CAP = 1.5  # clearances are exact up to this distance [m]


class MapError(ValueError):
    """Bad map input (world file, shape, query); the message names what was wrong."""


MAX_CELLS = 25_000_000  # a 100 m x 100 m floor at 2 cm; more is a mistake, not a room


def raises(error: type[ValueError]) -> Callable:
    """A decorator: the function raises ``error`` (a ValueError; TypeError as it is) for input
    it cannot compute with, never what its arithmetic lets out: an int beyond float64
    (OverflowError), a zero where it divides (ZeroDivisionError), a point or polygon of another
    shape (IndexError, KeyError, AttributeError), nesting too deep (RecursionError). Used by
    every module of tms_rp, whose public functions raise only TypeError or ValueError."""
    caught = (OverflowError, ZeroDivisionError, IndexError, KeyError, AttributeError,
              RecursionError)

    def decorate(fn: Callable) -> Callable:
        def fail(exc: BaseException) -> ValueError:
            return error(f"{fn.__qualname__}: bad input ({type(exc).__name__}: "
                         f"{str(exc)[:200]})")

        if inspect.isgeneratorfunction(fn):  # the errors come while the caller iterates
            @functools.wraps(fn)
            def checked_items(*args, **kwargs):
                try:
                    yield from fn(*args, **kwargs)
                except caught as exc:
                    raise fail(exc) from exc
            return checked_items

        @functools.wraps(fn)
        def checked(*args, **kwargs):
            try:
                return fn(*args, **kwargs)
            except caught as exc:
                raise fail(exc) from exc
        return checked
    return decorate


# --------------------------------------------------------------------- convex geometry

Poly = list[tuple[float, float]]  # convex polygon, counter-clockwise


@raises(MapError)
def rect_polygon(cx: float, cy: float, yaw: float, sx: float, sy: float) -> Poly:
    """Corners (CCW) of a rectangle with full sizes sx, sy along its own axes."""
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = sx / 2.0, sy / 2.0
    return [(cx + c * u - s * v, cy + s * u + c * v)
            for u, v in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))]


@raises(MapError)
def convex_hull(points: Iterable[tuple[float, float]]) -> Poly:
    """Convex hull (CCW) by the monotone chain."""
    pts = sorted(set(points))
    if len(pts) <= 2:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: Poly = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: Poly = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


def _seg_point_distance(a, b, p) -> float:
    ax, ay = b[0] - a[0], b[1] - a[1]
    n = ax * ax + ay * ay
    t = 0.0 if n == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * ax + (p[1] - a[1]) * ay) / n))
    return math.hypot(a[0] + t * ax - p[0], a[1] + t * ay - p[1])


def _separated(p: Poly, q: Poly) -> bool:
    """Whether an edge normal of ``p`` separates the two convex polygons."""
    n = len(p)
    for i in range(n):
        a, b = p[i], p[(i + 1) % n]
        nx, ny = b[1] - a[1], a[0] - b[0]  # outward normal of a CCW polygon
        if all((v[0] - a[0]) * nx + (v[1] - a[1]) * ny > 0 for v in q):
            return True
    return False


@raises(MapError)
def point_polygon_distance(poly: Poly, p: tuple[float, float]) -> float:
    """Distance from a point to a convex polygon (0 inside)."""
    n = len(poly)
    inside = True
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) < 0:
            inside = False
            break
    if inside:
        return 0.0
    return min(_seg_point_distance(poly[i], poly[(i + 1) % n], p) for i in range(n))


@raises(MapError)
def polygon_distance(p: Poly, q: Poly) -> float:
    """Distance between two convex polygons (0 if they touch or overlap)."""
    if not (_separated(p, q) or _separated(q, p)):
        return 0.0
    best = math.inf
    for poly, other in ((p, q), (q, p)):
        m = len(other)
        for v in poly:
            for i in range(m):
                best = min(best, _seg_point_distance(other[i], other[(i + 1) % m], v))
    return best


# --------------------------------------------------------------------- shapes


@dataclass(frozen=True)
class Rect:
    """An oriented rectangle: centre, yaw, full sizes along its own x and y. ``id`` 0 = no id."""

    cx: float
    cy: float
    yaw: float
    sx: float
    sy: float
    id: int = 0
    name: str = ""

    @raises(MapError)
    def distance(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Distance from points to the rectangle (0 inside)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        dx, dy = xs - self.cx, ys - self.cy
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        ex = np.maximum(np.abs(lx) - self.sx / 2.0, 0.0)
        ey = np.maximum(np.abs(ly) - self.sy / 2.0, 0.0)
        return np.hypot(ex, ey)

    def extent(self) -> float:
        """Radius of the circle around the centre that holds the rectangle."""
        return math.hypot(self.sx / 2.0, self.sy / 2.0)

    @cached_property
    def box(self) -> tuple[float, float, float, float]:
        """Axis-aligned bounds (x0, y0, x1, y1)."""
        c, s = abs(math.cos(self.yaw)), abs(math.sin(self.yaw))
        hx = c * self.sx / 2.0 + s * self.sy / 2.0
        hy = s * self.sx / 2.0 + c * self.sy / 2.0
        return (self.cx - hx, self.cy - hy, self.cx + hx, self.cy + hy)

    def polygon(self) -> Poly:
        return rect_polygon(self.cx, self.cy, self.yaw, self.sx, self.sy)

    @raises(MapError)
    def distance_to_polygon(self, poly: Poly) -> float:
        return polygon_distance(self.polygon(), poly)


@dataclass(frozen=True)
class Disc:
    """A disc: centre and radius."""

    cx: float
    cy: float
    r: float
    id: int = 0
    name: str = ""

    @raises(MapError)
    def distance(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Distance from points to the disc (0 inside)."""
        return np.maximum(np.hypot(xs - self.cx, ys - self.cy) - self.r, 0.0)

    def extent(self) -> float:
        return self.r

    @property
    def box(self) -> tuple[float, float, float, float]:
        """Axis-aligned bounds (x0, y0, x1, y1)."""
        return (self.cx - self.r, self.cy - self.r, self.cx + self.r, self.cy + self.r)

    @raises(MapError)
    def distance_to_polygon(self, poly: Poly) -> float:
        return max(0.0, point_polygon_distance(poly, (self.cx, self.cy)) - self.r)


Shape = Rect | Disc


# --------------------------------------------------------------------- the grid


class GridMap:
    """Clearance grid of the floor ``[x0, x0 + width] x [y0, y0 + height]`` plus the shapes.

    ``dist[row, col]`` is the distance from a cell centre to the nearest shape (row = y,
    col = x, capped at CAP). For one robot: ``occ`` = cells its centre may not use
    (clearance <= ``inflation``), ``near`` = free cells within ``band`` of that (costlier, so
    paths keep to the middle of passages), ``turnable`` = cells where it can turn in place
    (clearance > ``turn_radius``).
    """

    @raises(MapError)
    def __init__(self, shapes: Iterable[Shape], width: float, height: float, inflation: float,
                 resolution: float = RESOLUTION, origin: tuple[float, float] = (0.0, 0.0),
                 band: float = 0.15, turn_radius: float | None = None):
        for what, v in (("width", width), ("height", height), ("resolution", resolution)):
            if not (math.isfinite(v) and v > 0):
                raise MapError(f"grid {what} must be a positive number, got {v!r}")
        if not (math.isfinite(inflation) and inflation >= 0):
            raise MapError(f"grid inflation must be >= 0, got {inflation!r}")
        if (width / resolution) * (height / resolution) > MAX_CELLS:
            raise MapError(f"grid of {width!r} x {height!r} m at {resolution!r} m: more than "
                           f"{MAX_CELLS} cells")
        self.resolution = float(resolution)
        self.x0, self.y0 = float(origin[0]), float(origin[1])
        self.nx = int(math.ceil(width / resolution - 1e-9))
        self.ny = int(math.ceil(height / resolution - 1e-9))
        self.inflation = float(inflation)
        self.band = max(float(band), 0.0)
        self.turn_radius = float(inflation if turn_radius is None else turn_radius)
        self.shapes: list[Shape] = []
        self.dist = np.full((self.ny, self.nx), CAP, dtype=np.float64)
        # cell-centre coordinates along each axis
        self._xs = self.x0 + (np.arange(self.nx) + 0.5) * self.resolution
        self._ys = self.y0 + (np.arange(self.ny) + 0.5) * self.resolution
        for shape in shapes:
            self._add(shape)
        self._derive()

    def _add(self, shape: Shape) -> None:
        self.shapes.append(shape)
        reach = shape.extent() + CAP
        c0, c1 = self._span(shape.cx - reach, shape.cx + reach, self.x0, self.nx)
        r0, r1 = self._span(shape.cy - reach, shape.cy + reach, self.y0, self.ny)
        if c0 >= c1 or r0 >= r1:
            return  # entirely off the grid
        xs, ys = np.meshgrid(self._xs[c0:c1], self._ys[r0:r1])
        np.minimum(self.dist[r0:r1, c0:c1], shape.distance(xs, ys),
                   out=self.dist[r0:r1, c0:c1])

    def _derive(self) -> None:
        self.occ = self.dist <= self.inflation
        self.near = self.dist <= self.inflation + self.band
        self.turnable = self.dist > self.turn_radius

    def _span(self, lo: float, hi: float, origin: float, n: int) -> tuple[int, int]:
        a = int(math.floor((lo - origin) / self.resolution))
        b = int(math.ceil((hi - origin) / self.resolution)) + 1
        return max(a, 0), min(b, n)

    @raises(MapError)
    def with_shapes(self, shapes: Iterable[Shape]) -> GridMap:
        """A copy with extra shapes (moving obstacles such as people and other robots)."""
        other = GridMap.__new__(GridMap)
        other.__dict__.update(self.__dict__)
        other.dist = self.dist.copy()
        other.shapes = list(self.shapes)
        for shape in shapes:
            other._add(shape)
        other._derive()
        return other

    @raises(MapError)
    def for_robot(self, inflation: float, turn_radius: float, band: float = 0.15) -> GridMap:
        """The same clearances seen by a robot of another size (no recomputation)."""
        other = GridMap.__new__(GridMap)
        other.__dict__.update(self.__dict__)
        other.inflation, other.turn_radius, other.band = inflation, turn_radius, band
        other._derive()
        return other

    @raises(MapError)
    def block(self, x: float, y: float, radius: float) -> None:
        """Mark cells within ``radius`` of (x, y) occupied (planner repair; not a shape)."""
        c0, c1 = self._span(x - radius, x + radius, self.x0, self.nx)
        r0, r1 = self._span(y - radius, y + radius, self.y0, self.ny)
        if c0 >= c1 or r0 >= r1:
            return
        xs, ys = np.meshgrid(self._xs[c0:c1], self._ys[r0:r1])
        hit = np.hypot(xs - x, ys - y) <= radius
        self.occ[r0:r1, c0:c1] |= hit
        self.near[r0:r1, c0:c1] |= hit
        self.turnable[r0:r1, c0:c1] &= ~hit

    # ----------------------------------------------------------------- cell queries

    @raises(MapError)
    def cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of the cell holding the point (may be off the grid)."""
        return (int(math.floor((y - self.y0) / self.resolution)),
                int(math.floor((x - self.x0) / self.resolution)))

    @raises(MapError)
    def center(self, row: int, col: int) -> tuple[float, float]:
        """World (x, y) of a cell's centre."""
        return (self.x0 + (col + 0.5) * self.resolution, self.y0 + (row + 0.5) * self.resolution)

    def inside(self, row: int, col: int) -> bool:
        return 0 <= row < self.ny and 0 <= col < self.nx

    @raises(MapError)
    def free_cell(self, row: int, col: int) -> bool:
        """Inside the grid and not occupied."""
        return self.inside(row, col) and not self.occ[row, col]

    def free(self, x: float, y: float) -> bool:
        """Whether the robot's centre may be at (x, y) on the grid."""
        return self.free_cell(*self.cell(x, y))

    @raises(MapError)
    def can_turn(self, x: float, y: float) -> bool:
        """Whether the robot can turn in place at (x, y) (clearance > turn radius)."""
        r, c = self.cell(x, y)
        return self.inside(r, c) and bool(self.turnable[r, c]) and self.clearance(x, y) > \
            self.turn_radius

    @raises(MapError)
    def line_free(self, a: Sequence[float], b: Sequence[float]) -> bool:
        """Whether every cell along the segment a -> b is free (sampled at half a cell)."""
        if not (self.inside(*self.cell(a[0], a[1])) and self.inside(*self.cell(b[0], b[1]))):
            return False  # an end off the grid (and no sampling of a segment 1e300 m long)
        n = max(2, int(math.ceil(math.dist(a[:2], b[:2]) / (self.resolution * 0.5))) + 1)
        t = np.linspace(0.0, 1.0, n)
        xs = a[0] + (b[0] - a[0]) * t
        ys = a[1] + (b[1] - a[1]) * t
        cols = np.floor((xs - self.x0) / self.resolution).astype(int)
        rows = np.floor((ys - self.y0) / self.resolution).astype(int)
        if cols.min() < 0 or rows.min() < 0 or cols.max() >= self.nx or rows.max() >= self.ny:
            return False
        return not self.occ[rows, cols].any()

    @raises(MapError)
    def clearance(self, x: float, y: float) -> float:
        """Exact distance from (x, y) to the nearest shape."""
        if not self.shapes:
            return math.inf
        px, py = np.array([x]), np.array([y])
        return float(min(s.distance(px, py)[0] for s in self.shapes))

    def free_fraction(self) -> float:
        """Fraction of free cells (for diagnostics)."""
        return float(1.0 - self.occ.mean())

    # ----------------------------------------------------------------- exact footprint tests

    @raises(MapError)
    def polygon_clear(self, poly: Poly, margin: float) -> bool:
        """Whether a convex polygon keeps more than ``margin`` from every shape."""
        xs = [p[0] for p in poly]
        ys = [p[1] for p in poly]
        x0, y0, x1, y1 = min(xs) - margin, min(ys) - margin, max(xs) + margin, max(ys) + margin
        for s in self.shapes:
            b = s.box  # bounding boxes apart by more than the margin: clear (most shapes)
            if b[0] > x1 or b[2] < x0 or b[1] > y1 or b[3] < y0:
                continue
            if s.distance_to_polygon(poly) <= margin:
                return False
        return True

    def footprint_free(self, x: float, y: float, yaw: float, length: float, width: float,
                       margin: float = 0.0) -> bool:
        """Whether a ``length`` x ``width`` rectangle at pose (x, y, yaw) keeps ``margin``."""
        return self.polygon_clear(rect_polygon(x, y, yaw, length, width), margin)

    @raises(MapError)
    def sweep_free(self, a: Sequence[float], b: Sequence[float], yaw: float, length: float,
                   width: float, margin: float = 0.0) -> bool:
        """Whether the rectangle translated from a to b with heading ``yaw`` keeps ``margin``
        (the swept area is the convex hull of the two end rectangles)."""
        hull = convex_hull(rect_polygon(a[0], a[1], yaw, length, width)
                           + rect_polygon(b[0], b[1], yaw, length, width))
        return self.polygon_clear(hull, margin)

    @raises(MapError)
    def turn_free(self, x: float, y: float, yaw0: float, yaw1: float, length: float,
                  width: float, margin: float = 0.0) -> bool:
        """Whether the rectangle turning in place from yaw0 to yaw1 (the short way) keeps
        ``margin`` (checked every 5 degrees: corners deviate < 1 mm between checks)."""
        d = (yaw1 - yaw0 + math.pi) % (2 * math.pi) - math.pi
        n = max(1, int(math.ceil(abs(d) / math.radians(5.0))))
        return all(self.footprint_free(x, y, yaw0 + d * k / n, length, width, margin)
                   for k in range(n + 1))


# --------------------------------------------------------------------- the room from the world


@dataclass(frozen=True)
class Room:
    """What the planner needs from the world file: floor size, walls, furniture, the person."""

    width: float
    height: float
    walls: tuple[Rect, ...]
    furniture: tuple[Rect, ...]  # id, name, footprint of each piece (sizes in its own frame)
    movable: frozenset[int]  # furniture ids that move (the wagon): their DB pose wins
    person_radius: float = 0.25
    person_hand: tuple[float, float, float] = (0.30, 0.0, 1.0)  # person frame, x forward
    source: str = ""

    def furniture_by_id(self, fid: int) -> Rect | None:
        for f in self.furniture:
            if f.id == fid:
                return f
        return None

    def shapes(self, skip: Iterable[int] = ()) -> list[Shape]:
        """Walls and furniture, without the furniture ids in ``skip``."""
        skipped = set(skip)
        return [*self.walls, *(f for f in self.furniture if f.id not in skipped)]

    def grid(self, inflation: float, turn_radius: float | None = None,
             resolution: float = RESOLUTION, skip: Iterable[int] = ()) -> GridMap:
        """The room's grid for a robot of ``inflation`` (and ``turn_radius``)."""
        return GridMap(self.shapes(skip), self.width, self.height, inflation, resolution,
                       turn_radius=turn_radius)


def _num(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise MapError(f"{where}: expected a number, got {value!r}")
    try:
        v = _angle(value) if isinstance(value, str) else float(value)
    except ValueError:
        raise MapError(f"{where}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise MapError(f"{where}: {value!r} is not finite")
    return v


def _angle(text: str) -> float:
    from tms_db.store import parse_angle

    return parse_angle(text)


def _get(d: object, *names: str, default: object = None) -> object:
    """The first of ``names`` present in a mapping or as an attribute."""
    for n in names:
        if isinstance(d, dict):
            if n in d:
                return d[n]
        elif hasattr(d, n):
            return getattr(d, n)
    return default


def _triple(value: object, where: str, n: int) -> list[float]:
    if isinstance(value, str | bytes) or not hasattr(value, "__len__"):
        raise MapError(f"{where}: expected a list of {n} numbers, got {value!r}")
    vals = list(value)  # type: ignore[call-overload]
    if len(vals) < n:
        raise MapError(f"{where}: expected at least {n} numbers, got {value!r}")
    return [_num(v, where) for v in vals]


def room_from_data(data: object, source: str = "") -> Room:
    """A Room from the parsed world file (see sim_worlds/README.md for the format)."""
    where0 = f"world {source}" if source else "world"
    if not isinstance(data, dict):
        raise MapError(f"{where0}: expected a mapping at the top, got {type(data).__name__}")
    room = data.get("room") or {}
    if not isinstance(room, dict):
        raise MapError(f"{where0}: room must be a mapping")
    size = _triple(room.get("size", [8.0, 4.5]), f"{where0}: room size", 2)
    width, height = size[0], size[1]
    if width <= 0 or height <= 0:
        raise MapError(f"{where0}: room size {size} must be positive")
    t = _num(room.get("wall_thickness", WALL_THICKNESS), f"{where0}: room wall_thickness")
    walls = (Rect(width / 2, -t / 2, 0.0, width + 2 * t, t, 0, "wall_south"),
             Rect(width / 2, height + t / 2, 0.0, width + 2 * t, t, 0, "wall_north"),
             Rect(-t / 2, height / 2, 0.0, t, height + 2 * t, 0, "wall_west"),
             Rect(width + t / 2, height / 2, 0.0, t, height + 2 * t, 0, "wall_east"))
    furniture: list[Rect] = []
    movable: set[int] = set()
    for i, f in enumerate(data.get("furniture") or []):
        if not isinstance(f, dict):
            raise MapError(f"{where0}: furniture entry {i} must be a mapping")
        fid = f.get("id", 0)
        where = f"{where0}: furniture {f.get('name') or fid or i}"
        if isinstance(fid, bool) or not isinstance(fid, int):
            raise MapError(f"{where}: id {fid!r} must be an integer")
        for key in ("x", "y", "size"):
            if key not in f:
                raise MapError(f"{where}: missing {key!r}")
        sx, sy = _triple(f["size"], f"{where}: size", 2)[:2]
        if sx <= 0 or sy <= 0:
            raise MapError(f"{where}: size {f['size']} must be positive")
        furniture.append(Rect(_num(f["x"], f"{where}: x"), _num(f["y"], f"{where}: y"),
                              _num(f.get("yaw", 0.0), f"{where}: yaw"), sx, sy, fid,
                              str(f.get("name", ""))))
        if f.get("static", True) is False:
            movable.add(fid)
    person = data.get("person") or {}
    if not isinstance(person, dict):
        raise MapError(f"{where0}: person must be a mapping")
    radius = _num(person.get("radius", 0.25), f"{where0}: person radius")
    hand = _triple(person.get("hand", [0.30, 0.0, 1.0]), f"{where0}: person hand", 3)
    return Room(width, height, walls, tuple(furniture), frozenset(movable), radius,
                (hand[0], hand[1], hand[2]), source)


@raises(MapError)
def room_from_spec(spec: object) -> Room:
    """A Room from the simulator's parsed world (``tms_sim.spec.WorldSpec``)."""
    room = spec.room  # type: ignore[attr-defined]
    width, height = float(room.size[0]), float(room.size[1])
    walls = tuple(Rect(w.x, w.y, w.yaw, w.size[0], w.size[1], 0, w.name)
                  for w in spec.walls)  # type: ignore[attr-defined]
    furniture = tuple(Rect(f.x, f.y, f.yaw, f.size[0], f.size[1], f.id, f.name)
                      for f in spec.furniture)  # type: ignore[attr-defined]
    movable = frozenset(f.id for f in spec.furniture if not f.static)  # type: ignore[attr-defined]
    person = spec.person  # type: ignore[attr-defined]
    radius = float(person.radius) if person is not None else 0.25
    hand = tuple(float(v) for v in person.hand) if person is not None else (0.30, 0.0, 1.0)
    return Room(width, height, walls, furniture, movable, radius, hand,  # type: ignore[arg-type]
                str(spec.path))  # type: ignore[attr-defined]


def load_room(path: str) -> Room:
    """Read the world file (``sim_worlds/worlds/tms_room.yaml``) into a Room.

    Through the simulator's own reader ``tms_sim.spec.load_world`` when it is importable (so the
    map and the simulated room cannot disagree), else by parsing the YAML here.
    """
    try:
        from tms_sim.spec import SpecError, load_world
    except ImportError:
        load_world = None
    if load_world is not None:
        try:
            return room_from_spec(load_world(path))
        except SpecError as exc:
            raise MapError(str(exc)) from None
    import yaml

    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except OSError as exc:
        raise MapError(f"world file {path}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise MapError(f"world file {path}: not valid YAML: {exc}") from None
    return room_from_data(data, path)
