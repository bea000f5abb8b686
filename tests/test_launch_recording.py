"""A run started with roslaunch is recorded (issue 13, point 1), and its report (point 7).

The launch files start tms_bringup's recorder node (arg ``record``, default true): the first
tests check what the launch files and the bringup configure, without a master. Then one real
``roslaunch tms_bringup tms_sim.launch`` in fast mode runs the paper's SmartPal V fetch and is
stopped the way Ctrl-C in its terminal stops it: SIGINT to roslaunch's process group (roslaunch
then SIGINTs each node's own process group, SIGTERM 15 s later). The bag it leaves must be
closed (indexed, no ``.bag.active``), hold the run to its final 'succeeded' (read with rosbags,
without ROS) and every VICON message the simulator published (the simulator was held until the
recorder was connected); its report must carry the run's figures in the summary table and
frames that follow the robot, which differ visibly from subtask to subtask.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosutil import WS, stop_process, wait_for
from tms_system import StatusLog, request

from tms_bringup import recorder_node

LAUNCH = WS / "src" / "tms_bringup" / "launch"
ROBOT = "smartpal5_1"


# ---------------------------------------------------------------- without a master


def _config(name: str, *args: str):
    import roslaunch.config

    return roslaunch.config.load_config_default([(str(LAUNCH / name), list(args))], None)


@pytest.mark.parametrize("name, scenario, held", [
    ("tms_ts.launch", "", False), ("tms_sim.launch", "default", True),
    ("tms_fleet.launch", "fleet_20", True)])
def test_launch_files_start_the_recorder_unless_told_not_to(name, scenario, held):
    cfg = _config(name, "bag_dir:=/tmp/bags x")
    (rec,) = [n for n in cfg.nodes if n.name == "tms_recorder"]
    assert (rec.package, rec.type) == ("tms_bringup", "recorder")
    hold = "/tms_recorder/hold_sim" if held else ""
    assert rec.args == (f"--bag-dir '/tmp/bags x' --scenario '{scenario}' "
                        f"--hold-param '{hold}'")
    if held:  # the simulator waits on the parameter the launch sets and the recorder releases
        assert cfg.params[hold].value is True
        assert cfg.params["/tms_sim_bridge/hold_param"].value == hold
    # what the Python bringup passes: no second recorder, no hold on the recorder's parameter
    cfg = _config(name, "record:=false", "hold_param:=/tms_bringup/hold_sim")
    assert "tms_recorder" not in {n.name for n in cfg.nodes}
    assert "/tms_recorder/hold_sim" not in cfg.params
    if held:
        assert cfg.params["/tms_sim_bridge/hold_param"].value == "/tms_bringup/hold_sim"
        assert _config(name, "record:=false").params["/tms_sim_bridge/hold_param"].value == ""


def test_bringup_tells_the_launch_file_not_to_record(monkeypatch, ros_master):
    """The bringup records the run itself: it passes record:=false (else two bags)."""
    from tms_bringup import bringup

    seen = []

    class Stop(bringup.System):
        def start(self, uuid):
            seen.append(list(self.launch_args))
            raise bringup.BringupError("stopped by the test")

    monkeypatch.setattr(bringup, "System", Stop)
    # not this process's environment (LD_PRELOAD) or logging: only the arguments matter here
    monkeypatch.setattr("tms_bringup.network.configure", lambda env: "left alone")
    monkeypatch.setattr(bringup.roslaunch, "configure_logging", lambda uuid: None)
    assert bringup.main(["--no-record"]) == 1
    assert bringup.main(["--no-record", "record:=true"]) == 1
    assert [args[-1] for args in seen] == ["record:=false", "record:=false"]


def test_node_names_and_arguments_of_launched_processes(tmp_path):
    assert recorder_node.node_name(["python3", "x", "__name:=tms_rp", "__log:=/l"], {}) == \
        "/tms_rp"
    assert recorder_node.node_name(["x", "__name:=cam"], {"ROS_NAMESPACE": "/sim/"}) == \
        "/sim/cam"
    assert recorder_node.node_name(["x", "__ns:=/a", "__name:=b"], {"ROS_NAMESPACE": "c"}) == \
        "/a/b"
    assert recorder_node.node_name(["bash", "-c", "sleep 1"], {}) is None
    assert recorder_node.ros_args_removed(["--scenario", "x", "__name:=r", "__log:=y"]) == [
        "--scenario", "x"]
    assert recorder_node.bag_label("") == "tms_ts"
    assert recorder_node.bag_label("kxp_fetch") == "kxp_fetch"
    assert recorder_node.bag_label("/w/sim_worlds/scenarios/fleet_20.yaml") == "fleet_20"
    # the nodes roslaunch started beside the recorder: here, this process's children
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)",
                              "__name:=beside", "__ns:=/t"])
    try:
        wait_for(lambda: "/t/beside" in recorder_node.sibling_nodes(os.getpid(), -1), 10,
                 what="the child in /proc")
        assert "/t/beside" not in recorder_node.sibling_nodes(os.getpid(), child.pid)
    finally:
        child.kill()
        child.wait(5)


def test_recorder_refuses_bad_arguments_naming_them(capsys):
    for argv, what in ((["--timeout", "0"], "--timeout must be > 0"),
                       (["--stop-timeout", "nan"], "--stop-timeout must be > 0"),
                       (["--chunksize", "x"], "--chunksize")):
        with pytest.raises(SystemExit) as exc:
            recorder_node.parse_args(argv)
        assert exc.value.code == 2 and what in capsys.readouterr().err


# ---------------------------------------------------------------- one roslaunched run


class FrameStamps:
    """Stamps (ns) of the camera's frames as they are published."""

    def __init__(self, rospy) -> None:
        from sensor_msgs.msg import CompressedImage

        self.stamps: set[int] = set()
        self.sub = rospy.Subscriber("/tms_sim/snapshot/compressed", CompressedImage,
                                    lambda m: self.stamps.add(m.header.stamp.to_nsec()),
                                    queue_size=100)

    def close(self) -> None:
        self.sub.unregister()


@pytest.fixture(scope="module")
def launched(rospy_node, tmp_path_factory):
    """roslaunch tms_sim.launch (fast), one SmartPal V fetch, then Ctrl-C: what it left."""
    from tms_bringup.bringup import READY_SENSED, wait_for_sensed, wait_for_services

    tmp = tmp_path_factory.mktemp("launched")
    bags, log_path = tmp / "bags", tmp / "roslaunch.log"
    cmd = ["roslaunch", "tms_bringup", "tms_sim.launch", "scenario:=smartpal_fetch",
           "realtime:=false", "max_rtf:=4", f"bag_dir:={bags}", f"db_path:={tmp / 'db.sqlite'}",
           f"artifact_dir:={tmp / 'artifacts'}"]
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)  # its group: what a terminal signals
    status = None
    try:
        services = ("/tms_db_reader", "/tms_ts_master", "/rp_cmd", "/tms_sim/render")
        missing = wait_for_services(services, 90)
        assert not missing, f"not up: {missing}\n{log_path.read_text()[-3000:]}"
        assert not wait_for_sensed(READY_SENSED["tms_sim.launch"], 60)
        status = StatusLog(rospy_node)
        status.wait_connected()
        frames = FrameStamps(rospy_node)
        resp = request(rospy_node, 8001, 2002, 7001, 1001)
        assert resp.result == 1, resp.message
        final = status.final(resp.run_id, timeout=600)
        states = status.states(resp.run_id)
        status.close()
        status = None
        # the camera renders the last event's frame after the run ended; a Ctrl-C before it
        # is published leaves that frame out (the simulator is shutting down too)
        wait_for(lambda: final.header.stamp.to_nsec() in frames.stamps, 60,
                 what="the frame of the run's last subtask event")
        frames.close()
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C
        code = proc.wait(60)  # a bound: roslaunch's own escalation ends after 17 s a node
        yield {"bags": bags, "log": log_path.read_text(errors="replace"), "code": code,
               "run_id": resp.run_id, "final": final, "states": states}
    finally:
        if status is not None:
            status.close()
        stop_process(proc, timeout=60)


@pytest.fixture(scope="module")
def bag(launched) -> Path:
    (path,) = sorted(launched["bags"].glob("*.bag"))
    return path


@pytest.fixture(scope="module")
def bagrun(bag):
    from tms_bringup.bagdata import read_bag

    return read_bag(bag)


def test_ctrl_c_leaves_one_closed_bag(launched, bag):
    assert launched["code"] == 0, launched["log"][-3000:]
    left = sorted(p.name for p in launched["bags"].iterdir())
    assert left == [bag.name], f"more than the bag left: {left}"  # no .active, no log, no 2nd
    assert re.fullmatch(r"\d{8}-\d{6}_smartpal_fetch\.bag", bag.name)
    out = subprocess.run(["rosbag", "info", "--yaml", str(bag)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0 and "indexed: True" in out.stdout, out.stderr
    log = launched["log"]
    # the recorder closed the bag on roslaunch's SIGINT, before any escalation
    assert f"recorder: {bag.name}: " in log and "messages" in log
    assert "[tms_recorder-" in log
    assert not re.search(r"\[tms_recorder-\d+\] escalating", log)
    assert "recorder: connected to every node; the simulator starts" in log


def test_bag_holds_the_run_to_its_final_status(launched, bagrun):
    run_id, final = launched["run_id"], launched["final"]
    assert final.state == "succeeded", final.message
    states = [s.state for s in bagrun.statuses if s.run_id == run_id]
    assert states == launched["states"] and states[-1] == "succeeded"
    last = [s for s in bagrun.statuses if s.run_id == run_id][-1]
    assert last.message == final.message and last.duration == pytest.approx(final.duration)
    assert [(e.label, e.event) for e in bagrun.events if e.run_id == run_id] == [
        ("move", "started"), ("move", "succeeded"), ("grasp", "started"),
        ("grasp", "succeeded"), ("give", "started"), ("give", "succeeded")]
    assert [r.run_id for r in bagrun.request_events] == [run_id]
    assert run_id in bagrun.scripts and bagrun.world["scenario"] == "smartpal_fetch"
    # from the first message: every VICON frame the simulator published is in the bag
    from tms_bringup.metrics import vicon_until

    status = bagrun.sim_status
    in_bag = vicon_until(bagrun.vicon, status.sim_time)
    for subject, published in status.vicon_published.items():
        assert in_bag[subject] == published > 1000, subject


def test_report_summary_row_has_the_run_s_figures(launched, bagrun, tmp_path):
    from tms_bringup.report import build_report, summary_rows

    final = launched["final"]
    (run,) = summary_rows(bagrun)
    assert (run.robot, run.outcome, run.sim_time) == (ROBOT, "succeeded", True)
    assert run.duration == pytest.approx(final.duration)
    assert run.wall_duration == pytest.approx(final.wall_duration)
    # the scheduler's own figures; on a busy machine fast mode may be slower than real time
    assert final.duration > 30 and final.wall_duration > 0
    assert run.object_end.startswith("chipstar_red held by person_1 at (")
    page = build_report([bagrun], tmp_path / "report").read_text()
    table = page[page.index('<table class="summary"'):]
    table = table[:table.index("</table>")]
    cells = [re.sub(r"<[^>]+>", "", c)
             for c in re.findall(r"<td[^>]*>(.*?)</td>", re.findall(r"<tr><td.*?</tr>",
                                                                    table)[0])]
    assert cells == [str(launched["run_id"]), "8001 get_object", ROBOT, "succeeded",
                     f"{final.duration:.2f}", f"{final.wall_duration:.2f}",
                     f"{final.duration / final.wall_duration:.2f}", f"{run.path_length:.2f}",
                     run.object_end]
    assert run.path_length > 0.5


def test_frames_follow_the_robot_and_differ_between_subtasks(launched, bagrun):
    from tms_bringup.report import run_frames, summary_rows
    from tms_sim.imaging import decode_png

    (run,) = summary_rows(bagrun)
    frames = run_frames(bagrun, run)
    # move started; move ended + grasp started; grasp ended + give started; give ended
    assert len(frames) == 4
    assert {f.snapshot.frame_id for f in frames} == {f"follow/{ROBOT}"}
    images = [decode_png(f.snapshot.data).astype(float) for f in frames]
    # the camera looks at the robot: the central half of the frame is the region around it.
    # Mean absolute difference per pixel and channel (of 255) there, frame to frame; measured
    # 23 / 4.5 / 34 (the grasp: only the arm and the can move). The room's overview camera gave
    # 0.2-0.8 over the whole frame for the same pairs: a robot a few dozen pixels tall.
    diffs = []
    for a, b in zip(images, images[1:], strict=False):
        h, w = a.shape[:2]
        diffs.append(float(np.abs(a - b)[h // 4:3 * h // 4, w // 4:3 * w // 4].mean()))
    assert min(diffs) > 2.0, diffs
    assert max(diffs) > 10.0, diffs  # where the robot drove, the whole view changed
