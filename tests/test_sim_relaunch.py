"""The DB follows the world across a relaunch (issue 13), through roslaunch as a user runs it.

``roslaunch tms_bringup tms_sim.launch``, KXP fetches the chipstar for the user, Ctrl-C, the
same launch again on the same DB file, and a fetch sent as soon as ``/tms_ts_master`` answers:
it succeeds, because the simulator bridge put its room (chipstar back on the table) into the DB
before the scheduler served. After each hand-over every current row that says the chipstar is
somewhere agrees (with the user); the journal of the first launch is kept.

Fast mode (sim time), no camera snapshots; one launch after the other on the session's master.
"""
from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest
from rosutil import forget_stale, stop_process, wait_for
from tms_system import StatusLog, request

KXP, CHIPSTAR, USER, SMALL_TABLE = 2006, 7001, 1001, 6003


def launch(tmp: Path, db: Path, log: Path) -> subprocess.Popen:
    """``roslaunch tms_bringup tms_sim.launch`` on the session's master (its own process
    group, so that a SIGINT to the group is Ctrl-C)."""
    forget_stale()
    env = dict(os.environ, ROS_HOME=str(tmp / "ros_home"), TMS_BAGS_DIR=str(tmp / "bags"))
    out = open(log, "ab")  # noqa: SIM115 - handed to the child
    return subprocess.Popen(
        ["roslaunch", "tms_bringup", "tms_sim.launch", f"db_path:={db}", "realtime:=false",
         f"artifact_dir:={tmp / 'artifacts'}", "snapshots:=false",
         # what this test is about needs no bag and no 100 Hz VICON: less load, a faster run
         "record:=false", "vicon_rate:=20"],
        stdout=out, stderr=subprocess.STDOUT, start_new_session=True, env=env)


def served(master) -> bool:
    import rosgraph

    try:
        master.lookupService("/tms_ts_master")
        return True
    except rosgraph.MasterError:
        return False


def placed(db) -> set[tuple[int, int]]:
    """(place, state) of every current row of the chipstar that says where it is."""
    return {(r.place, r.state) for r in db.read(id=CHIPSTAR) if r.state != 0}


def fetch(rospy):
    """Request the paper's fetch by KXP; its run id."""
    resp = request(rospy, 8001, KXP, CHIPSTAR, USER)
    assert resp.result == 1, resp.message
    return resp.run_id


@pytest.mark.timeout(900)  # a hang guard: two fetches, each ~150 s sim
def test_relaunch_then_fetch_succeeds_and_no_row_places_the_chipstar_twice(rospy_node,
                                                                        tmp_path):
    import rosgraph

    from tms_db.client import DbClient, JournalClient

    master = rosgraph.Master("/relaunch_test")
    db_file = tmp_path / "tms_db.sqlite"
    logs = [tmp_path / "launch1.log", tmp_path / "launch2.log"]
    proc = launch(tmp_path, db_file, logs[0])
    status = db = None

    def tail() -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-3000:]}"
                         for p in logs if p.exists())

    try:
        wait_for(lambda: served(master), 120, what=f"/tms_ts_master of launch 1\n{tail()}")
        status = StatusLog(rospy_node)
        status.wait_connected(30)
        run1 = fetch(rospy_node)
        final = status.final(run1, timeout=400)
        assert final.state == "succeeded", f"{final.message}\n{tail()}"
        db = DbClient(timeout=10.0)
        # after the hand-over: only the user has it; the cabinet says it is not on its table
        assert placed(db) == {(USER, 1)}
        cabinet = db.current(CHIPSTAR, sensor=3002)
        assert (cabinet.place, cabinet.state) == (0, 0)
        db.close()
        t_stop = time.monotonic()
        stop_process(proc, timeout=45)  # Ctrl-C
        stopped = time.monotonic() - t_stop
        assert proc.returncode == 0, tail()
        wait_for(lambda: not served(master), 10, what="launch 1's services gone")

        proc = launch(tmp_path, db_file, logs[1])
        t0 = time.monotonic()
        wait_for(lambda: served(master), 120, interval=0.01,
                 what=f"/tms_ts_master of launch 2\n{tail()}")
        run2 = fetch(rospy_node)  # as soon as it answers
        up = time.monotonic() - t0
        # it was served in the room that is there, not the last launch's: the chipstar is on
        # the table (its rows change only once KXP has grasped it, seconds from now)
        db = DbClient(timeout=10.0)
        first = db.current(CHIPSTAR)
        assert (first.sensor, first.place, first.state) == (3002, SMALL_TABLE, 1), tail()
        assert placed(db) == {(SMALL_TABLE, 1)}
        final = status.final(run2, timeout=400)
        assert final.state == "succeeded", f"{final.message}\n{tail()}"
        assert run2 > run1  # run ids continue: the journal survived the relaunch
        assert placed(db) == {(USER, 1)}
        runs, _, _ = JournalClient(timeout=10.0).read(run_id=run1)
        assert [(r["run_id"], r["state"]) for r in runs] == [(run1, "succeeded")]
        print(f"\nrelaunch: launch 1 stopped in {stopped:.1f} s; launch 2 served after "
              f"{up:.1f} s; runs {run1}, {run2} succeeded")
    finally:
        if db is not None:
            db.close()
        if status is not None:
            status.close()
        stop_process(proc, timeout=45)
