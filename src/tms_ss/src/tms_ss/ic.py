"""The intelligent cabinet (sensor 3002): object states to database records (ROS-free).

Input objects look like tms_msg_sim/ObjectState (attributes ``id``, ``pose.position``,
``pose.orientation``, ``furniture_id``, ``held_by``). Only objects lying on furniture are
reported; an object someone holds belongs to whoever holds it (robot planning writes it), and
one on the floor is outside every cabinet.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from tms_ss.vicon import SENSOR_IC, pose_record, quaternion_to_rpy

__all__ = ["object_records"]


def object_records(objects: Iterable[Any]) -> tuple[list[dict[str, Any]], list[str]]:
    """(records to write, reasons for the objects skipped as unusable).

    Objects held by someone or standing on no furniture are left out silently (that is normal);
    an object id outside 7000..7999, a furniture id outside 6000..6999 or a non-finite pose is
    reported in the second list, naming the object.
    """
    records: list[dict[str, Any]] = []
    problems: list[str] = []
    for obj in objects:
        oid, fid = int(obj.id), int(obj.furniture_id)
        if obj.held_by or fid == 0:
            continue
        if not 7000 <= oid <= 7999:
            problems.append(f"object id {oid} is not an object id (7xxx)")
            continue
        if not 6000 <= fid <= 6999:
            problems.append(f"object {oid}: furniture id {fid} is not a furniture id (6xxx)")
            continue
        p, q = obj.pose.position, obj.pose.orientation
        try:
            rr, rp, ry = quaternion_to_rpy(q.x, q.y, q.z, q.w)
        except ValueError as exc:
            problems.append(f"object {oid}: {exc}")
            continue
        values = (p.x, p.y, p.z)
        if not all(math.isfinite(v) for v in values):
            problems.append(f"object {oid}: position {values} is not finite")
            continue
        records.append(pose_record(oid, SENSOR_IC, p.x, p.y, p.z, rr, rp, ry, place=fid,
                                   state=1))
    return records, problems
