"""A TMS run's ROS 1 bag read into plain Python data, without ROS (PyPI ``rosbags`` only).

:func:`read_bag` opens the bag with ``rosbags.rosbag1.Reader``, builds a type store from the
message definitions stored in the bag's connection records (so our own tms_msg_* types need no
installed package), and deserializes only the topics a report needs. Message counts come from
the bag index; /tf, joint states, /clock and the like are counted, never decoded. VICON poses and
odometry, the bulk of a run's messages, are decoded by a small fixed-layout parser when the
connection's md5sum proves the standard layout (rosbags is the fallback).

Everything that can go wrong with the file (missing, empty, truncated, not indexed, a ROS 2
folder, a bag of some other system) is a :class:`BagError` naming the file and the problem:
:func:`check_bag` looks at the file's structure first (plain Python, headers only), so a damaged
file is described by what is wrong with it, not by what the reader tripped over.
:func:`salvage` recovers every complete message of a truncated, unindexed or otherwise damaged
bag into a new, indexed bag (the tools' ``--repair``).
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
    "BagError", "BagRun", "DbWrite", "ObjectState", "RequestEvent", "RpEvent", "SimStatus",
    "Snapshot", "Salvage", "Script", "Status", "SubtaskEvent", "check_bag", "read_bag",
    "repaired_name", "salvage",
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
    # how long the run has run (from its 'running' status): ROS time (sim time when sim_time)
    # and wall clock; NaN / None in a bag from before the scheduler published them
    duration: float = math.nan
    wall_duration: float = math.nan
    sim_time: bool | None = None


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


class ObjectState(NamedTuple):
    """One object of a /tms_sim/objects message: world position (m), the furniture it stands on
    (0: none), the body holding it ('' : none)."""

    id: int
    name: str
    x: float
    y: float
    z: float
    furniture_id: int
    held_by: str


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
    # /tms_sim/objects: (stamp, object id -> state), in stamp order
    objects: list[tuple[float, dict[int, ObjectState]]] = field(default_factory=list)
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


# --- the file's structure: check and salvage (plain Python, no rosbags) -------------------------
#
# ROS 1 bag format 2.0: the line '#ROSBAG V2.0\n', then records: <u32 header length><header:
# fields <u32 length>name=value><u32 data length><data>. The file header record (op 3; rosbag pads
# it to 4096 bytes) gives index_pos, conn_count and chunk_count; chunk records (op 5) hold
# connection (op 7) and message (op 2) records, each chunk followed by one index record (op 4) per
# connection in it; at index_pos come the connection records and one chunk info (op 6) per chunk.
# 'rosbag record' writes index_pos = 0 until it closes the bag, and the open chunk's header says
# size 0 while its records follow it in the file.

_MAGIC = b"#ROSBAG V2.0\n"
_HEADER_POS = len(_MAGIC)
_DATA_POS = _HEADER_POS + 4104  # where the first chunk starts after rosbag's padded header
_OP_MSG, _OP_HEADER, _OP_INDEX, _OP_CHUNK, _OP_INFO, _OP_CONN = 2, 3, 4, 5, 6, 7
_MAX_RECORD_HEADER = 1 << 20  # bytes; rosbag's record headers are tens of bytes
_OUT_CHUNK = 768 * 1024  # bytes of records per chunk of a salvaged bag (rosbag's default)
_U64 = struct.Struct("<Q")
# what else a file given as a bag may be, by its first bytes
_SIGNATURES = ((b"\x89PNG", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"),
               (b"\x1f\x8b", "a gzip file"), (b"PK\x03\x04", "a zip file"),
               (b"BZh", "a bzip2 file"), (b"\x7fELF", "a program (ELF)"),
               (b"%PDF", "a PDF document"))
# kinds of BagError for which ``salvage`` can help
REPAIRABLE = ("header", "unindexed", "truncated", "index", "data")


class BagError(Exception):
    """A bag that cannot be read as a TMS run; the message names the file and the problem.

    ``kind``: missing, directory, unreadable, empty, not_a_bag, version, header (the file header
    is damaged), unindexed (a recording that was not closed), truncated, index (the index at the
    end is damaged), data (a chunk is damaged), no_messages, foreign (no TMS topics).
    ``problem`` is the message without the path, ``fix`` the remedy ('' if none), and
    ``recoverable`` the messages :func:`salvage` would recover (None: not a case for it).
    """

    def __init__(self, message: str, *, kind: str = "unreadable", path: Path | None = None,
                 problem: str = "", fix: str = "", recoverable: int | None = None) -> None:
        super().__init__(message)
        self.kind, self.path, self.fix, self.recoverable = kind, path, fix, recoverable
        self.problem = problem or message

    @property
    def repairable(self) -> bool:
        """True when ``salvage`` would recover at least one message."""
        return self.kind in REPAIRABLE and bool(self.recoverable)


def repaired_name(path: Path) -> Path:
    """Where ``--repair`` writes the salvaged copy of ``path``: ``<stem>.repaired.bag`` beside
    it (``.repaired-2.bag``, ... if that exists; ``x.bag.active``, ``x.bag.broken``: ``x``)."""
    path = Path(path)
    stem = re.sub(r"(\.bag)?(\.active|\.broken)?\Z", "", path.name) or path.name
    out, n = path.with_name(f"{stem}.repaired.bag"), 2
    while out.exists():
        out, n = path.with_name(f"{stem}.repaired-{n}.bag"), n + 1
    return out


def _fail(path: Path, kind: str, problem: str, recoverable: int | None = None,
          fix: str | None = None) -> BagError:
    if fix is None and kind in REPAIRABLE:
        fix = (f"--repair recovers the {recoverable} messages left in this truncated or corrupt "
               f"bag into {repaired_name(path).name}" if recoverable else
               "nothing in it is recoverable")
        if kind == "unindexed" and recoverable:
            fix += " (`rosbag reindex` also works, but drops the chunk the recorder left open)"
    fix = fix or ""
    return BagError(f"{path}: {problem}" + (f"; {fix}" if fix else ""), kind=kind, path=path,
                    problem=problem, fix=fix, recoverable=recoverable)


class _Cut(Exception):
    """The file ends inside the record that starts at ``at``."""

    def __init__(self, at: int) -> None:
        super().__init__(at)
        self.at = at


class _Garbled(Exception):
    """The bytes at ``at`` are not a record (``why``)."""

    def __init__(self, at: int, why: str) -> None:
        super().__init__(at, why)
        self.at, self.why = at, why


def _fields(buf: bytes) -> dict[bytes, bytes] | None:
    """The name=value fields of a record header, or None if ``buf`` is not one."""
    out: dict[bytes, bytes] = {}
    p, n = 0, len(buf)
    while p < n:
        if p + 4 > n:
            return None
        (flen,) = _U32.unpack_from(buf, p)
        field = buf[p + 4:p + 4 + flen]
        if p + 4 + flen > n or b"=" not in field:
            return None
        name, value = field.split(b"=", 1)
        out[name] = value
        p += 4 + flen
    return out if b"op" in out and len(out[b"op"]) == 1 else None


def _header_at(f: Any, pos: int, size: int) -> tuple[dict[bytes, bytes], int, int]:
    """(fields, data offset, data length) of the record at ``pos`` of file ``f`` (its data may
    run past the end: the caller checks). _Cut / _Garbled."""
    if pos + 4 > size:
        raise _Cut(pos)
    f.seek(pos)
    (hlen,) = _U32.unpack(f.read(4))
    if hlen > _MAX_RECORD_HEADER:
        raise _Garbled(pos, f"a record header of {hlen} bytes")
    if pos + 8 + hlen > size:
        raise _Cut(pos)
    hdr = _fields(f.read(hlen))
    if hdr is None:
        raise _Garbled(pos, "not a record header")
    (dlen,) = _U32.unpack(f.read(4))
    return hdr, pos + 8 + hlen, dlen


def _op(hdr: dict[bytes, bytes]) -> int:
    return hdr[b"op"][0]


def _int(hdr: dict[bytes, bytes], name: bytes, width: int) -> int | None:
    value = hdr.get(name)
    if value is None or len(value) != width:
        return None
    return int.from_bytes(value, "little")


def _file_header(f: Any, size: int) -> tuple[int, int, int, int]:
    """(index_pos, conn_count, chunk_count, end of the header record); _Cut / _Garbled."""
    hdr, dpos, dlen = _header_at(f, _HEADER_POS, size)
    if _op(hdr) != _OP_HEADER:
        raise _Garbled(_HEADER_POS, f"a record of op {_op(hdr)} where the file header belongs")
    index_pos = _int(hdr, b"index_pos", 8)
    conns, chunks = _int(hdr, b"conn_count", 4), _int(hdr, b"chunk_count", 4)
    if index_pos is None or conns is None or chunks is None:
        raise _Garbled(_HEADER_POS, "the file header lacks index_pos, conn_count or chunk_count")
    if dpos + dlen > size:
        raise _Cut(_HEADER_POS)
    return index_pos, conns, chunks, dpos + dlen


def _where(f: Any, size: int, start: int) -> str:
    """Where the data region ends in a cut file: 'inside chunk k' or 'after its k chunks'."""
    pos, chunks = start, 0
    while pos < size:
        try:
            hdr, dpos, dlen = _header_at(f, pos, size)
        except _Cut:
            break
        except _Garbled as g:
            return f"at damaged bytes at {g.at} ({g.why}) after {chunks} chunks"
        if _op(hdr) == _OP_CHUNK:
            chunks += 1
            if dpos + dlen > size:
                return f"inside chunk {chunks} (from byte {pos})"
        elif dpos + dlen > size:
            break
        pos = dpos + dlen
    if chunks == 0:
        return "before its first chunk"
    return f"after its {chunks} chunk{'' if chunks == 1 else 's'}"


def check_bag(path: str | Path) -> None:
    """Check that ``path`` is a complete, indexed ROS 1 bag (format 2.0) as far as can be seen
    without reading its messages: the file header, and the index at its end (every connection and
    chunk info record complete, each chunk info pointing at a chunk). Reads headers only.
    Raises :class:`BagError` naming the file, what is wrong and, where ``salvage`` helps, how
    many messages it would recover."""
    path = Path(path)
    if not path.exists():
        raise _fail(path, "missing", "no such file")
    if path.is_dir():
        if (path / "metadata.yaml").exists():
            raise _fail(path, "directory", "a ROS 2 bag folder (metadata.yaml); this tool reads "
                        "ROS 1 .bag files as 'rosbag record' writes them")
        raise _fail(path, "directory", "a directory, not a bag file")
    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            _check_open(path, f, size)
    except OSError as exc:
        raise _fail(path, "unreadable", f"cannot read: {exc.strerror or exc}") from None


def _check_open(path: Path, f: Any, size: int) -> None:
    head = f.read(64)
    if size == 0:
        raise _fail(path, "empty", "empty file (0 bytes)")
    if size < len(_MAGIC) and _MAGIC.startswith(head):
        raise _fail(path, "truncated", f"truncated at byte {size}, inside the bag's first line "
                    "'#ROSBAG V2.0'", 0)
    if head.startswith(b"SQLite format 3"):
        raise _fail(path, "not_a_bag", "a ROS 2 bag (sqlite3); this tool reads ROS 1 .bag files")
    if head.startswith(b"\x89MCAP"):
        raise _fail(path, "not_a_bag", "an MCAP file; this tool reads ROS 1 .bag files")
    if not head.startswith(b"#ROSBAG V"):
        what = next((w for sig, w in _SIGNATURES if head.startswith(sig)), None)
        if what is None:
            text = head.split(b"\n", 1)[0][:24]
            printable = bool(text) and all(32 <= c < 127 or c == 9 for c in text)
            what = (f"a text file starting {text.decode()!r}" if printable
                    else f"it starts with {bytes(head[:8])!r}")
        raise _fail(path, "not_a_bag",
                    f"not a ROS 1 bag (bad magic: {what}; a bag starts with '#ROSBAG V2.0')")
    if not head.startswith(_MAGIC):
        line = head[:16].split(b"\n", 1)[0].decode("ascii", "replace")
        raise _fail(path, "version", f"not a ROS 1 bag of format 2.0 (bad magic: its first line "
                    f"is {line!r}; this tool reads '#ROSBAG V2.0' bags)")
    try:
        index_pos, conns, chunks, data_pos = _file_header(f, size)
    except _Cut:
        if size < _DATA_POS:
            raise _fail(path, "truncated", f"truncated at byte {size}, inside the bag header "
                        f"(bytes {_HEADER_POS}-{_DATA_POS})", 0) from None
        raise _fail(path, "header", "the bag header is damaged (its data runs past the end of "
                    "the file)", salvage(path).messages) from None
    except _Garbled as g:
        raise _fail(path, "header", f"the bag header (byte {g.at}) is damaged ({g.why})",
                    salvage(path).messages) from None
    if index_pos == 0:
        raise _fail(path, "unindexed", "not indexed: a recording that was not closed (a killed "
                    "or crashed 'rosbag record' leaves its .bag.active like this)",
                    salvage(path).messages)
    if index_pos < data_pos:
        raise _fail(path, "header", f"the bag header is damaged (its index_pos {index_pos} "
                    "points into the header)", salvage(path).messages)
    if index_pos > size:
        raise _fail(path, "truncated", f"truncated at byte {size}: it ends "
                    f"{_where(f, size, data_pos)}, and its index (due at byte {index_pos}) is "
                    "missing", salvage(path).messages)
    _check_index(path, f, size, index_pos, conns, chunks, data_pos)


def _check_index(path: Path, f: Any, size: int, index_pos: int, conns: int, chunks: int,
                 data_pos: int) -> None:
    """The records from ``index_pos`` on: ``conns`` connections, ``chunks`` chunk infos."""
    pos, seen_conns, infos = index_pos, 0, []
    while pos < size and (seen_conns < conns or len(infos) < chunks):
        try:
            hdr, dpos, dlen = _header_at(f, pos, size)
            if dpos + dlen > size:
                raise _Cut(pos)
        except _Cut:
            break
        except _Garbled as g:
            raise _fail(path, "index", f"the bag's index (from byte {index_pos}) is damaged at "
                        f"byte {g.at} ({g.why})", salvage(path).messages) from None
        op = _op(hdr)
        if op == _OP_CONN:
            seen_conns += 1
        elif op == _OP_INFO:
            infos.append(_int(hdr, b"chunk_pos", 8))
        else:
            raise _fail(path, "index", f"the bag's index (from byte {index_pos}) is damaged at "
                        f"byte {pos} (a record of op {op})", salvage(path).messages)
        pos = dpos + dlen
    if seen_conns < conns or len(infos) < chunks:
        where = "just before its index" if size == index_pos else \
            f"inside its index (which starts at byte {index_pos})"
        raise _fail(path, "truncated", f"truncated at byte {size}, {where}: {seen_conns} of "
                    f"{conns} connections and {len(infos)} of {chunks} chunk records there",
                    salvage(path).messages)
    for chunk_pos in infos:
        ok = chunk_pos is not None and data_pos <= chunk_pos < index_pos
        if ok:
            try:
                hdr, dpos, dlen = _header_at(f, chunk_pos, size)
                ok = _op(hdr) == _OP_CHUNK and dpos + dlen <= index_pos
            except (_Cut, _Garbled):
                ok = False
        if not ok:
            raise _fail(path, "index", f"the bag's index is damaged: a chunk record it lists "
                        f"(at byte {chunk_pos}) is not there", salvage(path).messages)


@dataclass
class Salvage:
    """What :func:`salvage` recovered from a bag."""

    source: Path
    output: Path | None  # the bag written (None: only counted)
    messages: int = 0
    connections: int = 0
    chunks: int = 0  # chunks of the source read (complete or not)
    end: int = 0  # byte of the source where reading stopped
    dropped: int = 0  # messages of a connection whose definition was lost
    note: str = ""  # why reading stopped before the end of the data ('' if it did not)

    def summary(self) -> str:
        """One line: what was recovered and what was not."""
        text = (f"recovered {self.messages} messages on {self.connections} connections from "
                f"{self.source.name}")
        if self.output is not None:
            text += f" into {self.output.name}"
        if self.dropped:
            text += f"; {self.dropped} messages dropped (their connection record was lost)"
        if self.note:
            text += f"; {self.note}"
        return text


def _chunk_records(data: bytes, base: int) -> tuple[list[tuple[int, dict, bytes]], str]:
    """The complete connection and message records in a chunk's data, up to the first one that
    is not; (records, why it stopped or '')."""
    out, p, n = [], 0, len(data)
    while p < n:
        if p + 8 > n:
            return out, f"the file ends inside a record at byte {base + p}"
        (hlen,) = _U32.unpack_from(data, p)
        if hlen > min(_MAX_RECORD_HEADER, n - p - 8):
            return out, f"the record at byte {base + p} is cut off or damaged"
        hdr = _fields(data[p + 4:p + 4 + hlen])
        (dlen,) = _U32.unpack_from(data, p + 4 + hlen)
        end = p + 8 + hlen + dlen
        if hdr is None or end > n:
            return out, f"the record at byte {base + p} is cut off or damaged"
        op = _op(hdr)
        if op == _OP_MSG:
            if _int(hdr, b"conn", 4) is None or len(hdr.get(b"time", b"")) != 8:
                return out, f"the message record at byte {base + p} is damaged"
        elif op == _OP_CONN:
            if _int(hdr, b"conn", 4) is None or b"topic" not in hdr:
                return out, f"the connection record at byte {base + p} is damaged"
        else:
            return out, f"a record of op {op} inside a chunk at byte {base + p}"
        out.append((op, hdr, data[p:end]))
        p = end
    return out, ""


def _bag_record(hdr: dict[bytes, bytes], data: bytes) -> bytes:
    # hdr sorted by name as rosbag's writer does (rosbags expects one layout per record kind)
    header = b"".join(_U32.pack(len(k) + 1 + len(v)) + k + b"=" + v
                      for k, v in sorted(hdr.items()))
    return _U32.pack(len(header)) + header + _U32.pack(len(data)) + data


class _Writer:
    """Writes a bag from salvaged records: chunks with their index records, then the index."""

    def __init__(self, path: Path) -> None:
        self.f = path.open("wb")
        self.f.write(_MAGIC + bytes(4104))  # the file header, written at close()
        self.infos: list[bytes] = []
        # source connection id -> id in the new bag: 0, 1, ... in order of first use (rosbags
        # wants them dense, and the connections of a damaged bag may have gaps)
        self.ids: dict[int, int] = {}

    def chunk(self, records: list[tuple[int, dict, bytes]], conns: dict[int, tuple]) -> None:
        body, index = bytearray(), {}
        times: list[int] = []
        for _, hdr, raw in records:
            source = _int(hdr, b"conn", 4)
            conn = self.ids.get(source)
            if conn is None:  # its connection record first, as rosbag does
                conn = self.ids[source] = len(self.ids)
                body += _bag_record({b"op": bytes([_OP_CONN]), b"conn": _U32.pack(conn),
                                     b"topic": conns[source][0]}, conns[source][1])
            stamp = hdr[b"time"]
            sec, nsec = struct.unpack("<II", stamp)
            times.append(sec * 1_000_000_000 + nsec)
            index.setdefault(conn, []).append((times[-1], len(body), stamp))
            body += _bag_record({**hdr, b"conn": _U32.pack(conn)}, _record_data(raw))
        if not index:
            return
        pos = self.f.tell()
        self.f.write(_bag_record({b"op": bytes([_OP_CHUNK]), b"compression": b"none",
                              b"size": _U32.pack(len(body))}, bytes(body)))
        counts = b""
        for conn in sorted(index):
            entries = sorted(index[conn])
            self.f.write(_bag_record({b"op": bytes([_OP_INDEX]), b"ver": _U32.pack(1),
                                  b"conn": _U32.pack(conn), b"count": _U32.pack(len(entries))},
                                 b"".join(stamp + _U32.pack(off) for _, off, stamp in entries)))
            counts += _U32.pack(conn) + _U32.pack(len(entries))
        lo, hi = min(times), max(times)
        self.infos.append(_bag_record({
            b"op": bytes([_OP_INFO]), b"ver": _U32.pack(1), b"chunk_pos": _U64.pack(pos),
            b"start_time": struct.pack("<II", *divmod(lo, 1_000_000_000)),
            b"end_time": struct.pack("<II", *divmod(hi, 1_000_000_000)),
            b"count": _U32.pack(len(index))}, counts))

    def close(self, conns: dict[int, tuple]) -> None:
        index_pos = self.f.tell()
        for source, conn in sorted(self.ids.items(), key=lambda item: item[1]):
            topic, data = conns[source]
            self.f.write(_bag_record({b"op": bytes([_OP_CONN]), b"conn": _U32.pack(conn),
                                      b"topic": topic}, data))
        for info in self.infos:
            self.f.write(info)
        hdr = {b"op": bytes([_OP_HEADER]), b"index_pos": _U64.pack(index_pos),
                  b"conn_count": _U32.pack(len(self.ids)),
                  b"chunk_count": _U32.pack(len(self.infos))}
        header = _bag_record(hdr, b"")
        pad = 4104 - len(header)
        self.f.seek(_HEADER_POS)
        self.f.write(_bag_record(hdr, b" " * pad))
        self.f.close()


def salvage(path: str | Path, out: str | Path | None = None) -> Salvage:
    """Recover every complete message of a damaged bag (truncated anywhere after its header,
    not indexed, a killed recorder's .bag.active, a damaged header or index) by walking its
    records; with ``out``, write them as a new indexed bag there (``path`` is only read).

    Complete chunks are read whole (none, bz2 or lz4 compressed), the chunk the file ends in up
    to its last complete record (if uncompressed), and records a killed ``rosbag record`` left
    after its open chunk's header too. Reading stops at the first bytes that are not a record.
    Raises BagError if ``path`` is not a ROS 1 bag at all."""
    path = Path(path)
    rep = Salvage(path, Path(out) if out is not None else None)
    conns: dict[int, tuple[bytes, bytes]] = {}  # conn -> (topic, connection header)
    pending: list[tuple[int, dict, bytes]] = []  # records of the next output chunk
    late: list[tuple[int, dict, bytes]] = []  # messages whose connection is not known yet
    used: set[int] = set()  # connections of the recovered messages
    writer = None
    try:
        with path.open("rb") as f:
            size = f.seek(0, 2)
            f.seek(0)
            if f.read(len(_MAGIC)) != _MAGIC:
                raise _fail(path, "not_a_bag", "not a ROS 1 bag of format 2.0 (bad magic)")
            writer = _Writer(rep.output) if rep.output is not None else None

            def take(records: list[tuple[int, dict, bytes]]) -> None:
                for rec in records:
                    op, hdr, raw = rec
                    conn = _int(hdr, b"conn", 4)
                    if op == _OP_CONN:
                        conns.setdefault(conn, (hdr[b"topic"], _record_data(raw)))
                    elif conn in conns:
                        pending.append(rec)
                    else:
                        late.append(rec)
                if writer is not None and sum(len(r[2]) for r in pending) >= _OUT_CHUNK:
                    flush()

            def flush() -> None:
                rep.messages += len(pending)
                used.update(_int(r[1], b"conn", 4) for r in pending)
                if writer is not None:
                    writer.chunk(pending, conns)
                pending.clear()

            try:
                index_pos, _, _, pos = _file_header(f, size)
            except (_Cut, _Garbled):
                index_pos, pos = 0, _DATA_POS  # rebuilt: rosbag's header is always this long
            rep.note = _walk(f, size, pos, index_pos, take, flush, rep)
            flush()
            for rec in late:  # their connection came later (in the index at the end)
                if _int(rec[1], b"conn", 4) in conns:
                    pending.append(rec)
                else:
                    rep.dropped += 1
            flush()
            if writer is not None:
                writer.close(conns)
                writer = None
            rep.connections = len(used)
    except OSError as exc:
        where = f" ({exc.filename})" if exc.filename else ""
        raise _fail(path, "unreadable", f"cannot salvage it: {exc.strerror or exc}{where}"
                    ) from None
    finally:
        if writer is not None:  # failed half way: no half-written bag is left
            writer.f.close()
            rep.output.unlink(missing_ok=True)
    return rep


def _record_data(raw: bytes) -> bytes:
    (hlen,) = _U32.unpack_from(raw, 0)
    return raw[8 + hlen:]


def _walk(f: Any, size: int, pos: int, index_pos: int, take: Callable, flush: Callable,
          rep: Salvage) -> str:
    """Read the records from ``pos`` on into ``take``; returns why it stopped early, or ''."""
    from bz2 import decompress as bz2_decompress
    while pos < size:
        try:
            hdr, dpos, dlen = _header_at(f, pos, size)
        except _Cut:
            rep.end = pos
            return f"the file ends inside a record header at byte {pos}"
        except _Garbled as g:
            rep.end = pos
            return f"stopped at byte {g.at}: {g.why}"
        op = _op(hdr)
        cut = dpos + dlen > size
        data = f.read(min(dlen, size - dpos))
        if op == _OP_CHUNK:
            rep.chunks += 1
            compression = hdr.get(b"compression", b"none")
            if cut and compression != b"none":
                rep.end = pos
                return f"the file ends inside compressed chunk {rep.chunks} at byte {pos}"
            try:
                if compression == b"bz2":
                    data = bz2_decompress(data)
                elif compression == b"lz4":
                    from lz4.frame import decompress as lz4_decompress
                    data = lz4_decompress(data)
                elif compression != b"none":
                    raise ValueError(f"unknown compression {compression!r}")
            except Exception as exc:  # noqa: BLE001 - a damaged chunk: skip it, go on
                rep.note = rep.note or f"chunk at byte {pos} skipped ({exc})"
                data = b""
            records, why = _chunk_records(data, dpos if compression == b"none" else pos)
            take(records)
            flush()
            if cut:
                rep.end = size
                return f"the file ends inside chunk {rep.chunks} (at byte {size})"
            if why and not rep.note:
                rep.note = f"chunk {rep.chunks}: {why}"
        elif cut:
            rep.end = pos
            return f"the file ends inside a record at byte {pos}"
        elif op in (_OP_MSG, _OP_CONN):  # after the open chunk of a killed recorder
            f.seek(pos)
            records, why = _chunk_records(f.read(dpos + dlen - pos), pos)
            if why:
                rep.end = pos
                return why
            take(records)
        elif op not in (_OP_INDEX, _OP_INFO, _OP_HEADER):
            rep.end = pos
            return f"stopped at byte {pos}: a record of unknown op {op}"
        pos = dpos + dlen
    rep.end = pos
    return ""


def _open(path: Path):
    from rosbags.rosbag1 import Reader, ReaderError
    reader = Reader(path)
    try:
        reader.open()
    except ReaderError as exc:
        # what check_bag() does not see (damage inside the index records' data)
        # rosbags nests a cause as a tuple repr: "...: ('Header could not be read.',)"
        text = re.sub(r"\('(.*)',\)", r"\1", str(exc.args[0] if exc.args else exc)).rstrip(".")
        raise _fail(path, "index", f"cannot read the bag's index ({text})",
                    salvage(path).messages) from None
    except Exception as exc:  # noqa: BLE001 - rosbags also asserts/struct-errors on damage
        raise _fail(path, "index", f"cannot read the bag's index ({type(exc).__name__}: {exc})",
                    salvage(path).messages) from None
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
                  message=str(_get(msg, "message", "")),
                  duration=float(_get(msg, "duration", math.nan)),
                  wall_duration=float(_get(msg, "wall_duration", math.nan)),
                  sim_time=bool(msg.sim_time) if hasattr(msg, "sim_time") else None)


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
    check_bag(path)
    reader = _open(path)
    try:
        return _read(path, reader)
    except BagError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged index rosbags accepted: never a traceback
        raise _fail(path, "data", f"cannot read the bag ({type(exc).__name__}: {exc})",
                    salvage(path).messages) from None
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
        raise _fail(path, "no_messages", "the bag holds no messages")
    if not any(_is_tms_topic(t) for t in counts):
        shown = ", ".join(sorted(counts)[:_SHOWN_TOPICS])
        more = f" and {len(counts) - _SHOWN_TOPICS} more" if len(counts) > _SHOWN_TOPICS else ""
        raise _fail(path, "foreign", f"no ROS-TMS topics (/tms_*, /vicon/*) in this bag, "
                    f"only {shown}{more}; not the bag of a TMS run")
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
        # an empty list would mean every connection to rosbags
        for c, t_ns, raw in (reader.messages(connections=[w[0] for w in wanted.values()])
                             if wanted else ()):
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
    except Exception as exc:  # noqa: BLE001 - damaged chunks: ReaderError, zlib/bz2 errors...
        raise _fail(path, "data", f"damaged message data ({type(exc).__name__}: {exc})",
                    salvage(path).messages) from None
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

    def objects(c, msg, t, raw):
        seen = {}
        for o in msg.objects:
            p = o.pose.position
            seen[int(o.id)] = ObjectState(int(o.id), str(o.name), float(p.x), float(p.y),
                                          float(p.z), int(o.furniture_id), str(o.held_by))
        run.objects.append((_stamp(msg, t), seen))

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
        "/tms_sim/objects": ("tms_msg_sim/ObjectStates", objects, None),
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
    run.objects.sort(key=lambda item: item[0])
