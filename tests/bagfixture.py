"""Writes realistic synthetic bags of a TMS run for the report tests (tests only).

Uses Debian's ``rosbag`` Python API and the genpy messages of the devel space, so the bags are
what ``rosbag record`` would leave: one connection per topic and publisher (callerid), latched
topics flagged, bag time a little after each message's header stamp.

Time runs in ticks of 10 ms (the VICON period at 100 Hz): every subtask start and end and every
corner of a robot's path falls on a VICON sample, so the path length of the sampled track equals
the length of the drawn polyline exactly, and the expected values can be computed here.
"""
from __future__ import annotations

import io
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

TICK_NS = 10_000_000  # 10 ms
SPEED = 0.25  # m/s; legs are multiples of 2.5 mm so their corners fall on ticks
WALL_BASE = 1_700_000_000.0  # bags without the sim carry wall-clock stamps
RTF = 5.0  # sim seconds per wall second of a bag with the sim (its SimStatus says so too)

# the default room as tms_sim describes it (/tms_sim/world), trimmed to a few pieces
WORLD: dict[str, Any] = {
    "world": "tms_room", "scenario": "smartpal_fetch",
    "description": "synthetic run for the report tests",
    "room": {"id": 5001, "size": [8.0, 4.5]},
    "furniture": [
        {"id": 6001, "name": "big_sofa", "x": 6.8, "y": 4.1, "yaw": 0.0,
         "size": [1.8, 0.8, 0.8], "rgba": [0.3, 0.38, 0.45, 1.0], "static": True},
        {"id": 6003, "name": "small_table", "x": 6.8, "y": 3.0, "yaw": 0.0,
         "size": [0.8, 1.0, 0.45], "rgba": [0.5, 0.32, 0.18, 1.0], "static": True},
        {"id": 6007, "name": "partition2", "x": 4.0, "y": 2.65, "yaw": -math.pi / 2,
         "size": [0.7, 0.04, 1.05], "rgba": [0.7, 0.72, 0.75, 1.0], "static": True},
        {"id": 6009, "name": "bed", "x": 0.5, "y": 1.1, "yaw": math.pi / 2,
         "size": [2.0, 1.0, 0.5], "rgba": [0.9, 0.9, 0.95, 1.0], "static": True},
        {"id": 6010, "name": "shelf", "x": 4.15, "y": 1.95, "yaw": math.pi / 2,
         "size": [0.9, 0.26, 0.7], "rgba": [0.55, 0.33, 0.16, 1.0], "static": True},
        {"id": 6014, "name": "table", "x": 3.5, "y": 2.2, "yaw": 0.0,
         "size": [0.9, 0.7, 0.7], "rgba": [0.85, 0.8, 0.7, 1.0], "static": True},
        {"id": 6019, "name": "wagon", "x": 2.0, "y": 2.0, "yaw": 0.0,
         "size": [0.5, 0.4, 0.7], "rgba": [0.6, 0.62, 0.66, 1.0], "static": False},
    ],
    # kxp starts facing +y (the paper: 0) so that placing odometry in the world exercises
    # both the cosine and the sine of the odometry origin's yaw
    "robots": [{"name": "smartpal5_1", "id": 2002, "start": [5.5, 1.5, math.pi]},
               {"name": "kxp", "id": 2006, "start": [4.7, 0.8, math.pi / 2]}],
    "person": {"name": "person_1", "id": 1001},
    "vicon_subjects": {"smartpal5_1": 2002, "kxp": 2006, "wagon": 6019, "person_1": 1001},
    "objects": [{"id": 7001, "name": "chipstar_red"}],
}
ROBOT_NAMES = {2002: "smartpal5_1", 2006: "kxp"}

ABORT_MESSAGE = "rp_cmd 9006 on robot 2006 failed: <b>bumper</b> & stop"

# kind -> task id, task name, robot id, rpn, subtasks; a subtask is
# (label, subtask id, args, parallel group, ticks it lasts, outcome, message, legs (dx, dy) m)
# subtasks of one parallel group start together after the previous group ends.
RUN_KINDS: dict[str, dict[str, Any]] = {
    "fetch": dict(task_id=8001, task_name="get_object", robot_id=2002,
                  rpn="9001$7001 9002$7001 + 9003$1001 +",
                  subtasks=[("move", 9001, [7001.0], 0, 350, "succeeded", "", [(-0.6, 0.0),
                                                                                (0.0, 0.15)]),
                            ("grasp", 9002, [7001.0], 1, 200, "succeeded", "", []),
                            ("give", 9003, [1001.0], 2, 600, "succeeded", "",
                             [(0.8, 0.0), (0.0, -0.6)])]),
    "patrol_abort": dict(task_id=8002, task_name="patrol", robot_id=2006,
                         rpn="9001$2006 9006$7001 9007$7001 | +",
                         subtasks=[("move", 9001, [2006.0], 0, 650, "succeeded", "",
                                    [(0.46, 0.0), (0.0, 1.08)]),
                                   ("random_move", 9006, [7001.0], 1, 290, "aborted",
                                    ABORT_MESSAGE, [(0.0, -0.5)]),
                                   ("sensing", 9007, [7001.0], 1, 295, "preempted",
                                    "preempted: random_move aborted", [])]),
    # a run still going when the recording stopped: its move started and never ended
    "unfinished": dict(task_id=8005, task_name="simple_task", robot_id=2002, rpn="9001$7001 +",
                       subtasks=[("move", 9001, [7001.0], 0, None, "unfinished", "",
                                  [(0.3, 0.0)])]),
}


@dataclass
class ExpectedSubtask:
    label: str
    subtask_id: int
    start: float
    end: float
    outcome: str
    message: str
    row: int


@dataclass
class ExpectedRun:
    run_id: int
    task_id: int
    task_name: str
    robot_id: int
    robot: str
    outcome: str
    message: str
    start: float
    end: float
    path_length: float
    subtasks: list[ExpectedSubtask]
    script: str
    rpn: str
    # the final status's wall figure (None: unfinished); where the object was right after
    wall_duration: float | None = None
    object_holder: str = ""
    object_furniture: int = 0

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass
class Expected:
    """What a written bag holds, for the assertions."""

    path: Path
    counts: dict[str, int]
    runs: list[ExpectedRun]
    start: float
    end: float
    vicon_published: dict[str, int] = field(default_factory=dict)
    snapshot_stamps: list[float] = field(default_factory=list)
    db_callerids: dict[str, int] = field(default_factory=dict)
    odom_origin: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    n_statuses: int = 0
    n_events: int = 0
    n_requests: int = 0
    n_rp: int = 0


def _msgs() -> dict[str, Any]:
    """The message classes by name (imported late: only tests that write bags need them)."""
    import geometry_msgs.msg as geo
    import nav_msgs.msg as nav
    import rosgraph_msgs.msg as graph
    import sensor_msgs.msg as sensor
    import std_msgs.msg as std
    import tf2_msgs.msg as tf2

    import tms_msg_db.msg as db
    import tms_msg_rp.msg as rp
    import tms_msg_sim.msg as sim
    import tms_msg_ts.msg as ts
    names = {geo: ("TransformStamped", "Twist"), nav: ("Odometry",), graph: ("Clock", "Log"),
             sensor: ("CompressedImage", "JointState"), std: ("String",), tf2: ("TFMessage",),
             db: ("Tmsdb", "TmsdbStamped"), rp: ("RpCmdEvent",),
             sim: ("ObjectState", "ObjectStates", "SimStatus"),
             ts: ("SubtaskEvent", "TaskScript", "TaskStatus", "TsRequestEvent")}
    return {n: getattr(mod, n) for mod, ns in names.items() for n in ns}


def _time(ns: int):
    import genpy
    return genpy.Time(ns // 1_000_000_000, ns % 1_000_000_000)


def _quat(yaw: float):
    from geometry_msgs.msg import Quaternion
    return Quaternion(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def png_bytes(index: int, width: int = 32, height: int = 20) -> bytes:
    """A small real PNG whose colour depends on ``index``."""
    import matplotlib.image as mpimg
    img = np.zeros((height, width, 3))
    img[..., 0] = (index * 0.29) % 1.0
    img[..., 1] = np.linspace(0.0, 1.0, width)[None, :]
    img[..., 2] = np.linspace(1.0, 0.0, height)[:, None]
    buf = io.BytesIO()
    mpimg.imsave(buf, img, format="png")
    return buf.getvalue()


class _Track:
    """A body's planar pose against ticks: piecewise-linear legs, stationary between them."""

    def __init__(self, x: float, y: float, yaw: float) -> None:
        self.keys: list[tuple[int, float, float, float]] = [(0, x, y, yaw)]

    def drive(self, t0: int, legs: Sequence[tuple[float, float]]) -> float:
        """Drive ``legs`` from tick ``t0`` at SPEED; returns the metres driven."""
        tick, x, y, yaw = self.keys[-1]
        assert t0 >= tick, "legs must not overlap"
        self.keys.append((t0, x, y, yaw))
        total = 0.0
        for dx, dy in legs:
            length = math.hypot(dx, dy)
            ticks = round(length / SPEED * 100)
            assert abs(ticks * SPEED / 100 - length) < 1e-9, "leg not on the tick grid"
            x, y, t0 = x + dx, y + dy, t0 + ticks
            self.keys.append((t0, x, y, math.atan2(dy, dx)))
            total += length
        return total

    def end_tick(self) -> int:
        return self.keys[-1][0]

    def at(self, tick: int) -> tuple[float, float, float]:
        """Pose at ``tick``: on a leg, heading along it; standing, the last heading."""
        keys = self.keys
        for (ta, xa, ya, yawa), (tb, xb, yb, _) in zip(keys, keys[1:], strict=False):
            if ta <= tick < tb:
                if (xa, ya) == (xb, yb):
                    return xa, ya, yawa
                f = (tick - ta) / (tb - ta)
                return xa + f * (xb - xa), ya + f * (yb - ya), math.atan2(yb - ya, xb - xa)
        if tick < keys[0][0]:
            return keys[0][1:]
        return keys[-1][1:]


class _Writer:
    """rosbag.Bag with one connection per (topic, callerid), as ``rosbag record`` writes."""

    def __init__(self, path: Path, chunk_threshold: int) -> None:
        import rosbag
        self.bag = rosbag.Bag(str(path), "w", chunk_threshold=chunk_threshold)
        self.items: list[tuple[int, int, str, Any, str, bool]] = []
        self.counts: dict[str, int] = {}

    def add(self, topic: str, msg: Any, stamp_ns: int, callerid: str,
            latching: bool = False, delay_ns: int = 300_000) -> None:
        self.items.append((stamp_ns + delay_ns, len(self.items), topic, msg, callerid, latching))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def close(self) -> None:
        conns: dict[tuple[str, str], Any] = {}
        topic_conns = self.bag._topic_connections  # private: the API keeps one per topic
        for t_ns, _, topic, msg, callerid, latching in sorted(self.items, key=lambda i: i[:2]):
            key = (topic, callerid)
            header = None
            if key in conns:
                topic_conns[topic] = conns[key]
            else:
                topic_conns.pop(topic, None)
                header = {"topic": topic, "type": msg._type, "md5sum": msg._md5sum,
                          "message_definition": msg._full_text, "callerid": callerid}
                if latching:
                    header["latching"] = "1"
            self.bag.write(topic, msg, _time(t_ns), connection_header=header)
            conns[key] = topic_conns[topic]
        self.bag.close()


def _normalise(run: str | dict[str, Any]) -> dict[str, Any]:
    spec = {"kind": run} if isinstance(run, str) else dict(run)
    base = dict(RUN_KINDS[spec["kind"]])
    base.update({k: v for k, v in spec.items() if k != "kind"})
    return base


def write_run_bag(path: str | Path, *, runs: Iterable[str | dict[str, Any]] = (
        "fetch", "patrol_abort"), with_sim: bool = True, tail: float = 1.0,
        drop_vicon: int = 0, odom_drift: float = 0.0,
        chunk_threshold: int = 768 * 1024) -> Expected:
    """Write a bag of ``runs`` (kinds of RUN_KINDS, or dicts overriding a kind's fields, e.g.
    ``{"kind": "fetch", "task_name": "<i>x</i>"}``) one after the other.

    ``with_sim=False`` leaves out what the simulator publishes (clock, VICON, odometry, tf,
    joints, sim status, world, snapshots) and stamps everything with wall-clock time.
    ``tail`` s of idle recording follow the last run (a larger bag). ``drop_vicon`` VICON messages
    of smartpal5_1 are published (counted in the sim status) but missing from the bag.
    ``odom_drift`` scales the odometry (1 + drift) so it strays from the VICON track.
    """
    m = _msgs()
    path = Path(path)
    base_ns = 0 if with_sim else int(WALL_BASE * 1e9)

    def ns(tick: int) -> int:
        return base_ns + tick * TICK_NS

    def sec(tick: int) -> float:
        return ns(tick) / 1e9

    w = _Writer(path, chunk_threshold)
    subjects = list(WORLD["vicon_subjects"])
    starts = {r["name"]: tuple(r["start"]) for r in WORLD["robots"]}
    tracks = {name: _Track(*starts[name]) for name in starts}
    tracks["wagon"] = _Track(2.0, 2.0, 0.0)
    tracks["person_1"] = _Track(6.5, 1.0, math.pi)
    tracks["person_1"].drive(200, [(0.0, 0.5)])

    def header(msg: Any, tick: int, frame: str = "") -> Any:
        msg.header.stamp = _time(ns(tick))
        msg.header.frame_id = frame
        return msg

    # --- the task runs -------------------------------------------------------------------
    tick = 100
    expected_runs: list[ExpectedRun] = []
    holders: list[tuple[int, str]] = []  # (from tick, body holding the chipstar)
    run_end_ticks: list[int | None] = []
    event_ticks: list[int] = []
    n_status = n_event = n_rp = 0
    for run_id, run in enumerate((_normalise(r) for r in runs), start=1):
        robot_id, robot = run["robot_id"], ROBOT_NAMES[run["robot_id"]]
        status = dict(run_id=run_id, task_id=run["task_id"], task_name=run["task_name"],
                      robot_id=robot_id, priority=0)
        total = len(run["subtasks"])
        queued = tick
        start = queued + 10

        def put_status(t: int, state: str, active: list[str], done: int, message: str,
                       status=status, total=total, start=start) -> None:
            timing = {}
            if "wall_duration" in m["TaskStatus"].__slots__ and state != "queued":
                # the scheduler's figures: ROS time since running, the wall clock RTF x slower
                ros = (t - start) / 100
                timing = dict(duration=ros, wall_duration=ros / RTF if with_sim else ros,
                              sim_time=with_sim)
            w.add("/tms_ts/task_status", header(m["TaskStatus"](
                state=state, active=active, done=done, total=total, message=message,
                **status, **timing), t), ns(t), "/tms_ts_master")

        req = m["TsRequestEvent"](rostime=0, task_id=run["task_id"], robot_id=robot_id,
                                  object_id=7001, user_id=1001, place_id=0, priority=0,
                                  result=1, message=f"run {run_id} queued", run_id=run_id,
                                  chosen_robot_id=robot_id, wall_duration=0.004)
        w.add("/tms_ts/request_event", header(req, queued), ns(queued), "/tms_ts_master")
        put_status(queued, "queued", [], 0, "queued")
        put_status(start, "running", [], 0, "running")
        script = (f"# run {run_id}: task {run['task_id']} rpn {run['rpn']!r}  (a < b & c)\n"
                  "import smach\nsm = smach.StateMachine(outcomes=['succeeded', 'aborted'])\n"
                  + "".join(f"smach.StateMachine.add({s[0]!r}, ServiceState('rp_cmd', rp_cmd, "
                            f"request=rp_cmdRequest({s[1]}, {robot_id}, {s[2]!r})))\n"
                            for s in run["subtasks"]))
        w.add("/tms_ts/script", header(m["TaskScript"](
            run_id=run_id, task_id=run["task_id"], robot_id=robot_id, rpn=run["rpn"],
            script=script, path=f"/tmp/tms_ts/run_{run_id}.py"), start), ns(start),
            "/tms_ts_master", latching=True)

        groups: dict[int, list[tuple]] = {}
        for sub in run["subtasks"]:
            groups.setdefault(sub[3], []).append(sub)
        group_start, done, spans = start, 0, []
        final, final_msg, unfinished = "succeeded", "all subtasks succeeded", False
        path_length = 0.0
        for g in sorted(groups):
            members = groups[g]
            put_status(group_start, "running", [s[0] for s in members], done, "running")
            group_end = group_start
            for row, (label, sid, args, _, ticks, outcome, message, legs) in enumerate(members):
                ev = dict(run_id=run_id, task_id=run["task_id"], robot_id=robot_id, label=label,
                          subtask_id=sid, arg=args)
                w.add("/tms_ts/subtask_event", header(m["SubtaskEvent"](
                    event="started", message="", duration=0.0, **ev), group_start),
                    ns(group_start), "/tms_ts_master")
                event_ticks.append(group_start)
                n_event += 1
                driven = tracks[robot].drive(group_start, legs) if legs else 0.0
                path_length += driven
                if ticks is None:
                    unfinished = True
                    spans.append((label, sid, group_start, None, "unfinished", "", row))
                    continue
                end = group_start + ticks
                assert tracks[robot].end_tick() <= end
                w.add("/tms_ts/subtask_event", header(m["SubtaskEvent"](
                    event=outcome, message=message, duration=ticks / 100, **ev), end), ns(end),
                    "/tms_ts_master")
                event_ticks.append(end)
                n_event += 1
                rp = m["RpCmdEvent"](command=sid, robot_id=robot_id, arg=args,
                                     result=1 if outcome == "succeeded" else 0, val=[],
                                     message=message or "ok", start=_time(ns(group_start)),
                                     end=_time(ns(end)), wall_duration=ticks / 100 / 20,
                                     path_length=driven)
                if outcome != "preempted":  # a preempted call is not answered by RP
                    w.add("/tms_rp/cmd_event", header(rp, end), ns(end), "/tms_rp_master")
                    n_rp += 1
                spans.append((label, sid, group_start, end, outcome, message, row))
                if outcome == "succeeded":
                    done += 1
                elif final == "succeeded":
                    final, final_msg = outcome, f"{label} {outcome}: {message}"
                group_end = max(group_end, end)
            group_start = group_end
            if unfinished or final != "succeeded":
                break
        if unfinished:
            end_tick = None
        else:
            end_tick = group_start + 5
            put_status(end_tick, final, [], done, final_msg)
        expected_runs.append(ExpectedRun(
            run_id=run_id, task_id=run["task_id"], task_name=run["task_name"],
            robot_id=robot_id, robot=robot,
            outcome=final if not unfinished else "unfinished",
            message=final_msg if not unfinished else "running",
            start=sec(start), end=sec(end_tick) if end_tick is not None else math.nan,
            path_length=path_length, script=script, rpn=run["rpn"],
            subtasks=[ExpectedSubtask(label, sid, sec(a), sec(b) if b is not None else math.nan,
                                      outc, msg, row)
                      for label, sid, a, b, outc, msg, row in spans],
            wall_duration=None if end_tick is None else
            (end_tick - start) / 100 / (RTF if with_sim else 1.0)))
        # who holds the chipstar from when: the robot from a grasp's end, the person from a
        # give's end (the simulator's /tms_sim/objects)
        for label, _, _, b, outc, _, _ in spans:
            if outc == "succeeded" and label in ("grasp", "give"):
                holders.append((b, robot if label == "grasp" else "person_1"))
        run_end_ticks.append(end_tick)
        tick = (end_tick if end_tick is not None else group_start + 100) + 80
    last = tick + round(tail * 100)
    n_status = w.counts.get("/tms_ts/task_status", 0)

    # --- text requests, logs and DB writes ---------------------------------------------------
    w.add("/tms_ur/request_text", m["String"](data="SmartPalV, bring me the chipstar"),
          ns(90), "/tms_ur_request")
    w.add("/tms_ur/response", m["String"](data="ok: run 1"), ns(95), "/tms_ur_text")
    for i, t in enumerate(range(0, last, 500)):
        log = m["Log"](level=2, name="/tms_ts_master", msg=f"log line {i}", file="node.py",
                       function="run", line=10)
        w.add("/rosout", header(log, t), ns(t), "/rosout")
    db_callerids: dict[str, int] = {}
    if with_sim:
        for t in range(0, last, 10):
            recs = []
            for s in subjects:
                x, y, yaw = tracks[s].at(t)
                recs.append(m["Tmsdb"](time=f"{sec(t):.2f}", type="robot", id=WORLD[
                    "vicon_subjects"][s], name=s, x=x, y=y, z=0.0, ry=yaw, sensor=3001,
                    place=5001, state=1))
            w.add("/tms_db_data", header(m["TmsdbStamped"](tmsdb=recs), t, "world"), ns(t),
                  "/tms_ss_vicon")
            db_callerids["/tms_ss_vicon"] = db_callerids.get("/tms_ss_vicon", 0) + 1
    for r in expected_runs:
        if any(s.label == "grasp" and s.outcome == "succeeded" for s in r.subtasks):
            t = next(round((s.end - base_ns / 1e9) * 100) for s in r.subtasks
                     if s.label == "grasp")
            rec = m["Tmsdb"](type="object", id=7001, name="chipstar_red", state=2,
                             place=r.robot_id, sensor=3005, note="grasped")
            w.add("/tms_db_data", header(m["TmsdbStamped"](tmsdb=[rec]), t), ns(t), "/tms_rp")
            db_callerids["/tms_rp"] = db_callerids.get("/tms_rp", 0) + 1

    # --- the simulator ------------------------------------------------------------------------
    published = {s: 0 for s in subjects}
    snapshot_stamps: list[float] = []
    odom_origin: dict[str, tuple[float, float, float]] = {}
    if with_sim:
        w.add("/tms_sim/world", m["String"](data=json.dumps(WORLD)), ns(0), "/tms_sim_bridge",
              latching=True)
        tf_static = m["TFMessage"]()
        for name, (sx, sy, syaw) in starts.items():
            tr = m["TransformStamped"]()
            header(tr, 0, "world")
            tr.child_frame_id = f"{name}/odom"
            tr.transform.translation.x, tr.transform.translation.y = sx, sy
            tr.transform.rotation = _quat(syaw)
            tf_static.transforms.append(tr)
            odom_origin[name] = (sx, sy, syaw)
        w.add("/tf_static", tf_static, ns(0), "/tms_sim_bridge", latching=True)
        dropped = 0
        for t in range(0, last + 1):
            w.add("/clock", m["Clock"](clock=_time(ns(t))), ns(t), "/tms_sim_bridge")
            for s in subjects:
                x, y, yaw = tracks[s].at(t)
                tr = header(m["TransformStamped"](), t, "world")
                tr.child_frame_id = s
                tr.transform.translation.x, tr.transform.translation.y = x, y
                tr.transform.translation.z = 0.0
                tr.transform.rotation = _quat(yaw)
                published[s] += 1
                if s == "smartpal5_1" and dropped < drop_vicon and t % 7 == 3:
                    dropped += 1
                    continue
                w.add(f"/vicon/{s}/{s}", tr, ns(t), "/tms_sim_bridge")
            if t % 2 == 0:  # 50 Hz odometry, tf and joint states
                tf = m["TFMessage"]()
                for name, (sx, sy, syaw) in starts.items():
                    x, y, yaw = tracks[name].at(t)
                    c, s_ = math.cos(syaw), math.sin(syaw)
                    ox = (c * (x - sx) + s_ * (y - sy)) * (1 + odom_drift)
                    oy = (-s_ * (x - sx) + c * (y - sy)) * (1 + odom_drift)
                    od = header(m["Odometry"](), t, f"{name}/odom")
                    od.child_frame_id = f"{name}/base_link"
                    od.pose.pose.position.x, od.pose.pose.position.y = ox, oy
                    od.pose.pose.orientation = _quat(yaw - syaw)
                    w.add(f"/{name}/odom", od, ns(t), "/tms_sim_bridge")
                    tr = header(m["TransformStamped"](), t, f"{name}/odom")
                    tr.child_frame_id = f"{name}/base_link"
                    tr.transform.translation.x, tr.transform.translation.y = ox, oy
                    tr.transform.rotation = _quat(yaw - syaw)
                    tf.transforms.append(tr)
                    js = header(m["JointState"](name=["waist_p", "arm_r1", "arm_r2"],
                                                position=[0.0, 0.1, 0.2]), t)
                    w.add(f"/{name}/joint_states", js, ns(t), "/tms_sim_bridge")
                w.add("/tf", tf, ns(t), "/tms_sim_bridge")
            if t % 10 == 0:
                holder = next((h for since, h in reversed(holders) if since <= t), "")
                obj = m["ObjectState"](id=7001, name="chipstar_red",
                                       furniture_id=0 if holder else 6003, held_by=holder)
                obj.pose.position.x, obj.pose.position.y = tracks[holder].at(t)[:2] \
                    if holder else (6.8, 3.0)
                obj.pose.position.z = 1.0 if holder else 0.5
                w.add("/tms_sim/objects", header(m["ObjectStates"](objects=[obj]), t, "world"),
                      ns(t), "/tms_sim_bridge")
                for name in starts:
                    if any(k[0] <= t < k2[0] for k, k2 in zip(
                            tracks[name].keys, tracks[name].keys[1:], strict=False)):
                        w.add(f"/{name}/cmd_vel", m["Twist"](), ns(t), "/tms_rp_master")
            if t % 100 == 0 or t == last:
                st = header(m["SimStatus"](sim_time=sec(t), wall_time=sec(t) / 5,
                                           real_time_factor=5.0, steps=t * 24,
                                           contacts=[], contact_events=0,
                                           vicon_subjects=subjects,
                                           vicon_published=[published[s] for s in subjects]),
                            t)
                w.add("/tms_sim/status", st, ns(t), "/tms_sim_bridge")
        # one frame per distinct event stamp, rendered a little later (bag time after stamp)
        for i, t in enumerate(sorted(set(event_ticks))):
            img = header(m["CompressedImage"](format="png", data=png_bytes(i)), t, "overview")
            w.add("/tms_sim/snapshot/compressed", img, ns(t), "/tms_sim_camera",
                  delay_ns=40_000_000)
            snapshot_stamps.append(sec(t))
    for r, run_end in zip(expected_runs, run_end_ticks, strict=True):
        at = math.ceil(run_end / 10) * 10 if run_end is not None else None
        if with_sim and at is not None:
            r.object_holder = next((h for since, h in reversed(holders) if since <= at), "")
            r.object_furniture = 0 if r.object_holder else 6003
    first = min(item[0] for item in w.items)
    final_ns = max(item[0] for item in w.items)
    counts = dict(w.counts)
    w.close()
    for r in expected_runs:  # an unfinished run ends when the recording does
        if math.isnan(r.end):
            r.end = final_ns / 1e9
            for sub in r.subtasks:
                if math.isnan(sub.end):
                    sub.end = final_ns / 1e9
    return Expected(
        path=path, counts=counts, runs=expected_runs, start=first / 1e9, end=final_ns / 1e9,
        vicon_published=published if with_sim else {}, snapshot_stamps=snapshot_stamps,
        db_callerids=db_callerids, odom_origin=odom_origin, n_statuses=n_status,
        n_events=n_event, n_requests=len(expected_runs), n_rp=n_rp)


def write_chatter_bag(path: str | Path, n: int = 5) -> Path:
    """A bag that has nothing to do with TMS: ``n`` std_msgs/String on /chatter."""
    from std_msgs.msg import String
    w = _Writer(Path(path), 768 * 1024)
    for i in range(n):
        w.add("/chatter", String(data=f"hello {i}"), int((WALL_BASE + i) * 1e9), "/talker")
    w.close()
    return Path(path)
