"""The intelligent cabinet (sensor 3002): object states to database records (ROS-free).

Input objects look like tms_msg_sim/ObjectState (attributes ``id``, ``pose.position``,
``pose.orientation``, ``furniture_id``, ``held_by``). The cabinet says of every object it is told
about where it is as far as the cabinet knows:

* an object lying on furniture: *present* there -- world pose, ``place`` = the furniture id,
  ``state`` 1;
* an object on no furniture (held by a robot or a person, or on the floor): *absent* from the
  cabinet -- ``place`` 0, ``state`` 0, at the pose where the cabinet last saw it. This retracts
  the cabinet's earlier "present" row, so once an object has left its furniture no current row
  of the cabinet places it there; where it is now is said by whoever has it (robot planning
  writes the grasped object, ``state`` 2, and the handed-over one). The database's rule for
  objects (tms_db.store: the latest row that locates an object wins) does the rest.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from tms_ss.vicon import SENSOR_IC, pose_record, quaternion_to_rpy

__all__ = ["Cabinet", "STATE_ABSENT", "STATE_PRESENT", "object_records"]

STATE_ABSENT, STATE_PRESENT = 0, 1

Pose6 = tuple[float, float, float, float, float, float]


class Cabinet:
    """The cabinet's records over time: remembers where it last saw each object, so that an
    absent record keeps that pose (it does not follow an object being carried)."""

    def __init__(self) -> None:
        self._seen: dict[int, Pose6] = {}  # object id -> pose of its latest record

    def records(self, objects: Iterable[Any]) -> tuple[list[dict[str, Any]], list[str]]:
        """(records to write, reasons for the objects skipped as unusable): one record per
        usable object, present or absent (module doc).

        An object id outside 7000..7999, a furniture id outside 6000..6999, or a non-finite
        or degenerate pose of an object on furniture is reported in the second list, naming
        the object; such an object gets no record. An item without the fields of an
        ObjectState (or with ids that are not integers) raises TypeError naming its index.
        """
        records: list[dict[str, Any]] = []
        problems: list[str] = []
        for index, obj in enumerate(objects):
            oid, fid = _ids(obj, index)
            if not 7000 <= oid <= 7999:
                problems.append(f"object id {oid} is not an object id (7xxx)")
                continue
            on_furniture = not obj.held_by and fid != 0
            if on_furniture and not 6000 <= fid <= 6999:
                problems.append(f"object {oid}: furniture id {fid} is not a furniture id (6xxx)")
                continue
            pose, problem = _pose(obj)
            if on_furniture:
                if problem:
                    problems.append(f"object {oid}: {problem}")
                    continue
                self._seen[oid] = pose
                records.append(pose_record(oid, SENSOR_IC, *pose, place=fid,
                                           state=STATE_PRESENT))
                continue
            # absent: where it was last seen; an object never seen keeps its first pose
            # (or the origin, if the feed gives none usable)
            last = self._seen.get(oid)
            if last is None:
                last = self._seen[oid] = pose if not problem else (0.0,) * 6
            records.append(pose_record(oid, SENSOR_IC, *last, place=0, state=STATE_ABSENT))
        return records, problems


def _ids(obj: Any, index: int) -> tuple[int, int]:
    """(object id, furniture id) of an ObjectState-like item; TypeError if it is none."""
    try:
        oid, fid = obj.id, obj.furniture_id
        obj.held_by, obj.pose.position, obj.pose.orientation  # noqa: B018 - present?
    except AttributeError as exc:
        raise TypeError(f"objects[{index}] is not an object state (id, furniture_id, held_by, "
                        f"pose): {exc}") from None
    for name, value in (("id", oid), ("furniture_id", fid)):
        if isinstance(value, bool) or not isinstance(value, int):
            raise TypeError(f"objects[{index}]: {name} {value!r} is not an integer")
    return int(oid), int(fid)


def _pose(obj: Any) -> tuple[Pose6, str]:
    """(x, y, z, roll, pitch, yaw) of an object, and '' or why it is unusable."""
    p, q = obj.pose.position, obj.pose.orientation
    try:
        values = (p.x, p.y, p.z)
        xyz = tuple(float(v) for v in values)
        if not all(math.isfinite(v) for v in xyz):
            return (0.0,) * 6, f"position {values} is not finite"
        rr, rp, ry = quaternion_to_rpy(q.x, q.y, q.z, q.w)
    except (ValueError, TypeError, OverflowError, AttributeError) as exc:
        return (0.0,) * 6, str(exc) or type(exc).__name__
    return (*xyz, rr, rp, ry), ""


def object_records(objects: Iterable[Any]) -> tuple[list[dict[str, Any]], list[str]]:
    """The records of one look at ``objects`` by a cabinet that has seen nothing before
    (:meth:`Cabinet.records`): what it writes at the start of a room."""
    return Cabinet().records(objects)
