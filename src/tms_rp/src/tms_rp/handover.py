"""Where to stand and where to hold the object when handing it to a person (ROS-free)."""
from __future__ import annotations

import math
from collections.abc import Iterator

Pose = tuple[float, float, float]
Point3 = tuple[float, float, float]

STAND_DISTANCE = 0.8  # robot centre to person centre when handing over [m]
HANDOVER_HEIGHT = 1.0  # a comfortable height for the person's hand [m]
HANDOVER_OFFSET = 0.45  # hand-over point in front of the person [m]: their hand is at 0.3 m
# in front, and an arm reaching closer would touch their body
MAX_FROM_PERSON = 0.55  # keep the hand-over point this close to the person [m]


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def facing_pose(person: Pose, distance: float = STAND_DISTANCE, bearing: float = 0.0) -> Pose:
    """The pose ``distance`` from the person in direction (their yaw + ``bearing``), facing them."""
    x, y, yaw = person
    d = yaw + bearing
    rx, ry = x + distance * math.cos(d), y + distance * math.sin(d)
    return (rx, ry, wrap(math.atan2(y - ry, x - rx)))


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


def handover_candidates(robot: Pose, person_xy: tuple[float, float],
                        height: float = HANDOVER_HEIGHT) -> Iterator[Point3]:
    """Hand-over points (world frame) between the person and the robot, preferred first:
    HANDOVER_OFFSET in front of the person at ``height``, then nearer/farther and lower/higher,
    never farther than MAX_FROM_PERSON from the person."""
    px, py = person_xy
    bearing = math.atan2(robot[1] - py, robot[0] - px)  # from the person toward the robot
    c, s = math.cos(bearing), math.sin(bearing)
    for dz in (0.0, -0.1, 0.1, -0.2, -0.3):
        for off in (HANDOVER_OFFSET, 0.40, 0.50, 0.35, MAX_FROM_PERSON, 0.30):
            for side in (0.0, 0.1, -0.1):  # a little to either side of the line
                yield (px + c * off - s * side, py + s * off + c * side, height + dz)
