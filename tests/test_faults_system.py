"""Faults of the whole system, with real processes killed: the simulator bridge (respawned by the
launch) and the ROS master (restarted under running nodes).

For each: the run in flight ends with a defined outcome and a reason, within a bound; the robot
is left standing; the system serves the next request; nothing already stored is lost. Figures go
to tests/figures.py (``make faults`` prints them).

The bridge case runs the simulated system (fast mode, no recording); the master cases the
task-scheduler bringup (DB, scheduler) on a master of its own -- one the test restarts (roscore,
then a bare rosmaster on the same port), and one the bringup started itself -- robot planning
being the rp_cmd double as a process of its own. A Ctrl-C of ``roslaunch tms_ts.launch`` mid-run
(every node signalled at once) must leave the run's end in the journal as the status gave it.
ROS-free tests cover the bridge's clock lease and the bringup's supervisor deciding to restart
or to give up.
"""
from __future__ import annotations

import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
import xmlrpc.client
from pathlib import Path

import figures
import pytest
from rosutil import WS, free_port, kill_strays, stop_process, wait_for
from simwatch import start_system, stop_system
from tms_system import StatusLog, request, write_task

pytestmark = pytest.mark.faults

SMARTPAL, KXP = 2002, 2006
CHIPSTAR, USER = 7001, 1001
SIMPLE_TASK = 8005  # 9001$oid +: one move
STEP_TASK, STEP_RPN = 8095, "9001$-1$5.0$0.8$0.0 +"  # KXP 0.3 m ahead of its start pose
START = {SMARTPAL: (5.50, 1.50, math.pi), KXP: (4.70, 0.80, 0.0)}  # scenario default


# ----------------------------------------------------------------------------- clock lease

def test_the_clock_lease_stays_ahead_of_the_published_time():
    from tms_sim.restart import ClockLease, resume_time

    stored: list[float] = []
    lease = ClockLease(stored.append, lease=2.0)
    published = 0.0
    for k in range(1, 2001):  # 5 s of sim time at 400 steps/s
        published = k / 400.0
        lease.keep(published)
        assert stored and stored[-1] >= published  # a respawn never starts before this
    assert 5.0 <= stored[-1] <= 7.0 and 4 <= len(stored) <= 6, stored  # one store a sim second
    assert resume_time(stored[-1]) == stored[-1]
    for bad in (-1.0, float("nan"), "12", True, None):
        with pytest.raises(ValueError, match="last_time"):
            resume_time(bad)

    def refuse(bound: float) -> None:
        raise OSError("connection refused")

    failing = ClockLease(refuse)
    assert "connection refused" in failing.keep(1.0) and failing.failures == 1
    assert failing.keep(1.0) is not None  # tried again, not given up


# ----------------------------------------------------------------------------- the supervisor

class _FakeSystem:
    """What the bringup's Supervisor drives: spin_once / stop / start, counted."""

    def __init__(self, turns: int) -> None:
        self.turns, self.events = turns, []

    def spin_once(self) -> bool:
        self.turns -= 1
        return self.turns > 0

    def stop(self) -> None:
        self.events.append("stop")

    def start(self, uuid: str) -> None:
        self.events.append(f"start {uuid}")


class _FakeWatch:
    uri = "http://127.0.0.1:1"

    def __init__(self, identities) -> None:
        self.identities = list(identities)

    def identity(self):
        return self.identities.pop(0) if len(self.identities) > 1 else self.identities[0]


def test_the_bringup_restarts_its_nodes_when_the_master_restarted(capsys):
    from tms_bringup.bringup import Supervisor

    system = _FakeSystem(turns=12)
    watch = _FakeWatch([(10, "a"), (10, "a"), None, None, (11, "b")])
    sup = Supervisor(system, None, master_wait=30, period=0, watch=watch,
                     new_uuid=lambda: "b")
    assert sup.run() == 0 and sup.restarts == 1
    assert system.events == ["stop", "start b"]  # once: the new identity is the known one then
    out = capsys.readouterr().out
    assert "does not answer; waiting up to 30 s" in out
    assert "the ROS master restarted (run_id a -> run_id b): restarting the system's nodes" in out


def test_the_bringup_says_it_must_be_restarted_when_the_master_stays_away(capsys):
    from tms_bringup.bringup import Supervisor

    system = _FakeSystem(turns=10 ** 6)
    sup = Supervisor(system, None, master_wait=0.2, period=0.01,
                     watch=_FakeWatch([(10, ""), None]))
    assert sup.run() == 1 and system.events == []  # nodes left as they are; main stops them
    err = capsys.readouterr().err
    assert "did not come back within 0.2 s: the system must be restarted" in err


# ----------------------------------------------------------------------------- the bridge

def _pid_of_node(name: str) -> int:
    """The pid of a node, asked over its own XML-RPC API."""
    import rosgraph

    api = rosgraph.Master("/tms_pytest_faults").lookupNode(name)
    code, msg, pid = xmlrpc.client.ServerProxy(api).getPid("/tms_pytest_faults")
    assert code == 1, msg
    return int(pid)


def _db_pose(rid: int):
    from tms_db.client import DbClient

    db = DbClient()
    try:
        return db.current(rid, 3001)
    finally:
        db.close()


@pytest.mark.timeout(240)
def test_a_killed_simulator_bridge_respawns_and_the_system_carries_on(rospy_node, tmp_path):
    system, watch, _ = start_system(rospy_node, tmp_path, "default", fast=True)
    log = StatusLog(rospy_node)
    try:
        log.wait_connected()
        write_task(rospy_node, STEP_TASK, "fault_step", STEP_RPN)
        # a run in flight: SmartPal V moving to the chipstar's table (about 2 m)
        resp = request(rospy_node, SIMPLE_TASK, SMARTPAL, CHIPSTAR)
        assert resp.result == 1, resp.message
        wait_for(lambda: math.dist(watch.pose(SMARTPAL)[:2], START[SMARTPAL][:2]) > 0.10, 60,
                 interval=0.05, what="SmartPal V on its way to the table")
        old_pid = _pid_of_node("/tms_sim_bridge")
        clock_at_kill = watch.now()
        t_kill = time.perf_counter()
        os.kill(old_pid, signal.SIGKILL)

        # the run ends (bound: 60 s) with the reason naming the simulator: the respawned
        # bridge has robot planning stop every robot ("the simulator restarted"), or, should
        # the respawn take longer, the controller finds no odometry for 5 s ("is the simulator
        # running?") or the bridge's services unavailable (/tms_sim/...)
        final = log.final(resp.run_id, timeout=60)
        detection = log.end_time(resp.run_id) - t_kill
        assert final.state == "aborted", (final.state, final.message)
        assert "simulator" in final.message or "tms_sim" in final.message, final.message

        # respawned: a new process, the clock continued (never back), the room started over
        wait_for(lambda: _bridge_respawned(old_pid), 60, interval=0.2,
                 what="the bridge respawned by the launch")
        wait_for(lambda: watch.now() > clock_at_kill + 0.5, 60, interval=0.05,
                 what="the respawned bridge's clock running")
        t_clock = time.perf_counter()
        # VICON frames of the new bridge (each topic's subscription reconnects on its own)
        wait_for(lambda: all(_vicon_stamp(watch, rid) > clock_at_kill for rid in START), 30,
                 interval=0.05, what="VICON frames from the respawned bridge")
        vicon_lag = time.perf_counter() - t_clock
        watch.wait_sim(1.0)
        for rid, start in START.items():  # VICON: at the start pose, standing still
            assert math.dist(watch.pose(rid)[:2], start[:2]) < 0.02, (rid, watch.pose(rid))
        before = {rid: watch.pose(rid) for rid in START}
        watch.wait_sim(1.0)
        for rid in START:
            assert math.dist(before[rid][:2], watch.pose(rid)[:2]) < 1e-3, (rid, before,
                                                                            watch.pose(rid))
        # the DB has the new poses (sensing wrote them)
        wait_for(lambda: (r := _db_pose(SMARTPAL)) is not None and
                 math.dist((r.x, r.y), START[SMARTPAL][:2]) < 0.02, 30, interval=0.2,
                 what="SmartPal V's start pose in the DB after the restart")

        # the next task succeeds (a short move of KXP)
        nxt = request(rospy_node, STEP_TASK, KXP)
        assert nxt.result == 1, nxt.message
        nxt_final = log.final(nxt.run_id, timeout=120)
        assert nxt_final.state == "succeeded", nxt_final.message
        with watch.lock:  # sim time never went back: odometry stamps across the restart
            stamps = [o[0] for o in watch.odom[SMARTPAL]]
        back = [(a, b) for a, b in zip(stamps, stamps[1:], strict=False) if b < a]
        assert not back and stamps[-1] > clock_at_kill, back[:3]
        # the journal has the aborted run, with its reason and its events
        from tms_db.client import JournalClient

        def journalled():
            runs, events, _ = JournalClient(timeout=10).read(run_id=resp.run_id, events=True)
            return runs and runs[0]["state"] == final.state and (runs, events)

        runs, events = wait_for(journalled, 20, interval=0.2, what="the aborted run journalled")
        assert [(r["state"], r["message"]) for r in runs] == [(final.state, final.message)]
        assert [(e["label"], e["event"]) for e in events if e["label"] == "move"][:1] == [
            ("move", "started")], events
        print(f"\nbridge killed at {clock_at_kill:.2f} s sim: run {resp.run_id} {final.state} "
              f"after {detection:.2f} s ({final.message}); VICON {vicon_lag:.2f} s after the "
              f"clock; next run {nxt_final.state}")
        figures.record("fault", "simulator bridge killed (respawned)", detection_s=detection,
                       outcome=final.state, reason=final.message, next=nxt_final.state,
                       journal="intact")
    finally:
        log.close()
        stop_system(rospy_node, system, watch)
        # a bridge stopped cleanly deletes its clock lease; one killed at the wrong moment
        # would leave it on the shared master, and a later bridge would continue its clock
        from tms_sim.restart import CLOCK_PARAM

        if rospy_node.has_param(CLOCK_PARAM):
            rospy_node.delete_param(CLOCK_PARAM)


def _vicon_stamp(watch, rid: int) -> float:
    with watch.lock:
        return watch.vicon[rid][3] if rid in watch.vicon else 0.0


def _bridge_respawned(old_pid: int) -> bool:
    try:
        return _pid_of_node("/tms_sim_bridge") != old_pid
    except Exception:
        return False


# ----------------------------------------------------------------------------- the master

def _env(uri: str) -> dict[str, str]:
    return dict(os.environ, ROS_MASTER_URI=uri, ROS_HOSTNAME="127.0.0.1")


def _master_call(uri: str, method: str, *args):
    code, msg, value = getattr(xmlrpc.client.ServerProxy(uri), method)("/tms_pytest_faults",
                                                                      *args)
    assert code == 1, f"{method}: {msg}"
    return value


def _services(uri: str) -> set[str]:
    try:
        _, _, srvs = _master_call(uri, "getSystemState")
    except (OSError, AssertionError):
        return set()
    return {name for name, _ in srvs}


def _kill_strays(uri: str) -> None:
    """Whatever is left running against the master at ``uri`` (roslaunch gives its nodes the
    URI with a trailing slash; roscore's rosout can outlive a launcher whose master was killed)."""
    kill_strays(uri)
    kill_strays(uri + "/")


class _Roscore:
    """A master of its own on ``port``: ``roscore`` (rosmaster, rosout, a /run_id) or, bare,
    ``rosmaster --core`` alone (no /run_id: its pid tells it apart)."""

    def __init__(self, port: int, bare: bool = False) -> None:
        self.port, self.uri, self.bare = port, f"http://127.0.0.1:{port}", bare
        self.procs: list[subprocess.Popen] = []

    def start(self) -> _Roscore:
        cmd = ["rosmaster", "--core", "-p", str(self.port)] if self.bare else \
            ["roscore", "-p", str(self.port)]
        self.procs.append(subprocess.Popen(cmd, env=_env(self.uri), stdout=subprocess.DEVNULL,
                                           stderr=subprocess.DEVNULL, start_new_session=True))
        try:
            wait_for(lambda: self.pid() > 0 and (
                self.bare or "/rosout/get_loggers" in _services(self.uri)), 30, interval=0.05,
                what=f"{cmd[0]} on port {self.port}")
        except TimeoutError:
            self.stop()
            raise
        return self

    def pid(self) -> int:
        try:
            return int(_master_call(self.uri, "getPid"))
        except (OSError, AssertionError):
            return 0

    def restart(self, bare: bool) -> int:
        """SIGKILL the rosmaster process (roscore's launcher then ends by itself) and start
        another on the same port; the killed one's pid."""
        pid = self.pid()
        os.kill(pid, signal.SIGKILL)
        self.bare = bare
        self.start()
        return pid

    def stop(self) -> None:
        for proc in self.procs:
            stop_process(proc)


class TsSystem:
    """``rosrun tms_bringup bringup`` (DB, scheduler; no recording) against the master at
    ``uri``, and robot planning as the rp_cmd double in a process of its own (outside the
    bringup, like a user's own node)."""

    def __init__(self, uri: str, tmp: Path) -> None:
        self.uri, self.tmp = uri, tmp
        self.log = tmp / "bringup.log"
        self.bringup: subprocess.Popen | None = None
        self.rp: subprocess.Popen | None = None
        self._old_rps: list[subprocess.Popen] = []
        self._clients: list[subprocess.Popen] = []
        self._rp_logs = 0

    def start(self) -> TsSystem:
        self.bringup = subprocess.Popen(
            ["rosrun", "tms_bringup", "bringup", "--db", str(self.tmp / "db.sqlite"),
             "--artifact-dir", str(self.tmp / "artifacts"), "--no-record",
             # a run that starts as soon as the scheduler is back waits this long for robot
             # planning (outside the bringup) to register again
             "service_wait_timeout:=15.0"], env=_env(self.uri), stdout=self.log.open("wb"),
            stderr=subprocess.STDOUT, start_new_session=True)
        return self

    def start_rp(self, *args: str, keep_old: bool = False) -> None:
        """A new rp_cmd double (the old one stopped, or with ``keep_old`` left running till
        the end): the way a rospy node registers with a new master is to start again."""
        if keep_old and self.rp is not None:
            self._old_rps.append(self.rp)
            self.rp = None
        self.stop_rp()
        self._rp_logs += 1
        log = (self.tmp / f"rp{self._rp_logs}.log").open("wb")
        self.rp = subprocess.Popen(
            [sys.executable, str(WS / "tests" / "doubles" / "rp_double.py"), "--name",
             "/rp_cmd", *args], env=_env(self.uri), stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True)

    def stop_rp(self) -> None:
        if self.rp is not None:
            stop_process(self.rp)
            self.rp = None

    def said(self, text: str) -> int:
        """How often the bringup printed ``text``."""
        return self.log.read_text(errors="replace").count(text) if self.log.exists() else 0

    def wait_said(self, text: str, count: int, timeout: float) -> None:
        wait_for(lambda: self.said(text) >= count or self.bringup.poll() is not None, timeout,
                 interval=0.05, what=f"the bringup printing {text!r} (#{count})")
        assert self.bringup.poll() is None, f"the bringup exited:\n{self.tail()}"

    def wait_ready(self, count: int, timeout: float = 90) -> None:
        """The bringup's ``count``-th ready, and robot planning registered."""
        self.wait_said("tms_bringup: ready", count, timeout)
        wait_for(lambda: "/rp_cmd" in _services(self.uri), 30, what="the rp_cmd double")

    def tail(self) -> str:
        return self.log.read_text(errors="replace")[-3000:]

    def request(self, *args: str, wait: bool = True) -> subprocess.CompletedProcess:
        """``rosrun tms_ur request ARGS [--wait]``."""
        follow = ["--wait", "--timeout", "60"] if wait else []
        return subprocess.run(["rosrun", "tms_ur", "request", *args, *follow],
                              env=_env(self.uri), capture_output=True, text=True, timeout=90)

    def request_waiting(self, *args: str) -> tuple[subprocess.Popen, Path]:
        """``rosrun tms_ur request ARGS --wait`` left running: the process and its output."""
        self._rp_logs += 1
        out = self.tmp / f"request{self._rp_logs}.log"
        with out.open("wb") as f:
            proc = subprocess.Popen(["rosrun", "tms_ur", "request", *args, "--wait",
                                     "--timeout", "120"], env=_env(self.uri), stdout=f,
                                    stderr=subprocess.STDOUT, start_new_session=True)
        self._clients.append(proc)
        return proc, out

    def journal(self, run_id: int) -> dict:
        """The journal's row of a run as the DB file holds it (read-only, beside the DB
        node); {"state": ""} if there is none."""
        con = sqlite3.connect(f"file:{self.tmp / 'db.sqlite'}?mode=ro", uri=True, timeout=5)
        con.row_factory = sqlite3.Row
        try:
            row = con.execute("SELECT * FROM runs WHERE run_id = ?", (run_id,)).fetchone()
        except sqlite3.OperationalError:  # not created yet
            row = None
        finally:
            con.close()
        return dict(row) if row is not None else {"state": ""}

    def stop(self) -> None:
        self.stop_rp()
        for proc in self._old_rps + self._clients:
            stop_process(proc)
        if self.bringup is not None:
            stop_process(self.bringup, timeout=45)


def _accepted_run(out: subprocess.CompletedProcess) -> int:
    """The run id of ``rosrun tms_ur request``'s "accepted: run N" line."""
    run_id = _accepted_in(out.stdout)
    if run_id is None:
        raise AssertionError(f"request not accepted:\n{out.stdout}{out.stderr}")
    return run_id


def _accepted_in(text: str) -> int | None:
    for line in text.splitlines():
        if line.startswith("accepted: run "):
            return int(line.split()[2].rstrip(":,"))
    return None


def _succeeded(out: subprocess.CompletedProcess) -> int:
    """The run id of a request that ``rosrun tms_ur request --wait`` saw succeed."""
    assert out.returncode == 0, out.stdout + out.stderr
    return _accepted_run(out)


MOVE = (str(SIMPLE_TASK), "--object", str(CHIPSTAR), "--robot")


@pytest.mark.timeout(240)
def test_a_restarted_master_gets_the_system_back(tmp_path):
    core = _Roscore(free_port()).start()
    ts = TsSystem(core.uri, tmp_path)
    try:
        ts.start()
        # robot planning that takes its time: run A is in flight when the master dies, B queued
        ts.start_rp("--delay", "60")
        ts.wait_ready(1)
        # a user waits for run A with `request --wait`: it must learn how A ended
        client, client_log = ts.request_waiting(*MOVE, str(SMARTPAL))
        run_a = wait_for(lambda: _accepted_in(client_log.read_text()), 60, interval=0.1,
                         what="run A accepted")
        run_b = _accepted_run(ts.request(*MOVE, str(SMARTPAL), wait=False))
        # (the scheduler journals in batches: wait until the DB has both)
        wait_for(lambda: ts.journal(run_a)["state"] == "running" and
                 ts.journal(run_b)["state"] == "queued", 30, interval=0.1,
                 what=f"run {run_a} running and {run_b} queued in the journal")

        t_kill = time.perf_counter()
        old_pid = core.restart(bare=True)  # a bare master: no /run_id, a new pid
        # robot planning (not the bringup's) registers again by starting again; the old one
        # keeps run A's call until its scheduler goes (a scheduler that saw it fail would
        # start B before the bringup restarts it)
        ts.start_rp(keep_old=True)
        ts.wait_said("the ROS master restarted", 1, 30)
        detection = time.perf_counter() - t_kill
        ts.wait_ready(2)
        ready = time.perf_counter() - t_kill
        said = ts.log.read_text(errors="replace").split("the ROS master restarted")[1]
        said = said.splitlines()[0]
        assert "run_id" in said and f"-> pid {core.pid()}): restarting the system's nodes" in \
            said, said
        assert core.pid() != old_pid
        assert {"/tms_ts_master", "/tms_db_reader", "/tms_ts/cancel"} <= _services(core.uri)

        # the run in flight ended (its scheduler went down with the master), the queued one
        # continued from the journal, and a new request is served
        ended = wait_for(lambda: (r := ts.journal(run_a))["state"] not in ("", "queued",
                                                                            "running") and r,
                         60, interval=0.1, what=f"run {run_a} ended after the restart")
        outcome = time.perf_counter() - t_kill
        assert ended["state"] in ("preempted", "aborted") and ended["message"], ended
        # the waiting client printed that end (the journal's, or the status its scheduler
        # published as it shut down) within 10 s of it, not a timeout 120 s later
        client.wait(60)  # a hang guard; the bound under test is the next one
        client_s = time.perf_counter() - t_kill - outcome
        said = client_log.read_text()
        assert client.returncode == 1, said
        assert (f"request: run {run_a} {ended['state']}: {ended['message']}" in said
                or f"request: run {run_a} aborted: task scheduler shut down" in said), said
        assert "did not finish" not in said and "Traceback" not in said, said
        assert client_s < 10.0, f"the client said how run {run_a} ended {client_s:.1f} s late"
        wait_for(lambda: ts.journal(run_b)["state"] == "succeeded", 60, interval=0.1,
                 what=f"queued run {run_b} succeeded after the restart")
        assert _succeeded(ts.request(*MOVE, str(KXP))) > run_b
        recovered = time.perf_counter() - t_kill
        figures.record("fault", "ROS master restarted", detection_s=detection, ready_s=ready,
                       outcome_s=outcome, recovery_s=recovered, outcome=ended["state"],
                       reason=ended["message"], next="succeeded", journal="intact")
        print(f"\nmaster restarted: said so after {detection:.2f} s, ready after {ready:.2f} s, "
              f"next run done after {recovered:.2f} s; run {run_a} {ended['state']}: "
              f"{ended['message']}")
    finally:
        ts.stop()
        core.stop()
        _kill_strays(core.uri)


@pytest.mark.timeout(180)
def test_the_master_the_bringup_started_is_started_again_when_it_dies(tmp_path):
    uri = f"http://127.0.0.1:{free_port()}"  # no master there: the bringup starts its own
    ts = TsSystem(uri, tmp_path)
    try:
        # a request sent before the bringup (and its master) is up waits for them, and says so
        client, client_log = ts.request_waiting(*MOVE, str(SMARTPAL), "--connect-timeout", "90")
        wait_for(lambda: "for the ROS master at" in client_log.read_text(), 60, interval=0.1,
                 what="the request waiting for the master")
        assert client.poll() is None, client_log.read_text()
        ts.start()
        ts.start_rp()
        ts.wait_ready(1)
        assert client.wait(90) == 0, client_log.read_text()
        first = _accepted_in(client_log.read_text())
        assert f"run {first} succeeded" in client_log.read_text()

        old_pid = int(_master_call(uri, "getPid"))
        t_kill = time.perf_counter()
        os.kill(old_pid, signal.SIGKILL)
        ts.start_rp()  # waits for the new master
        ts.wait_said("the ROS master the bringup started", 1, 30)
        detection = time.perf_counter() - t_kill
        ts.wait_ready(2)
        assert int(_master_call(uri, "getPid")) != old_pid
        assert {"/tms_ts_master", "/tms_db_reader", "/rosout/get_loggers"} <= _services(uri)
        assert _succeeded(ts.request(*MOVE, str(KXP))) > first
        recovered = time.perf_counter() - t_kill
        assert ts.journal(first)["state"] == "succeeded"  # stored before the kill
        figures.record("fault", "ROS master (the bringup's own) killed", detection_s=detection,
                       recovery_s=recovered, outcome="master and nodes restarted",
                       reason="bringup: the ROS master the bringup started died",
                       next="succeeded", journal="intact")
    finally:
        ts.stop()
        _kill_strays(uri)


# ----------------------------------------------------------------------------- Ctrl-C mid-run

class LaunchedTs(TsSystem):
    """``roslaunch tms_bringup tms_ts.launch`` as a user starts it (no recording), on a master
    it starts itself at ``uri``; robot planning, clients and the journal as in TsSystem."""

    def start(self) -> LaunchedTs:
        self.bringup = subprocess.Popen(
            ["roslaunch", "tms_bringup", "tms_ts.launch", f"db_path:={self.tmp / 'db.sqlite'}",
             f"artifact_dir:={self.tmp / 'artifacts'}", "record:=false"], env=_env(self.uri),
            stdout=self.log.open("wb"), stderr=subprocess.STDOUT, start_new_session=True)
        return self


def _node_pid(uri: str, name: str) -> int:
    """The pid of a node of the master at ``uri``, asked over the node's own XML-RPC API."""
    api = _master_call(uri, "lookupNode", name)
    code, msg, pid = xmlrpc.client.ServerProxy(api).getPid("/tms_pytest_faults")
    assert code == 1, msg
    return int(pid)


@pytest.mark.timeout(180)
def test_ctrl_c_of_a_launch_mid_run_journals_the_end_its_status_gave(tmp_path):
    """Every node signalled at once (the DB first, then the scheduler, then roslaunch, which
    signals each again): the DB serves on for its grace, the scheduler journals the end of the
    run it was executing before stopping the robot, so the journal holds the end that
    `request --wait` printed from the status topic, not the next start's "scheduler
    restarted"; and the launch ends before roslaunch escalates to SIGTERM."""
    uri = f"http://127.0.0.1:{free_port()}"  # no master there: roslaunch starts its own
    ts = LaunchedTs(uri, tmp_path)
    try:
        ts.start()
        ts.start_rp("--delay", "600")  # robot planning that holds the run in flight
        wait_for(lambda: {"/tms_ts_master", "/tms_db/journal_write", "/rp_cmd"}
                 <= _services(uri), 90, interval=0.1, what=f"the launch up\n{ts.tail()}")
        client, client_log = ts.request_waiting(*MOVE, str(SMARTPAL))
        run = wait_for(lambda: _accepted_in(client_log.read_text()), 60, interval=0.1,
                       what="the run accepted")
        wait_for(lambda: "move started" in client_log.read_text() and
                 ts.journal(run)["state"] == "running", 30, interval=0.1,
                 what=f"run {run}'s rp_cmd call in flight and journalled")
        nodes = [_node_pid(uri, n) for n in ("/tms_db_manager", "/tms_ts_master")]
        t_int = time.perf_counter()
        for pid in nodes:  # roslaunch starts each node in a process group of its own
            os.killpg(pid, signal.SIGINT)
        os.killpg(ts.bringup.pid, signal.SIGINT)  # Ctrl-C in roslaunch's terminal
        code = ts.bringup.wait(60)  # a hang guard: roslaunch escalates after 15 s a node
        stopped = time.perf_counter() - t_int
        log = ts.log.read_text(errors="replace")
        assert code == 0, log[-3000:]
        assert "escalating" not in log, log[-3000:]  # every node ended on SIGINT
        client.wait(30)  # the master is gone: the client has what it will get
        said = client_log.read_text()
        said_end = f"request: run {run} aborted: "
        assert client.returncode == 1 and said_end in said, said
        reason = said.split(said_end, 1)[1].splitlines()[0]
        assert reason == "task scheduler shut down", said
        row = ts.journal(run)
        assert (row["state"], row["message"]) == ("aborted", reason), (row, log[-3000:])
        assert row["ended"], row
        # the DB's grace saw the scheduler's last write
        assert "tms_db_manager: SIGINT: serving journal writes" in log, log[-3000:]
        grace = log.split("tms_db_manager: shutting down after a ", 1)[1].split()
        assert int(grace[3].lstrip("(")) >= 1, grace[:6]
        figures.record("fault", "Ctrl-C of tms_ts.launch mid-run", outcome="aborted",
                       reason=reason, stopped_s=stopped, db_grace_s=float(grace[0]),
                       journal="the status's end")
        print(f"\nCtrl-C mid-run: launch ended {stopped:.1f} s after SIGINT, the DB's grace "
              f"{grace[0]} s; run {run} journalled aborted: {reason}")
    finally:
        ts.stop()
        _kill_strays(uri)
