"""Helpers of the load suite (tests/test_load.py): a node's resources from /proc, a bounded
follower of /tms_ts/task_status, and the journal read back over ROS.

Kept ROS-light: rospy is imported only where a node is needed.
"""
from __future__ import annotations

import itertools
import os
import threading
import time
import xmlrpc.client
from dataclasses import dataclass
from pathlib import Path

FINAL = ("succeeded", "aborted", "preempted")
# /proc/net/tcp states (include/net/tcp_states.h)
TCP_ESTABLISHED, TCP_CLOSE_WAIT, TCP_LISTEN = "01", "08", "0A"


def node_pid(name: str) -> int:
    """The pid of ROS node ``name`` on this master, asked through its own slave API."""
    import rosgraph

    uri = rosgraph.Master("/tms_pytest_load").lookupNode("/" + name.lstrip("/"))
    code, msg, pid = xmlrpc.client.ServerProxy(uri).getPid("/tms_pytest_load")
    if code != 1:
        raise RuntimeError(f"node {name} did not give its pid: {msg}")
    return int(pid)


@dataclass
class Usage:
    """What one process holds at one instant."""

    rss_mb: float
    threads: int
    fds: int
    sockets: int
    tcp_established: int
    tcp_close_wait: int
    tcp_inbound: int  # established connections its clients opened to its listening ports
    pooled: int = 0   # established connections it opened to the ``pool_peer`` of usage()


def _status_field(pid: int, key: str) -> str:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return line.split(":", 1)[1].strip()
    raise KeyError(f"/proc/{pid}/status has no {key}")


def _socket_inodes(pid: int) -> tuple[int, set[str]]:
    """(open fds, inodes of the sockets among them)."""
    fd_dir = Path(f"/proc/{pid}/fd")
    names = os.listdir(fd_dir)
    inodes = set()
    for fd in names:
        try:
            target = os.readlink(fd_dir / fd)
        except OSError:  # closed between listdir and readlink
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    return len(names), inodes


def _tcp_rows(pid: int, inodes: set[str]) -> list[list[str]]:
    """Rows of /proc/<pid>/net/tcp{,6} of the sockets in ``inodes``."""
    rows = []
    for table in ("tcp", "tcp6"):
        try:
            lines = Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        rows += [cols for cols in map(str.split, lines) if len(cols) > 9 and cols[9] in inodes]
    return rows


def _port(address: str) -> str:
    return address.rsplit(":", 1)[1]


def listening_ports(pid: int) -> set[str]:
    """The TCP ports (hex, as /proc writes them) ``pid`` listens on."""
    return {_port(c[1]) for c in _tcp_rows(pid, _socket_inodes(pid)[1]) if c[3] == TCP_LISTEN}


def usage(pid: int, pool_peer: int | None = None) -> Usage:
    """RSS (VmRSS), threads, open fds, socket fds and its TCP connections: established, in
    CLOSE_WAIT (the peer closed, it did not), opened by its clients, and opened by it to the
    process ``pool_peer`` (where its bounded connection pools point)."""
    rss_kb = int(_status_field(pid, "VmRSS").split()[0])
    threads = int(_status_field(pid, "Threads"))
    fds, inodes = _socket_inodes(pid)
    rows = _tcp_rows(pid, inodes)
    own = {_port(c[1]) for c in rows if c[3] == TCP_LISTEN}
    peer = listening_ports(pool_peer) if pool_peer else set()
    established = [c for c in rows if c[3] == TCP_ESTABLISHED]
    inbound = sum(_port(c[1]) in own for c in established)
    pooled = sum(_port(c[1]) not in own and _port(c[2]) in peer for c in established)
    return Usage(rss_kb / 1024, threads, fds, len(inodes), len(established),
                 sum(c[3] == TCP_CLOSE_WAIT for c in rows), inbound, pooled)


def listen_overflows() -> int:
    """The kernel's count of connections dropped because a listen backlog was full
    (TcpExt ListenOverflows, this network namespace; -1 if unreadable)."""
    try:
        lines = Path("/proc/net/netstat").read_text().splitlines()
    except OSError:
        return -1
    for head, values in zip(lines[::2], lines[1::2], strict=False):
        if head.startswith("TcpExt:"):
            row = dict(zip(head.split()[1:], values.split()[1:], strict=False))
            return int(row.get("ListenOverflows", -1))
    return -1


@dataclass
class RunSeen:
    """What the status topic said of one run: receipt order numbers and the final state."""

    robot_id: int
    priority: int
    first: int                    # receipt number of the run's first status of any state
    running: int | None = None    # receipt number of its first 'running'
    state: str = ""               # final state, '' while not ended
    message: str = ""
    ended_at: float | None = None  # perf_counter when the final status arrived
    finals: int = 0               # final statuses received (a correct scheduler sends one)


class RunTracker:
    """Follows /tms_ts/task_status keeping one small record per run, not the messages.

    Receipt numbers order everything the scheduler published on the topic: one publisher
    thread writes it and TCP keeps its order. The queue is unbounded (``queue_size=None``) so
    no status is dropped however far the callback falls behind.
    """

    def __init__(self, rospy) -> None:
        from tms_msg_ts.msg import TaskStatus

        self.runs: dict[int, RunSeen] = {}
        self.messages = 0
        self._n = itertools.count(1)
        self._cond = threading.Condition()
        self.sub = rospy.Subscriber("/tms_ts/task_status", TaskStatus, self._on_status,
                                    queue_size=None)

    def _on_status(self, msg) -> None:
        with self._cond:
            n = next(self._n)
            self.messages += 1
            seen = self.runs.get(msg.run_id)
            if seen is None:
                seen = self.runs[msg.run_id] = RunSeen(msg.robot_id, msg.priority, n)
            if msg.state == "running" and seen.running is None:
                seen.running = n
            if msg.state in FINAL:
                seen.finals += 1
                if not seen.state:
                    seen.state, seen.message = msg.state, msg.message
                    seen.ended_at = time.perf_counter()
                    self._cond.notify_all()

    def wait_connected(self, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while self.sub.get_num_connections() == 0:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no connection to /tms_ts/task_status within {timeout} s")
            time.sleep(0.02)

    def wait_ended(self, run_ids: list[int], timeout: float) -> None:
        """Wait (bounded) until every run in ``run_ids`` has a final status."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                left = [i for i in run_ids if not (i in self.runs and self.runs[i].state)]
                if not left:
                    return
                rest = deadline - time.monotonic()
                if rest <= 0:
                    shown = {i: self.runs[i].running and "running" or "queued"
                             for i in left[:10] if i in self.runs}
                    raise TimeoutError(
                        f"{len(left)} of {len(run_ids)} runs had no final status within "
                        f"{timeout} s (first: {left[:10]}; seen of those: {shown})")
                self._cond.wait(min(rest, 0.5))

    def forget(self, run_ids: list[int]) -> None:
        """Drop the records of ``run_ids`` (long runs keep only their open window)."""
        with self._cond:
            for i in run_ids:
                self.runs.pop(i, None)

    def snapshot(self) -> dict[int, RunSeen]:
        with self._cond:
            return dict(self.runs)

    def close(self) -> None:
        self.sub.unregister()


def journal_runs(rospy, state: str = "", limit: int = 0, timeout: float = 30.0) -> list:
    """The journal's runs (JournalRun messages) over /tms_db/journal_read, newest first."""
    from tms_msg_db.srv import JournalRead

    rospy.wait_for_service("/tms_db/journal_read", timeout=timeout)
    resp = rospy.ServiceProxy("/tms_db/journal_read", JournalRead)(
        run_id=0, state=state, robot_id=0, limit=limit, events=False)
    if resp.result != 1:
        raise RuntimeError(f"journal_read failed: {resp.message}")
    return list(resp.runs)


def wait_journalled(rospy, run_ids: list[int], timeout: float) -> dict:
    """Wait (bounded) until the journal holds every run of ``run_ids`` in a final state;
    returns {run_id: JournalRun} of those runs."""
    want = set(run_ids)
    deadline = time.monotonic() + timeout
    while True:
        # newest first: the window from the newest run back past the oldest wanted one
        rows = {r.run_id: r for r in journal_runs(rospy, limit=max(run_ids) - min(run_ids) + 1000)
                if r.run_id in want}
        done = {i: r for i, r in rows.items() if r.state in FINAL}
        if len(done) == len(want):
            return done
        if time.monotonic() > deadline:
            missing = sorted(want - set(done))
            raise TimeoutError(
                f"{len(missing)} of {len(want)} runs not journalled as ended within {timeout} s "
                f"(first: {missing[:10]}; their journal states: "
                f"{[(i, rows[i].state) for i in missing[:10] if i in rows]})")
        time.sleep(0.2)
