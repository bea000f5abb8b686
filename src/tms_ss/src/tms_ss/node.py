"""Thin rospy adapters: tms_ss_vicon (sensors 3001, 3003) and tms_ss_ic (sensor 3002).

Both write batches of records on ``tms_db_data`` (tms_msg_db/TmsdbStamped) on the schedule of
:class:`tms_ss.vicon.Batcher`, timed by the (sim) stamps of the messages they receive.

tms_ss_vicon parameters: ~subjects (map subject: id, default smartpal5_1 2002, kxp 2006,
wagon 6019, person_1 1001), ~topic_format ("/vicon/{subject}/{subject}"), ~odom_subjects (map
robot: id for /<robot>/odom, default smartpal5_1 2002, kxp 2006; {} = none), ~world_frame
("world": odometry is placed in the room through the static tf world -> <robot>/odom),
~db_rate 10 (Hz sim), ~max_age 1.0 (s), ~min_move 0.001 (m), ~min_turn 0.001 (rad).
tms_ss_ic parameters: ~topic ("/tms_sim/objects"), ~db_rate, ~max_age, ~min_move, ~min_turn.
It writes every object of the feed: present on its furniture, or absent (state 0, place 0) once
it has left every furniture (tms_ss.ic).
"""
from __future__ import annotations

import math
import sys
import threading
from typing import Any

import rospy
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from tf2_msgs.msg import TFMessage

from tms_msg_db.msg import Tmsdb, TmsdbStamped
from tms_msg_sim.msg import ObjectStates
from tms_ss.ic import Cabinet
from tms_ss.vicon import (
    DEFAULT_ODOM_SUBJECTS,
    DEFAULT_SUBJECTS,
    SENSOR_ODOM,
    SENSOR_VICON,
    Batcher,
    ConfigError,
    compose_planar,
    parse_subjects,
    pose_record,
    quaternion_to_rpy,
)


def _num(name: str, default: float, minimum: float = 0.0, strict: bool = True) -> float:
    value = rospy.get_param("~" + name, default)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
            or value < minimum or (strict and value == minimum):
        bound = f"> {minimum:g}" if strict else f">= {minimum:g}"
        raise ConfigError(f"parameter ~{name} = {value!r} must be a number {bound}")
    return float(value)


def _batcher() -> Batcher:
    return Batcher(period=1.0 / _num("db_rate", 10.0), max_age=_num("max_age", 1.0),
                   min_move=_num("min_move", 0.001, strict=False),
                   min_turn=_num("min_turn", 0.001, strict=False))


def _stamp(header) -> float:
    t = header.stamp.to_sec()
    return t if t > 0 else rospy.get_time()


class DbWriter:
    """A Batcher shared by subscriber threads (rospy runs each subscription in its own)."""

    def __init__(self, batcher: Batcher) -> None:
        self.batcher = batcher
        self.lock = threading.Lock()
        self.pub = rospy.Publisher("tms_db_data", TmsdbStamped, queue_size=100)
        self.written = 0

    def offer(self, items: list[tuple[Any, dict[str, Any]]], t: float) -> None:
        """Keep each (key, record) as the newest of its key; write a batch if one is due."""
        with self.lock:
            for key, record in items:
                if not self.batcher.offer(key, record):
                    rospy.logwarn_throttle(5.0, "tms_ss: non-finite pose of %s ignored", key)
            if not self.batcher.due(t):
                return
            records = self.batcher.flush(t)
            if records:
                msg = TmsdbStamped(tmsdb=[Tmsdb(**r) for r in records])
                msg.header.stamp = rospy.Time.from_sec(t)
                self.pub.publish(msg)
                self.written += len(records)


def _fatal(node: str, exc: Exception) -> None:
    rospy.logfatal("%s: %s", node, exc)
    sys.exit(2)


def run_vicon() -> None:
    """Node tms_ss_vicon."""
    rospy.init_node("tms_ss_vicon")
    try:
        subjects = parse_subjects(rospy.get_param("~subjects", DEFAULT_SUBJECTS))
        odom_param = rospy.get_param("~odom_subjects", DEFAULT_ODOM_SUBJECTS)
        odom_subjects = {} if odom_param in ({}, "", None) else parse_subjects(
            odom_param, "~odom_subjects")
        fmt = str(rospy.get_param("~topic_format", "/vicon/{subject}/{subject}"))
        if "{subject}" not in fmt:
            raise ConfigError(f"parameter ~topic_format = {fmt!r} must contain {{subject}}")
        world = str(rospy.get_param("~world_frame", "world")).strip("/")
        writer = DbWriter(_batcher())
    except ConfigError as exc:
        _fatal("tms_ss_vicon", exc)

    def on_vicon(msg: TransformStamped, subject: str) -> None:
        tr, q = msg.transform.translation, msg.transform.rotation
        try:
            rr, rp, ry = quaternion_to_rpy(q.x, q.y, q.z, q.w)
        except ValueError:
            rospy.logwarn_throttle(5.0, "tms_ss_vicon: %s: invalid orientation", subject)
            return
        ident = subjects[subject]
        writer.offer([((ident, SENSOR_VICON),
                       pose_record(ident, SENSOR_VICON, tr.x, tr.y, tr.z, rr, rp, ry))],
                     _stamp(msg.header))

    origins: dict[str, tuple[float, float, float, float]] = {}  # robot -> x, y, yaw, z

    def on_static(msg: TFMessage) -> None:
        for tf in msg.transforms:
            parent, child = tf.header.frame_id.strip("/"), tf.child_frame_id.strip("/")
            for robot in odom_subjects:
                if parent == world and child == f"{robot}/odom":
                    t, q = tf.transform.translation, tf.transform.rotation
                    try:
                        yaw = quaternion_to_rpy(q.x, q.y, q.z, q.w)[2]
                    except ValueError:
                        continue
                    if robot not in origins:
                        rospy.loginfo("tms_ss_vicon: %s odometry placed by %s -> %s", robot,
                                      world, child)
                    origins[robot] = (t.x, t.y, yaw, t.z)

    def on_odom(msg: Odometry, robot: str) -> None:
        origin = origins.get(robot)
        if origin is None:
            rospy.logwarn_throttle(10.0, "tms_ss_vicon: no static tf %s -> %s/odom yet; "
                                   "odometry of %s not written", world, robot, robot)
            return
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        try:
            rr, rp, yaw = quaternion_to_rpy(q.x, q.y, q.z, q.w)
        except ValueError:
            return
        x, y, ry = compose_planar(origin[:3], (p.x, p.y, yaw))
        ident = odom_subjects[robot]
        writer.offer([((ident, SENSOR_ODOM),
                       pose_record(ident, SENSOR_ODOM, x, y, origin[3] + p.z, rr, rp, ry))],
                     _stamp(msg.header))

    for subject in subjects:
        rospy.Subscriber(fmt.format(subject=subject), TransformStamped, on_vicon,
                         callback_args=subject, queue_size=1, tcp_nodelay=True)
    if odom_subjects:
        rospy.Subscriber("/tf_static", TFMessage, on_static, queue_size=10)
        for robot in odom_subjects:
            rospy.Subscriber(f"/{robot}/odom", Odometry, on_odom, callback_args=robot,
                             queue_size=1, tcp_nodelay=True)
    rospy.loginfo("tms_ss_vicon: %s -> sensor 3001; odometry of %s -> sensor 3003",
                  ", ".join(f"{s}={i}" for s, i in subjects.items()),
                  ", ".join(odom_subjects) or "none")
    rospy.spin()


def run_ic() -> None:
    """Node tms_ss_ic."""
    rospy.init_node("tms_ss_ic")
    try:
        topic = str(rospy.get_param("~topic", "/tms_sim/objects"))
        writer = DbWriter(_batcher())
    except ConfigError as exc:
        _fatal("tms_ss_ic", exc)
    reported: set[str] = set()
    cabinet = Cabinet()

    def on_objects(msg: ObjectStates) -> None:
        records, problems = cabinet.records(msg.objects)
        for p in problems:
            if p not in reported:  # once each: the same object comes 10 times a second
                reported.add(p)
                rospy.logwarn("tms_ss_ic: %s; not written", p)
        writer.offer([(r["id"], r) for r in records], _stamp(msg.header))

    # 10 Hz of small messages: keep every one (a replayed bag, played faster, must give the
    # same writes; with a queue of 1 the object's last pose on furniture depended on timing)
    rospy.Subscriber(topic, ObjectStates, on_objects, queue_size=100)
    rospy.loginfo("tms_ss_ic: objects from %s -> sensor 3002 (on furniture: present there; "
                  "elsewhere: absent)", topic)
    rospy.spin()
