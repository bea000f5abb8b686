#!/usr/bin/env python3
"""A small stand-in for the simulator bridge (tms_sim_bridge) with the same topics and service.

Kinematic only (tests/doubles/kinematics.py): each robot's base follows ``/R/cmd_vel`` (SmartPal
holonomic, KXP differential; zero after 0.5 s sim without a message), joints move toward the
targets of ``/tms_sim/set_joint_targets``. Publishes ``/clock``, ``/R/odom`` (frame R/odom: the
start pose is its origin, as in the bridge), ``/R/joint_states``, latched ``/tf_static`` world ->
R/odom, ``/vicon/<s>/<s>`` (TransformStamped) for smartpal5_1, kxp, wagon, person_1 and
``/tms_sim/objects``. (A frozen simulator is made by SIGSTOPping the process.)

Run as its own node process::

    python tests/doubles/sim_double.py [--rtf 4] [--block x0,y0,x1,y1 ...]
        [--reach joint=lo,hi ...] [--vicon-rate 20]

``--block`` makes an axis-aligned box of the world that no robot centre may enter (the base
stops, as in the bridge); ``--reach`` confines a joint (a gripper closing on an object).
"""
from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from kinematics import Joints, KinematicBase  # noqa: E402

SMARTPAL_JOINTS = ([f"r_arm_j{i}" for i in range(1, 8)] + [f"l_arm_j{i}" for i in range(1, 8)]
                   + ["r_gripper_joint", "l_gripper_joint", "waist_yaw", "waist_pitch"])
KXP_JOINTS = [f"katana_j{i}" for i in range(1, 6)] + ["katana_gripper_joint"]
START = {"smartpal5_1": (5.50, 1.50, math.pi), "kxp": (4.70, 0.80, 0.0)}
STATIC_SUBJECTS = {"wagon": (2.0, 2.0, 0.0, 0.0), "person_1": (6.5, 1.0, 1.60, math.pi)}
# id, name, world x, y, z, furniture id, position on it, held by
OBJECTS = [
    (7001, "chipstar_red", 4.15, 1.95, 0.9175, 6010, (0.0, 0.0, 0.80), ""),
    (7003, "chipstar_green", 6.80, 3.00, 0.5175, 6003, (0.0, 0.0, 0.40), ""),
    (7002, "chipstar_orange", 5.30, 1.50, 0.9, 0, (0.0, 0.0, 0.0), "smartpal5_1"),
]


def quat(yaw: float):
    from geometry_msgs.msg import Quaternion

    return Quaternion(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


class SimDouble:
    def __init__(self, args) -> None:
        import rospy
        from geometry_msgs.msg import TransformStamped, Twist
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from tf2_msgs.msg import TFMessage

        from tms_msg_sim.msg import ObjectStates
        from tms_msg_sim.srv import SetJointTargets

        self.rospy = rospy
        self.args = args
        self.dt = 0.01
        self.t = 0.0
        self.lock = threading.Lock()
        blocks = [tuple(float(v) for v in b.split(",")) for b in args.block]

        def blocked(x: float, y: float) -> bool:
            return any(x0 <= x <= x1 and y0 <= y <= y1 for x0, y0, x1, y1 in blocks)

        self.bases = {r: KinematicBase(*START[r], holonomic=(r == "smartpal5_1"), blocked=blocked)
                      for r in START}
        self.joints = {"smartpal5_1": Joints(dict.fromkeys(SMARTPAL_JOINTS, 0.0)),
                       "kxp": Joints(dict.fromkeys(KXP_JOINTS, 0.0))}
        for spec in args.reach:
            name, rng = spec.split("=")
            lo, hi = (float(v) for v in rng.split(","))
            for j in self.joints.values():
                if name in j.q:
                    j.reach[name] = (lo, hi)
        self.last_cmd = dict.fromkeys(START, -1.0)

        self.clock_pub = rospy.Publisher("/clock", Clock, queue_size=10)
        self.odom_pub = {r: rospy.Publisher(f"/{r}/odom", Odometry, queue_size=10) for r in START}
        self.js_pub = {r: rospy.Publisher(f"/{r}/joint_states", JointState, queue_size=10)
                       for r in START}
        subjects = list(START) + list(STATIC_SUBJECTS)
        self.vicon_pub = {s: rospy.Publisher(f"/vicon/{s}/{s}", TransformStamped, queue_size=10)
                          for s in subjects}
        self.obj_pub = rospy.Publisher("/tms_sim/objects", ObjectStates, queue_size=10)
        static = rospy.Publisher("/tf_static", TFMessage, queue_size=1, latch=True)
        static.publish(TFMessage(transforms=[self._tf("world", f"{r}/odom", *START[r], 0.0)
                                             for r in START]))
        for r in START:
            rospy.Subscriber(f"/{r}/cmd_vel", Twist, self._on_cmd, callback_args=r)
        rospy.Service("/tms_sim/set_joint_targets", SetJointTargets, self._on_targets)
        self.msgs = (TransformStamped, Odometry, JointState, Clock, ObjectStates)

    def _tf(self, parent, child, x, y, yaw, z):
        from geometry_msgs.msg import TransformStamped

        tf = TransformStamped()
        tf.header.frame_id, tf.child_frame_id = parent, child
        tf.header.stamp = self.rospy.Time.from_sec(self.t)
        tf.transform.translation.x, tf.transform.translation.y = x, y
        tf.transform.translation.z = z
        tf.transform.rotation = quat(yaw)
        return tf

    def _on_cmd(self, msg, robot) -> None:
        with self.lock:
            self.bases[robot].set_cmd(msg.linear.x, msg.linear.y, msg.angular.z)
            self.last_cmd[robot] = self.t

    def _on_targets(self, req):
        from tms_msg_sim.srv import SetJointTargetsResponse

        joints = self.joints.get(req.robot)
        if joints is None:
            return SetJointTargetsResponse(ok=False, message=f"unknown robot {req.robot!r}")
        if not math.isfinite(req.max_velocity) or req.max_velocity < 0:
            return SetJointTargetsResponse(ok=False, message="bad max_velocity")
        err = joints.set_targets(list(req.names), list(req.positions), req.max_velocity)
        return SetJointTargetsResponse(ok=not err, message=err)

    def odom_pose(self, robot):
        b, (sx, sy, sth) = self.bases[robot], START[robot]
        c, s = math.cos(sth), math.sin(sth)
        dx, dy = b.x - sx, b.y - sy
        th = math.atan2(math.sin(b.th - sth), math.cos(b.th - sth))
        return c * dx + s * dy, -s * dx + c * dy, th

    def publish(self, step: int) -> None:
        rospy = self.rospy
        TransformStamped, Odometry, JointState, Clock, ObjectStates = self.msgs
        now = rospy.Time.from_sec(self.t)
        self.clock_pub.publish(Clock(clock=now))
        if step % 2 == 0:  # 50 Hz odometry and joint states
            for r in START:
                x, y, th = self.odom_pose(r)
                od = Odometry()
                od.header.stamp, od.header.frame_id = now, f"{r}/odom"
                od.child_frame_id = f"{r}/base_link"
                od.pose.pose.position.x, od.pose.pose.position.y = x, y
                od.pose.pose.orientation = quat(th)
                self.odom_pub[r].publish(od)
                js = JointState()
                js.header.stamp = now
                q = dict(self.joints[r].q)
                js.name, js.position = list(q), list(q.values())
                self.js_pub[r].publish(js)
        vicon_every = max(1, round(1.0 / (self.args.vicon_rate * self.dt)))
        if step % vicon_every == 0:
            for r, b in self.bases.items():
                tf = self._tf("world", f"vicon/{r}", b.x, b.y, b.th, 0.0)
                self.vicon_pub[r].publish(tf)
            for s, (x, y, z, yaw) in STATIC_SUBJECTS.items():
                self.vicon_pub[s].publish(self._tf("world", f"vicon/{s}", x, y, yaw, z))
        if step % 10 == 0:  # 10 Hz objects
            from tms_msg_sim.msg import ObjectState

            msg = ObjectStates()
            msg.header.stamp = now
            for oid, name, x, y, z, fid, rel, held in OBJECTS:
                o = ObjectState(id=oid, name=name, furniture_id=fid, held_by=held)
                o.pose.position.x, o.pose.position.y, o.pose.position.z = x, y, z
                o.pose.orientation.w = 1.0
                o.on_furniture.x, o.on_furniture.y, o.on_furniture.z = rel
                msg.objects.append(o)
            self.obj_pub.publish(msg)

    def run(self) -> None:
        rospy = self.rospy
        step = 0
        wall_dt = self.dt / self.args.rtf
        next_wall = time.monotonic()
        while not rospy.is_shutdown():
            with self.lock:
                self.t += self.dt
                step += 1
                for r, b in self.bases.items():
                    if self.t - self.last_cmd[r] > 0.5:  # cmd_vel watchdog
                        b.set_cmd(0.0, 0.0, 0.0)
                    b.step(self.dt)
                for j in self.joints.values():
                    j.step(self.dt)
            self.publish(step)
            next_wall += wall_dt
            delay = next_wall - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_wall = time.monotonic()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rtf", type=float, default=4.0, help="sim seconds per wall second")
    ap.add_argument("--vicon-rate", type=float, default=20.0, help="Hz sim")
    ap.add_argument("--block", action="append", default=[], help="x0,y0,x1,y1 (world)")
    ap.add_argument("--reach", action="append", default=[], help="joint=lo,hi")
    args, _ = ap.parse_known_args()
    import rospy

    rospy.init_node("sim_double")
    SimDouble(args).run()


if __name__ == "__main__":
    main()
