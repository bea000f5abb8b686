"""Fault: the bringup's ``rosbag record`` is SIGKILLed in the middle of a run.

A task-scheduler bringup (DB + tms_ts_master, no simulator) records into a bag dir; robot
planning is the rp_cmd double of this test process, held so that the run is between its first
``rp_cmd`` call and its end when the recorder is killed. The run must still end (a defined
outcome), the scheduler must serve the next request, the journal must hold both runs, and the bag
must be repaired (by the running bringup's watch, at its stop, or by the next bringup on the same
bag dir, whichever comes first) into a bag that Debian's rosbag, ``rosbag info`` and rosbags read,
holding the messages published before the kill.

A second, smaller test kills a watched :class:`tms_bringup.recording.Recorder` directly: the
watch notices, repairs the bag and records on in a second part.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import threading
import time
import xmlrpc.client
from pathlib import Path

import figures
import pytest
from doubles.rp_double import RpCmdDouble
from rosutil import wait_for
from tms_system import StatusLog, TmsSystem, request

pytestmark = pytest.mark.faults

RECORDER = "/tms_recorder"  # the bringup's recorder node (recording.DEFAULT_NODE_NAME)
REPAIRED = ("recovered ", "could not repair ")  # how a repair is reported (recording.repair_one)


def _node_pid(node: str) -> int:
    """The pid of a node (here the ``record`` process behind a recorder): the master's
    lookupNode, then the node's own XML-RPC getPid."""
    import rosgraph

    api = rosgraph.Master("/test_faults_recorder").lookupNode(node)
    code, msg, pid = xmlrpc.client.ServerProxy(api).getPid("/test_faults_recorder")
    assert code == 1, msg
    return int(pid)


def _kill(pid: int) -> float:
    """SIGKILL ``pid``; wait (bounded) until it is gone; return the monotonic kill time."""
    os.kill(pid, signal.SIGKILL)
    killed = time.monotonic()

    def gone() -> bool:
        try:
            return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1][0] in "ZX"
        except OSError:
            return True

    wait_for(gone, 5.0, interval=0.01, what=f"pid {pid} to end after SIGKILL")
    return killed


def _on_disk(active: Path, work: Path):
    """What the file ``active`` holds right now (a copy salvaged and read), or None."""
    from tms_bringup.bagdata import BagError, read_bag, salvage

    work.mkdir(exist_ok=True)
    copy, out = work / "disk.bag.active", work / "disk.bag"
    out.unlink(missing_ok=True)
    try:
        shutil.copyfile(active, copy)
        salvage(copy, out)
        return read_bag(out)
    except (OSError, BagError):
        return None


class LogWatch:
    """Stamps (time.monotonic) the first line of any of the given logs that reports a repair."""

    def __init__(self) -> None:
        self.logs: list[Path] = []
        self.seen: tuple[float, Path, str] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def add(self, log: Path) -> None:
        self.logs.append(log)

    def _scan(self) -> None:
        for log in list(self.logs):
            try:
                text = log.read_text(errors="replace")
            except OSError:
                continue
            for line in text.splitlines():
                if line.startswith("bringup: ") and any(k in line for k in REPAIRED):
                    self.seen = (time.monotonic(), log, line[len("bringup: "):])
                    return

    def _run(self) -> None:
        while self.seen is None and not self._stop.wait(0.05):
            self._scan()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        if self.seen is None:
            self._scan()


def _held(run) -> dict[str, int]:
    """Messages per topic of a bag (topics whose connection is there with no message left
    out: the recorder writes a connection's record before its first message)."""
    return {topic: n for topic, n in run.counts.items() if n}


def _journal(rospy, run_ids: list[int]) -> dict[int, str]:
    from tms_msg_db.srv import JournalRead

    rospy.wait_for_service("/tms_db/journal_read", timeout=10)
    read = rospy.ServiceProxy("/tms_db/journal_read", JournalRead)
    out = {}
    for run_id in run_ids:
        resp = read(run_id=run_id, state="", robot_id=0, limit=0, events=False)
        assert resp.result == 1, resp.message
        out.update({r.run_id: r.state for r in resp.runs})
    return out


def test_recorder_sigkilled_mid_run(rospy_node, tmp_path):
    import rosbag

    from tms_bringup.bagdata import BagError, read_bag

    rospy = rospy_node
    bags = tmp_path / "bags"
    first = TmsSystem(tmp_path / "first", "--bag-dir", str(bags))
    second = TmsSystem(tmp_path / "second", "--bag-dir", str(bags))
    rp = RpCmdDouble("/rp_cmd")
    watch = LogWatch()
    log = None
    try:
        first.start()
        watch.add(first.log)
        bag = first.bag_path
        assert bag is not None and bag.parent == bags, first.log.read_text()[-2000:]
        active = bag.with_name(bag.name + ".active")
        log = StatusLog(rospy)
        log.wait_connected()
        rp.block()
        run1 = request(rospy, 8001, 2002, 7001, 1001)  # get_object: move, grasp, give
        assert run1.result == 1, run1.message
        rp.wait_calls(1, timeout=10)  # the run is in its first subtask

        # rosbag record writes through a 4 KB stdio buffer: log on /rosout (recorded) until
        # the file itself holds the run's start, so that the kill has something stored to lose
        def started_on_disk() -> bool:
            rospy.loginfo("test_faults_recorder: filler %s", "x" * 1500)
            disk = _on_disk(active, tmp_path / "probe")
            return disk is not None and "running" in [
                m.state for m in disk.statuses if m.run_id == run1.run_id]

        wait_for(started_on_disk, 15, interval=0.2, what="run 1's start written to the bag")
        killed = _kill(_node_pid(RECORDER))
        at_kill = _on_disk(active, tmp_path / "at_kill")  # what was stored when it died
        assert at_kill is not None, "the killed recorder's file should still be there"
        rp.release()
        final1 = log.final(run1.run_id, timeout=20)
        run2 = request(rospy, 8005, 2002, 7001)  # simple_task: the scheduler serves on
        assert run2.result == 1, run2.message
        final2 = log.final(run2.run_id, timeout=20)
        # the journal's writer gathers entries for up to 20 ms: the final status comes first
        want = {run1.run_id: "succeeded", run2.run_id: "succeeded"}
        journal = wait_for(lambda: (j := _journal(rospy, list(want))) == want and j, 10,
                           interval=0.05, what=f"both runs ended in the journal: {want}")
    finally:
        if log is not None:
            log.close()
        rp.release()
        rp.shutdown()
        first.stop()
    assert final1.state == "succeeded", final1.message
    assert final2.state == "succeeded", final2.message
    assert journal == {run1.run_id: "succeeded", run2.run_id: "succeeded"}, journal

    # the next bringup on the same bag dir repairs whatever is still open (its recorder, of
    # the same name, drops the killed one's registration at the master itself)
    watch.add(second.log)
    try:
        second.start()
    finally:
        second.stop()
        watch.close()
    assert watch.seen is not None, (first.log.read_text()[-2000:], second.log.read_text()[-2000:])
    seen_at, where, reason = watch.seen
    assert not list(bags.glob("*.bag.active")), sorted(p.name for p in bags.iterdir())
    assert reason.startswith(f"recovered {bag.name}: "), reason

    # the repaired bag: rosbag info, Debian's rosbag and rosbags read it, and it holds every
    # message the file held when the recorder died
    info = subprocess.run(["rosbag", "info", str(bag)], capture_output=True, text=True,
                          timeout=30)
    assert info.returncode == 0 and "messages:" in info.stdout, info.stderr
    run = read_bag(bag)
    assert _held(run) == _held(at_kill), (run.counts, at_kill.counts)
    states = [s.state for s in run.statuses if s.run_id == run1.run_id]
    assert states == [s.state for s in at_kill.statuses if s.run_id == run1.run_id]
    live = [m.state for m in log.status[run1.run_id]]
    assert states == live[:len(states)] and "running" in states, (states, live)
    with rosbag.Bag(str(bag)) as b:
        assert b.get_message_count() == sum(run.counts.values())
        assert [m.state for _, m, _ in b.read_messages(topics=["/tms_ts/task_status"])
                if m.run_id == run1.run_id] == states
    # the tools on the file exactly as the killed recorder left it: what is wrong, and --repair
    with pytest.raises(BagError) as err:
        read_bag(tmp_path / "at_kill" / "disk.bag.active")
    assert err.value.kind == "unindexed" and err.value.repairable, str(err.value)
    assert f"--repair recovers the {sum(_held(at_kill).values())} messages" in str(err.value)
    figures.record("fault", "recorder SIGKILLed", detection_s=round(seen_at - killed, 3),
                   outcome=final1.state, reason=reason, next=final2.state, journal="intact",
                   repaired_by=("the first bringup" if where == first.log
                                else "the next bringup"),
                   messages_kept=sum(run.counts.values()))


def test_watched_recorder_is_repaired_and_recording_goes_on(rospy_node, tmp_path):
    """Recorder.watch (what the bringup runs): a SIGKILLed recorder's bag is repaired at once
    and a second part records what comes after."""
    from std_msgs.msg import String

    from tms_bringup.bagdata import read_bag
    from tms_bringup.recording import Recorder

    rospy = rospy_node
    topic = "/tms_ts/test_faults_recorder"  # a /tms_ name: read_bag takes it as a TMS bag
    rec = Recorder(tmp_path / "w.bag", [topic], node_name="test_faults_recorder_w")
    lines: list[tuple[float, str]] = []
    pub = rospy.Publisher(topic, String, queue_size=200)
    rec.start()
    try:
        assert rec.wait_subscribed(10.0) == [] and rec.unconnected(10.0) == []
        rec.watch(lambda text: lines.append((time.monotonic(), text)), interval=0.2)
        for i in range(40):  # 40 x 300 B: more than the recorder's 4 KB buffer
            pub.publish(String(data=f"a{i:02d} " + "x" * 300))
            time.sleep(0.005)
        wait_for(lambda: (d := _on_disk(rec.active_path, tmp_path / "probe")) is not None
                 and d.counts.get(topic, 0) >= 20, 10, what="the first messages on disk")
        killed = _kill(_node_pid("/test_faults_recorder_w"))
        at_kill = _on_disk(rec.active_path, tmp_path / "at_kill")
        assert at_kill is not None
        wait_for(lambda: lines, 15, what="the watch to report the recorder's death")
        wait_for(lambda: len(lines) >= 2, 15, what="the watch to restart the recorder")
        (detected, text), (_, restarted) = lines[:2]
        assert rec.alive() and rec.bag_path == tmp_path / "w_2.bag", lines
        assert rec.unconnected(10.0) == [], "the new recorder is not connected to the publisher"
        for i in range(10):
            pub.publish(String(data=f"b{i:02d}"))
            time.sleep(0.005)
        time.sleep(0.3)  # in flight on loopback
    finally:
        report = rec.stop()
        pub.unregister()
    assert text.startswith("recovered w.bag: ") and "rosbag record died" in text, text
    assert restarted == "recorder restarted: recording on in w_2.bag", restarted
    first = read_bag(tmp_path / "w.bag")
    assert _held(first) == _held(at_kill)  # all that was stored when it died
    assert report.clean and report.path == tmp_path / "w_2.bag" and report.messages == 10
    assert "earlier part (the recorder died): w.bag" in report.message, report.message
    assert not list(tmp_path.glob("*.active"))
    figures.record("fault", "recorder SIGKILLed (Recorder.watch)",
                   detection_s=round(detected - killed, 3), outcome="bag repaired",
                   reason=text, next=restarted, journal="intact")
