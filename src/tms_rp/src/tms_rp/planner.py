"""Path planning on a GridMap (ROS-free).

1. A* on the grid (8-connected, octile heuristic: admissible and consistent for unit/sqrt(2)
   steps; steps near obstacles cost more so paths keep to the middle of passages). The robot's
   centre may use cells whose clearance exceeds half its larger side plus a margin.
2. Shortcut smoothing by line of sight, where "line of sight" is exact: the robot's rectangle
   swept along the shortcut keeps the margin from every obstacle shape.
3. A route of poses, with the robot's heading on each: consecutive poses differ either in
   position (a straight translation with the heading kept) or in heading only (a turn in
   place). Turns are only planned where the rectangle can turn (exact check).

Robots: a differential robot (KXP) faces along each translation (or backs straight out); a
holonomic one (SmartPal V) turns once to the goal's heading and then translates in any
direction with that heading (falling back to the differential way if that does not fit).
Start and goal may lie in a tight spot (an approach pose close to a shelf): they are joined
to the open map by a straight segment along their heading (any direction if holonomic).
"""
from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from tms_rp.grid_map import GridMap, raises

SQRT2 = math.sqrt(2.0)
NEAR_COST = 3.0  # cost factor of a step into the band near obstacles (>= 1 keeps h admissible)
_MOVES = ((0, 1, 1.0), (1, 0, 1.0), (0, -1, 1.0), (-1, 0, 1.0),
          (1, 1, SQRT2), (1, -1, SQRT2), (-1, 1, SQRT2), (-1, -1, SQRT2))
MAX_REPAIRS = 12


class PlanError(ValueError):
    """No plan: start or goal in collision, or no path; the message names which."""


Point = tuple[float, float]
Pose = tuple[float, float, float]


@raises(PlanError)
def wrap(angle: float) -> float:
    """An angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Footprint:
    """A robot's rectangle (length along its x, width along y) and the clearance it keeps."""

    length: float
    width: float
    margin: float = 0.03

    @property
    def radius(self) -> float:
        """Circumscribed radius: what turning in place sweeps."""
        return math.hypot(self.length, self.width) / 2.0

    @property
    def inflation(self) -> float:
        """Clearance the centre needs on the grid: half the larger side plus the margin."""
        return max(self.length, self.width) / 2.0 + self.margin

    @property
    def turn_radius(self) -> float:
        return self.radius + self.margin

    def grid(self, base: GridMap) -> GridMap:
        """``base``'s clearances seen by this robot."""
        return base.for_robot(self.inflation, self.turn_radius)


@dataclass(frozen=True)
class Waypoint:
    """A pose of a route. From the previous pose the robot either translates to (x, y) keeping
    ``yaw`` (``kind`` "move") or turns in place to ``yaw`` (``kind`` "turn")."""

    x: float
    y: float
    yaw: float
    kind: str = "move"

    @property
    def pose(self) -> Pose:
        return (self.x, self.y, self.yaw)


# --------------------------------------------------------------------- A*


def _search_arrays(grid: GridMap) -> tuple[int, list[bool], list[bool]]:
    """The grid as A* walks it: flat lists (much faster to index than numpy) with a border of
    blocked cells, so neighbours need no bounds checks. Cached on the grid (grids are reused)."""
    cached = getattr(grid, "_search", None)
    if cached is not None and cached[0] is grid.occ:
        return cached[1]
    w = grid.nx + 2
    blocked = np.pad(grid.occ, 1, constant_values=True).ravel().tolist()
    near = np.pad(grid.near, 1, constant_values=True).ravel().tolist()
    out = (w, blocked, near)
    grid._search = (grid.occ, out)  # keyed on the array: a repaired copy gets its own
    return out


@raises(PlanError)
def astar(grid: GridMap, start: Point, goal: Point) -> list[Point]:
    """Cell-centre path from ``start`` to ``goal`` (both must be free cells); PlanError if none.

    Diagonal steps past an occupied orthogonal neighbour are not taken (no corner cutting).
    """
    sr, sc = grid.cell(*start)
    gr, gc = grid.cell(*goal)
    if not grid.free_cell(sr, sc):
        raise PlanError(f"start ({start[0]:.3f}, {start[1]:.3f}) is in collision")
    if not grid.free_cell(gr, gc):
        raise PlanError(f"goal ({goal[0]:.3f}, {goal[1]:.3f}) is in collision")
    w, blocked, near = _search_arrays(grid)
    # padded indices: row r, col c of the grid is (r + 1) * w + c + 1
    s, g = (sr + 1) * w + sc + 1, (gr + 1) * w + gc + 1
    gr1, gc1 = gr + 1, gc + 1
    # (offset, length, and for a diagonal the two orthogonal neighbours it passes between)
    moves = ((1, 1.0, 0, 0), (-1, 1.0, 0, 0), (w, 1.0, 0, 0), (-w, 1.0, 0, 0),
             (w + 1, SQRT2, w, 1), (w - 1, SQRT2, w, -1), (-w + 1, SQRT2, -w, 1),
             (-w - 1, SQRT2, -w, -1))
    k = SQRT2 - 2.0
    inf = math.inf
    best = [inf] * len(blocked)
    best[s] = 0.0
    parent = {s: -1}
    dr, dc = abs(sr + 1 - gr1), abs(sc + 1 - gc1)
    heap = [((dr + dc) + k * min(dr, dc), 0.0, s)]
    closed = bytearray(len(blocked))
    pop, push = heapq.heappop, heapq.heappush
    found = False
    while heap:
        _, cost, idx = pop(heap)
        if idx == g:
            found = True
            break
        if closed[idx]:
            continue
        closed[idx] = 1
        for d, step, vert, horiz in moves:
            nidx = idx + d
            if blocked[nidx] or closed[nidx] or (vert and (blocked[idx + vert] or
                                                           blocked[idx + horiz])):
                continue
            ncost = cost + (step * NEAR_COST if near[nidx] else step)
            if ncost < best[nidx]:
                best[nidx] = ncost
                parent[nidx] = idx
                r, c = divmod(nidx, w)
                dr, dc = abs(r - gr1), abs(c - gc1)
                push(heap, (ncost + (dr + dc) + k * (dr if dr < dc else dc), ncost, nidx))
    if not found:
        raise PlanError(f"no path from ({start[0]:.3f}, {start[1]:.3f}) to "
                        f"({goal[0]:.3f}, {goal[1]:.3f}): the goal is not reachable")
    cells = []
    idx = g
    while idx != -1:
        r, c = divmod(idx, w)
        cells.append(grid.center(r - 1, c - 1))
        idx = parent[idx]
    cells.reverse()
    cells[0], cells[-1] = (start[0], start[1]), (goal[0], goal[1])
    return cells


@raises(PlanError)
def smooth(grid: GridMap, path: Sequence[Point],
           visible: Callable[[Point, Point], bool] | None = None) -> list[Point]:
    """Shortcut ``path``: from each kept point, go as far along the path as ``visible``
    (default: grid line of sight) allows."""
    see = visible or grid.line_free
    if len(path) <= 2:
        return list(path)
    out = [path[0]]
    anchor = 0
    i = 1
    while i < len(path):
        if see(path[anchor], path[i]):
            i += 1
            continue
        anchor = max(i - 1, anchor + 1)
        out.append(path[anchor])
        i = anchor + 1
    if out[-1] != path[-1]:
        out.append(path[-1])
    return out


@raises(PlanError)
def plan(grid: GridMap, start: Point, goal: Point) -> list[Point]:
    """Smoothed A* waypoints (grid line of sight) from ``start`` to ``goal`` (both included)."""
    if grid.free(*start) and grid.free(*goal) and grid.line_free(start, goal):
        return [(start[0], start[1]), (goal[0], goal[1])]
    return smooth(grid, astar(grid, start, goal))


# --------------------------------------------------------------------- routes


class _Blocked(Exception):
    """A step of a candidate route collides at (x, y): block there and plan again."""

    def __init__(self, x: float, y: float, why: str) -> None:
        super().__init__(why)
        self.x, self.y, self.why = x, y, why


def _escape(grid: GridMap, pose: Pose, fp: Footprint, holonomic: bool,
            max_dist: float = 1.0) -> Point | None:
    """Nearest point, reachable from ``pose`` by a straight translation with the heading kept
    (forward/backward; any of 16 directions if holonomic), where the robot can turn."""
    x, y, yaw = pose
    step = grid.resolution
    directions = [yaw + k * math.pi / 8.0 for k in range(16)] if holonomic else [yaw,
                                                                                  yaw + math.pi]
    best: tuple[float, Point] | None = None
    for d in directions:
        c, s = math.cos(d), math.sin(d)
        dist = step
        while dist <= max_dist + 1e-9:
            if best is not None and dist >= best[0]:
                break
            px, py = x + c * dist, y + s * dist
            if not grid.footprint_free(px, py, yaw, fp.length, fp.width, fp.margin * 0.5):
                break
            if grid.free(px, py) and grid.can_turn(px, py):
                best = (dist, (px, py))
                break
            dist += step
    return None if best is None else best[1]


def _heading(a: Point, b: Point) -> float:
    return math.atan2(b[1] - a[1], b[0] - a[0])


def _core_points(grid: GridMap, a: Point, b: Point, fp: Footprint, fixed_yaw: float | None
                 ) -> list[Point]:
    """A* from a to b, smoothed with exact sweeps; with ``fixed_yaw`` the heading is kept,
    else the robot faces each segment and kept points must allow turning."""
    cells = astar(grid, a, b)
    n = len(cells)
    m = fp.margin

    def sweep_ok(p: Point, q: Point) -> bool:
        if math.dist(p, q) < 1e-9:
            return True
        yaw = fixed_yaw if fixed_yaw is not None else _heading(p, q)
        return grid.sweep_free(p, q, yaw, fp.length, fp.width, m)

    out = [cells[0]]
    anchor = 0
    while anchor < n - 1:
        # the farthest point of the path the robot can reach in one straight move (exactly
        # checked, so skipping the path's own detours is safe), preferring points to turn at
        best = visible = None
        i = n - 1
        while i > anchor:
            if sweep_ok(cells[anchor], cells[i]):
                if visible is None:
                    visible = i
                if i == n - 1 or fixed_yaw is not None or grid.can_turn(*cells[i]):
                    best = i
                    break
            i -= 1 if i - 3 <= anchor else 3
        if best is None:
            best = visible
        if best is None:
            x, y = cells[anchor + 1]
            raise _Blocked(x, y, f"the footprint does not fit at ({x:.2f}, {y:.2f})")
        anchor = best
        out.append(cells[anchor])
    return out


def _route_fixed(grid: GridMap, start: Pose, a: Point, pts: list[Point], b: Point, goal: Pose,
                 fp: Footprint) -> list[Waypoint]:
    """Holonomic: escape with the start heading, turn at ``a``, translate with the goal's."""
    route = [Waypoint(*start, "move")]
    if math.dist(a, start[:2]) > 1e-9:
        route.append(Waypoint(a[0], a[1], start[2], "move"))
    if abs(wrap(goal[2] - start[2])) > 1e-9:
        route.append(Waypoint(a[0], a[1], goal[2], "turn"))
    for p in pts[1:]:
        route.append(Waypoint(p[0], p[1], goal[2], "move"))
    if math.dist(b, goal[:2]) > 1e-9:
        route.append(Waypoint(goal[0], goal[1], goal[2], "move"))
    return route


def _route_facing(grid: GridMap, start: Pose, a: Point, pts: list[Point], b: Point, goal: Pose,
                  fp: Footprint) -> list[Waypoint]:
    """Differential: escape straight, then face each segment, turning at its start."""
    route = [Waypoint(*start, "move")]
    yaw = start[2]
    if math.dist(a, start[:2]) > 1e-9:
        route.append(Waypoint(a[0], a[1], yaw, "move"))
    for p, q in zip(pts, pts[1:], strict=False):
        h = _heading(p, q)
        if abs(wrap(h - yaw)) > 1e-9:
            if not grid.turn_free(p[0], p[1], yaw, h, fp.length, fp.width, fp.margin * 0.5):
                raise _Blocked(p[0], p[1], f"cannot turn at ({p[0]:.2f}, {p[1]:.2f})")
            route.append(Waypoint(p[0], p[1], h, "turn"))
        route.append(Waypoint(q[0], q[1], h, "move"))
        yaw = h
    if abs(wrap(goal[2] - yaw)) > 1e-9:
        if not grid.turn_free(b[0], b[1], yaw, goal[2], fp.length, fp.width, fp.margin * 0.5):
            raise _Blocked(b[0], b[1], f"cannot turn at ({b[0]:.2f}, {b[1]:.2f})")
        route.append(Waypoint(b[0], b[1], goal[2], "turn"))
    if math.dist(b, goal[:2]) > 1e-9:
        route.append(Waypoint(goal[0], goal[1], goal[2], "move"))
    return route


@raises(PlanError)
def plan_route(grid: GridMap, start: Pose, goal: Pose, footprint: Footprint,
               holonomic: bool) -> list[Waypoint]:
    """The route from ``start`` to ``goal`` (first waypoint = start, last = goal).

    ``grid`` must be the robot's view (``footprint.grid(room_grid)``). PlanError names the pose
    in collision, or says that there is no path for this footprint.
    """
    fp = footprint
    for name, pose in (("start", start), ("goal", goal)):
        if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
            raise PlanError(f"{name} pose {tuple(pose)} must be 3 finite numbers x, y, yaw")
    start = (float(start[0]), float(start[1]), float(start[2]))
    goal = (float(goal[0]), float(goal[1]), float(goal[2]))
    if not grid.footprint_free(*start, fp.length, fp.width, 0.0):
        raise PlanError(f"start ({start[0]:.3f}, {start[1]:.3f}, {start[2]:.3f}) is in "
                        f"collision with an obstacle")
    if not grid.footprint_free(*goal, fp.length, fp.width, fp.margin * 0.5):
        raise PlanError(f"goal ({goal[0]:.3f}, {goal[1]:.3f}, {goal[2]:.3f}) is in collision "
                        f"with an obstacle (the robot's footprint does not fit there)")
    if math.dist(start[:2], goal[:2]) < 1e-6:
        if abs(wrap(goal[2] - start[2])) < 1e-6:
            return [Waypoint(*start)]
        if grid.turn_free(*start, goal[2], fp.length, fp.width, 0.0):
            return [Waypoint(*start), Waypoint(*goal, "turn")]
    # direct: one straight translation, turning where needed (short hops such as corrections)
    direct = _direct(grid, start, goal, fp, holonomic)
    if direct is not None:
        return direct
    a = start[:2] if grid.free(*start[:2]) and grid.can_turn(*start[:2]) else \
        _escape(grid, start, fp, holonomic)
    if a is None:
        raise PlanError(f"start ({start[0]:.3f}, {start[1]:.3f}) is boxed in: no straight way "
                        f"out to where the robot can turn")
    b = goal[:2] if grid.free(*goal[:2]) and grid.can_turn(*goal[:2]) else \
        _escape(grid, goal, fp, holonomic)
    if b is None:
        raise PlanError(f"goal ({goal[0]:.3f}, {goal[1]:.3f}) is boxed in: no straight way in "
                        f"from where the robot can turn")
    work = grid.for_robot(grid.inflation, grid.turn_radius, grid.band)
    work.occ, work.near, work.turnable = grid.occ.copy(), grid.near.copy(), grid.turnable.copy()
    policies = ["fixed", "facing"] if holonomic else ["facing"]
    last = "no path"
    for _ in range(MAX_REPAIRS):
        try:
            for policy in policies:
                try:
                    if policy == "fixed":
                        pts = _core_points(work, a, b, fp, goal[2])
                        return _route_fixed(work, start, a, pts, b, goal, fp)
                    pts = _core_points(work, a, b, fp, None)
                    return _route_facing(work, start, a, pts, b, goal, fp)
                except _Blocked:
                    if policy == policies[-1]:
                        raise
        except _Blocked as exc:
            last = exc.why
            # close the spot to the search; only a cell's width next to the start or goal
            near_end = min(math.dist((exc.x, exc.y), a), math.dist((exc.x, exc.y), b)) < 0.15
            work.block(exc.x, exc.y, grid.resolution if near_end else 0.08)
            for name, p in (("start", a), ("goal", b)):
                if not work.free(*p):
                    raise PlanError(f"no path from start ({start[0]:.3f}, {start[1]:.3f}) to goal "
                                    f"({goal[0]:.3f}, {goal[1]:.3f}) for a "
                                    f"{fp.length:.3f} x {fp.width:.3f} m robot: near the {name},"
                                    f" {last}") from None
        except PlanError as exc:
            raise PlanError(f"no path from start ({start[0]:.3f}, {start[1]:.3f}) to goal "
                            f"({goal[0]:.3f}, {goal[1]:.3f}) for a {fp.length:.3f} x "
                            f"{fp.width:.3f} m robot: {exc}") from None
    raise PlanError(f"no path from start ({start[0]:.3f}, {start[1]:.3f}) to goal "
                    f"({goal[0]:.3f}, {goal[1]:.3f}) for a {fp.length:.3f} x {fp.width:.3f} m "
                    f"robot: {last}")


def _direct(grid: GridMap, start: Pose, goal: Pose, fp: Footprint,
            holonomic: bool) -> list[Waypoint] | None:
    """A route of at most turn-move-turn if it fits (exactly checked), else None."""
    s, g = start[:2], goal[:2]
    m = fp.margin * 0.5
    if holonomic:
        # translate with the start heading then turn, or turn then translate
        if grid.sweep_free(s, g, start[2], fp.length, fp.width, m) and \
                grid.turn_free(*g, start[2], goal[2], fp.length, fp.width, m):
            route = [Waypoint(*start), Waypoint(g[0], g[1], start[2])]
            if abs(wrap(goal[2] - start[2])) > 1e-9:
                route.append(Waypoint(*goal, "turn"))
            return route
        if grid.turn_free(*s, start[2], goal[2], fp.length, fp.width, m) and \
                grid.sweep_free(s, g, goal[2], fp.length, fp.width, m):
            route = [Waypoint(*start)]
            if abs(wrap(goal[2] - start[2])) > 1e-9:
                route.append(Waypoint(s[0], s[1], goal[2], "turn"))
            route.append(Waypoint(*goal))
            return route
        return None
    h = _heading(s, g)
    # a short hop behind the robot is driven backwards
    if abs(wrap(h - start[2])) > math.pi / 2 and math.dist(s, g) < 0.5:
        h = wrap(h + math.pi)
    if grid.turn_free(*s, start[2], h, fp.length, fp.width, m) and \
            grid.sweep_free(s, g, h, fp.length, fp.width, m) and \
            grid.turn_free(*g, h, goal[2], fp.length, fp.width, m):
        route = [Waypoint(*start)]
        if abs(wrap(h - start[2])) > 1e-9:
            route.append(Waypoint(s[0], s[1], h, "turn"))
        route.append(Waypoint(g[0], g[1], h))
        if abs(wrap(goal[2] - h)) > 1e-9:
            route.append(Waypoint(*goal, "turn"))
        return route
    return None


@raises(PlanError)
def path_length(route: Sequence[Waypoint]) -> float:
    """Length of the polyline through the waypoints [m]."""
    return sum(math.hypot(b.x - a.x, b.y - a.y) for a, b in zip(route, route[1:], strict=False))
