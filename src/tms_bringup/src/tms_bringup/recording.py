"""Recording a run with Debian's ``rosbag record``, and repairing bags a crash left open.

Plain Python around the ``rosbag`` command line and the master's / a node's XML-RPC API; no
rospy node is needed. The bringup uses it like this::

    rec = Recorder(bags / bag_name(time.time(), scenario), record_topics(world))
    rec.start()
    rec.wait_subscribed(10.0)     # before the other nodes publish: no first message missed
    ...start the nodes...
    rec.unconnected(10.0)          # every publisher of a recorded topic is connected
    ...run...
    rec.watch(print)               # optional: a recorder that dies is noticed, repaired, restarted
    ...run...
    report = rec.stop()            # closes the bag; no .bag.active left

and, at the next start, ``repair_active(bags)`` for the ``.bag.active`` files a crash left.

Chunk size and crash loss, measured here (Debian ros_comm 1.15.15, 2 cores):

- ``rosbag record`` writes each message into the open chunk of the file as it arrives (through a
  4 KB stdio buffer), but the chunk's header keeps size 0 until the chunk is closed, which happens
  only when it exceeds ``--chunksize`` (there is no time-based close). ``rosbag reindex`` drops a
  chunk of size 0, so after a SIGKILL plain reindex loses the whole open chunk: up to
  ``chunksize / data rate``.
- Data rate: the TMS sim (default scenario, 26 topics: VICON 4 x 100 Hz, odom and joint_states
  2 x 50 Hz, /tf 50 Hz, /clock 240 Hz, objects 10 Hz, ...) writes ~270 KB per sim second, the same
  per sim second in fast mode (~8x per wall second there).
- Measured with plain reindex: real time, 128 KB chunks lost 0.09-0.50 sim s, 256 KB chunks
  0.09-0.95 sim s; fast mode, 128 KB lost 0.06-0.46 sim s. So ``DEFAULT_CHUNKSIZE_KB`` = 128: at
  most ~0.5 sim s at the sim's rate, still <= 1 s down to 128 KB/s. Each chunk costs ~100 B plus
  ~70 B per topic in it of index (~2 % at 128 KB).
- Without the sim (TS events only, ~1 KB/s) a chunk may never fill in a run, and plain reindex
  would recover nothing. ``close_open_chunk`` therefore closes the open chunk (in a copy) before
  reindexing. With it a SIGKILL lost 0-4 ms sim time of the real-time sim, 20-40 ms at 100 Hz x
  1-2.6 KB, 1 of 30 messages at 10 Hz (what was still in the stdio buffer or the recorder's
  queue). The chunk size bounds the loss when that step finds nothing it trusts.
- With /use_sim_time set, messages that arrive before the first /clock are kept (stamped with
  the first clock time), so the recorder may start before the simulator.
"""
from __future__ import annotations

import http.client
import os
import re
import shutil
import signal
import subprocess
import threading
import time
import xmlrpc.client
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

# tms_db.links, not tms_bringup.graph (which re-exports it): graph imports rosnode, hence rospy
from tms_db.links import bounded_proxy

DEFAULT_CHUNKSIZE_KB = 128
DEFAULT_NODE_NAME = "tms_recorder"

# topics every bringup records (sim or not)
BASE_TOPICS = (
    "/clock", "/tf", "/tf_static", "/rosout",
    "/tms_ts/task_status", "/tms_ts/subtask_event", "/tms_ts/script", "/tms_ts/request_event",
    "/tms_rp/cmd_event", "/tms_db_data", "/tms_ur/request_text", "/tms_ur/response",
)
# topics of the simulated room (recorded when a world is given)
SIM_TOPICS = ("/tms_sim/status", "/tms_sim/objects", "/tms_sim/world",
              "/tms_sim/snapshot/compressed")
ROBOT_TOPICS = ("odom", "joint_states", "cmd_vel")

_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
_TOPIC = re.compile(r"(/[A-Za-z][A-Za-z0-9_]*)+\Z")
_XMLRPC_TIMEOUT = 2.0  # s, each master / node call (a hung peer must not block a bounded wait)


def _check_name(value: object, what: str) -> str:
    if not isinstance(value, str) or not _NAME.match(value):
        raise ValueError(f"{what}: {value!r} is not a ROS name ([A-Za-z][A-Za-z0-9_]*)")
    return value


def record_topics(world: dict | None) -> list[str]:
    """The explicit topics a run's bag records; with ``world`` (the /tms_sim/world JSON as a
    dict) also the sim, VICON and robot topics. Sorted, unique."""
    topics = set(BASE_TOPICS)
    if world is None:
        return sorted(topics)
    if not isinstance(world, dict):
        raise ValueError(f"world: expected a dict (the /tms_sim/world JSON), got "
                         f"{type(world).__name__}")
    topics.update(SIM_TOPICS)
    subjects = world.get("vicon_subjects") or {}
    if not isinstance(subjects, dict | list | tuple):
        raise ValueError("world.vicon_subjects: expected a dict subject -> id, got "
                         f"{type(subjects).__name__}")
    for s in subjects:
        _check_name(s, "world.vicon_subjects")
        topics.add(f"/vicon/{s}/{s}")
    robots = world.get("robots") or []
    if not isinstance(robots, list | tuple):
        raise ValueError(f"world.robots: expected a list, got {type(robots).__name__}")
    for i, robot in enumerate(robots):
        if not isinstance(robot, dict) or "name" not in robot:
            raise ValueError(f"world.robots[{i}]: expected a dict with a 'name', got {robot!r}")
        name = _check_name(robot["name"], f"world.robots[{i}].name")
        topics.update(f"/{name}/{t}" for t in ROBOT_TOPICS)
    return sorted(topics)


def bag_name(start: float, label: str) -> str:
    """``YYYYmmdd-HHMMSS_<label>.bag`` from a ``time.time()`` (local time) and a label reduced to
    ``[A-Za-z0-9_-]`` (other characters become ``_``; an empty label becomes ``run``)."""
    # a range, not math.isfinite: that raises OverflowError for an int beyond float64
    if isinstance(start, bool) or not isinstance(start, int | float) or not 0 <= start < 1e11:
        raise ValueError(f"bag_name: start must be a time.time() value, got {start!r}")
    if not isinstance(label, str):
        raise ValueError(f"bag_name: label must be a str, got {type(label).__name__}")
    clean = re.sub(r"[^A-Za-z0-9_-]+", "_", label).strip("_") or "run"
    try:
        stamp = time.strftime('%Y%m%d-%H%M%S', time.localtime(start))
    except (OverflowError, OSError):  # beyond the platform's time_t
        raise ValueError(f"bag_name: start {start!r} is not a time this system can show") from None
    return f"{stamp}_{clean}.bag"


# ---------------------------------------------------------------- XML-RPC with a bound


def _proxy(uri: str) -> xmlrpc.client.ServerProxy:
    return bounded_proxy(uri, _XMLRPC_TIMEOUT)


def _bus_info(uri: str) -> list | None:
    """A node's getBusInfo rows, or None if it does not answer."""
    try:
        code, _, rows = _proxy(uri).getBusInfo("/tms_recorder_probe")
    except (OSError, xmlrpc.client.Error, http.client.HTTPException):
        return None
    return rows if code == 1 else None


def _master(caller: str, master_uri: str):
    import rosgraph  # Debian's; imported late so the pure helpers work without ROS

    master = rosgraph.Master(caller, master_uri=master_uri)
    master.handle = _proxy(master_uri)  # rosgraph's own proxy has no timeout
    return master


# ---------------------------------------------------------------- process group


def _group_alive(pgid: int) -> list[int]:
    """Pids of the non-zombie processes in process group ``pgid``."""
    alive = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        # "pid (comm) state ppid pgrp ...": comm may hold spaces and parentheses
        fields = stat[stat.rfind(")") + 2:].split()
        if len(fields) > 2 and int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            alive.append(int(entry.name))
    return alive


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


# ---------------------------------------------------------------- log noise

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
# what the Debian 1.15.15 wrapper prints when it gets SIGINT (ros_comm #2235): its handler calls
# the previous handler, SIG_IGN (TypeError) or Python's default one (KeyboardInterrupt)
_WRAPPER_NOISE = ("TypeError: 'Handlers' object is not callable", "KeyboardInterrupt")
# roscpp INFO lines, and its note while it waits for the sim's first /clock
_HARMLESS = re.compile(r"\[ ?INFO\]|\[ ?WARN\] \[[0-9.]+\]: /use_sim_time set to true and no clock")


def filter_log(text: str) -> str:
    """``text`` (a recorder log) without the harmless lines: roscpp INFO lines, the wait for the
    first /clock and the wrapper's traceback on SIGINT. What is left is worth a look."""
    if not isinstance(text, str):
        raise TypeError(f"filter_log: a log is a string, got {type(text).__name__}")
    out: list[str] = []
    block: list[str] = []
    for raw in text.splitlines():
        line = _ANSI.sub("", raw).rstrip()
        if block:
            block.append(line)
            if line and not line[0].isspace():  # the exception line ends a traceback
                if line not in _WRAPPER_NOISE:
                    out.extend(block)
                block = []
            continue
        if line.startswith("Traceback (most recent call last):"):
            block = [line]
        elif line and not _HARMLESS.match(line):
            out.append(line)
    out.extend(block)
    return "\n".join(out)


# ---------------------------------------------------------------- reading bags


def bag_summary(path: Path) -> tuple[int, float | None, float | None]:
    """(messages, start, end) of a closed bag, times in s (bag time); start/end None if empty.
    Raises ValueError naming the file if it cannot be read."""
    import rosbag  # Debian's python3-rosbag

    try:
        with rosbag.Bag(str(path), "r") as bag:
            n = bag.get_message_count()
            if n == 0:
                return 0, None, None
            return n, bag.get_start_time(), bag.get_end_time()
    except Exception as ex:  # noqa: BLE001 - a damaged bag raises all sorts (struct, unicode...)
        raise ValueError(f"{path}: cannot be read as a bag: {type(ex).__name__}: {ex}") from ex


# ---------------------------------------------------------------- repair


@dataclass
class RepairReport:
    """Outcome of repairing one ``.bag.active``."""

    original: Path
    repaired: Path | None  # the readable bag made from it (None if it could not be repaired)
    ok: bool
    messages: int = 0
    start: float | None = None  # bag time of the first / last recovered message, s
    end: float | None = None
    message: str = ""
    salvaged: int = 0  # records (messages, connections) taken from the unclosed last chunk

    @property
    def span(self) -> float:
        """Seconds between the first and the last recovered message."""
        return (self.end - self.start) if self.start is not None and self.end is not None else 0.0


_MAGIC = b"#ROSBAG V2.0\n"
_OP_MSG, _OP_INDEX, _OP_CHUNK, _OP_CONN = 0x02, 0x04, 0x05, 0x07
_MAX_HEADER = 1 << 20  # a record header this long is garbage, not a bag
# an unclosed bag with no record yet: magic, 4 KB file header record, one empty chunk header
_EMPTY_ACTIVE = 4117 + 64


def _record_at(buf: memoryview, pos: int) -> tuple[dict[bytes, tuple[int, bytes]], int, int] | None:
    """The record at ``pos``: ({field: (offset of its value, value)}, data offset, data length),
    or None if it is not complete in ``buf`` (or not a record)."""
    end = len(buf)
    if pos + 4 > end:
        return None
    hlen = int.from_bytes(buf[pos:pos + 4], "little")
    hstart = pos + 4
    if hlen > _MAX_HEADER or hstart + hlen + 4 > end:
        return None
    fields: dict[bytes, tuple[int, bytes]] = {}
    p = hstart
    while p < hstart + hlen:
        if p + 4 > hstart + hlen:
            return None
        flen = int.from_bytes(buf[p:p + 4], "little")
        field = bytes(buf[p + 4:p + 4 + flen])
        if p + 4 + flen > hstart + hlen or b"=" not in field:
            return None
        name = field.split(b"=", 1)[0]
        fields[name] = (p + 4 + len(name) + 1, field[len(name) + 1:])
        p += 4 + flen
    dlen = int.from_bytes(buf[hstart + hlen:hstart + hlen + 4], "little")
    dstart = hstart + hlen + 4
    if dstart + dlen > end:
        return None
    return fields, dstart, dlen


def _record(fields: dict[bytes, bytes], data: bytes) -> bytes:
    # fields sorted by name, as rosbag's C++ writer does: rosbags' reader assumes every index
    # record has the field layout of the first one it reads
    header = b"".join(len(k + b"=" + v).to_bytes(4, "little") + k + b"=" + v
                      for k, v in sorted(fields.items()))
    return len(header).to_bytes(4, "little") + header + len(data).to_bytes(4, "little") + data


def close_open_chunk(path: Path) -> int:
    """Make the chunk ``rosbag record`` left open in ``path`` (an unclosed bag; modified in
    place, so pass a copy) readable by ``rosbag reindex``; return the records kept from it.

    The recorder writes each message into the file as it arrives, but the chunk's header says
    size 0 until the chunk is closed, and reindex drops a chunk of size 0. Here the complete
    connection and message records after that header are counted, the header's two sizes are set
    to their length and a trailing partial record is cut off. Returns 0 (file unchanged) when
    there is no open chunk or anything does not look like a bag written by rosbag record.
    """
    if not isinstance(path, str | os.PathLike):  # open(True) would open, then close, fd 1
        raise TypeError(f"close_open_chunk: a path is a str or Path, got {type(path).__name__}")
    with open(path, "r+b") as f:
        data = f.read()
        if not data.startswith(_MAGIC):
            return 0
        buf = memoryview(data)
        pos = len(_MAGIC)
        while True:
            rec = _record_at(buf, pos)
            if rec is None:
                return 0
            fields, dstart, dlen = rec
            op = fields.get(b"op", (0, b""))[1]
            if op == bytes([_OP_CHUNK]) and dlen == 0 and b"size" in fields \
                    and fields[b"size"][1] == bytes(4) \
                    and fields.get(b"compression", (0, b""))[1] == b"none":
                break  # the open chunk: its records follow its header
            pos = dstart + dlen
        kept, p = 0, dstart
        index: dict[bytes, list[bytes]] = {}  # conn -> entries (time, offset in the chunk)
        while True:
            inner = _record_at(buf, p)
            op = inner[0].get(b"op", (0, b""))[1] if inner else b""
            if op == bytes([_OP_MSG]):
                conn, stamp = inner[0].get(b"conn"), inner[0].get(b"time")
                if conn is None or stamp is None or len(conn[1]) != 4 or len(stamp[1]) != 8:
                    break
                index.setdefault(conn[1], []).append(stamp[1] + (p - dstart).to_bytes(4, "little"))
            elif op != bytes([_OP_CONN]):
                break
            kept += 1
            p = inner[1] + inner[2]
        if kept == 0:
            return 0
        size = (p - dstart).to_bytes(4, "little")
        f.seek(fields[b"size"][0])
        f.write(size)
        f.seek(dstart - 4)  # the chunk record's data length
        f.write(size)
        f.truncate(p)
        f.seek(p)
        # reindex wants the closed chunk's index records after it, as the recorder writes them
        for conn, entries in sorted(index.items()):
            f.write(_record({b"op": bytes([_OP_INDEX]), b"ver": (1).to_bytes(4, "little"),
                             b"conn": conn, b"count": len(entries).to_bytes(4, "little")},
                            b"".join(entries)))
    return kept


def _free_name(folder: Path, stem: str) -> Path:
    target = folder / f"{stem}.bag"
    n = 1
    while target.exists():
        target = folder / f"{stem}_recovered{'' if n == 1 else n}.bag"
        n += 1
    return target


def _open_by(path: Path) -> list[int]:
    """Pids of the processes that hold ``path`` open (a live recorder must not be repaired)."""
    try:
        want = str(path.resolve())
    except OSError:
        return []
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            for fd in (entry / "fd").iterdir():
                if os.readlink(fd) == want:
                    pids.append(int(entry.name))
                    break
        except OSError:
            continue
    return pids


def repair_one(active: Path, timeout: float = 120.0,
               reason: str = "bag was not closed: the recorder was killed or crashed",
               env: dict | None = None) -> RepairReport:
    """Repair one ``<name>.bag.active`` into ``<name>.bag`` with ``rosbag reindex``.

    ``rosbag reindex x.bag.active`` would reindex in place and keep a copy named
    ``x.bag.orig.active``; with ``--output-dir D`` it copies the file to ``D/x.bag.active`` and
    reindexes the copy (dropping the chunk the recorder left open: it truncates after the last
    closed one). Its exit code is 0 even when it fails (it prints ``ERROR ...``), so the result
    is checked by reading it. Here: copy the bag into a hidden folder beside it, close its open
    chunk (``close_open_chunk``), reindex that into a second folder, check that the result reads,
    move it to ``<name>.bag`` (``<name>_recovered.bag`` if that exists) and only then delete the
    ``.bag.active`` (needs up to 3x its size on disk meanwhile). A file reindex cannot read is
    renamed ``<name>.bag.broken`` (kept: it may still hold data; not retried at every start). On
    a timeout the ``.bag.active`` stays as it was.
    """
    active = Path(active)
    name = active.name
    if not name.endswith(".bag.active"):
        raise ValueError(f"repair: {active} does not end in .bag.active")
    stem = name[: -len(".bag.active")]
    if not active.is_file():
        return RepairReport(active, None, False, message=f"{active}: no such file")
    holders = _open_by(active)
    if holders:
        return RepairReport(active, None, False, message=(
            f"skipped {name}: still open by pid {', '.join(map(str, holders))} "
            "(a recorder is writing it)"))
    broken = active.with_name(f"{stem}.bag.broken")
    try:
        with open(active, "rb") as f:
            head = f.read(len(_MAGIC))
    except OSError as ex:
        return RepairReport(active, None, False, message=f"could not repair {name}: {ex}")
    if head != _MAGIC:
        os.replace(active, broken)
        what = "it is empty" if not head else "it does not start with '#ROSBAG V2.0'"
        return RepairReport(active, None, False, message=(
            f"could not repair {name}: not a ROS bag ({what}); kept as {broken.name}"))
    work = active.parent / f".reindex-{stem}-{os.getpid()}"
    shutil.rmtree(work, ignore_errors=True)
    deadline = time.monotonic() + timeout
    try:
        work.mkdir()
        copy = work / name
        shutil.copyfile(active, copy)
        try:
            salvaged = close_open_chunk(copy)
        except OSError:
            salvaged = 0
        summary, out, errors = _reindex(copy, work / "out", deadline, env)
        if summary is None and salvaged:
            # closing the open chunk did not give a readable bag: plain reindex of the original
            salvaged = 0
            summary, out, errors = _reindex(active, work / "plain", deadline, env)
        if summary is None and errors is None:
            return RepairReport(active, None, False, message=(
                f"could not repair {name}: rosbag reindex did not finish within {timeout:.0f} s;"
                f" left as it was (try `rosbag reindex {active}` by hand)"))
        if summary is not None and summary[0] == 0 and not salvaged \
                and active.stat().st_size > _EMPTY_ACTIVE:
            # reindex "succeeded" but found nothing in a file that holds more than headers
            summary, errors = None, "no chunk rosbag reindex could read"
        # bagdata.salvage reads it record by record: a cut inside a chunk, a damaged header or
        # index make rosbag reindex give up or drop a chunk; the repair that keeps more wins
        rescued = _salvage(active, work / "salvaged" / f"{stem}.bag")
        if rescued is not None and (summary is None or rescued[0][0] > summary[0]):
            how = ("rosbag reindex could not read it" if summary is None else
                   f"rosbag reindex kept {summary[0]} messages")
            (summary, out), salvaged = rescued, rescued[0][0]
            reason += f"; {how}, salvaged record by record"
        if summary is None:
            os.replace(active, broken)
            errors = (errors or "").replace(str(work / "out" / name), str(active)).replace(
                str(work / "plain" / name), str(active)).replace(str(work / name), str(active))
            return RepairReport(active, None, False, message=(
                f"could not repair {name}: {errors}; kept as {broken.name}"))
        target = _free_name(active.parent, stem)
        os.replace(out, target)
        active.unlink()
        n, t0, t1 = summary
        span = (t1 - t0) if n else 0.0
        return RepairReport(active, target, True, n, t0, t1, salvaged=salvaged, message=(
            f"recovered {target.name}: {n} messages, {span:.1f} s ({reason})"))
    except OSError as ex:
        return RepairReport(active, None, False, message=(
            f"could not repair {name}: {ex}; left as it was"))
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _salvage(src: Path, out: Path) -> tuple[tuple[int, float | None, float | None], Path] | None:
    """``bagdata.salvage`` of ``src`` into ``out``: (summary, out) if it recovered messages
    that Debian's rosbag reads back, else None."""
    from tms_bringup.bagdata import BagError, salvage

    try:
        out.parent.mkdir(exist_ok=True)
        if salvage(src, out).messages == 0:
            return None
        return bag_summary(out), out
    except (BagError, ValueError, OSError):
        return None


def _reindex(src: Path, outdir: Path, deadline: float, env: dict | None
             ) -> tuple[tuple[int, float | None, float | None] | None, Path, str | None]:
    """``rosbag reindex --output-dir outdir src`` and read the result: (summary or None, output
    path, error text; None on a timeout)."""
    outdir.mkdir()
    out = outdir / src.name
    try:
        proc = subprocess.run(
            ["rosbag", "reindex", "-q", "--output-dir", str(outdir), str(src)],
            capture_output=True, text=True, timeout=max(0.1, deadline - time.monotonic()),
            env=env, stdin=subprocess.DEVNULL,
            start_new_session=True)  # a Ctrl-C of the bringup must not cut a repair short
    except subprocess.TimeoutExpired:
        return None, out, None
    # its exit code is 0 even when it fails: look for its ERROR lines and read what it wrote
    errors = "; ".join(x.strip() for x in (proc.stderr + proc.stdout).splitlines()
                       if "ERROR" in x or "Error" in x)
    if proc.returncode != 0 and not errors:
        errors = f"rosbag reindex exited with {proc.returncode}: {proc.stderr.strip()}"
    if errors:
        return None, out, errors
    if not out.is_file():
        return None, out, "rosbag reindex wrote no output"
    try:
        return bag_summary(out), out, ""
    except ValueError as ex:
        return None, out, str(ex)


def find_active(folder: Path) -> list[Path]:
    """``*.bag.active`` in ``folder`` and its direct subfolders, sorted."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(set(folder.glob("*.bag.active")) | set(folder.glob("*/*.bag.active")))


def repair_active(folder: Path, timeout: float = 120.0,
                  env: dict | None = None) -> list[RepairReport]:
    """Repair every leftover ``.bag.active`` in ``folder`` (and one level of subfolders); one
    report each (``timeout`` is per file). Nothing that holds data is deleted."""
    return [repair_one(p, timeout=timeout, env=env) for p in find_active(folder)]


# ---------------------------------------------------------------- recorder


@dataclass
class StopReport:
    """Outcome of stopping a recorder."""

    path: Path  # the bag (repaired if the recorder left it open; .broken if that failed)
    clean: bool  # closed by the recorder itself on SIGINT
    messages: int = 0
    duration: float = 0.0  # s between first and last message (bag time)
    repaired: bool = False
    message: str = ""
    log: Path | None = None  # kept only when it holds more than the known noise


class Recorder:
    """One ``rosbag record`` process writing ``bag_path``, in a process session of its own."""

    def __init__(self, bag_path: Path, topics: list[str], *, node_name: str = DEFAULT_NODE_NAME,
                 chunksize_kb: int = DEFAULT_CHUNKSIZE_KB, env: dict | None = None) -> None:
        self.bag_path = Path(bag_path)
        if self.bag_path.suffix != ".bag":
            raise ValueError(f"Recorder: bag path {self.bag_path} must end in .bag "
                             "(rosbag record would append it)")
        if isinstance(topics, str) or not topics:
            raise ValueError("Recorder: topics must be a non-empty list of topic names")
        for t in topics:
            if not isinstance(t, str) or not _TOPIC.match(t):
                raise ValueError(f"Recorder: topic {t!r} is not an absolute ROS topic name")
        self.topics = sorted(set(topics))
        _check_name(node_name, "Recorder node_name")
        if isinstance(chunksize_kb, bool) or not isinstance(chunksize_kb, int) \
                or chunksize_kb <= 0:
            raise ValueError(f"Recorder: chunksize_kb must be a positive int, got {chunksize_kb!r}")
        self.chunksize_kb = chunksize_kb
        self.env = dict(os.environ if env is None else env)
        ns = self.env.get("ROS_NAMESPACE", "").strip("/")
        self.node = f"/{ns}/{node_name}" if ns else f"/{node_name}"
        self.log_path = self.bag_path.with_name(self.bag_path.name + ".log")
        self.active_path = self.bag_path.with_name(self.bag_path.name + ".active")
        self._proc: subprocess.Popen | None = None
        self._log = None
        self._first = self.bag_path  # later parts after a restart are named from it
        # the bags of the parts that ended before the current one (a restart after a death)
        self.segments: list[Path] = []
        self.restarts = 0
        self._lock = threading.RLock()  # the watch and stop() never handle the process together
        self._stopping = threading.Event()
        self._watch: threading.Thread | None = None
        self._dead: Path | None = None  # the bag of the part whose recorder died

    # -- state

    @property
    def pid(self) -> int | None:
        """Pid of the ``rosbag`` wrapper (= the process group of the recorder)."""
        return self._proc.pid if self._proc else None

    @property
    def running(self) -> bool:
        """Whether any process of the recorder's group still runs."""
        return self._proc is not None and bool(self._alive())

    def alive(self) -> bool:
        """Whether the recorder still records: its ``rosbag`` wrapper runs (it ends right after
        the recorder it started), or else any process of its group does. False before start()."""
        if self._proc is None:
            return False
        if self._proc.poll() is None:
            return True
        return bool(_group_alive(self._proc.pid))

    @property
    def watching(self) -> bool:
        """Whether the watch (see :meth:`watch`) is on: False before it, after ``stop()``, and
        once it gave up restarting a recorder that died."""
        return self._watch is not None and self._watch.is_alive()

    def _alive(self) -> list[int]:
        if self._proc is None:
            return []
        self._proc.poll()  # reap the wrapper so it does not count as alive
        return _group_alive(self._proc.pid)

    def _gone_within(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while self._alive():
            if time.monotonic() >= end:
                return False
            time.sleep(0.02)
        return True

    def _master_uri(self) -> str:
        uri = self.env.get("ROS_MASTER_URI")
        if not uri:
            raise RuntimeError("Recorder: ROS_MASTER_URI is not set")
        return uri

    # -- start

    def start(self) -> None:
        """Start ``rosbag record`` (returns at once; see ``wait_subscribed``)."""
        if self._proc is not None:
            raise RuntimeError(f"Recorder for {self.bag_path} was already started")
        self._master_uri()
        for p in (self.bag_path, self.active_path):
            if p.exists():
                raise FileExistsError(f"Recorder: {p} exists already; not overwriting it")
        self.bag_path.parent.mkdir(parents=True, exist_ok=True)
        self._forget_dead_node()  # a recorder of this name killed earlier (by a crash)
        cmd = ["rosbag", "record", "-O", str(self.bag_path), f"--chunksize={self.chunksize_kb}",
               f"__name:={self.node.rsplit('/', 1)[1]}", *self.topics]
        self._log = open(self.log_path, "ab")  # noqa: SIM115 - the child writes it until stop()
        try:
            self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self._log,
                                          stderr=subprocess.STDOUT, env=self.env,
                                          start_new_session=True)
        except OSError as ex:
            self._log.close()
            raise RuntimeError(f"Recorder: cannot run rosbag record: {ex}") from ex

    # -- waits

    def wait_subscribed(self, timeout: float) -> list[str]:
        """Wait (at most ``timeout`` s) until the master lists the recorder as a subscriber of
        every topic; return the topics it does not yet (all of them if it died)."""
        deadline = time.monotonic() + timeout
        missing = list(self.topics)
        master = _master("/tms_recorder_probe", self._master_uri())
        while True:
            try:
                _, subs, _ = master.getSystemState()
                mine = {topic for topic, nodes in subs if self.node in nodes}
                missing = [t for t in self.topics if t not in mine]
            except Exception:  # noqa: BLE001 - master not up yet or busy: try again
                pass
            if not missing or time.monotonic() >= deadline or not self.running \
                    or self._stopping.is_set():
                return missing
            time.sleep(0.05)

    def unconnected(self, timeout: float) -> list[str]:
        """Wait (at most ``timeout`` s) until every publisher (registered at the master) of every
        recorded topic is connected to the recorder; return ``"topic <- /node"`` for those
        still missing. A publisher whose slave API does not answer (a dead node left registered
        at the master, or a hung one) is skipped: it cannot publish.

        Publishers come from the master (getSystemState, lookupNode). Both ends are asked with
        the slave API ``getBusInfo``, rows ``[id, peer, 'i' | 'o', transport, topic, connected,
        info]``: the recorder (roscpp) must have an inbound row whose peer is the publisher's
        XML-RPC URI, and the publisher an outbound row whose peer is the recorder's name.
        Measured: the recorder's row alone is not enough; roscpp lists the link (and reports
        connected=True, a constant) as soon as it starts connecting, and in about 1 run of 4 the
        publisher's first message was then lost. rospy and roscpp publishers list a subscriber
        once they have answered its header; what they publish after that reaches it.
        """
        deadline = time.monotonic() + timeout
        master = _master("/tms_recorder_probe", self._master_uri())
        missing = ["(recorder) <- master: not asked yet"]
        while True:
            try:
                missing = self._missing_connections(master)
            except Exception as ex:  # noqa: BLE001 - node/master not reachable yet
                missing = [f"(recorder) <- master: {ex}"]
            if not missing or time.monotonic() >= deadline or not self.running:
                return missing
            time.sleep(0.05)

    def _missing_connections(self, master) -> list[str]:
        pubs, _, _ = master.getSystemState()
        wanted = set(self.topics)
        mine = _bus_info(master.lookupNode(self.node))
        if mine is None:
            raise RuntimeError(f"{self.node} does not answer getBusInfo")
        inbound = {(row[4], row[1]) for row in mine if row[2] == "i"}
        nodes: dict[str, tuple[str, list | None] | None] = {}  # node -> (uri, its bus info)
        missing = []
        for topic, publishers in pubs:
            if topic not in wanted:
                continue
            for node in publishers:
                if node == self.node:
                    continue  # its own /rosout: roscpp does not subscribe to itself
                if node not in nodes:
                    try:
                        uri = master.lookupNode(node)
                        nodes[node] = (uri, _bus_info(uri))
                    except Exception:  # noqa: BLE001 - gone since getSystemState
                        nodes[node] = None
                if nodes[node] is None:
                    continue
                uri, theirs = nodes[node]
                if theirs is None:
                    # dead but still registered (killed with SIGKILL), or hung: it publishes
                    # nothing the recorder could miss; waiting for it would only stall startup
                    continue
                if (topic, uri) not in inbound or not any(
                        row[2] == "o" and row[4] == topic and row[1] == self.node
                        for row in theirs):
                    missing.append(f"{topic} <- {node}")
        return sorted(missing)

    # -- watch

    def watch(self, report: Callable[[str], None], *, interval: float = 0.5,
              restart: bool = True, max_restarts: int = 3,
              subscribe_timeout: float = 10.0) -> None:
        """Watch the started recorder from a daemon thread until ``stop()``.

        When it dies on its own (killed, crashed) its bag is repaired at once and ``report`` gets
        the repair's line (``recovered <bag>: ...``); with ``restart`` a new ``rosbag record``
        then continues in ``<stem>_2.bag`` (``_3`` ...; at most ``max_restarts`` times) and
        ``report`` gets a second line, so the rest of the run is recorded too. What was
        published between the death and the new recorder's subscription is in no bag.
        Detection takes at most ``interval`` s (plus a /proc scan of the recorder's group).
        """
        if self._proc is None:
            raise RuntimeError(f"Recorder for {self.bag_path}: watch() before start()")
        if self._watch is not None:
            raise RuntimeError(f"Recorder for {self.bag_path} is already watched")
        if not interval > 0:
            raise ValueError(f"Recorder.watch: interval must be > 0, got {interval!r}")

        def say(text: str) -> None:
            try:
                report(text)
            except Exception:  # noqa: BLE001 - a failing reporter must not end the watch
                pass

        def run() -> None:
            while not self._stopping.wait(interval):
                with self._lock:
                    if self._stopping.is_set() or self.alive():
                        continue
                    text = self._repair_dead()
                say(text)  # first: the repair is what matters, the restart takes a while
                if not restart:
                    return
                if self.restarts >= max_restarts:
                    say(f"the recorder died {self.restarts + 1} times; not restarting it: the "
                        "rest of this run is not recorded")
                    return
                with self._lock:
                    if self._stopping.is_set():
                        return
                    text, going = self._restart(subscribe_timeout)
                say(text)
                if not going:
                    return

        self._watch = threading.Thread(target=run, name=f"watch {self.node}", daemon=True)
        self._watch.start()

    def _repair_dead(self) -> str:
        """The recorder died: close its log, repair its bag; the line that says so."""
        self._close_log()
        # the wrapper's exit code says nothing (it exits 0 whatever ended its recorder)
        dead = self._finish("died")
        self._report_log(dead)
        if dead.path.name.endswith(".bag"):
            self.bag_path = dead.path  # what stop() reports if no new part starts
        self._dead = dead.path
        return dead.message

    def _restart(self, subscribe_timeout: float) -> tuple[str, bool]:
        """A new ``rosbag record`` into the next part's bag; (the line that says so, ok?)."""
        prev, dead = self._proc, self._dead
        self.segments.append(dead)
        self.restarts += 1
        n = self.restarts + 1
        while True:
            part = self._first.with_name(f"{self._first.stem}_{n}.bag")
            if not (part.exists() or part.with_name(part.name + ".active").exists()):
                break
            n += 1
        self.bag_path, self._proc = part, None
        self.active_path = part.with_name(part.name + ".active")
        self.log_path = part.with_name(part.name + ".log")
        try:
            self.start()
        except (OSError, RuntimeError) as ex:
            self.segments.pop()
            self.bag_path, self._proc = dead, prev
            return f"cannot restart the recorder: {ex}", False
        missing = self.wait_subscribed(subscribe_timeout)
        if not self.alive():
            return f"the restarted recorder for {part.name} died at once", False
        if missing:
            return (f"recorder restarted: recording on in {part.name}, but not yet subscribed "
                    f"to {', '.join(missing)}"), True
        return f"recorder restarted: recording on in {part.name}", True

    def _forget_dead_node(self) -> None:
        """Drop the dead recorder's registrations at the master: a new node of the same name
        makes the master call the old address, which the OS may have given to another node."""
        try:
            master = _master(self.node, self._master_uri())
            api = master.lookupNode(self.node)
        except Exception:  # noqa: BLE001 - not registered (or no master): nothing to drop
            return
        try:
            code, _, name = _proxy(api).getName("/tms_recorder_probe")
            if code == 1 and name == self.node:
                return  # it answers as itself: alive (a new one replaces it the ROS way)
        except (OSError, xmlrpc.client.Error, http.client.HTTPException):
            pass  # dead; or its port now belongs to another node, which must not be shut down
        try:
            pubs, subs, srvs = master.getSystemState()
            for topic, nodes in subs:
                if self.node in nodes:
                    master.unregisterSubscriber(topic, api)
            for topic, nodes in pubs:
                if self.node in nodes:
                    master.unregisterPublisher(topic, api)
            for srv, nodes in srvs:
                if self.node in nodes:
                    master.unregisterService(srv, master.lookupService(srv))
        except Exception:  # noqa: BLE001 - best effort: the master copes with a stale entry
            pass

    def _close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    # -- stop

    def stop(self, timeout: float = 10.0) -> StopReport:
        """SIGINT the recorder (it closes the bag), escalate to SIGTERM / SIGKILL if it does not
        end within ``timeout`` s, repair a ``.bag.active`` left behind, report. Ends the watch."""
        self._stopping.set()
        with self._lock:
            report = self._stop(timeout)
        if self._watch is not None and self._watch is not threading.current_thread():
            self._watch.join(5.0)
        if self.segments:
            report.message += (f"; earlier part{'s' if len(self.segments) > 1 else ''} "
                               f"(the recorder died): {', '.join(p.name for p in self.segments)}")
        return report

    def _stop(self, timeout: float) -> StopReport:
        if self._proc is None:
            return StopReport(self.bag_path, False, message=(
                f"recorder for {self.bag_path.name} was never started"))
        how = "interrupted"
        pgid = self._proc.pid
        if self._alive():
            _signal_group(pgid, signal.SIGINT)  # the recorder closes the bag on SIGINT
            if not self._gone_within(timeout):
                how = "terminated"  # a second chance: it closes the bag on SIGTERM too
                _signal_group(pgid, signal.SIGTERM)
                if not self._gone_within(3.0):
                    how = "killed"
                    _signal_group(pgid, signal.SIGKILL)
                    self._gone_within(3.0)
        elif self._dead is not None and self._dead == self.bag_path:
            how = "died while recording; its bag was repaired then"  # by the watch
        else:
            how = f"exited by itself (code {self._proc.returncode})"
        if self._proc.poll() is None:
            try:
                self._proc.wait(1.0)
            except subprocess.TimeoutExpired:
                pass
        self._close_log()
        report = self._finish(how)
        self._report_log(report)
        return report

    def _finish(self, how: str) -> StopReport:
        if self.active_path.exists():
            reason = {"interrupted": "bag was not closed by the recorder",
                      "terminated": "bag was not closed: the recorder ignored SIGINT",
                      "killed": "bag was not closed: the recorder was killed",
                      "died": "bag was not closed: rosbag record died while recording"}.get(
                how, f"bag was not closed: the recorder {how}")
            rep = repair_one(self.active_path, reason=reason, env=self.env)
            if rep.ok:
                return StopReport(rep.repaired, False, rep.messages, rep.span, True, rep.message)
            broken = self.bag_path.with_name(self.bag_path.name + ".broken")
            left = broken if broken.exists() and not self.active_path.exists() \
                else self.active_path
            return StopReport(left, False, message=rep.message)
        if not self.bag_path.exists():
            return StopReport(self.bag_path, False, message=(
                f"recorder {how} and left no bag at {self.bag_path}"))
        try:
            n, t0, t1 = bag_summary(self.bag_path)
        except ValueError as ex:
            return StopReport(self.bag_path, False, message=str(ex))
        dur = (t1 - t0) if n else 0.0
        clean = how == "interrupted"
        text = f"{self.bag_path.name}: {n} messages, {dur:.1f} s"
        if not clean:
            text += f" (recorder {how})"
        return StopReport(self.bag_path, clean, n, dur, False, text)

    def _report_log(self, report: StopReport) -> None:
        try:
            rest = filter_log(self.log_path.read_text(errors="replace"))
        except OSError:
            return
        if report.clean and not rest.strip():
            self.log_path.unlink(missing_ok=True)
            return
        report.log = self.log_path
        if rest.strip():
            report.message += f"; recorder output in {self.log_path}"
