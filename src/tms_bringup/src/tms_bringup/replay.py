"""``rosrun tms_bringup replay <bag> [<bag> ...]``: rebuild a recorded run's DB from its sensing.

For each bag: a fresh DB (seeded like the original) with the sensing nodes (``tms_replay.launch``:
tms_db_manager, tms_ss_vicon, tms_ss_ic, on sim time) on a master of the replay's own, then
``rosbag play --clock`` of the bag. The DB's poses are rebuilt by sensing from the recorded VICON,
odometry and objects; the recorded writes of the other writers (robot planning's bookkeeping:
an object now held, then handed over) are re-sent at their recorded times. The run's task
timeline is printed as it plays. At the end the replayed DB is compared with the state the
original run left (its recorded writes applied in order): poses to 1 mm and 0.1 deg, place and
state exactly. Exits 0 if every bag's state matched, 1 if one did not, 2 for unusable input (one
line per bag saying what is wrong with it; ``--repair`` recovers what a truncated, unindexed or
damaged bag still holds into ``<stem>.repaired.bag`` and replays that).
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tms_bringup.bagdata import BagError, check_bag, repaired_name, salvage

# BagError kinds that mean "a bag, but damaged" (the message says how)
_DAMAGED = ("header", "unindexed", "truncated", "index", "data")
# writers whose DB writes a replay rebuilds itself (from the recorded sensor topics)
SENSING_NODES = ("/tms_ss_vicon", "/tms_ss_ic")
NOT_PLAYED = ("/tms_db_data", "/clock", "/rosout", "/rosout_agg")


class ReplayError(Exception):
    """A bag that cannot be replayed; the message names the file and the reason."""


@dataclass
class RecordedRun:
    """What the replay needs from a bag."""

    path: Path
    start: float
    end: float
    topics: list[str]
    writes: list[tuple[float, str, list[dict[str, Any]]]] = field(default_factory=list)
    note: str = ""  # what --repair did ('' if the bag was read as it is)

    @property
    def duration(self) -> float:
        return self.end - self.start


def _problem(exc: BagError) -> ReplayError:
    if exc.kind in _DAMAGED:
        fix = f"; {exc.fix}" if exc.fix else ""
        return ReplayError(f"{exc.path}: not a readable ROS 1 bag: {exc.problem}{fix}")
    return ReplayError(str(exc))


def load_recorded(path: Path, repair: bool = False) -> RecordedRun:
    """Topics, time span and DB writes (bag time, writer, records) of a bag (rosbag API).
    ReplayError naming the file and what is wrong; with ``repair`` a damaged bag is first
    recovered into ``repaired_name(path)`` (``bagdata.salvage``) and that is read."""
    path = Path(path)
    note = ""
    if path.name.endswith(".active") and path.is_file() and not repair:
        raise ReplayError(f"{path}: the recording was not closed; run the bringup once (it "
                          f"repairs such files), `rosbag reindex` it, or pass --repair")
    try:
        check_bag(path)
    except BagError as exc:
        if not (repair and exc.repairable):
            raise _problem(exc) from None
        out = repaired_name(path)
        try:
            done = salvage(path, out)
            check_bag(out)
        except BagError as err:
            raise ReplayError(f"{path}: {exc.problem}; --repair failed: {err.problem}") from None
        note = f"{path}: {exc.problem}; {done.summary()}"
        path = out
    try:
        run = _read_recorded(path)
    except ReplayError:
        raise
    except Exception as exc:  # noqa: BLE001 - rosbag's reader raises all sorts on bad data
        raise ReplayError(f"{path}: not a readable ROS 1 bag ({type(exc).__name__}: "
                          f"{exc})") from None
    run.note = note
    return run


def _read_recorded(path: Path) -> RecordedRun:
    import rosbag

    from tms_db.client import to_record

    with rosbag.Bag(str(path)) as bag:
        info = bag.get_type_and_topic_info()
        topics = sorted(info.topics)
        if "/tms_ts/task_status" not in topics and not any(
                t.startswith("/vicon/") for t in topics):
            raise ReplayError(f"{path}: no ROS-TMS topics in this bag (it has "
                              f"{', '.join(topics[:6]) or 'no topics'})")
        if bag.get_message_count() == 0:
            raise ReplayError(f"{path}: the bag holds no messages")
        run = RecordedRun(path, bag.get_start_time(), bag.get_end_time(), topics)
        for _topic, msg, t, header in bag.read_messages(
                topics=["/tms_db_data"], return_connection_header=True):
            caller = header.get("callerid", b"")
            if isinstance(caller, bytes):  # rosbag gives header values as bytes
                caller = caller.decode(errors="replace")
            run.writes.append((t.to_sec(), caller, [to_record(m) for m in msg.tmsdb]))
        return run


class Timeline:
    """Prints the run's task status and subtask events as they are played."""

    def __init__(self, rospy, out=sys.stdout) -> None:
        from tms_msg_ts.msg import SubtaskEvent, TaskStatus
        from tms_ur.cli import describe_event, describe_status

        self.describe_status, self.describe_event = describe_status, describe_event
        self.out = out
        self.lines = 0
        self.subs = [
            rospy.Subscriber("/tms_ts/task_status", TaskStatus, self._status, queue_size=1000),
            rospy.Subscriber("/tms_ts/subtask_event", SubtaskEvent, self._event,
                             queue_size=1000)]

    def _print(self, stamp, text: str) -> None:
        self.lines += 1
        print(f"  {stamp.to_sec():8.2f} s  {text.strip()}", file=self.out, flush=True)

    def _status(self, msg) -> None:
        self._print(msg.header.stamp, f"{self.describe_status(msg)} "
                    f"(task {msg.task_id} {msg.task_name}, robot {msg.robot_id})")

    def _event(self, msg) -> None:
        self._print(msg.header.stamp, f"run {msg.run_id}: {self.describe_event(msg)}")

    def close(self) -> None:
        for s in self.subs:
            s.unregister()


class WriteForwarder:
    """Re-sends the recorded DB writes of non-sensing writers when sim time reaches them."""

    def __init__(self, rospy, writes: list[tuple[float, str, list[dict[str, Any]]]]) -> None:
        from tms_msg_db.msg import Tmsdb, TmsdbStamped

        self.rospy = rospy
        self.batches = [(t, TmsdbStamped(tmsdb=[Tmsdb(**r) for r in recs]))
                        for t, caller, recs in writes if caller not in SENSING_NODES]
        self.pub = rospy.Publisher("/tms_db_data", TmsdbStamped, queue_size=1000)
        self.sent = 0
        self._flush = threading.Event()
        self._thread = threading.Thread(target=self._run, name="replay writes", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        for t, msg in self.batches:
            while not self._flush.is_set() and self.rospy.get_time() < t:
                time.sleep(0.005)
            msg.header.stamp = self.rospy.Time.from_sec(t)
            self.pub.publish(msg)
            self.sent += 1

    def finish(self, timeout: float) -> None:
        """The bag ended: send what is left now (bounded)."""
        self._flush.set()
        self._thread.join(timeout)


def replay_one(rospy, run: RecordedRun, work: Path, rate: float, seed: str,
               timeout: float) -> bool:
    """Replay one bag on the current master; print the timeline and the comparison."""
    import roslaunch
    import roslaunch.parent
    import roslaunch.rlutil

    from tms_bringup.bringup import wait_for_services
    from tms_bringup.dbstate import apply_writes, compare, read_state

    expected, rejected = apply_writes((recs for _, _, recs in run.writes), seed or "")
    db_path = work / f"{run.path.stem}_replay_db.sqlite"
    for suffix in ("", "-wal", "-shm"):
        Path(f"{db_path}{suffix}").unlink(missing_ok=True)
    launch_file = roslaunch.rlutil.resolve_launch_arguments(["tms_bringup",
                                                             "tms_replay.launch"])[0]
    args = [f"db_path:={db_path}"] + ([f"seed_file:={seed}"] if seed else [])
    uuid = roslaunch.rlutil.get_or_generate_uuid(None, False)
    parent = roslaunch.parent.ROSLaunchParent(uuid, [(launch_file, args)])
    timeline = forwarder = None
    try:
        try:
            parent.start()
        except roslaunch.RLException as exc:
            raise ReplayError(f"cannot start the replay's nodes: {exc}") from None
        missing = wait_for_services(("/tms_db_reader",), 30.0)
        if missing:
            raise ReplayError("the replay's DB node did not come up")
        time.sleep(0.5)  # the sensing nodes subscribe before the first message is played
        timeline = Timeline(rospy)
        forwarder = WriteForwarder(rospy, run.writes)
        forwarder.start()
        topics = [t for t in run.topics if t not in NOT_PLAYED]
        print(f"replay: playing {run.path.name} ({run.duration:.1f} s of sim time, "
              f"{len(topics)} topics) at {rate:g}x", flush=True)
        cmd = ["rosbag", "play", "--clock", "-q", "-r", f"{rate:g}", str(run.path),
               "--topics", *topics]
        play = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                start_new_session=True)
        try:
            _, err = play.communicate(timeout=run.duration / rate + timeout)
        except subprocess.TimeoutExpired:
            os.killpg(play.pid, signal.SIGINT)
            play.wait(10)
            raise ReplayError(f"{run.path}: rosbag play did not finish in time") from None
        if play.returncode != 0:
            raise ReplayError(f"{run.path}: rosbag play failed: "
                              f"{err.decode(errors='replace').strip()[-500:]}")
        forwarder.finish(5.0)
        time.sleep(1.0)  # the DB node stores what sensing wrote last
    finally:
        if timeline is not None:
            timeline.close()
        parent.shutdown()
    result = compare(expected, read_state(db_path))
    print(f"replay: {run.path.name}: {len(run.writes)} recorded DB writes "
          f"({rejected} rejected then too), {forwarder.sent} re-sent from non-sensing writers",
          flush=True)
    print(f"replay: {result.summary()}", flush=True)
    return result.ok


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="replay", description=__doc__.splitlines()[0])
    p.add_argument("bags", nargs="+", help="bags recorded by the bringup")
    p.add_argument("--rate", type=float, default=5.0, help="playback rate (default 5x)")
    p.add_argument("--seed-file", default="", help="seed of the original DB (default: tms_db's)")
    p.add_argument("--work-dir", default="", help="where the replayed DBs go (default: temp)")
    p.add_argument("--current-master", action="store_true",
                   help="use ROS_MASTER_URI instead of a private master")
    p.add_argument("--timeout", type=float, default=120.0,
                   help="wall seconds beyond the bag's own duration before giving up")
    p.add_argument("--repair", action="store_true",
                   help="a truncated, unindexed (.bag.active) or damaged bag: recover what it "
                        "still holds into <stem>.repaired.bag beside it and replay that")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    if not (args.rate > 0):
        print("replay: --rate must be > 0", file=sys.stderr)
        return 2
    runs, bad = [], 0
    for b in args.bags:  # every bag checked before anything starts: one line per bad one
        try:
            runs.append(load_recorded(Path(b), repair=args.repair))
        except ReplayError as exc:
            print(f"replay: {exc}", file=sys.stderr)
            bad += 1
            continue
        if runs[-1].note:
            print(f"replay: {runs[-1].note}", flush=True)
    if bad:
        return 2
    work_tmp = None if args.work_dir else tempfile.TemporaryDirectory(prefix="tms_replay_")
    work = Path(args.work_dir or work_tmp.name)
    work.mkdir(parents=True, exist_ok=True)
    import roslaunch.parent
    import roslaunch.rlutil

    from tms_bringup.demo import free_port

    core = None
    try:
        if not args.current_master:
            os.environ["ROS_MASTER_URI"] = f"http://127.0.0.1:{free_port()}"
            os.environ.setdefault("ROS_HOSTNAME", "127.0.0.1")
            uuid = roslaunch.rlutil.get_or_generate_uuid(None, False)
            roslaunch.configure_logging(uuid)
            core = roslaunch.parent.ROSLaunchParent(
                uuid, [], is_core=True, port=int(os.environ["ROS_MASTER_URI"].rsplit(":", 1)[1]))
            core.start()
        import rosgraph

        rosgraph.Master("/tms_replay").setParam("/use_sim_time", True)
        import rospy

        rospy.init_node("tms_replay", anonymous=True, disable_signals=True)
        ok = True
        for run in runs:
            try:
                ok = replay_one(rospy, run, work, args.rate, args.seed_file,
                                args.timeout) and ok
            except ReplayError as exc:
                print(f"replay: {exc}", file=sys.stderr)
                ok = False
        return 0 if ok else 1
    except KeyboardInterrupt:
        return 130
    finally:
        if core is not None:
            core.shutdown()
        if work_tmp is not None:
            work_tmp.cleanup()
