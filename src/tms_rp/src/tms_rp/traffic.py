"""Other robots on a robot's way (ROS-free): is the rest of its route blocked right now?

While a robot follows a route, robot planning checks, at its watch rate, the part of the route
still ahead (from the robot's current pose, up to ``lookahead`` metres of travel) against the
other robots' current footprints. The swept area is approximated by the convex hulls of
footprints sampled along the motion (every 5 cm and 5 degrees: a corner deviates < 2 mm
between samples).

A robot counts as blocking when the path ahead comes within the threshold of its footprint
*and* closer than the robot stands to it now (moving away from a robot next to it is never
blocked, like the simulator's own rule). The threshold is ``block_margin``, but never more than
half the clearance the route had to that robot when it was planned: a route planned tight past a
robot standing still (say next to the goal) is not flagged as long as that robot stays put.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from tms_rp.grid_map import Poly, Rect, convex_hull, raises, rect_polygon
from tms_rp.planner import Footprint, PlanError, Waypoint, wrap

Pose = tuple[float, float, float]

POS_STEP = 0.05  # m between footprint samples along a translation
YAW_STEP = math.radians(5.0)  # rad between samples along a turn
MAX_SAMPLES = 100_000  # per hop: 5 km


@dataclass(frozen=True)
class Blocker:
    """A robot in the way: which, how close the path ahead comes to it and how far along."""

    id: int
    name: str
    distance: float  # m between the swept path and its footprint
    along: float  # m of travel from the current pose to where the path comes that close


def _samples(a: Pose, b: Pose) -> list[Pose]:
    """Poses from a to b (position and heading interpolated together; a excluded)."""
    d = math.dist(a[:2], b[:2])
    dth = wrap(b[2] - a[2])
    n = max(1, int(math.ceil(max(d / POS_STEP, abs(dth) / YAW_STEP))))
    if n > MAX_SAMPLES:  # a hop of kilometres: no room has one, and it would take forever
        raise PlanError(f"a route hop of {d:.3g} m: more than {MAX_SAMPLES} samples")
    return [(a[0] + (b[0] - a[0]) * k / n, a[1] + (b[1] - a[1]) * k / n, a[2] + dth * k / n)
            for k in range(1, n + 1)]


def _motion(pose: Pose, wp: Waypoint, holonomic: bool) -> list[Pose]:
    """The poses the robot goes through from ``pose`` to waypoint ``wp`` (as RP's step drives
    it: holonomic bases translate and turn together, differential ones turn to face the target
    of a move first)."""
    if holonomic or wp.kind == "turn":
        return _samples(pose, wp.pose)
    dist = math.dist(pose[:2], (wp.x, wp.y))
    if dist < 1e-3:
        return _samples(pose, (pose[0], pose[1], wp.yaw))
    heading = math.atan2(wp.y - pose[1], wp.x - pose[0])
    if abs(wrap(heading - wp.yaw)) > math.pi / 2:  # driven backwards
        heading = wrap(heading + math.pi)
    turned = (pose[0], pose[1], heading)
    return _samples(pose, turned) + _samples(turned, (wp.x, wp.y, heading))


@raises(PlanError)
def sweep_ahead(pose: Pose, route: Sequence[Waypoint], index: int, footprint: Footprint,
                holonomic: bool, lookahead: float) -> list[tuple[Poly, float]]:
    """Convex pieces of the area the robot sweeps from ``pose`` through ``route[index:]``, each
    with the travel distance at its start, up to ``lookahead`` metres. The first piece is the
    footprint where the robot stands."""
    length, width = footprint.length, footprint.width
    pieces: list[tuple[Poly, float]] = [(rect_polygon(*pose, length, width), 0.0)]
    prev_poly = pieces[0][0]
    prev, along = pose, 0.0
    for wp in route[index:]:
        for p in _motion(prev, wp, holonomic):
            step = math.dist(prev[:2], p[:2])
            if along + step > lookahead:
                return pieces
            poly = rect_polygon(*p, length, width)
            pieces.append((convex_hull(prev_poly + poly), along))
            prev_poly, prev, along = poly, p, along + step
        prev = (wp.x, wp.y, prev[2])  # samples end exactly at the waypoint's position
    return pieces


@raises(PlanError)
def route_clearance(route: Sequence[Waypoint], footprint: Footprint, holonomic: bool,
                    other: Rect) -> float:
    """Smallest distance between the whole route's swept area and ``other``'s footprint."""
    if not route:
        return math.inf
    pieces = sweep_ahead(route[0].pose, route, 1, footprint, holonomic, math.inf)
    return min(other.distance_to_polygon(poly) for poly, _ in pieces)


@raises(PlanError)
def find_blocker(pose: Pose, route: Sequence[Waypoint], index: int, footprint: Footprint,
                 holonomic: bool, others: Iterable[Rect], block_margin: float,
                 lookahead: float, planned: dict[int, float] | None = None) -> Blocker | None:
    """The nearest robot of ``others`` blocking the route ahead (see the module doc), or None.

    ``planned``: per robot id, the route's clearance to that robot when it was planned.
    """
    others = list(others)
    if not others:
        return None
    reach = lookahead + 2.0 * footprint.radius + block_margin
    near = [o for o in others if math.hypot(o.cx - pose[0], o.cy - pose[1]) <= reach +
            o.extent()]
    if not near:
        return None
    pieces = sweep_ahead(pose, route, index, footprint, holonomic, lookahead)
    here = pieces[0][0]
    best: Blocker | None = None
    for other in near:
        now = other.distance_to_polygon(here)
        limit = block_margin
        if planned is not None and other.id in planned:
            limit = min(limit, 0.5 * planned[other.id])
        for poly, along in pieces[1:]:
            if best is not None and along >= best.along:
                break
            d = other.distance_to_polygon(poly)
            if d <= limit and d < now - 1e-3:
                best = Blocker(other.id, other.name, d, along)
                break
    return best
