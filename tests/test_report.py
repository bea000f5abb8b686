"""The run report (issue 4 §3): a bag read back with rosbags, the run numbers, the report folder
and its HTML, and clear errors for unusable bags. No ROS master needed; bags are written by
tests/bagfixture.py."""
from __future__ import annotations

import base64
import io
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from bagfixture import ABORT_MESSAGE, WALL_BASE, WORLD, write_chatter_bag, write_run_bag

from tms_bringup.bagdata import BagError, read_bag
from tms_bringup.metrics import (
    SubtaskSpan,
    assign_rows,
    path_length,
    robot_names,
    run_summaries,
)
from tms_bringup.report import build_report, fmt_metres, fmt_seconds, main

PNG = b"\x89PNG\r\n\x1a\n"
INJECTED = "<script>alert('x')</script>"
DROPPED = 3  # VICON messages of smartpal5_1 published but not in the main bag

SCRIPT = Path(__file__).resolve().parents[1] / "src" / "tms_bringup" / "scripts" / "report"


@pytest.fixture(scope="module")
def main_bag(tmp_path_factory):
    """A fetch that succeeds, a patrol whose parallel pair ends aborted/preempted, a run still
    going at the end of the recording; the last task name tries to inject markup."""
    path = tmp_path_factory.mktemp("bags") / "2024-01-01_smartpal_fetch.bag"
    runs = ("fetch", "patrol_abort", {"kind": "unfinished", "task_name": INJECTED})
    return write_run_bag(path, runs=runs, drop_vicon=DROPPED)


@pytest.fixture(scope="module")
def main_run(main_bag):
    return read_bag(main_bag.path)


@pytest.fixture(scope="module")
def main_report(main_bag):
    index = build_report([main_bag.path])
    return index, index.read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def nosim_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("nosim") / "ts_only.bag"
    return write_run_bag(path, runs=("fetch", "patrol_abort"), with_sim=False)


# --- reading ------------------------------------------------------------------------------------

def test_read_bag_counts_and_times(main_bag, main_run):
    assert main_run.counts == main_bag.counts
    assert main_run.start == pytest.approx(main_bag.start, abs=1e-9)
    assert main_run.end == pytest.approx(main_bag.end, abs=1e-9)
    assert main_run.duration == pytest.approx(main_bag.end - main_bag.start, abs=1e-9)
    assert main_run.types["/tms_ts/task_status"] == "tms_msg_ts/TaskStatus"
    assert main_run.has_sim and main_run.warnings == []


def test_read_bag_world_and_tracks(main_bag, main_run):
    assert main_run.world == WORLD
    assert set(main_run.vicon) == set(WORLD["vicon_subjects"])
    for subject, track in main_run.vicon.items():
        assert len(track) == main_bag.counts[f"/vicon/{subject}/{subject}"]
        assert all(a[0] <= b[0] for a, b in zip(track, track[1:], strict=False))
    assert len(main_run.vicon["smartpal5_1"]) == main_bag.vicon_published["smartpal5_1"] - DROPPED
    assert main_run.vicon_counts["kxp"] == main_bag.vicon_published["kxp"]
    # VICON at the start: the world's start pose of each robot (x, y, yaw)
    for robot in WORLD["robots"]:
        t, x, y, yaw = main_run.vicon[robot["name"]][0]
        sx, sy, syaw = robot["start"]
        assert (x, y) == pytest.approx((sx, sy), abs=1e-9)
        assert math.cos(yaw - syaw) == pytest.approx(1.0, abs=1e-9)
    assert main_run.sim_status is not None
    assert main_run.sim_status.vicon_published == main_bag.vicon_published


def test_odometry_is_placed_in_the_world(main_run):
    """Odometry is recorded in <robot>/odom (origin = start pose, smartpal5_1 facing -x);
    placed with tf_static it lies on the VICON track."""
    for robot in ("smartpal5_1", "kxp"):
        vicon = {round(p[0], 4): p for p in main_run.vicon[robot]}
        odom = main_run.odom[robot]
        assert len(odom) > 100
        moved = 0.0
        for t, x, y, yaw in odom:
            v = vicon.get(round(t, 4))
            if v is None:  # a dropped VICON sample
                continue
            assert (x, y) == pytest.approx(v[1:3], abs=1e-9), (robot, t)
            assert math.cos(yaw - v[3]) == pytest.approx(1.0, abs=1e-9)
            moved = max(moved, math.hypot(x - odom[0][1], y - odom[0][2]))
        assert moved > 0.4  # the robot drove, so the rotation of the placement mattered


def test_read_bag_task_records(main_bag, main_run):
    assert len(main_run.statuses) == main_bag.n_statuses
    assert len(main_run.events) == main_bag.n_events
    assert [s.state for s in main_run.statuses if s.run_id == 1] == [
        "queued", "running", "running", "running", "running", "succeeded"]
    abort = [e for e in main_run.events if e.event == "aborted"]
    assert len(abort) == 1 and abort[0].label == "random_move"
    assert abort[0].message == ABORT_MESSAGE and abort[0].duration == pytest.approx(2.9)
    assert abort[0].arg == [7001.0] and abort[0].subtask_id == 9006
    assert sorted(main_run.scripts) == [1, 2, 3]
    for run in main_bag.runs:
        script = main_run.scripts[run.run_id]
        assert script.text == run.script and script.rpn == run.rpn
        assert script.path == f"/tmp/tms_ts/run_{run.run_id}.py"
    assert [r.run_id for r in main_run.request_events] == [1, 2, 3]
    assert main_run.request_events[0].chosen_robot_id == 2002
    assert len(main_run.rp_events) == main_bag.n_rp
    move = main_run.rp_events[0]
    assert (move.command, move.robot_id, move.result) == (9001, 2002, 1)
    assert move.path_length == pytest.approx(0.75)
    assert (move.start, move.end) == pytest.approx((1.1, 4.6), abs=1e-9)


def test_read_bag_snapshots_and_db_writes(main_bag, main_run):
    assert [s.stamp for s in main_run.snapshots] == pytest.approx(main_bag.snapshot_stamps)
    for _, fmt, data, frame_id in main_run.snapshots:
        assert fmt == "png" and frame_id == "overview" and data.startswith(PNG)
    callers: dict[str, int] = {}
    for w in main_run.db_writes:
        callers[w.callerid] = callers.get(w.callerid, 0) + 1
    assert callers == main_bag.db_callerids
    grasped = [w for w in main_run.db_writes if w.callerid == "/tms_rp"]
    rec = grasped[0].records[0]
    assert (rec["id"], rec["state"], rec["place"], rec["note"]) == (7001, 2, 2002, "grasped")
    vicon_batch = next(w for w in main_run.db_writes if w.callerid == "/tms_ss_vicon")
    assert [r["name"] for r in vicon_batch.records] == list(WORLD["vicon_subjects"])


# --- metrics ------------------------------------------------------------------------------------

def test_path_length_sums_hops_inside_the_window():
    track = [(0.0, 0.0, 0.0, 0.0), (1.0, 3.0, 4.0, 0.0), (2.0, 3.0, 0.0, 0.0),
             (3.0, 0.0, 0.0, 0.0)]
    assert path_length(track, 0.0, 3.0) == pytest.approx(12.0)
    assert path_length(track, 1.0, 2.0) == pytest.approx(4.0)  # both ends inclusive
    assert path_length(track, 0.5, 2.5) == pytest.approx(4.0)  # samples at 1 and 2 only
    assert path_length(track, 2.5, 9.0) == 0.0
    assert path_length(track, 3.0, 1.0) == 0.0
    assert path_length([], 0.0, 1.0) == 0.0


def test_assign_rows_is_greedy_interval_partitioning():
    spans = [SubtaskSpan("a", 9001, 0.0, 4.0, "succeeded"),
             SubtaskSpan("b", 9006, 1.0, 3.0, "succeeded"),
             SubtaskSpan("c", 9007, 1.0, 5.0, "aborted"),
             SubtaskSpan("d", 9001, 3.0, 6.0, "succeeded"),  # b's row is free at 3
             SubtaskSpan("e", 9002, 6.0, 7.0, "succeeded")]  # all free again
    assign_rows(spans)
    assert [s.row for s in spans] == [0, 1, 2, 1, 0]


def test_run_summaries_match_the_known_runs(main_bag, main_run):
    runs = run_summaries(main_run.statuses, main_run.events, main_run.vicon, main_run.world,
                         until=main_run.end)
    assert [r.run_id for r in runs] == [1, 2, 3]
    for got, want in zip(runs, main_bag.runs, strict=True):
        assert (got.task_id, got.task_name, got.robot_id, got.robot) == (
            want.task_id, want.task_name, want.robot_id, want.robot)
        assert got.outcome == want.outcome and got.message == want.message
        assert got.start == pytest.approx(want.start, abs=1e-9)
        assert got.end == pytest.approx(want.end, abs=1e-9)
        assert got.duration == pytest.approx(want.duration, abs=1e-9)
        assert got.path_length == pytest.approx(want.path_length, abs=1e-9)
        assert [(s.label, s.subtask_id, s.outcome, s.message, s.row) for s in got.subtasks] == [
            (s.label, s.subtask_id, s.outcome, s.message, s.row) for s in want.subtasks]
        for s, w in zip(got.subtasks, want.subtasks, strict=True):
            assert (s.start, s.end) == pytest.approx((w.start, w.end), abs=1e-9)
    fetch, patrol, unfinished = runs
    assert (fetch.outcome, fetch.duration, fetch.path_length) == pytest.approx(
        ("succeeded", 11.55, 2.15))
    assert patrol.outcome == "aborted" and patrol.path_length == pytest.approx(2.04)
    assert [(s.label, s.row) for s in patrol.subtasks] == [
        ("move", 0), ("random_move", 0), ("sensing", 1)]
    assert patrol.rows == 2
    assert unfinished.outcome == "unfinished" and unfinished.subtasks[0].outcome == "unfinished"
    assert unfinished.end == pytest.approx(main_run.end)


def test_run_summaries_carry_the_scheduler_s_figures_and_where_the_object_ended(main_bag,
                                                                              main_run):
    from tms_bringup.report import summary_rows

    runs = summary_rows(main_run)
    for got, want in zip(runs, main_bag.runs, strict=True):
        assert got.sim_time and got.sim_duration == pytest.approx(want.duration, abs=1e-9)
        if want.wall_duration is None:  # unfinished: no final status, no wall figure
            assert got.wall_duration is None and got.real_time_factor is None
        else:
            assert got.wall_duration == pytest.approx(want.wall_duration, abs=1e-9)
            assert got.real_time_factor == pytest.approx(5.0)
            assert f"held by {want.object_holder}" in got.object_end
        assert got.object_id == 7001 and got.object_end.startswith("chipstar_red ")
    fetch = runs[0]
    assert fetch.object_end == "chipstar_red held by person_1 at (6.50, 1.50, 1.00) m"
    # every subtask's wall figure is its ending event's
    assert [s.wall_duration for s in fetch.subtasks] == pytest.approx([3.5, 2.0, 6.0])


def test_object_end_falls_back_to_the_db_and_names_places():
    from tms_bringup.bagdata import DbWrite, ObjectState
    from tms_bringup.metrics import describe_object, object_end

    on_table = ObjectState(7001, "chipstar_red", 6.8, 3.0, 0.5, 6003, "")
    assert describe_object(on_table, {"furniture": [{"id": 6003, "name": "small_table"}]}) == (
        "chipstar_red on small_table (6003) at (6.80, 3.00, 0.50) m")
    floor = on_table._replace(furniture_id=0, z=0.03)
    assert "on the floor" in describe_object(floor)
    # the first states at or after the end; the last ones if the recording stopped before
    objects = [(1.0, {7001: on_table}), (2.0, {7001: floor})]
    assert object_end(7001, 1.5, objects).endswith("on the floor at (6.80, 3.00, 0.03) m")
    assert "on 6003" in object_end(7001, 0.5, objects)
    assert "on the floor" in object_end(7001, 9.0, objects)
    # no simulator: the DB's last write of the object, up to a second after the end
    writes = [DbWrite(2.0, "/tms_ss_ic", [{"id": 7001, "name": "chipstar_red", "state": 1,
                                           "place": 6003}]),
              DbWrite(4.5, "/tms_rp", [{"id": 7001, "name": "chipstar_red", "state": 2,
                                        "place": 2002}]),
              DbWrite(9.0, "/tms_rp", [{"id": 7001, "state": 1, "place": 1001}])]
    assert object_end(7001, 4.0, [], writes, WORLD) == (
        "chipstar_red: grasped, place smartpal5_1 (2002) (DB)")
    assert object_end(7001, 2.0, [], writes) == "chipstar_red: present, place 6003 (DB)"
    assert object_end(7001, 0.5, [], writes) == ""  # nothing written yet
    assert object_end(0, 4.0, objects, writes) == ""  # the run names no object


def test_run_summaries_without_world_or_final_status():
    from tms_bringup.bagdata import Status, SubtaskEvent

    def ev(t, label, event, duration=0.0, message=""):
        return SubtaskEvent(t, 7, 8005, 2002, label, 9001, [], event, message, duration)

    statuses = [Status(1.0, 7, 8005, "simple_task", 2002, 0, "queued", [], 0, 1, "queued")]
    # an end whose start was not recorded begins `duration` s earlier
    events = [ev(2.0, "move", "started"), ev(5.0, "move", "succeeded", 3.0),
              ev(6.0, "grasp", "aborted", 0.5, "no object")]
    [run] = run_summaries(statuses, events, {}, None)
    assert run.robot == "" and run.path_length is None
    assert run.wall_duration is None and run.object_end == ""
    assert run.outcome == "unfinished" and run.start == 1.0 and run.end == 6.0
    assert [(s.label, s.start, s.end, s.outcome) for s in run.subtasks] == [
        ("move", 2.0, 5.0, "succeeded"), ("grasp", 5.5, 6.0, "aborted")]
    assert robot_names(WORLD) == {2002: "smartpal5_1", 2006: "kxp"}


# --- the report ---------------------------------------------------------------------------------

def _is_png(path: Path, min_size: int = 2000) -> bool:
    data = path.read_bytes()
    return data.startswith(PNG) and len(data) > min_size


def test_report_folder_and_figures(main_bag, main_report):
    import matplotlib.image as mpimg
    index, _ = main_report
    stem = main_bag.path.name[:-len(".bag")]
    assert index == main_bag.path.parent / f"{stem}_report" / "index.html"
    folder = index.parent
    for name in (f"{stem}_map.png", f"{stem}_timeline.png", f"{stem}_frames_run1.png",
                 f"{stem}_frames_run2.png", f"{stem}_frames_run3.png"):
        assert _is_png(folder / name), name
    img = mpimg.imread(folder / f"{stem}_map.png")
    assert img.shape[0] > 300 and img.shape[1] > 500
    assert float(np.var(img[..., :3])) > 1e-3  # not a blank image
    # one frame file per distinct event stamp of each run
    frames = sorted(p.name for p in (folder / "frames").iterdir())
    assert len(frames) == 9 and all(_is_png(folder / "frames" / f, 100) for f in frames)


def test_report_html_is_self_contained(main_report):
    index, page = main_report
    uris = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(uris) == 5  # map, timeline, a frame sheet per run
    embedded = {base64.b64decode(u) for u in uris}
    on_disk = {p.read_bytes() for p in index.parent.glob("*.png")}
    assert embedded == on_disk
    assert "<img" in page and 'src="http' not in page and "<link" not in page


def test_report_html_numbers_outcomes_and_captions(main_bag, main_report):
    _, page = main_report
    for run in main_bag.runs:
        assert f"<td>{fmt_seconds(run.duration, 'sim')}" in page
        assert f"<td>{fmt_metres(run.path_length)}</td>" in page
        assert f">{run.outcome}</span>" in page
    # the fetch: the scheduler's sim and wall figures, both named
    assert "<td>11.55 s sim, 2.31 s wall (5.00x real time)</td>" in page
    assert "<td>2.15 m</td>" in page
    assert "<td>2.04 m</td>" in page
    assert "(b) move succeeded, grasp started — t = 4.6 s" in page
    assert "(b) move succeeded, random_move started, sensing started — t = 20.1 s" in page
    assert "smach.StateMachine.add(&#x27;move&#x27;" in page


def _cells(row: str) -> list[str]:
    return [re.sub(r"<[^>]+>", "", c) for c in re.findall(r"<td[^>]*>(.*?)</td>", row)]


def test_summary_table_of_every_run_comes_first(main_bag, main_report):
    _, page = main_report
    start = page.index('<table class="summary"')
    assert start < page.index('<h2 id="bag1"') and start < page.index("<img")
    table = page[start:page.index("</table>", start)]
    header = re.findall(r"<th>(.*?)</th>", table)
    assert header == ["run", "task", "robot", "outcome", "sim s", "wall s", "real-time factor",
                      "path m", "where the object ended"]
    rows = [_cells(r) for r in re.findall(r"<tr><td.*?</tr>", table)]
    assert len(rows) == len(main_bag.runs)
    for cells, want in zip(rows, main_bag.runs, strict=True):
        wall = "—" if want.wall_duration is None else f"{want.wall_duration:.2f}"
        rtf = "—" if want.wall_duration is None else "5.00"
        assert cells[:8] == [str(want.run_id), f"{want.task_id} {html_text(want.task_name)}",
                             want.robot, want.outcome, f"{want.duration:.2f}", wall, rtf,
                             f"{want.path_length:.2f}"]
        if want.object_holder:
            assert f"chipstar_red held by {want.object_holder} at (" in cells[8]
    assert rows[0][4:7] == ["11.55", "2.31", "5.00"]  # the fetch
    assert re.search(r'<a href="#bag1-run1">1</a>', table) and 'id="bag1-run1"' in page


def html_text(text: str) -> str:
    import html
    return html.escape(text, quote=True)


def test_emitted_scripts_are_collapsed(main_bag, main_report):
    _, page = main_report
    for run in main_bag.runs:
        lines = run.script.count("\n")
        block = re.search(rf'<details id="bag1-run{run.run_id}-script"><summary>emitted SMACH '
                          rf"script, {lines} lines \(written to [^)]*\)</summary><pre>(.*?)"
                          r"</pre></details>", page, re.S)
        assert block is not None, f"run {run.run_id}: no collapsed script"
        assert html_text(run.script) == block.group(1)
    assert page.count("<pre>") == len(main_bag.runs)  # every script inside its <details>
    assert page.count("</summary><pre>") == len(main_bag.runs)


def test_frames_follow_the_run_s_robot_where_the_bag_has_such_frames(main_run):
    """Frames of several cameras at one stamp: the one following the run's robot is shown,
    never one following another robot; where there is none, the fixed camera's."""
    import dataclasses

    from tms_bringup.report import run_frames
    fetch = run_summaries(main_run.statuses, main_run.events, main_run.vicon, main_run.world)[0]
    shots = list(main_run.snapshots)
    extra = [s._replace(frame_id="follow/smartpal5_1", data=b"mine") for s in shots[:3]]
    extra += [s._replace(frame_id="follow/kxp", data=b"other") for s in shots]
    frames = run_frames(dataclasses.replace(main_run, snapshots=shots + extra), fetch)
    assert [f.snapshot.frame_id for f in frames] == ["follow/smartpal5_1"] * 3 + ["overview"]
    assert all(f.snapshot.data != b"other" for f in frames)


def test_report_html_escapes_bag_text(main_report):
    _, page = main_report
    assert "<b>bumper</b>" not in page and INJECTED not in page
    assert "&lt;b&gt;bumper&lt;/b&gt; &amp; stop" in page
    assert "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt;" in page
    assert "(a &lt; b &amp; c)" in page  # the script's comment in its <pre>
    assert page.count("<script") == 0


def test_report_of_a_bag_without_the_sim(nosim_bag, tmp_path):
    run = read_bag(nosim_bag.path)
    assert not run.has_sim and run.vicon == {} and run.snapshots == []
    assert run.start == pytest.approx(WALL_BASE, abs=0.01)
    index = build_report([nosim_bag.path], out_dir=tmp_path / "out")
    assert index == tmp_path / "out" / "index.html"
    page = index.read_text(encoding="utf-8")
    pngs = sorted(p.name for p in index.parent.glob("*.png"))
    assert pngs == ["ts_only_timeline.png"] and _is_png(index.parent / pngs[0])
    assert "no map" in page
    for want in nosim_bag.runs:
        assert f"<td>{fmt_seconds(want.duration, 'wall')}</td>" in page
        assert f">{want.outcome}</span>" in page
    assert "<td>—</td>" in page  # no VICON: no path length
    assert " s sim" not in page  # no simulator: every duration is the wall clock's
    assert "time since the bag started" in page
    # times are shown from the bag start (a /rosout line at its first instant)
    assert "<td>1.10 s – 12.65 s wall</td>" in page


def test_several_bags_make_one_page(main_bag, nosim_bag, tmp_path):
    index = build_report([main_bag.path, nosim_bag.path], out_dir=tmp_path / "both")
    page = index.read_text(encoding="utf-8")
    assert page.count('<h2 id="bag') == 2
    assert main_bag.path.name in page and nosim_bag.path.name in page
    assert (index.parent / "2024-01-01_smartpal_fetch_map.png").exists()
    assert (index.parent / "ts_only_timeline.png").exists()


# --- errors -------------------------------------------------------------------------------------

def _unindexed(src: Path, dst: Path) -> Path:
    """What a killed recorder leaves (.bag.active): the header's index_pos still 0."""
    data = bytearray(src.read_bytes())
    at = data.index(b"index_pos=", 0, 4096) + len(b"index_pos=")
    data[at:at + 8] = bytes(8)
    dst.write_bytes(bytes(data))
    return dst


@pytest.mark.parametrize("case, expect", [
    ("missing", "no such file"),
    ("empty", "empty file (0 bytes)"),
    ("truncated", "truncated or corrupt"),
    ("foreign", "no ROS-TMS topics"),
    ("directory", "a directory, not a bag file"),
    ("ros2", "ROS 2 bag folder"),
    ("text", "not a ROS 1 bag"),
    ("active", "rosbag reindex"),
])
def test_bag_errors_name_the_file_and_the_problem(case, expect, main_bag, tmp_path):
    target = tmp_path / f"{case}.bag"
    if case == "empty":
        target.write_bytes(b"")
    elif case == "truncated":
        data = main_bag.path.read_bytes()
        target.write_bytes(data[:len(data) // 2])
    elif case == "foreign":
        write_chatter_bag(target)
    elif case in ("directory", "ros2"):
        target.mkdir()
        if case == "ros2":
            (target / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    elif case == "text":
        target.write_text("not a bag at all\n")
    elif case == "active":
        target = _unindexed(main_bag.path, tmp_path / "run.bag.active")
    with pytest.raises(BagError) as err:
        read_bag(target)
    assert str(target) in str(err.value) and expect in str(err.value)
    if case == "foreign":
        assert "/chatter" in str(err.value)
    with pytest.raises(BagError):
        build_report([target], out_dir=tmp_path / "never")
    assert not (tmp_path / "never").exists()


def test_main_prints_the_index_path(main_bag, tmp_path, capsys):
    assert main([str(main_bag.path), "--out", str(tmp_path / "cli")]) == 0
    out = capsys.readouterr()
    assert out.out == f"report: {tmp_path / 'cli' / 'index.html'}\n" and out.err == ""


def test_main_reports_bag_errors_without_traceback(tmp_path, capsys):
    assert main([str(tmp_path / "absent.bag")]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err == f"report: {tmp_path / 'absent.bag'}: no such file\n"


def test_script_runs_without_ros_master(tmp_path):
    """The rosrun script itself: error exit 2 with one line, no traceback; no master needed."""
    bad = tmp_path / "half.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + bytes(40))
    proc = subprocess.run([sys.executable, str(SCRIPT), str(bad)], capture_output=True,
                          text=True, timeout=60, env={"PATH": "/usr/bin:/bin",
                                                      "PYTHONPATH": ":".join(sys.path)})
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith(f"report: {bad}: ") and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1


def test_report_needs_no_ros_python(main_bag, tmp_path):
    """Built in a fresh interpreter, the report imports none of rospy, rosbag, genpy."""
    code = ("import sys; from tms_bringup.report import build_report; "
            f"build_report([{str(main_bag.path)!r}], {str(tmp_path / 'fresh')!r}); "
            "print(sorted({'rospy', 'rosbag', 'genpy', 'roslib'} & set(sys.modules)))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env={"PATH": "/usr/bin:/bin",
                                            "PYTHONPATH": ":".join(sys.path)})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"
    assert (tmp_path / "fresh" / "index.html").exists()


def test_rosbag_reads_the_fixture_too(main_bag):
    """The fixture's bag is a real ROS 1 bag: Debian's rosbag sees the same counts."""
    import rosbag
    with rosbag.Bag(str(main_bag.path)) as bag:
        info = bag.get_type_and_topic_info().topics
    assert {t: i.message_count for t, i in info.items()} == main_bag.counts


def test_frames_join_snapshots_on_the_exact_event_stamp(main_run):
    """A frame belongs to the events with its stamp: one rendered for no event is not shown,
    and an event stamp without a frame gets none (the others keep their letters in order)."""
    import dataclasses

    from tms_bringup.report import run_frames
    runs = run_summaries(main_run.statuses, main_run.events, main_run.vicon, main_run.world)
    fetch = runs[0]
    shots = list(main_run.snapshots)
    second = shots.pop(1)  # the frame at 4.6 s: move succeeded, grasp started
    shots.append(second._replace(stamp=second.stamp + 0.02))
    frames = run_frames(dataclasses.replace(main_run, snapshots=shots), fetch)
    assert [f.caption for f in frames] == [
        "(a) move started — t = 1.1 s sim", "(b) grasp succeeded, give started — t = 6.6 s sim",
        "(c) give succeeded — t = 12.6 s sim"]
    assert len(run_frames(main_run, fetch)) == 4


def test_frames_decode_back_to_images(main_run):
    import matplotlib.image as mpimg
    img = mpimg.imread(io.BytesIO(main_run.snapshots[0].data), format="png")
    assert img.shape[:2] == (20, 32)
