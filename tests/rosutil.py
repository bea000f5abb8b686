"""Helpers for tests that need ROS: a private master on a free port and nodes started as processes.

Kept out of any package named ``tests`` (standalone-smach installs one into site-packages).
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
import xmlrpc.client
from pathlib import Path

WS = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port on loopback that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def master_up(uri: str) -> bool:
    try:
        code, _, _ = xmlrpc.client.ServerProxy(uri).getPid("/tms_pytest_probe")
        return code == 1
    except OSError:
        return False


class Master:
    """A rosmaster (with /rosout) of its own on a free loopback port."""

    def __init__(self) -> None:
        self.port = free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen | None = None

    def start(self, timeout: float = 15.0) -> Master:
        env = dict(os.environ, ROS_MASTER_URI=self.uri, ROS_HOSTNAME="127.0.0.1")
        self.proc = subprocess.Popen(
            ["roscore", "-p", str(self.port)], env=env, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if master_up(self.uri):
                return self
            if self.proc.poll() is not None:
                raise RuntimeError(
                    f"roscore on port {self.port} exited with {self.proc.returncode}")
            time.sleep(0.05)
        self.stop()
        raise RuntimeError(f"roscore on port {self.port} did not come up within {timeout} s")

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            stop_process(self.proc)
        kill_strays(self.uri)


def kill_strays(master_uri: str) -> list[int]:
    """SIGKILL what is still running against ``master_uri`` (found by its environment).

    roslaunch starts each node in a session of its own, so a bringup killed before it finished
    shutting down leaves orphans; they must not outlive the test session that started them.
    """
    # roslaunch hands its nodes the URI with a trailing slash
    needles = {f"ROS_MASTER_URI={master_uri.rstrip('/')}{tail}".encode() for tail in ("", "/")}
    killed = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if needles & set((entry / "environ").read_bytes().split(b"\0")):
                os.kill(int(entry.name), signal.SIGKILL)
                killed.append(int(entry.name))
        except (OSError, ProcessLookupError):
            continue
    return killed


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    """SIGINT the process group, then SIGKILL it if it does not end in time."""
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGINT)
    except ProcessLookupError:
        return
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5)


def forget_stale(name: str | None = None, timeout: float = 1.0) -> list[str]:
    """Drop the master's registrations of dead nodes (all, or just ``name``); return them.

    A killed node's registrations stay at the master; when a node of the same name registers,
    the master shuts down whatever process now has the old node's port (tms_bringup.graph).
    """
    import rosgraph

    from tms_bringup.graph import forget_stale_nodes

    try:
        names = None if name is None else ["/" + name.lstrip("/")]
        return forget_stale_nodes(rosgraph.Master("/tms_pytest_cleanup"), timeout, names)
    except (OSError, rosgraph.MasterError):
        return []  # no master (yet): nothing registered to clean


# parameters every roscore has; a module that started the master finds only these before it
ROSCORE_PARAMS = {"/run_id", "/rosdistro", "/rosversion"}


def param_names(uri: str) -> set[str]:
    """The parameter names on the master at ``uri``."""
    import rosgraph

    return set(rosgraph.Master("/tms_pytest_params", master_uri=uri).getParamNames())


def drop_params_since(uri: str, before: set[str] | None) -> list[str]:
    """Delete from the master at ``uri`` every parameter namespace that appeared since
    ``before`` (``param_names`` then; None: the master was not up, so only a roscore's own
    parameters count as before), and /use_sim_time; return what was deleted.

    A launch file's nodes leave their private parameters on the master (roslaunch never deletes
    them): a later test's node of the same name would read them, e.g. tms_ts_master's
    ``~world_topic`` makes it wait for a simulator that is not there."""
    import rosgraph

    master = rosgraph.Master("/tms_pytest_params", master_uri=uri)
    new = param_names(uri) - (ROSCORE_PARAMS if before is None else before)
    spaces = {"/" + n.split("/")[1] for n in new}
    spaces -= {"/roslaunch", *ROSCORE_PARAMS}
    spaces.add("/use_sim_time")  # set by tms_sim.launch; later modules run on wall time
    dropped = []
    for space in sorted(spaces):
        try:
            master.deleteParam(space)
            dropped.append(space)
        except rosgraph.MasterError:  # not there
            pass
    return dropped


def rosrun(pkg: str, exe: str, *args: str, name: str | None = None, params: dict | None = None,
           log: Path | None = None) -> subprocess.Popen:
    """Start ``rosrun pkg exe`` in its own process group; private params as _name:=value.

    Registrations left by killed nodes are dropped first (see forget_stale).
    """
    cmd = ["rosrun", pkg, exe, *args]
    forget_stale()
    if name:
        cmd.append(f"__name:={name}")
    for k, v in (params or {}).items():
        cmd.append(f"_{k}:={v}")
    out = open(log, "ab") if log else subprocess.DEVNULL  # noqa: SIM115 - handed to the child
    return subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)


def wait_for(pred, timeout: float, interval: float = 0.02, what: str = "condition"):
    """Poll ``pred`` until it returns a truthy value; raise TimeoutError naming ``what``."""
    deadline = time.monotonic() + timeout
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(interval)
