"""Where to stand and where to hold the object when handing it to a person (ROS-free).

The stand pose (the spot) is chosen by :func:`choose_spot`: the candidates of
:func:`facing_candidates` in their order (the pose ``STAND_DISTANCE`` straight in front of the
person first, then by growing deviation in bearing and distance, always facing the person), the
first that

1. is free on the map (room, people, the other robots where they stand now, as the caller's
   ``is_free`` says),
2. keeps ``gap`` from every footprint in ``keep_off`` (the other robots where they stand now and
   where they are heading: another robot's hand-over spot is taken while it drives there),
3. lets the robot's arm reach a hand-over point the person can take (``arm_reaches``), and
4. has a way there now (``way``: WAY_CLEAR), else the first one the robot can reach once the
   robots standing in the way now have moved (WAY_WAIT), else the first of 1-3 (WAY_NONE: the
   planner cannot tell).

If no candidate passes 1-3 the first free one is taken, as before other robots were considered.
With nobody else near, 2 holds for every pose and 3 and 4 for the first free one whenever a
give from there can succeed at all: the spot is the first free pose, as without other robots
(the ideal one unless furniture or a person is in the way).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

from tms_rp.grid_map import Rect, raises

Pose = tuple[float, float, float]
Point3 = tuple[float, float, float]

STAND_DISTANCE = 0.8  # robot centre to person centre when handing over [m]
HANDOVER_HEIGHT = 1.0  # a comfortable height for the person's hand [m]
HANDOVER_OFFSET = 0.45  # hand-over point in front of the person [m]: their hand is at 0.3 m
# in front, and an arm reaching closer would touch their body
MAX_FROM_PERSON = 0.55  # keep the hand-over point this close to the person [m]
PERSON_HAND = (0.30, 0.0, 1.0)  # where the person takes an object, in their frame (x forward)
PERSON_REACH = 0.55  # [m] from PERSON_HAND: the simulated person takes an object within 0.6 m
# of their hand; 5 cm are kept for the arm's tolerance and the object's size
HANDOVER_GAP = 0.15  # [m] a hand-over spot keeps this from other robots and their goals

WAY_CLEAR, WAY_WAIT, WAY_NONE = "clear", "wait", "none"


@raises(ValueError)
def wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@raises(ValueError)
def facing_pose(person: Pose, distance: float = STAND_DISTANCE, bearing: float = 0.0) -> Pose:
    """The pose ``distance`` from the person in direction (their yaw + ``bearing``), facing them."""
    x, y, yaw = person
    d = yaw + bearing
    rx, ry = x + distance * math.cos(d), y + distance * math.sin(d)
    return (rx, ry, wrap(math.atan2(y - ry, x - rx)))


@raises(ValueError)
def facing_candidates(person: Pose, distance: float = STAND_DISTANCE) -> Iterator[Pose]:
    """Stand poses around the person, the ideal one first, then by growing deviation
    (bearing up to +-90 degrees, distance 0.7..1.2 m), always facing the person."""
    options = []
    for k in range(-6, 7):
        bearing = math.radians(15.0 * k)
        for dist in (distance, distance - 0.1, distance + 0.1, distance + 0.2, distance + 0.3,
                     distance + 0.4):
            cost = abs(bearing) / math.radians(15.0) + abs(dist - distance) / 0.1
            options.append((cost, abs(bearing), dist, bearing))
    options.sort()
    for _, _, dist, bearing in options:
        yield facing_pose(person, dist, bearing)


@raises(ValueError)
def person_takes(point: Point3, person: Pose, hand: Sequence[float] = PERSON_HAND,
                 reach: float = PERSON_REACH) -> bool:
    """Whether ``point`` (world) is within ``reach`` of the person's hand (``hand`` in the
    person's frame, x forward)."""
    c, s = math.cos(person[2]), math.sin(person[2])
    hx, hy = person[0] + c * hand[0] - s * hand[1], person[1] + s * hand[0] + c * hand[1]
    return math.dist(point, (hx, hy, hand[2])) <= reach


@raises(ValueError)
def handover_candidates(robot: Pose, person_xy: tuple[float, float],
                        height: float = HANDOVER_HEIGHT, taker: Pose | None = None,
                        hand: Sequence[float] = PERSON_HAND,
                        reach: float = PERSON_REACH) -> Iterator[Point3]:
    """Hand-over points (world frame) between the person and the robot, preferred first:
    HANDOVER_OFFSET in front of the person at ``height``, then nearer/farther and lower/higher,
    never farther than MAX_FROM_PERSON from the person. With ``taker`` (the person's pose) only
    the points the person can take (:func:`person_takes`): in front of them all but the last,
    lowest ones; beside them fewer."""
    px, py = person_xy
    bearing = math.atan2(robot[1] - py, robot[0] - px)  # from the person toward the robot
    c, s = math.cos(bearing), math.sin(bearing)
    for dz in (0.0, -0.1, 0.1, -0.2, -0.3):
        for off in (HANDOVER_OFFSET, 0.40, 0.50, 0.35, MAX_FROM_PERSON, 0.30):
            for side in (0.0, 0.1, -0.1):  # a little to either side of the line
                point = (px + c * off - s * side, py + s * off + c * side, height + dz)
                if taker is None or person_takes(point, taker, hand, reach):
                    yield point


@dataclass(frozen=True)
class Spot:
    """The chosen stand pose for a hand-over and why it is not the first free one."""

    pose: Pose
    index: int  # among facing_candidates (0: straight in front at STAND_DISTANCE)
    shifted: bool  # not the first free pose (other robots, reach or the way made it move)
    near: tuple[str, ...] = ()  # robots whose footprints (or goals) made closer poses taken
    way: str = WAY_CLEAR  # what ``way`` said about it


@raises(ValueError)
def footprint_gap(pose: Pose, length: float, width: float, other: Rect) -> float:
    """Distance between a footprint at ``pose`` and another footprint."""
    return other.distance_to_polygon(Rect(pose[0], pose[1], pose[2], length, width).polygon())


@raises(ValueError)
def choose_spot(person: Pose, length: float, width: float, is_free: Callable[[Pose], bool],
                keep_off: Sequence[Rect] = (), gap: float = HANDOVER_GAP,
                arm_reaches: Callable[[Pose], bool] | None = None,
                way: Callable[[Pose], str] | None = None,
                distance: float = STAND_DISTANCE) -> Spot | None:
    """The hand-over spot for a robot of footprint ``length`` x ``width`` (the rule in the
    module doc), or None if no candidate is free at all."""
    first_free: tuple[int, Pose] | None = None
    waiting: Spot | None = None
    unsure: Spot | None = None
    near: list[str] = []
    for index, pose in enumerate(facing_candidates(person, distance)):
        free = is_free(pose)
        if free and first_free is None:
            first_free = (index, pose)
        close = [o for o in keep_off if footprint_gap(pose, length, width, o) < gap]
        for o in close:  # for the log: who took the poses passed over
            if (o.name or str(o.id)) not in near:
                near.append(o.name or str(o.id))
        if not free or close:
            continue
        if arm_reaches is not None and not arm_reaches(pose):
            continue
        verdict = way(pose) if way is not None else WAY_CLEAR
        spot = Spot(pose, index, first_free is not None and index != first_free[0], tuple(near),
                    verdict)
        if verdict == WAY_CLEAR:
            return spot
        if verdict == WAY_WAIT and waiting is None:
            waiting = spot
        elif verdict not in (WAY_WAIT, WAY_NONE):
            raise ValueError(f"way({pose}) answered {verdict!r}, not one of "
                             f"{WAY_CLEAR!r}, {WAY_WAIT!r}, {WAY_NONE!r}")
        if unsure is None:
            unsure = spot
    if waiting is not None:
        return waiting
    if unsure is not None:
        return unsure
    if first_free is not None:
        return Spot(first_free[1], first_free[0], False, tuple(near), WAY_NONE)
    return None
