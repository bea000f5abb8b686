"""rospy adapter of the simulator: owns a SimWorld, steps it on a sim-time schedule and publishes.

One thread (the caller of ``SimBridge.run``) owns the PyBullet world. Subscribers only store the
latest twist; services hand a job to that thread and wait for it (bounded), so every PyBullet call
happens between steps, in order. Publishing reuses message objects and skips topics nobody
subscribes to; all transforms due at one instant go out in one TFMessage.

Timing: events are physics steps (every 1/rate) and VICON frames (every 1/vicon_rate) in sim time.
In real-time mode the loop sleeps until each event's wall time (anchored once, so it does not
drift), which keeps VICON frames evenly spaced even when the VICON rate does not divide the
physics rate; a VICON frame carries the state of the last step and the frame's own stamp. In fast
mode the same events run back to back.

Restarts: the published time is ``time_offset`` + the world's own time. A respawned bridge starts
at the clock lease the one before it left on the master (see :mod:`tms_sim.restart`), so sim time
continues instead of jumping back to 0; with a ``lease`` the bridge renews that bound as it goes.
"""
from __future__ import annotations

import collections
import json
import math
import threading
import time
import traceback
import warnings
from dataclasses import dataclass

from tms_sim.imaging import encode_png
from tms_sim.restart import ClockLease
from tms_sim.world import SimError, SimWorld, yaw_quat

JOB_TIMEOUT = 10.0  # wall s a service waits for the simulation thread
LAG_RESET = 0.25  # real-time mode: re-anchor the schedule when this far behind (wall s)


@dataclass
class BridgeConfig:
    """The node's parameters (see scripts/tms_sim_bridge)."""

    realtime: bool = True
    vicon_rate: float = 100.0
    odom_rate: float = 50.0
    joint_state_rate: float = 50.0
    objects_rate: float = 10.0
    status_rate: float = 2.0  # wall Hz
    clock_every: int = 0  # steps between /clock messages; 0 = every step in real time, in fast
    # mode at most clock_wall_rate per wall second, plus one with each odom / joint-state tick
    clock_wall_rate: float = 500.0  # each /clock goes to every node on sim time: keep it cheap
    sync_publish: bool = True  # write to subscriber sockets in the simulation thread (no
    # per-connection queue thread)
    link_tf_idle_rate: float = 1.0  # sim Hz of a robot's link tfs while none of its joints move
    max_rtf: float = 0.0  # fast mode: at most this many sim seconds per wall second (0 = no cap)

    def check(self) -> None:
        """Raise ValueError naming a bad parameter."""
        for name in ("vicon_rate", "odom_rate", "joint_state_rate", "objects_rate",
                     "status_rate", "link_tf_idle_rate", "clock_wall_rate", "max_rtf"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                    or v < 0 or v > 10000:
                raise ValueError(f"~{name} must be a number in 0..10000 (0 = off), got {v!r}")
        if isinstance(self.clock_every, bool) or not isinstance(self.clock_every, int) or \
                self.clock_every < 0:
            raise ValueError(f"~clock_every must be an integer >= 0, got {self.clock_every!r}")


class _Job:
    __slots__ = ("fn", "result", "error", "done")

    def __init__(self, fn) -> None:
        self.fn = fn
        self.result = None
        self.error: str | None = None
        self.done = threading.Event()


class _Periodic:
    """Due times k / rate on the sim-time grid."""

    def __init__(self, rate: float, start: float) -> None:
        self.period = 1.0 / rate if rate > 0 else math.inf
        self.k = math.ceil(start / self.period - 1e-9) if rate > 0 else 0

    def due(self, t: float) -> bool:
        if t + 1e-9 < self.k * self.period:
            return False
        self.k = max(self.k + 1, math.floor(t / self.period + 1e-9) + 1)
        return True


class SimBridge:
    """Publishes a SimWorld on ROS topics and serves its services (see the module docstring)."""

    def __init__(self, rospy, world: SimWorld, cfg: BridgeConfig,
                 drive_rostime: bool = False, time_offset: float = 0.0,
                 lease: ClockLease | None = None) -> None:
        """``time_offset``: sim time of the world's time 0 (a respawned bridge continues the
        clock); ``lease``: the clock's bound on the master, renewed while running."""
        from geometry_msgs.msg import TransformStamped
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from tf2_msgs.msg import TFMessage

        from tms_msg_sim.msg import ObjectState, ObjectStates, SimStatus
        from tms_msg_sim.srv import Attach, Detach, Render, SetJointTargets

        cfg.check()
        self.rospy, self.world, self.cfg = rospy, world, cfg
        self.time_offset = float(time_offset)
        self.lease = lease
        self._jobs: collections.deque[_Job] = collections.deque()
        self._TS, self._TF, self._ObjectState = TransformStamped, TFMessage, ObjectState
        # rospy's queued publishers hand every message to a thread per subscriber and yield
        # the GIL (time.sleep(0)) on each write: thousands of thread switches per second in fast
        # mode, and a third more CPU in real time. Synchronous publishers write in this thread
        # (rospy subscribers drain their sockets whatever their callbacks do); only a subscriber
        # process that stops reading altogether would, once the socket buffer is full, hold the
        # simulation up instead of losing messages.
        q = None if cfg.sync_publish else 100

        def P(topic, cls):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # rospy warns about queue_size=None
                return rospy.Publisher(topic, cls, queue_size=q)

        self.pub_clock = P("/clock", Clock)
        self.pub_tf = P("/tf", TFMessage)
        self.pub_tf_static = rospy.Publisher("/tf_static", TFMessage, queue_size=1, latch=True)
        self.pub_objects = P("/tms_sim/objects", ObjectStates)
        self.pub_status = P("/tms_sim/status", SimStatus)
        self._clock = Clock()
        self._objects_msg = ObjectStates()
        self._objects_msg.header.frame_id = "world"
        self._status = SimStatus()
        self._status.header.frame_id = "world"
        self._robots = []
        for name in world.robot_names:
            odom = Odometry()
            odom.header.frame_id = f"{name}/odom"
            odom.child_frame_id = f"{name}/base_link"
            js = JointState()
            js.name = world.joint_names(name)
            odom_tf = self._transform(f"{name}/odom", f"{name}/base_link")
            link_tfs = [self._transform(f"{name}/base_link", f"{name}/{ln}")
                        for ln in world.link_names(name)]
            self._robots.append(_RobotPubs(
                name, P(f"/{name}/odom", Odometry),
                P(f"/{name}/joint_states", JointState), odom, js, odom_tf,
                link_tfs))
            rospy.Subscriber(f"/{name}/cmd_vel", _twist_class(), self._on_cmd_vel,
                             callback_args=name, queue_size=1)
        self._vicon = []
        for s in world.vicon_subjects:
            msg = self._transform("world", f"vicon/{s}")
            self._vicon.append(_ViconPub(s, P(f"/vicon/{s}/{s}", TransformStamped),
                                         msg))
        self.vicon_counts = {s: 0 for s in world.vicon_subjects}
        static = []
        for name in world.robot_names:
            x, y, yaw = world.start_pose(name)
            t = self._transform("world", f"{name}/odom")
            self._set_tf(t, (x, y, 0.0), yaw_quat(yaw))
            static.append(t)
        self.pub_tf_static.publish(TFMessage(transforms=static))
        # the room this run happens in, for a recorded bag's readers (latched, once)
        from std_msgs.msg import String

        from tms_sim.describe import describe

        self.pub_world = rospy.Publisher("/tms_sim/world", String, queue_size=1, latch=True)
        self.pub_world.publish(String(data=json.dumps(describe(world))))
        S = rospy.Service
        self._services = [
            S("/tms_sim/set_joint_targets", SetJointTargets, self._srv_joints),
            S("/tms_sim/attach", Attach, self._srv_attach),
            S("/tms_sim/detach", Detach, self._srv_detach),
            S("/tms_sim/render", Render, self._srv_render),
        ]
        self._srv_types = (SetJointTargets, Attach, Detach, Render)
        # one TFMessage per odometry / joint-state tick, the VICON transforms included
        self._tf_at_steps = cfg.odom_rate > 0 or cfg.joint_state_rate > 0
        self._vicon_tf: dict[int, object] = {}
        self._link_idle_period = 1.0 / cfg.link_tf_idle_rate if cfg.link_tf_idle_rate > 0 \
            else math.inf
        self.steps_run = 0
        self.lag_resets = 0
        # under use_sim_time the node does not hear its own /clock: keep rospy's time itself
        self._drive_rostime = drive_rostime

    # ------------------------------------------------------------------ messages

    def _transform(self, parent: str, child: str):
        t = self._TS()
        t.header.frame_id = parent
        t.child_frame_id = child
        t.transform.rotation.w = 1.0
        return t

    @staticmethod
    def _set_tf(t, pos, q) -> None:
        tr, rot = t.transform.translation, t.transform.rotation
        tr.x, tr.y, tr.z = pos[0], pos[1], pos[2]
        rot.x, rot.y, rot.z, rot.w = q[0], q[1], q[2], q[3]

    def _stamp(self, t: float):
        """ROS time of the world's time ``t`` (the offset of a respawned bridge added)."""
        t += self.time_offset
        secs = int(t)
        nsecs = int(round((t - secs) * 1e9))
        if nsecs >= 1_000_000_000:
            secs, nsecs = secs + 1, nsecs - 1_000_000_000
        return self.rospy.Time(secs, nsecs)

    # ------------------------------------------------------------------ callbacks (ROS threads)

    def _on_cmd_vel(self, msg, robot: str) -> None:
        try:
            # only stores the twist (no PyBullet call): safe from this thread
            self.world.set_cmd_vel(robot, msg.linear.x, msg.linear.y, msg.angular.z)
        except SimError as exc:
            self.rospy.logwarn_throttle(5.0, f"tms_sim: ignored cmd_vel: {exc}")

    def _call(self, fn):
        """Run fn(world) in the simulation thread; (result, error message or None)."""
        job = _Job(fn)
        self._jobs.append(job)
        if not job.done.wait(JOB_TIMEOUT):
            return None, f"the simulator did not answer within {JOB_TIMEOUT:.0f} s"
        return job.result, job.error

    def _run_jobs(self) -> None:
        while self._jobs:
            job = self._jobs.popleft()
            try:
                job.result = job.fn(self.world)
            except SimError as exc:
                job.error = str(exc)
            except Exception as exc:  # never let a caller's request kill the simulation
                self.rospy.logerr(f"tms_sim: internal error: {traceback.format_exc()}")
                job.error = f"internal error: {type(exc).__name__}: {exc}"
            job.done.set()

    def _srv_joints(self, req):
        names, positions = list(req.names), list(req.positions)
        _, err = self._call(lambda w: w.set_joint_targets(req.robot, names, positions,
                                                          req.max_velocity))
        resp = self._srv_types[0]._response_class()
        done = "moving" if positions else "holding"
        resp.ok, resp.message = err is None, err or f"{done} {len(names)} joint(s) of {req.robot}"
        return resp

    def _srv_attach(self, req):
        d, err = self._call(lambda w: w.attach(req.robot, req.link, req.object,
                                               req.max_distance))
        resp = self._srv_types[1]._response_class()
        resp.ok = err is None
        resp.message = err or f"{req.object} held by {req.robot}/{req.link} ({d:.3f} m away)"
        return resp

    def _srv_detach(self, req):
        who, err = self._call(lambda w: w.detach(req.object, req.to_body))
        resp = self._srv_types[2]._response_class()
        resp.ok = err is None
        resp.message = err or (f"{req.object} handed to {who}" if who else
                               f"{req.object} released")
        return resp

    def _srv_render(self, req):
        resp = self._srv_types[3]._response_class()
        img, err = self._call(lambda w: w.render(req.camera, req.width, req.height))
        if err is not None:
            resp.ok, resp.message = False, err
            return resp
        h, w = img.shape[:2]
        stamp = self._stamp(self.world.time)
        resp.image.header.stamp = resp.compressed.header.stamp = stamp
        resp.image.header.frame_id = resp.compressed.header.frame_id = req.camera or "overview"
        resp.image.height, resp.image.width, resp.image.encoding = h, w, "rgb8"
        resp.image.step = 3 * w
        resp.image.data = img.tobytes()
        resp.compressed.format = "png"
        resp.compressed.data = encode_png(img)
        resp.ok, resp.message = True, f"{w}x{h} from camera {req.camera or 'overview'}"
        return resp

    # ------------------------------------------------------------------ publishing

    def _publish_vicon(self, t: float) -> None:
        stamp = self._stamp(t)
        sent = []
        w = self.world
        for v in self._vicon:
            m = w.vicon_pose(v.subject)
            if m is None:
                continue  # dropped frame
            v.msg.header.stamp = stamp
            self._set_tf(v.msg, m[0], m[1])
            v.pub.publish(v.msg)
            self.vicon_counts[v.subject] += 1
            sent.append(v.msg)
        if sent and self.pub_tf.get_num_connections():
            if self._tf_at_steps:  # goes out with the next odometry / joint-state tick
                self._vicon_tf.update((id(m), m) for m in sent)
            else:
                self.pub_tf.publish(self._TF(transforms=sent))

    def _publish_step(self, odom_due: bool, js_due: bool, t: float) -> None:
        w = self.world
        stamp = self._stamp(t)
        tfs = []
        want_tf = self.pub_tf.get_num_connections() > 0
        for rp in self._robots:
            if odom_due:
                o = w.odometry(rp.name)
                q = yaw_quat(o.yaw)
                if rp.pub_odom.get_num_connections():
                    m = rp.odom
                    m.header.stamp = stamp
                    p, r = m.pose.pose.position, m.pose.pose.orientation
                    p.x, p.y = o.x, o.y
                    r.z, r.w = q[2], q[3]
                    m.twist.twist.linear.x, m.twist.twist.linear.y = o.vx, o.vy
                    m.twist.twist.angular.z = o.wz
                    rp.pub_odom.publish(m)
                if want_tf:
                    rp.odom_tf.header.stamp = stamp
                    self._set_tf(rp.odom_tf, (o.x, o.y, 0.0), q)
                    tfs.append(rp.odom_tf)
            if js_due:
                if rp.pub_js.get_num_connections():
                    _, pos, vel, eff = w.joint_state(rp.name)
                    js = rp.js
                    js.header.stamp = stamp
                    js.position, js.velocity, js.effort = pos, vel, eff
                    rp.pub_js.publish(js)
                # link frames relative to base_link change only when joints move
                if want_tf and (w.joints_moving(rp.name) or rp.link_tf_moved
                                or t >= rp.link_tf_next):
                    rp.link_tf_moved = w.joints_moving(rp.name)  # once more after a motion
                    rp.link_tf_next = t + self._link_idle_period
                    pos, quat = w.link_transforms(rp.name)
                    for k, lt in enumerate(rp.link_tfs):
                        lt.header.stamp = stamp
                        self._set_tf(lt, pos[k].tolist(), quat[k].tolist())
                    tfs.extend(rp.link_tfs)
        if want_tf and self._vicon_tf:
            tfs.extend(self._vicon_tf.values())  # the latest VICON frame of each subject
            self._vicon_tf.clear()
        if tfs:
            self.pub_tf.publish(self._TF(transforms=tfs))

    def _publish_objects(self, t: float) -> None:
        if not self.pub_objects.get_num_connections():
            return
        msg = self._objects_msg
        msg.header.stamp = self._stamp(t)
        out = []
        for o in self.world.objects():
            s = self._ObjectState()
            s.id, s.name, s.furniture_id, s.held_by = o.id, o.name, o.furniture_id, o.held_by
            p, r = s.pose.position, s.pose.orientation
            p.x, p.y, p.z = o.position
            r.x, r.y, r.z, r.w = o.orientation
            s.on_furniture.x, s.on_furniture.y, s.on_furniture.z = o.on_furniture
            out.append(s)
        msg.objects = out
        self.pub_objects.publish(msg)

    def _publish_status(self, sim_dt: float, wall_dt: float, wall: float) -> None:
        w, m = self.world, self._status
        m.header.stamp = self._stamp(w.time)
        m.sim_time, m.wall_time = w.time + self.time_offset, wall
        m.real_time_factor = sim_dt / wall_dt if wall_dt > 0 else 0.0
        m.steps = w.steps
        m.contacts = [f"{a}|{b}" for a, b in sorted(w.contacts)]
        m.contact_events = w.contact_events
        m.vicon_subjects = list(self.vicon_counts)
        m.vicon_published = list(self.vicon_counts.values())
        self.pub_status.publish(m)

    # ------------------------------------------------------------------ the loop

    def hold(self, param: str, timeout: float) -> bool:
        """Wait (bounded) before the simulation runs while the ROS parameter ``param`` is true:
        the bringup sets it until its recorder is connected to every publisher and recording, so
        that a bag holds every message from the first. Services are served meanwhile.

        The clock is published during the hold, at the first step's time (a recorder on sim time
        opens its bag only once the clock is valid, i.e. non-zero). True if released in time.
        """
        rospy, w = self.rospy, self.world
        if w.time <= 0.0:
            w.step()  # nothing moves in one step; it makes the clock valid
            self.steps_run += 1
        self._keep_lease(w.time)
        self._clock.clock = self._stamp(w.time)
        deadline = time.monotonic() + timeout
        next_clock = 0.0
        while not rospy.is_shutdown():
            now = time.monotonic()
            if now >= next_clock:  # /clock is not latched: repeat it for late subscribers
                self.pub_clock.publish(self._clock)
                if self._drive_rostime:
                    rospy.rostime._set_rostime(self._clock.clock)
                next_clock = now + 0.1
            try:
                if not rospy.get_param(param, False):
                    return True
            except (OSError, rospy.ROSException):
                pass
            if now > deadline:
                return False
            self._run_jobs()
            time.sleep(0.01)
        return True

    def _keep_lease(self, t: float) -> float:
        """Renew the clock lease (if any) to cover the world's time ``t``; the world time at
        which to call again (infinite without a lease)."""
        lease = self.lease
        if lease is None:
            return math.inf
        err = lease.keep(t + self.time_offset)
        if err is not None:
            self.rospy.logwarn_throttle(
                10.0, f"tms_sim: cannot store the clock lease on the master ({err}); a "
                      "respawned bridge may start its clock earlier than this one ended")
            return t + 0.25 * lease.lease  # try again a little later
        return lease.bound - 0.5 * lease.lease - self.time_offset

    def run(self, max_sim_time: float = math.inf) -> None:
        """Step and publish until rospy shuts down (or sim time reaches max_sim_time)."""
        rospy, w, cfg = self.rospy, self.world, self.cfg
        dt = w.dt
        vicon = _Periodic(cfg.vicon_rate, w.time)
        odom = _Periodic(cfg.odom_rate, w.time)
        js = _Periodic(cfg.joint_state_rate, w.time)
        objs = _Periodic(cfg.objects_rate, w.time)
        status_period = 1.0 / cfg.status_rate if cfg.status_rate > 0 else math.inf
        clock_every = cfg.clock_every or (1 if cfg.realtime else 0)
        clock_gap = 1.0 / cfg.clock_wall_rate if cfg.clock_wall_rate > 0 else 0.0
        wall_start = time.monotonic()
        # sim seconds per wall second to keep to: 1 in real time; in fast mode max_rtf (0 = none)
        speed = 1.0 if cfg.realtime else cfg.max_rtf
        anchor = wall_start - w.time / speed if speed else wall_start  # wall time of sim 0
        last_status = (wall_start, w.time)
        last_clock_wall = 0.0
        steps_since_clock = 0
        sleep, now = time.sleep, time.monotonic
        renew_at = self._keep_lease(w.time + dt)
        self._clock.clock = self._stamp(w.time)
        self.pub_clock.publish(self._clock)
        while not rospy.is_shutdown() and w.time < max_sim_time - 1e-12:
            if self._jobs:
                self._run_jobs()
            t_next = w.time + dt
            t_vicon = vicon.k * vicon.period
            is_vicon = t_vicon < t_next - 1e-9
            t_event = t_vicon if is_vicon else t_next
            if speed:
                wait = anchor + t_event / speed - now()
                if wait > 0:
                    sleep(wait)
                elif not cfg.realtime:  # capped fast mode: behind is fine, bursting is not
                    anchor -= wait
                elif wait < -LAG_RESET:  # e.g. after a render: do not burst to catch up
                    anchor = now() - t_event / speed
                    self.lag_resets += 1
            if is_vicon:
                vicon.due(t_vicon)
                self._publish_vicon(t_vicon)
                continue
            w.step()
            self.steps_run += 1
            t = w.time
            if t >= renew_at:  # before anything stamped t (or the next VICON frame) goes out
                renew_at = self._keep_lease(t + dt)
            o_due, j_due = odom.due(t), js.due(t)
            other = o_due or j_due
            if o_due or j_due:
                self._publish_step(o_due, j_due, t)
            if objs.due(t):
                self._publish_objects(t)
                other = True
            steps_since_clock += 1
            if clock_every:
                send = steps_since_clock >= clock_every
            else:
                wall = now()
                send = other or wall - last_clock_wall >= clock_gap
                if send:
                    last_clock_wall = wall
            if send:
                steps_since_clock = 0
                self._clock.clock = self._stamp(t)
                self.pub_clock.publish(self._clock)
            if self.steps_run % 16 == 0:
                wall = now()
                if wall - last_status[0] >= status_period:
                    self._publish_status(t - last_status[1], wall - last_status[0],
                                         wall - wall_start)
                    last_status = (wall, t)
                    if self._drive_rostime:
                        rospy.rostime._set_rostime(self._stamp(t))
        self._run_jobs()


@dataclass
class _RobotPubs:
    name: str
    pub_odom: object
    pub_js: object
    odom: object
    js: object
    odom_tf: object
    link_tfs: list
    link_tf_moved: bool = True
    link_tf_next: float = 0.0


@dataclass
class _ViconPub:
    subject: str
    pub: object
    msg: object


def _twist_class():
    from geometry_msgs.msg import Twist

    return Twist


def stop_robots(rospy, service: str, robots: list[tuple[int, str]], reason: str,
                timeout: float = 2.0) -> list[str]:
    """Ask robot planning (``service``, tms_msg_rp/rp_stop) to stop each (id, name) robot with
    ``reason``, each call bounded by ``timeout`` wall s; one line per robot saying what happened.
    A respawned bridge does this before its first step: the world the running commands were
    planned in has started over, so they must end (with the reason) rather than continue."""
    from tms_msg_rp.srv import rp_stop

    try:
        rospy.wait_for_service(service, timeout=timeout)
    except rospy.ROSInterruptException:  # (a ROSException too: first)
        return ["shutting down"]
    except rospy.ROSException:
        return [f"{service} is not served: no robot planning to tell"]
    proxy = rospy.ServiceProxy(service, rp_stop)
    lines = []
    for rid, name in robots:
        box: dict[str, object] = {}

        def call(rid: int = rid, box: dict = box) -> None:
            try:
                box["resp"] = proxy(robot_id=rid, reason=reason)
            except Exception as exc:  # the planner died meanwhile: say so, carry on
                box["error"] = f"{type(exc).__name__}: {exc}"

        worker = threading.Thread(target=call, daemon=True, name=f"stop {name}")
        worker.start()
        worker.join(timeout)
        if "resp" in box:
            lines.append(f"{name} ({rid}): {box['resp'].message}")
        else:
            lines.append(f"{name} ({rid}): {box.get('error', f'no answer within {timeout:g} s')}")
    return lines


WORLD_READY_TOPIC = "/tms_sim/world_ready"


def reset_db_state(rospy, world: SimWorld, service: str, source: str, reason: str,
                   stamp, wait: float = 30.0):
    """Put the room as it is now into the DB (``service``: tms_db/reset_state; records of
    :func:`tms_sim.db_state.world_records`), waiting up to ``wait`` wall s for the DB; the
    tms_msg_db/WorldState to announce, or None with the reason (the DB did not answer in time
    or rejected the reset, e.g. a sensor the DB's ID table does not define).

    A respawned bridge calls it too: its room started over as well. ``stamp``: the ROS time the
    world starts at."""
    from tms_db.client import DbError, DbUnavailable, reset_state
    from tms_msg_db.msg import WorldState
    from tms_sim.db_state import world_records

    try:
        ids, records = world_records(world)
    except ValueError as exc:
        return None, f"the room's state is not usable: {exc}"
    deadline = time.monotonic() + wait
    last = ""
    while not rospy.is_shutdown():
        left = deadline - time.monotonic()
        if left <= 0:
            return None, f"{service} did not take the room's state within {wait:g} s ({last})"
        try:
            resp = reset_state(ids, records, source=source, reason=reason, service=service,
                               timeout=max(0.1, min(left, 5.0)))
        except DbUnavailable as exc:  # the DB not up yet (it starts beside the bridge)
            last = str(exc)
            time.sleep(min(0.2, max(0.0, deadline - time.monotonic())))
            continue
        except DbError as exc:
            return None, f"{service} rejected the room's state: {exc}"
        msg = WorldState(source=source, reason=reason, epoch=resp.epoch, entities=len(ids),
                         records=resp.stored)
        msg.header.stamp = stamp
        msg.header.frame_id = "world"
        return msg, resp.message
    return None, "shutting down"
