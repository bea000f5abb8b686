"""What RP's subtask logic needs from the outside world, as protocols (ROS-free).

The node implements them over ROS (tms_db_reader + tms_db_data, the RC services, the simulator
bridge's attach/detach, /clock); tests implement them with fakes.
Records are dicts with Tmsdb field names (``id``, ``x``, ``y``, ``z``, ``ry``, ``place``, ...).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol

Record = dict[str, Any]

VICON = 3001  # sensor id of the motion-capture poses
IC = 3002  # intelligent cabinet (objects on furniture)


class RcError(RuntimeError):
    """A robot controller refused or failed a command; the message says what and why."""


class SimError(RuntimeError):
    """The simulator bridge refused or failed attach/detach."""


class DbUnavailableError(RuntimeError):
    """The database cannot be read or written."""


class Db(Protocol):
    """Reads definitions and current data; writes object states."""

    def definition(self, id: int) -> Record | None:
        """The ID-table row of ``id``, or None."""

    def current(self, id: int, sensor: int = 0) -> Record | None:
        """The latest current data of ``id`` (from ``sensor`` if not 0), or None."""

    def by_type(self, type: str) -> list[Record]:
        """Every entity of a type, ID-table rows merged with their latest state."""

    def write(self, records: Sequence[Record]) -> None:
        """Store data records (id, x, y, z, place, state, sensor ...)."""


class Controller(Protocol):
    """One robot's controller (RC). Every method blocks until the motion ended; RcError if it
    failed. A robot implements the base motions it has (holonomic: move_relative; differential:
    turn and drive) -- the other ones raise RcError."""

    def move_relative(self, dx: float, dy: float, dth: float) -> None:
        """Move by (dx, dy) [m] and turn by dth [rad], all in the current base_link frame."""

    def turn(self, angle: float) -> None:
        """Turn in place by ``angle`` [rad] (positive = left)."""

    def drive(self, distance: float) -> None:
        """Drive straight ``distance`` [m] (negative = backwards)."""

    def arm(self, joints: Mapping[str, float]) -> None:
        """Move arm (and waist) joints to positions [rad], by joint name."""

    def gripper(self, open: bool) -> None:
        """Open or close the gripper."""

    def stop(self) -> None:
        """Stop every motion now (must work while another call is in flight)."""


class Sim(Protocol):
    """The simulator's stand-in for friction grasping."""

    def attach(self, robot: str, link: str, obj: str, max_distance: float) -> None:
        """Fix object ``obj`` to ``link`` of ``robot``; SimError if too far or unknown."""

    def detach(self, obj: str, to_body: str = "") -> None:
        """Release ``obj`` (to ``to_body``'s hand if given)."""


class Poses(Protocol):
    """The robots' latest ground-truth poses, as fresh as they come (the node: VICON topics)."""

    def pose(self, robot_id: int) -> tuple[float, float, float] | None:
        """(x, y, yaw) of robot ``robot_id`` in the world frame, or None if not seen."""


class DbPoses:
    """Poses from the DB's VICON records (what the sensing node last wrote)."""

    def __init__(self, db: Db) -> None:
        self.db = db

    def pose(self, robot_id: int) -> tuple[float, float, float] | None:
        try:
            rec = self.db.current(robot_id, VICON)
        except Exception:  # the caller treats an unreadable pose as unknown
            return None
        if rec is None:
            return None
        return (float(rec["x"]), float(rec["y"]), float(rec["ry"]))


class Clock(Protocol):
    """Time as the robots live it (sim time under the simulator)."""

    def now(self) -> float:
        """Seconds."""

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` (bounded even if the clock stops: raises RuntimeError then)."""
