"""Every run is recorded: the bag of a real simulated fetch, read back without ROS (rosbags).

One SmartPal V fetch through the whole simulated system, at most twice real time (the VICON
completeness holds there; uncapped fast mode on a busy machine can make rosbag record drop
bursts, see make bench), is recorded by the bringup;
while it runs, this test follows the same topics live. Then the bag is checked against what was
seen and published: topics, VICON counts against the bridge's own count, subtask events against
the task status, rp_cmd / ts_req events, snapshots; the report's numbers against the live ones;
and the replay rebuilds the DB the run left. A second test kills the recorder and the bringup
with SIGKILL (a crash) and checks that the next bringup repairs the bag, losing at most about a
second.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
from rosutil import Master, wait_for
from tms_system import FINAL, StatusLog, TmsSystem, request

ROBOT = "smartpal5_1"
EXPECTED_TOPICS = {
    "/clock", "/tf", "/tf_static", "/tms_sim/status", "/tms_sim/objects", "/tms_sim/world",
    "/tms_sim/snapshot/compressed", "/tms_ts/task_status", "/tms_ts/subtask_event",
    "/tms_ts/script", "/tms_ts/request_event", "/tms_rp/cmd_event", "/tms_db_data",
    "/smartpal5_1/odom", "/smartpal5_1/joint_states", "/kxp/odom", "/kxp/joint_states",
    "/smartpal5_1/cmd_vel", "/rosout",
    *(f"/vicon/{s}/{s}" for s in ("smartpal5_1", "kxp", "wagon", "person_1")),
}


class LiveTrack:
    """The robot's VICON poses as they arrive (the test's own computation of the path)."""

    def __init__(self, rospy) -> None:
        from geometry_msgs.msg import TransformStamped

        self.lock = threading.Lock()
        self.samples: list[tuple[float, float, float, float]] = []
        self.sub = rospy.Subscriber(f"/vicon/{ROBOT}/{ROBOT}", TransformStamped, self._on,
                                    queue_size=100000, tcp_nodelay=True)

    def _on(self, msg) -> None:
        t = msg.transform.translation
        with self.lock:
            self.samples.append((msg.header.stamp.to_sec(), t.x, t.y, 0.0))

    def close(self) -> None:
        self.sub.unregister()


@pytest.fixture(scope="module")
def recorded(rospy_node, tmp_path_factory):
    """One recorded fetch: what was seen live, the bag, the DB file."""
    tmp = tmp_path_factory.mktemp("recorded")
    system = TmsSystem(tmp, "--sim", "--fast", "--scenario", "smartpal_fetch",
                       "max_rtf:=2").start(timeout=90)
    log = track = None
    try:
        log = StatusLog(rospy_node)
        log.wait_connected()
        track = LiveTrack(rospy_node)
        wait_for(lambda: track.sub.get_num_connections() > 0, 10, what="VICON subscription")
        resp = request(rospy_node, 8001, 2002, 7001, 1001)
        assert resp.result == 1, resp.message
        final = log.final(resp.run_id, timeout=400)
        events = log.wait_events(resp.run_id, 6)
        rospy_node.sleep(0.5)
        statuses = list(log.status[resp.run_id])
        running = next(m for m in statuses if m.state == "running")
        t0, t1 = running.header.stamp.to_sec(), final.header.stamp.to_sec()
        from tms_bringup.metrics import path_length

        with track.lock:
            live_path = path_length(list(track.samples), t0, t1)
        # history's account of the run, while the DB is up (the journal is written behind)
        history = wait_for(lambda: (out := subprocess.run(
            ["rosrun", "tms_ur", "history", "--run", str(resp.run_id)], capture_output=True,
            text=True, timeout=60)).returncode == 0 and "succeeded" in out.stdout.split(
            "\n")[0] and out.stdout, 30, interval=0.5, what="the run ended in history")
        live = {"run_id": resp.run_id, "final": final, "events": events,
                "statuses": statuses, "duration": t1 - t0, "path_length": live_path,
                "history": history}
    finally:
        if track:
            track.close()
        if log:
            log.close()
        system.stop()
        if rospy_node.has_param("/use_sim_time"):
            rospy_node.delete_param("/use_sim_time")
    bag = system.bag_path
    assert bag is not None, system.log.read_text()[-2000:]
    return {"live": live, "bag": bag, "db": system.db_path, "tmp": tmp, "system": system}


@pytest.fixture(scope="module")
def bagrun(recorded):
    from tms_bringup.bagdata import read_bag

    return read_bag(recorded["bag"])


def test_bag_is_closed_and_rosbag_info_reads_it(recorded):
    bag: Path = recorded["bag"]
    assert bag.is_file()
    assert not list(bag.parent.glob("*.active")), "a .bag.active was left behind"
    out = subprocess.run(["rosbag", "info", "--yaml", str(bag)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert "indexed: True" in out.stdout


def test_bag_holds_every_expected_topic(bagrun):
    missing = EXPECTED_TOPICS - set(bagrun.counts)
    assert not missing, f"topics missing from the bag: {sorted(missing)}"
    assert bagrun.world is not None and bagrun.world["scenario"] == "smartpal_fetch"


def test_every_published_vicon_message_is_in_the_bag(bagrun):
    status = bagrun.sim_status
    assert status is not None and status.vicon_published
    from tms_bringup.metrics import vicon_until

    in_bag_by_subject = vicon_until(bagrun.vicon, status.sim_time)
    for subject, published in status.vicon_published.items():
        in_bag = in_bag_by_subject[subject]
        assert in_bag == published, f"{subject}: {in_bag} in the bag, {published} published"
        assert published > 1000


def test_subtask_events_in_the_bag_match_the_run(recorded, bagrun):
    live = recorded["live"]
    run_id = live["run_id"]
    bag_events = [(e.label, e.event) for e in bagrun.events if e.run_id == run_id]
    assert bag_events == [(e.label, e.event) for e in live["events"]]
    assert bag_events == [("move", "started"), ("move", "succeeded"), ("grasp", "started"),
                          ("grasp", "succeeded"), ("give", "started"), ("give", "succeeded")]
    bag_states = [s.state for s in bagrun.statuses if s.run_id == run_id]
    assert bag_states == [s.state for s in live["statuses"]]
    final = [s for s in bagrun.statuses if s.run_id == run_id and s.state in FINAL]
    assert len(final) == 1 and final[0].state == "succeeded"
    ended_ok = sum(1 for _, ev in bag_events if ev == "succeeded")
    assert final[0].done == final[0].total == ended_ok


def test_requests_and_rp_commands_are_in_the_bag(recorded, bagrun):
    run_id = recorded["live"]["run_id"]
    reqs = [r for r in bagrun.request_events if r.run_id == run_id]
    assert len(reqs) == 1 and reqs[0].result == 1 and reqs[0].task_id == 8001
    cmds = [(e.command, e.result) for e in bagrun.rp_events if e.robot_id == 2002]
    assert cmds == [(9001, 1), (9002, 1), (9003, 1)]
    move = next(e for e in bagrun.rp_events if e.command == 9001)
    assert move.path_length > 0.3  # SmartPal V drives to the shelf


def test_a_snapshot_for_every_subtask_event(recorded, bagrun):
    run_id = recorded["live"]["run_id"]
    shots = {round(s.stamp, 6): s for s in bagrun.snapshots}
    for e in (e for e in bagrun.events if e.run_id == run_id):
        shot = shots.get(round(e.stamp, 6))
        assert shot is not None, f"no frame for {e.label} {e.event} at {e.stamp}"
        assert shot.format == "png" and shot.data[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_numbers_equal_the_ones_computed_during_the_run(recorded, bagrun, tmp_path):
    from tms_bringup.metrics import run_summaries
    from tms_bringup.report import build_report, fmt_metres, fmt_seconds

    live = recorded["live"]
    (summary,) = [s for s in run_summaries(bagrun.statuses, bagrun.events, bagrun.vicon,
                                           bagrun.world) if s.run_id == live["run_id"]]
    assert summary.outcome == live["final"].state == "succeeded"
    assert summary.duration == pytest.approx(live["duration"], abs=1e-6)
    assert summary.path_length == pytest.approx(live["path_length"], abs=1e-3)
    assert summary.path_length > 0.5
    index = build_report([recorded["bag"]], tmp_path / "report")
    html = index.read_text()
    assert fmt_seconds(summary.duration) in html and fmt_metres(summary.path_length) in html
    pngs = sorted(index.parent.glob("*.png"))
    assert {p.name.rsplit("_", 1)[-1] for p in pngs} >= {"map.png", "timeline.png"}
    assert all(p.stat().st_size > 2000 for p in pngs)


def test_status_history_report_and_demo_give_the_run_one_duration_naming_its_clocks(
        recorded, bagrun):
    from tms_bringup.demo import Experiment, Result, summary_line
    from tms_bringup.metrics import run_summaries
    from tms_ts.clocks import span

    live = recorded["live"]
    final = live["final"]
    # the status: sim time and the wall clock (fast mode, capped at 2x: a busy machine makes it
    # slower than real time, an idle one faster), both in the message
    assert final.sim_time and final.duration > 0 and final.wall_duration > 0
    took = span(final.duration, final.wall_duration, True)
    assert re.fullmatch(r"\d+\.\d s sim \(\d+\.\d s wall\)", took), took
    assert final.message == f"all 3 subtasks ended normally in {took}"
    assert final.duration == pytest.approx(live["duration"], abs=1e-6)  # = its status stamps
    # history, from the journal: the same two instants
    assert f"took {took}" in live["history"], live["history"]
    # the report's run figure (from the bag) is the final status's
    (summary,) = [s for s in run_summaries(bagrun.statuses, bagrun.events, bagrun.vicon,
                                           bagrun.world) if s.run_id == live["run_id"]]
    assert summary.duration == pytest.approx(final.duration, abs=1e-6)
    # and the demo prints the figures of the final status it followed
    result = Result(Experiment("t", "smartpal_fetch", 8001, 2002, "smartpal5_1", 7001, 1001),
                    "succeeded", run_id=live["run_id"], sim_time=final.duration,
                    wall_time=final.wall_duration, sim=final.sim_time)
    assert f"run {live['run_id']} took {took}, driven" in summary_line(result)


def test_replay_rebuilds_the_db_the_run_left(recorded, tmp_path):
    from tms_bringup.dbstate import compare, read_state

    out = subprocess.run(["rosrun", "tms_bringup", "replay", str(recorded["bag"]),
                          "--work-dir", str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "the DB state equals the original run's" in out.stdout
    assert "give succeeded" in out.stdout  # the timeline was printed as it played
    (replayed,) = tmp_path.glob("*_replay_db.sqlite")
    result = compare(read_state(recorded["db"]), read_state(replayed))
    assert result.ok, result.summary()
    # poses were rebuilt by sensing, not copied: the robot's VICON row is among those compared
    assert result.compared > 20


# ------------------------------------------------------------------ a crash


def _pids_of(master_uri: str, needle: bytes) -> list[int]:
    env = f"ROS_MASTER_URI={master_uri}".encode()
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if needle in (entry / "cmdline").read_bytes() and \
                    env in (entry / "environ").read_bytes().split(b"\0"):
                pids.append(int(entry.name))
        except OSError:
            continue
    return pids


def _sim_now(master_uri: str) -> float:
    out = subprocess.run(["rostopic", "echo", "-n", "1", "/clock/clock"], capture_output=True,
                         text=True, timeout=30, env=dict(os.environ, ROS_MASTER_URI=master_uri))
    fields = dict(line.split(":") for line in out.stdout.splitlines() if ":" in line)
    return int(fields["secs"]) + int(fields["nsecs"]) * 1e-9


def test_a_killed_recorder_s_bag_is_repaired_by_the_next_bringup(ros_master, tmp_path):
    """SIGKILL the recorder and the bringup mid-run (real time), then bring up again."""
    from tms_bringup.bagdata import read_bag

    master = Master().start()
    old = os.environ.get("ROS_MASTER_URI")
    os.environ["ROS_MASTER_URI"] = master.uri
    try:
        first = TmsSystem(tmp_path / "first", "--sim", "--scenario", "default",
                          "--bag-dir", str(tmp_path / "bags"))
        first.start(timeout=90)
        time.sleep(3.0)
        for pid in _pids_of(master.uri, b"__name:=tms_recorder") + [first.proc.pid]:
            os.kill(pid, signal.SIGKILL)
        # the nodes run on (orphans): the clock read just after the kill bounds its sim time
        sim_at_kill = _sim_now(master.uri)
        first.proc.wait(10)
        actives = list((tmp_path / "bags").glob("*.bag.active"))
        assert len(actives) == 1, "the killed recorder should leave its .bag.active"
    finally:
        master.stop()  # and everything still running against it
        os.environ["ROS_MASTER_URI"] = old
    second = TmsSystem(tmp_path / "second", "--bag-dir", str(tmp_path / "bags")).start()
    second.stop()
    log = second.log.read_text()
    assert "recovered" in log, log[-2000:]
    repaired = actives[0].with_name(actives[0].name[:-len(".active")])
    assert repaired.is_file() and not actives[0].exists()
    run = read_bag(repaired)
    last_clock = max(s[0] for s in run.vicon[ROBOT])
    lost = sim_at_kill - last_clock
    # the loss itself is a benchmark figure (bench_bag: <= 0.3 s); here only that the repair
    # kept all but the tail: the clock is read after the kill, late on a loaded machine
    assert lost < 5.0, f"{lost:.2f} s of data lost"
    assert run.counts["/vicon/smartpal5_1/smartpal5_1"] > 200
