"""A TMS run's ROS 1 bag read into plain Python data, without ROS (PyPI ``rosbags`` only).

:func:`read_bag` opens the bag with ``rosbags.rosbag1.Reader``, builds a type store from the
message definitions stored in the bag's connection records (so our own tms_msg_* types need no
installed package), and deserializes only the topics a report needs. Message counts come from
the bag index; /tf, joint states, /clock and the like are counted, never decoded. VICON poses and
odometry, the bulk of a run's messages, are decoded by a small fixed-layout parser when the
connection's md5sum proves the standard layout (rosbags is the fallback).

Everything that can go wrong with the file (missing, empty, truncated, not indexed, a ROS 2
folder, a bag of some other system) is a :class:`BagError` naming the file and the problem.
"""
from __future__ import annotations

import json
import math
import re
import struct
from collections.abc import Callable
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, NamedTuple

__all__ = [
    "BagError", "BagRun", "DbWrite", "RequestEvent", "RpEvent", "SimStatus", "Snapshot",
    "Script", "Status", "SubtaskEvent", "read_bag",
]

Pose2D = tuple[float, float, float, float]  # (t s, x m, y m, yaw rad)

# topics whose presence makes a bag a TMS bag
TMS_PREFIXES = ("/tms_", "/vicon/")
_VICON = re.compile(r"^/vicon/([^/]+)/([^/]+)$")
_ODOM = re.compile(r"^/([^/]+)/odom$")
# md5sums of the standard ROS 1 layouts the fast parsers assume
_MD5_TRANSFORM_STAMPED = "b5764a33bfeb3588febc2682852579b0"
_MD5_ODOMETRY = "cd5e73d190d741a2f92e81eda573aca7"
_SHOWN_TOPICS = 8


class BagError(Exception):
    """A bag that cannot be read as a TMS run; the message names the file and the problem."""


@dataclass
class Status:
    """One tms_msg_ts/TaskStatus (``stamp``: header stamp, s)."""

    stamp: float
    run_id: int
    task_id: int
    task_name: str
    robot_id: int
    priority: int
    state: str
    active: list[str]
    done: int
    total: int
    message: str


@dataclass
class SubtaskEvent:
    """One tms_msg_ts/SubtaskEvent."""

    stamp: float
    run_id: int
    task_id: int
    robot_id: int
    label: str
    subtask_id: int
    arg: list[float]
    event: str
    message: str
    duration: float


@dataclass
class Script:
    """The SMACH script emitted for one run (tms_msg_ts/TaskScript)."""

    stamp: float
    run_id: int
    task_id: int
    robot_id: int
    rpn: str
    text: str
    path: str


@dataclass
class RequestEvent:
    """One ts_req call and its response (tms_msg_ts/TsRequestEvent)."""

    stamp: float
    rostime: int
    task_id: int
    robot_id: int
    object_id: int
    user_id: int
    place_id: int
    priority: int
    result: int
    message: str
    run_id: int
    chosen_robot_id: int
    wall_duration: float


@dataclass
class RpEvent:
    """One rp_cmd call and its response (tms_msg_rp/RpCmdEvent); start/end in sim s."""

    stamp: float
    command: int
    robot_id: int
    arg: list[float]
    result: int
    val: list[float]
    message: str
    start: float
    end: float
    wall_duration: float
    path_length: float


@dataclass
class SimStatus:
    """The simulator bridge's status (tms_msg_sim/SimStatus), VICON counts per subject."""

    stamp: float
    sim_time: float
    wall_time: float
    real_time_factor: float
    steps: int
    contact_events: int
    vicon_published: dict[str, int]


class Snapshot(NamedTuple):
    """A room frame; ``stamp`` equals the stamp of the subtask event(s) it shows."""

    stamp: float
    format: str
    data: bytes
    frame_id: str


class DbWrite(NamedTuple):
    """One tms_msg_db/TmsdbStamped: who wrote it (the publisher's callerid) and its records."""

    stamp: float
    callerid: str
    records: list[dict[str, Any]]


@dataclass
class BagRun:
    """What one bag holds of a TMS run. Times are bag/header time in s (sim time when the
    simulator ran, else wall clock)."""

    path: Path
    start: float
    end: float
    counts: dict[str, int]
    types: dict[str, str]
    world: dict[str, Any] | None = None
    vicon: dict[str, list[Pose2D]] = field(default_factory=dict)
    odom: dict[str, list[Pose2D]] = field(default_factory=dict)
    statuses: list[Status] = field(default_factory=list)
    events: list[SubtaskEvent] = field(default_factory=list)
    scripts: dict[int, Script] = field(default_factory=dict)
    snapshots: list[Snapshot] = field(default_factory=list)
    request_events: list[RequestEvent] = field(default_factory=list)
    rp_events: list[RpEvent] = field(default_factory=list)
    sim_status: SimStatus | None = None
    db_writes: list[DbWrite] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def duration(self) -> float:
        return self.end - self.start

    @property
    def has_sim(self) -> bool:
        """True when the simulator's topics (world, VICON, status) are in the bag."""
        return self.world is not None or bool(self.vicon) or self.sim_status is not None

    @property
    def vicon_counts(self) -> dict[str, int]:
        """VICON messages in the bag per subject (from the index)."""
        out: dict[str, int] = {}
        for topic, n in self.counts.items():
            m = _VICON.match(topic)
            if m and self.types.get(topic) == "geometry_msgs/TransformStamped":
                out[m.group(1)] = out.get(m.group(1), 0) + n
        return out


# --- opening ------------------------------------------------------------------------------------

def _check_path(path: Path) -> None:
    if not path.exists():
        raise BagError(f"{path}: no such file")
    if path.is_dir():
        if (path / "metadata.yaml").exists():
            raise BagError(f"{path}: a ROS 2 bag folder (metadata.yaml); this report reads "
                           "ROS 1 .bag files as 'rosbag record' writes them")
        raise BagError(f"{path}: a directory, not a bag file")
    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            head = f.read(16)
    except OSError as exc:
        raise BagError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if size == 0:
        raise BagError(f"{path}: empty file (0 bytes)")
    if head.startswith(b"SQLite format 3"):
        raise BagError(f"{path}: a ROS 2 bag (sqlite3); this report reads ROS 1 .bag files")
    if head.startswith(b"\x89MCAP"):
        raise BagError(f"{path}: an MCAP file; this report reads ROS 1 .bag files")
    if not head.startswith(b"#ROSBAG V"):
        raise BagError(f"{path}: not a ROS 1 bag (it does not start with '#ROSBAG V2.0')")


def _open(path: Path):
    from rosbags.rosbag1 import Reader, ReaderError
    reader = Reader(path)
    try:
        reader.open()
    except ReaderError as exc:
        # rosbags nests a cause as a tuple repr: "...: ('Header could not be read.',)"
        text = re.sub(r"\('(.*)',\)", r"\1", str(exc.args[0] if exc.args else exc)).rstrip(".")
        if "not indexed" in text:
            raise BagError(f"{path}: the bag is not indexed (a recording that did not close, "
                           "e.g. a .bag.active); repair it with 'rosbag reindex'") from None
        raise BagError(f"{path}: cannot read the bag ({text}); the file may be truncated or "
                       "corrupt ('rosbag reindex' may recover it)") from None
    except Exception as exc:  # rosbags also asserts/struct-errors on damaged files
        raise BagError(f"{path}: cannot read the bag index ({type(exc).__name__}: {exc}); the "
                       "file may be truncated or corrupt ('rosbag reindex' may recover it)"
                       ) from None
    return reader


def _ros1_type(msgtype: str) -> str:
    """'tms_msg_ts/msg/TaskStatus' (rosbags' name) -> 'tms_msg_ts/TaskStatus'."""
    return msgtype.replace("/msg/", "/")


# --- converters (getattr with defaults: a bag from an older message version still reads) --------

def _stamp(msg: Any, fallback: float) -> float:
    st = getattr(getattr(msg, "header", None), "stamp", None)
    if st is None:
        return fallback
    value = st.sec + st.nanosec * 1e-9
    return value if value > 0 else fallback


def _time(t: Any) -> float:
    return t.sec + t.nanosec * 1e-9 if t is not None else math.nan


def _get(msg: Any, name: str, default: Any) -> Any:
    return getattr(msg, name, default)


def _floats(values: Any) -> list[float]:
    return [float(v) for v in values] if values is not None else []


def _status(msg: Any, t: float) -> Status:
    return Status(stamp=_stamp(msg, t), run_id=int(_get(msg, "run_id", 0)),
                  task_id=int(_get(msg, "task_id", 0)), task_name=str(_get(msg, "task_name", "")),
                  robot_id=int(_get(msg, "robot_id", 0)), priority=int(_get(msg, "priority", 0)),
                  state=str(_get(msg, "state", "")), active=list(_get(msg, "active", [])),
                  done=int(_get(msg, "done", 0)), total=int(_get(msg, "total", 0)),
                  message=str(_get(msg, "message", "")))


def _event(msg: Any, t: float) -> SubtaskEvent:
    return SubtaskEvent(stamp=_stamp(msg, t), run_id=int(_get(msg, "run_id", 0)),
                        task_id=int(_get(msg, "task_id", 0)),
                        robot_id=int(_get(msg, "robot_id", 0)), label=str(_get(msg, "label", "")),
                        subtask_id=int(_get(msg, "subtask_id", 0)),
                        arg=_floats(_get(msg, "arg", None)), event=str(_get(msg, "event", "")),
                        message=str(_get(msg, "message", "")),
                        duration=float(_get(msg, "duration", 0.0)))


def _script(msg: Any, t: float) -> Script:
    return Script(stamp=_stamp(msg, t), run_id=int(_get(msg, "run_id", 0)),
                  task_id=int(_get(msg, "task_id", 0)), robot_id=int(_get(msg, "robot_id", 0)),
                  rpn=str(_get(msg, "rpn", "")), text=str(_get(msg, "script", "")),
                  path=str(_get(msg, "path", "")))


def _request(msg: Any, t: float) -> RequestEvent:
    ints = ("rostime", "task_id", "robot_id", "object_id", "user_id", "place_id", "priority",
            "result", "run_id", "chosen_robot_id")
    return RequestEvent(stamp=_stamp(msg, t), message=str(_get(msg, "message", "")),
                        wall_duration=float(_get(msg, "wall_duration", 0.0)),
                        **{k: int(_get(msg, k, 0)) for k in ints})


def _rp(msg: Any, t: float) -> RpEvent:
    return RpEvent(stamp=_stamp(msg, t), command=int(_get(msg, "command", 0)),
                   robot_id=int(_get(msg, "robot_id", 0)), arg=_floats(_get(msg, "arg", None)),
                   result=int(_get(msg, "result", 0)), val=_floats(_get(msg, "val", None)),
                   message=str(_get(msg, "message", "")), start=_time(_get(msg, "start", None)),
                   end=_time(_get(msg, "end", None)),
                   wall_duration=float(_get(msg, "wall_duration", 0.0)),
                   path_length=float(_get(msg, "path_length", 0.0)))


def _sim_status(msg: Any, t: float) -> SimStatus:
    subjects = list(_get(msg, "vicon_subjects", []))
    counts = [int(n) for n in _get(msg, "vicon_published", [])]
    return SimStatus(stamp=_stamp(msg, t), sim_time=float(_get(msg, "sim_time", 0.0)),
                     wall_time=float(_get(msg, "wall_time", 0.0)),
                     real_time_factor=float(_get(msg, "real_time_factor", 0.0)),
                     steps=int(_get(msg, "steps", 0)),
                     contact_events=int(_get(msg, "contact_events", 0)),
                     vicon_published=dict(zip(subjects, counts, strict=False)))


def _plain(value: Any) -> Any:
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    return value


def _record(rec: Any) -> dict[str, Any]:
    if is_dataclass(rec):
        return {f.name: _plain(getattr(rec, f.name)) for f in fields(rec)
                if not f.name.startswith("_")}
    return {k: _plain(v) for k, v in vars(rec).items() if not k.startswith("_")}


def _yaw(qx: float, qy: float, qz: float, qw: float) -> float:
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


# --- fast fixed-layout parsers (ROS 1 serialization, little endian) ----------------------------

_U32 = struct.Struct("<I")
_HEAD = struct.Struct("<III")  # seq, stamp sec, stamp nsec
_POSE = struct.Struct("<7d")  # x y z qx qy qz qw


def _skip_string(raw: bytes, pos: int) -> int:
    (n,) = _U32.unpack_from(raw, pos)
    return pos + 4 + n


def _fast_pose(raw: bytes) -> tuple[float, float, float, float]:
    """(stamp, x, y, yaw) of a TransformStamped or an Odometry: header, one string
    (child_frame_id), then 7 float64 (translation/position, rotation/orientation)."""
    _, sec, nsec = _HEAD.unpack_from(raw, 0)
    pos = _skip_string(raw, 12)  # header.frame_id
    pos = _skip_string(raw, pos)  # child_frame_id
    x, y, _, qx, qy, qz, qw = _POSE.unpack_from(raw, pos)
    return sec + nsec * 1e-9, x, y, _yaw(qx, qy, qz, qw)


def _frame_id(raw: bytes) -> str:
    (n,) = _U32.unpack_from(raw, 12)
    return raw[16:16 + n].decode("utf-8", "replace")


# --- reading ------------------------------------------------------------------------------------

def _is_tms_topic(topic: str) -> bool:
    return topic.startswith(TMS_PREFIXES)


def read_bag(path: str | Path) -> BagRun:
    """Read a TMS run's bag (see the module doc); BagError for anything unusable."""
    path = Path(path)
    _check_path(path)
    reader = _open(path)
    try:
        return _read(path, reader)
    finally:
        try:
            reader.close()
        except Exception:  # closing a damaged file must not hide the real error
            pass


def _read(path: Path, reader: Any) -> BagRun:
    conns = list(reader.connections)
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    for c in conns:
        counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        types[c.topic] = _ros1_type(c.msgtype)
    if not any(counts.values()):
        raise BagError(f"{path}: the bag holds no messages")
    if not any(_is_tms_topic(t) for t in counts):
        shown = ", ".join(sorted(counts)[:_SHOWN_TOPICS])
        more = f" and {len(counts) - _SHOWN_TOPICS} more" if len(counts) > _SHOWN_TOPICS else ""
        raise BagError(f"{path}: no ROS-TMS topics (/tms_*, /vicon/*) in this bag, only {shown}"
                       f"{more}; not the bag of a TMS run")
    times = [idx[0].time for idx in reader.indexes.values() if idx]
    ends = [idx[-1].time for idx in reader.indexes.values() if idx]
    run = BagRun(path=path, start=min(times) / 1e9, end=max(ends) / 1e9, counts=counts,
                 types=types)

    extra = _Extra()
    handlers = _handlers(run, extra)
    wanted: dict[int, tuple[Any, Callable[[Any, Any, float, bytes], None], bool]] = {}
    for c in conns:
        pick = _pick(c.topic, _ros1_type(c.msgtype), handlers)
        if pick is None:
            continue
        handler, fast_md5 = pick
        wanted[c.id] = (c, handler, fast_md5 is not None and c.digest == fast_md5)
    store = _typestore(path, [c for c, _, fast in wanted.values() if not fast], run)
    failed: dict[str, int] = {}
    try:
        for c, t_ns, raw in reader.messages(connections=[w[0] for w in wanted.values()]):
            _, handler, fast = wanted[c.id]
            try:
                msg = None if fast else store.deserialize_ros1(raw, c.msgtype)
                handler(c, msg, t_ns / 1e9, raw)
            except (KeyError, ValueError, TypeError, AttributeError, IndexError,
                    struct.error, AssertionError) as exc:
                if c.topic not in failed:
                    run.warnings.append(f"{c.topic}: a message could not be decoded "
                                        f"({type(exc).__name__}: {exc}); such messages skipped")
                failed[c.topic] = failed.get(c.topic, 0) + 1
    except BagError:
        raise
    except Exception as exc:  # damaged chunk data: rosbags raises ReaderError, zlib/bz2 errors
        raise BagError(f"{path}: damaged message data ({type(exc).__name__}: {exc}); the file "
                       "may be truncated or corrupt") from None
    for topic, n in failed.items():
        if n > 1:
            run.warnings.append(f"{topic}: {n} messages could not be decoded")
    _place_odometry(run, extra)
    _sort(run)
    return run


def _typestore(path: Path, conns: list[Any], run: BagRun):
    """A type store with the types these connections' stored definitions declare."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.EMPTY)
    typs: dict[str, Any] = {}
    for c in conns:
        try:
            typs.update(get_types_from_msg(c.msgdef.data, c.msgtype))
        except Exception as exc:  # a definition rosbags cannot parse: say so, go on without it
            run.warnings.append(f"{c.topic}: the stored definition of {_ros1_type(c.msgtype)} "
                                f"could not be parsed ({exc}); topic skipped")
    try:
        store.register(typs)
    except Exception as exc:
        raise BagError(f"{path}: the message definitions stored in the bag cannot be used "
                       f"({exc})") from None
    return store


def _pick(topic: str, msgtype: str, handlers: dict[str, tuple[str, Any, str | None]]
          ) -> tuple[Any, str | None] | None:
    """The handler for a topic of that type (None: not needed, or not the type we read)."""
    key = topic
    if _VICON.match(topic):
        key = "vicon"
    elif _ODOM.match(topic):
        key = "odom"
    entry = handlers.get(key)
    if entry is None or entry[0] != msgtype:
        return None
    return entry[1], entry[2]


@dataclass
class _Extra:
    """What is read on the way but not kept as such: raw odometry and its frames, tf_static."""

    odom: dict[str, list[Pose2D]] = field(default_factory=dict)
    odom_frames: dict[str, str] = field(default_factory=dict)
    static: dict[tuple[str, str], tuple[float, float, float]] = field(default_factory=dict)


def _handlers(run: BagRun, extra: _Extra) -> dict[str, tuple[str, Any, str | None]]:
    """topic (or 'vicon'/'odom') -> (expected ROS 1 type, handler, md5 of the fast layout)."""

    def world(c, msg, t, raw):
        try:
            data = json.loads(msg.data)
        except ValueError as exc:
            run.warnings.append(f"/tms_sim/world: not JSON ({exc}); no room drawn")
            return
        if isinstance(data, dict):
            run.world = data
        else:
            run.warnings.append("/tms_sim/world: JSON is not an object; no room drawn")

    def vicon(c, msg, t, raw):
        subject = _VICON.match(c.topic).group(1)
        if msg is None:
            pose = _fast_pose(raw)
            if pose[0] <= 0:
                pose = (t,) + pose[1:]
        else:
            tr, q = msg.transform.translation, msg.transform.rotation
            pose = (_stamp(msg, t), tr.x, tr.y, _yaw(q.x, q.y, q.z, q.w))
        run.vicon.setdefault(subject, []).append(pose)

    def odom(c, msg, t, raw):
        robot = _ODOM.match(c.topic).group(1)
        if msg is None:
            pose = _fast_pose(raw)
            frame = _frame_id(raw)
            if pose[0] <= 0:
                pose = (t,) + pose[1:]
        else:
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            pose = (_stamp(msg, t), p.x, p.y, _yaw(q.x, q.y, q.z, q.w))
            frame = msg.header.frame_id
        extra.odom.setdefault(robot, []).append(pose)
        extra.odom_frames.setdefault(robot, frame)

    def tf_static(c, msg, t, raw):
        for tr in msg.transforms:
            q, v = tr.transform.rotation, tr.transform.translation
            extra.static[(tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/"))] = (
                v.x, v.y, _yaw(q.x, q.y, q.z, q.w))

    def sim_status(c, msg, t, raw):
        run.sim_status = _sim_status(msg, t)

    def snapshot(c, msg, t, raw):
        data = msg.data.tobytes() if hasattr(msg.data, "tobytes") else bytes(msg.data)
        run.snapshots.append(Snapshot(_stamp(msg, t), str(msg.format), data,
                                      str(msg.header.frame_id)))

    def script(c, msg, t, raw):
        s = _script(msg, t)
        run.scripts[s.run_id] = s

    def db(c, msg, t, raw):
        callerid = (c.ext.callerid if c.ext is not None else None) or ""
        run.db_writes.append(DbWrite(_stamp(msg, t), callerid,
                                     [_record(r) for r in _get(msg, "tmsdb", [])]))

    def appender(target: list, convert):
        return lambda c, msg, t, raw: target.append(convert(msg, t))

    return {
        "/tms_sim/world": ("std_msgs/String", world, None),
        "vicon": ("geometry_msgs/TransformStamped", vicon, _MD5_TRANSFORM_STAMPED),
        "odom": ("nav_msgs/Odometry", odom, _MD5_ODOMETRY),
        "/tf_static": ("tf2_msgs/TFMessage", tf_static, None),
        "/tms_sim/status": ("tms_msg_sim/SimStatus", sim_status, None),
        "/tms_sim/snapshot/compressed": ("sensor_msgs/CompressedImage", snapshot, None),
        "/tms_ts/task_status": ("tms_msg_ts/TaskStatus", appender(run.statuses, _status), None),
        "/tms_ts/subtask_event": ("tms_msg_ts/SubtaskEvent", appender(run.events, _event), None),
        "/tms_ts/script": ("tms_msg_ts/TaskScript", script, None),
        "/tms_ts/request_event": ("tms_msg_ts/TsRequestEvent",
                                  appender(run.request_events, _request), None),
        "/tms_rp/cmd_event": ("tms_msg_rp/RpCmdEvent", appender(run.rp_events, _rp), None),
        "/tms_db_data": ("tms_msg_db/TmsdbStamped", db, None),
    }


def _place_odometry(run: BagRun, extra: _Extra) -> None:
    """Odometry is in <robot>/odom; tf_static world -> <robot>/odom (else the world's start
    pose of the robot) puts it in the world frame."""
    static, frames = extra.static, extra.odom_frames
    starts = {}
    for r in (run.world or {}).get("robots", []) or []:
        try:
            x, y, yaw = (float(v) for v in r["start"])
            starts[str(r["name"])] = (x, y, yaw)
        except (KeyError, TypeError, ValueError):
            continue
    for robot, track in extra.odom.items():
        frame = (frames.get(robot) or f"{robot}/odom").lstrip("/")
        origin = static.get(("world", frame)) or static.get(("map", frame))
        if origin is None:
            origin = starts.get(robot)
            if origin is None:
                run.warnings.append(f"/{robot}/odom: no world -> {frame} transform and no start "
                                    "pose in the world; odometry drawn from the origin")
                origin = (0.0, 0.0, 0.0)
        ox, oy, oyaw = origin
        c, s = math.cos(oyaw), math.sin(oyaw)
        run.odom[robot] = [(t, ox + c * x - s * y, oy + s * x + c * y,
                            math.atan2(math.sin(oyaw + yaw), math.cos(oyaw + yaw)))
                           for t, x, y, yaw in track]


def _sort(run: BagRun) -> None:
    """Stable sort by stamp: bag order is receive order, the report wants stamp order."""
    for tracks in (run.vicon, run.odom):
        for track in tracks.values():
            track.sort(key=lambda p: p[0])
    for items in (run.statuses, run.events, run.snapshots, run.request_events, run.rp_events,
                  run.db_writes):
        items.sort(key=lambda item: item.stamp)
