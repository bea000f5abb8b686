"""Durability of the task scheduler over ROS: every run journalled in the DB, a killed
tms_ts_master restarted with runs queued and running, ``rosrun tms_ur history``, cancel by
robot, and the robot choice in the response.

Real nodes (tms_db_manager and tms_ts_master as processes of their own, restarted for real), on
both DB engines (SQLite, and PostgreSQL as several hosts would share it); robot planning is the
in-process doubles of rp_cmd, tms_rp/stop and tms_rp/estimate.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import figures
import pytest
from doubles.rp_double import RpCmdDouble, RpEstimateDouble, RpStopDouble
from rosutil import rosrun, stop_process, wait_for
from tms_system import StatusLog, request

A, B = 2002, 2006
CHIPSTAR, USER = 7001, 1001


pytest_plugins = ["pgserver"]


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def db(request, rospy_node, tmp_path_factory):
    """The DB node on either engine (PostgreSQL: Debian's server, started by the tests)."""
    tmp = tmp_path_factory.mktemp(f"durable_{request.param}")
    if request.param == "sqlite":
        params = {"db_path": tmp / "db.sqlite"}
    else:
        server = request.getfixturevalue("pg_server")
        params = {"db_url": server.create_database()}
    proc = rosrun("tms_db", "tms_db_manager", params=params, log=tmp / "db.log")
    try:
        rospy_node.wait_for_service("/tms_db/journal_read", timeout=20)
        yield tmp
    finally:
        stop_process(proc)
        # private params stay on the shared master: a later DB node must not inherit this URL
        for name in params:
            if rospy_node.has_param(f"/tms_db_manager/{name}"):
                rospy_node.delete_param(f"/tms_db_manager/{name}")
        if request.param != "sqlite":
            server.drop_database(params["db_url"])


@pytest.fixture(scope="module")
def robots(rospy_node, db):
    rp = RpCmdDouble("/rp_cmd")
    stop = RpStopDouble("/tms_rp/stop", on_stop=lambda rid, why: None)
    est = RpEstimateDouble("/tms_rp/estimate", costs={A: (1.0, 10.0), B: (3.0, 25.0)})
    yield rp, stop, est
    rp.shutdown()
    stop.shutdown()
    est.shutdown()


class Ts:
    """tms_ts_master as a process of its own."""

    def __init__(self, tmp) -> None:
        self.tmp, self.proc = tmp, None

    def start(self, rospy_node) -> Ts:
        self.proc = rosrun("tms_ts", "tms_ts_master",
                           params={"artifact_dir": self.tmp / "artifacts",
                                   "service_wait_timeout": 2.0},
                           log=self.tmp / "ts.log")
        wait_for(lambda: _advertised(rospy_node, "/tms_ts_master"), 20, what="tms_ts_master")
        return self

    def kill(self) -> None:
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            stop_process(self.proc)


def _advertised(rospy_node, name: str) -> bool:
    try:
        rospy_node.wait_for_service(name, timeout=0.2)
        return True
    except rospy_node.ROSException:
        return False


@pytest.fixture
def ts(rospy_node, db, robots):
    server = Ts(db)
    yield server.start(rospy_node)
    server.stop()


@pytest.fixture
def log(rospy_node, ts):
    status = StatusLog(rospy_node)
    status.wait_connected()
    yield status
    status.close()


def history(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["rosrun", "tms_ur", "history", *args], capture_output=True,
                          text=True, timeout=60)


def test_a_run_is_in_the_journal_and_in_history(rospy_node, robots, ts, log):
    rp, _, _ = robots
    rp.clear()
    resp = request(rospy_node, 8001, A, CHIPSTAR, USER)
    assert resp.result == 1, resp.message
    assert log.final(resp.run_id).state == "succeeded"

    def listed():
        out = history("--limit", "5")
        return out.returncode == 0 and any(
            ln.startswith(f"{resp.run_id} ") and "succeeded" in ln
            for ln in out.stdout.splitlines()) and out
    out = wait_for(listed, 20, interval=0.2, what="the run in `tms_ur history`")
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith(f"{resp.run_id} "))
    assert "8001 get_object" in line and " 2002 " in line and "succeeded" in line
    detail = history("--run", str(resp.run_id))
    assert detail.returncode == 0, detail.stderr
    lines = detail.stdout.splitlines()
    events = [ln.split()[1:3] for ln in lines[lines.index("  events:") + 1:]]
    assert ["started", "move"] in events and ["succeeded", "give"] in events
    assert "succeeded: all 3 subtasks ended normally" in lines[-1]
    lines = history("--run", str(resp.run_id), "--json").stdout.splitlines()
    assert json.loads(lines[0])["state"] == "succeeded"
    assert history("--run", "999999").returncode == 1
    assert history("--limit", "0").returncode == 2


def test_the_system_chooses_the_robot_and_says_what_it_weighed(rospy_node, robots, ts, log):
    rp, _, est = robots
    rp.clear()
    resp = request(rospy_node, 8001, 0, CHIPSTAR, USER)
    assert resp.result == 1 and resp.robot_id == A, resp.message
    assert [(c.robot_id, c.capable, c.cost) for c in resp.candidates] == \
        [(A, True, 10.0), (B, True, 25.0)]
    final = log.final(resp.run_id)
    assert final.state == "succeeded" and final.robot_id == A
    assert [c.robot_id for c in final.candidates] == [A, B]
    assert {c.robot_id for c in rp.calls} == {A}


def test_cancel_all_runs_of_a_robot_stops_it(rospy_node, robots, ts, log):
    from tms_msg_ts.srv import ts_cancel

    rp, stop, _ = robots
    rp.clear()
    rp.block()
    try:
        ids = [request(rospy_node, 8001, A, CHIPSTAR, USER).run_id for _ in range(3)]
        rp.wait_calls(1)
        n_stops = len(stop.stops)
        resp = rospy_node.ServiceProxy("/tms_ts/cancel", ts_cancel)(run_id=0, robot_id=A)
        assert resp.result == 1 and list(resp.run_ids) == ids, resp.message
        assert [log.final(i).state for i in ids] == ["preempted"] * 3
        assert stop.wait_stops(n_stops + 1)[n_stops][0] == A
    finally:
        rp.release()


def journal_run(run_id: int) -> dict | None:
    out = history("--run", str(run_id), "--json")
    if out.returncode != 0:
        return None
    return json.loads(out.stdout.splitlines()[0])


@pytest.mark.faults
def test_a_killed_scheduler_restarts_with_its_queue_and_ends_running_runs(
        rospy_node, db, robots, ts):
    rp, stop, _ = robots
    rp.clear()
    rp.block()
    try:
        running = request(rospy_node, 8001, A, CHIPSTAR, USER).run_id
        low, high = (request(rospy_node, 8001, A, CHIPSTAR, USER, priority=p).run_id
                     for p in (0, 5))
        rp.wait_calls(1)
        wait_for(lambda: len(history("--state", "unfinished").stdout.splitlines()) == 4, 20,
                 interval=0.2, what="three unfinished runs journalled")
        t_kill = time.monotonic()
        ts.kill()
        rp.release()
        n_stops = len(stop.stops)
        ts.start(rospy_node)
        # the running one ends aborted with the reason, its robot stopped
        stopped = stop.wait_stops(n_stops + 1, timeout=20)[n_stops]
        assert stopped[0] == A
        ended = wait_for(lambda: (r := journal_run(running)) and r["state"] != "running" and r,
                         20, interval=0.2, what=f"run {running} ended in the journal")
        assert (ended["state"], ended["message"]) == ("aborted", "scheduler restarted")
        # the queued ones run after the restart, in priority order, and succeed
        rows = [wait_for(lambda i=i: (r := journal_run(i)) and r["state"] == "succeeded" and r,
                         30, interval=0.2, what=f"run {i} succeeded after the restart")
                for i in (low, high)]
        assert rows[1]["started_stamp"] <= rows[0]["started_stamp"]
        # the restarted scheduler journals the run aborted, stops its robot, then publishes
        # the status: the stop's arrival is when the run got its outcome (restart included)
        engine = "postgresql" if "postgresql" in db.name else "sqlite"
        figures.record("fault", f"task scheduler killed, runs queued and running ({engine})",
                       detection_s=stopped[2] - t_kill, outcome=ended["state"],
                       reason=ended["message"], next=rows[0]["state"], journal="intact")
        # new runs get new ids
        assert request(rospy_node, 8001, A, CHIPSTAR, USER).run_id > high
        assert history("--state", "unfinished").stdout.strip() in (
            "no runs in the journal match",) or str(running) not in history(
            "--state", "unfinished").stdout
    finally:
        rp.release()
