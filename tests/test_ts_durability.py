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
import threading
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


class Output:
    """A process's stdout (and stderr) as it comes, collected by a thread."""

    def __init__(self, cmd: list[str]) -> None:
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, start_new_session=True)
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def text(self) -> str:
        return "\n".join(self.lines)

    def stop(self) -> None:
        stop_process(self.proc)
        self._thread.join(5)


def _accepted(text: str) -> int | None:
    for line in text.splitlines():
        if line.startswith("accepted: run "):
            return int(line.split()[2].rstrip(":,"))
    return None


@pytest.mark.faults
def test_a_waiting_request_learns_how_a_restarted_scheduler_ended_its_run(rospy_node, robots,
                                                                          ts):
    rp, _, _ = robots
    rp.clear()
    rp.block()
    client = Output(["rosrun", "tms_ur", "request", "8001", "--robot", str(A), "--object",
                     str(CHIPSTAR), "--user", str(USER), "--wait", "--timeout", "120"])
    try:
        wait_for(lambda: "running 0/3 [move]" in client.text, 30, what="the run running")
        run_id = _accepted(client.text)
        wait_for(lambda: (r := journal_run(run_id)) and r["state"] == "running", 20,
                 interval=0.2, what=f"run {run_id} running in the journal")
        ts.kill()  # as a Ctrl-C'd launch leaves it: no chance to end its run
        rp.release()
        ts.start(rospy_node)
        back = time.monotonic()
        client.proc.wait(60)  # a hang guard: the bound under test is the one below
        took = time.monotonic() - back
    finally:
        client.stop()
        rp.release()
    assert client.proc.returncode == 1, client.text
    assert f"request: run {run_id} aborted: scheduler restarted" in client.text, client.text
    # it heard the end on the status topic from the new scheduler, or, noticing the restart
    # first, read it from the journal
    assert f"run {run_id}: aborted 0/0 - scheduler restarted" in client.text or \
        "the task scheduler restarted" in client.text or \
        "the task scheduler (tms_ts_master) is gone" in client.text, client.text
    assert "did not finish" not in client.text and "Traceback" not in client.text
    # the done-when of issue 13: the real outcome within 10 s of the scheduler being back
    assert took < 10.0, f"the outcome came {took:.1f} s after the scheduler was back"
    figures.record("fault", "task scheduler killed under a waiting `request --wait`",
                   detection_s=took, outcome="aborted", reason="scheduler restarted",
                   next="-", journal="intact")


def _echoed(text: str) -> dict[int, tuple[str, str]]:
    """run_id -> (state, message) of the TaskStatus that ``rostopic echo`` printed last for it
    (YAML documents)."""
    import yaml

    out: dict[int, tuple[str, str]] = {}
    for doc in text.split("\n---"):
        try:
            msg = yaml.safe_load(doc)
        except yaml.YAMLError:
            continue  # the last document may still be coming
        if isinstance(msg, dict) and "run_id" in msg and "state" in msg:
            out[int(msg["run_id"])] = (str(msg["state"]), str(msg.get("message", "")))
    return out


def test_a_late_subscriber_is_sent_every_current_run_at_once(rospy_node, robots, ts, log):
    rp, _, _ = robots
    rp.clear()
    ended = request(rospy_node, 8001, A, CHIPSTAR, USER).run_id
    assert log.final(ended).state == "succeeded"
    rp.block()
    try:
        running = request(rospy_node, 8001, A, CHIPSTAR, USER).run_id
        queued = request(rospy_node, 8001, A, CHIPSTAR, USER).run_id
        rp.wait_calls(1)
        wait_for(lambda: "move started" in [m.message for m in log.status.get(running, [])]
                 and log.states(queued) == ["queued"], 10, what="one run running, one queued")
        seen = sum(len(v) for v in log.status.values())
        # nothing changes while the move is held: whatever the echo shows was sent to it alone
        echo = Output(["rostopic", "echo", "/tms_ts/task_status"])
        try:
            wait_for(lambda: {ended, running, queued} <= set(_echoed(echo.text)), 20,
                     interval=0.1, what="rostopic echo showing the three runs")
        finally:
            echo.stop()
        shown = _echoed(echo.text)
        assert shown[ended][0] == "succeeded"
        assert shown[running] == ("running", "move started")  # its latest status
        assert shown[queued] == ("queued", "queued")
        assert sum(len(v) for v in log.status.values()) == seen  # none published to all
    finally:
        rp.release()
