"""The simulated room's state as database records, for ``tms_db/reset_state`` (ROS-free).

When the simulator starts (or is respawned) its room starts over from the scenario, while the
database, a file that persists, still holds the state the last run left: the chipstar with the
person, the robots where they stopped. So before its first step the bridge replaces the
current state of every entity of its world by what is there now, written as the room's sensors
would write it at that instant:

* every VICON subject (the robots spawned, the movable furniture, the person's head marker):
  its true pose as sensor 3001 (``tms_ss.vicon.pose_record``: ``place`` 5001, ``state`` 1);
* every object built: the intelligent cabinet's record, sensor 3002 (``tms_ss.ic``: on furniture
  present there, else absent).

The entities reset are every robot, object and movable furniture of the world file and its
person, also those the scenario leaves out: they are not in this room, so they keep no current
row (a robot not spawned is not where the last run left it). Static furniture is not touched
(its rows are the seed's; robot planning maps it from the world file).
"""
from __future__ import annotations

from types import SimpleNamespace
from typing import Any

from tms_sim.world import SimWorld
from tms_ss.ic import object_records
from tms_ss.vicon import SENSOR_VICON, pose_record, quaternion_to_rpy

__all__ = ["world_records"]


def world_records(world: SimWorld) -> tuple[list[int], list[dict[str, Any]]]:
    """(ids of the entities the world owns, their current records now) of a
    :class:`tms_sim.world.SimWorld`; see the module doc. Raises TypeError if ``world`` is not
    one, ValueError naming an entity whose pose is unusable (not finite)."""
    if not isinstance(world, SimWorld):
        raise TypeError(f"world must be a tms_sim.world.SimWorld, got {type(world).__name__}")
    spec = world.world
    ids: list[int] = [r.id for r in spec.robots]
    ids += [f.id for f in spec.furniture if not f.static]
    ids += [o.id for o in spec.objects]
    if spec.person is not None:
        ids.append(spec.person.id)
    subject_ids = {r.name: r.id for r in spec.robots}
    subject_ids.update({f.name: f.id for f in spec.furniture if not f.static})
    if spec.person is not None:
        subject_ids[spec.person.name] = spec.person.id
    records: list[dict[str, Any]] = []
    for subject in world.vicon_subjects:
        (x, y, z), q = world.true_pose(subject)
        try:
            rr, rp, ry = quaternion_to_rpy(*q)
        except ValueError as exc:
            raise ValueError(f"VICON subject {subject}: {exc}") from None
        records.append(pose_record(subject_ids[subject], SENSOR_VICON, x, y, z, rr, rp, ry))
    seen, problems = object_records(_as_object_state(o) for o in world.objects())
    if problems:
        raise ValueError("; ".join(problems))
    records += seen
    return sorted(set(ids)), records


def _as_object_state(info: Any) -> SimpleNamespace:
    """A :class:`tms_sim.world.ObjectInfo` in the shape of tms_msg_sim/ObjectState (what the
    cabinet reads on /tms_sim/objects)."""
    (px, py, pz), (qx, qy, qz, qw) = info.position, info.orientation
    return SimpleNamespace(
        id=info.id, furniture_id=info.furniture_id, held_by=info.held_by,
        pose=SimpleNamespace(position=SimpleNamespace(x=px, y=py, z=pz),
                             orientation=SimpleNamespace(x=qx, y=qy, z=qz, w=qw)))
