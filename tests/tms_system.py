"""Bring the real DB + task scheduler up for a test module, and follow runs on their topics."""
from __future__ import annotations

import threading
import time
from pathlib import Path

from rosutil import rosrun, stop_process, wait_for

FINAL = ("succeeded", "aborted", "preempted")


class StatusLog:
    """Collects /tms_ts/task_status and /tms_ts/subtask_event per run id."""

    def __init__(self, rospy) -> None:
        from tms_msg_ts.msg import SubtaskEvent, TaskStatus

        self.rospy = rospy
        self.status: dict[int, list] = {}
        self.events: dict[int, list] = {}
        self.ended: dict[int, float] = {}  # perf_counter when the final status arrived
        self.cond = threading.Condition()
        self.subs = [
            rospy.Subscriber("/tms_ts/task_status", TaskStatus, self._on_status, queue_size=1000),
            rospy.Subscriber("/tms_ts/subtask_event", SubtaskEvent, self._on_event,
                             queue_size=1000),
        ]

    def _on_status(self, msg) -> None:
        with self.cond:
            self.status.setdefault(msg.run_id, []).append(msg)
            if msg.state in FINAL:
                self.ended.setdefault(msg.run_id, time.perf_counter())
            self.cond.notify_all()

    def _on_event(self, msg) -> None:
        with self.cond:
            self.events.setdefault(msg.run_id, []).append(msg)
            self.cond.notify_all()

    def final(self, run_id: int, timeout: float = 20.0):
        """The final TaskStatus of ``run_id`` (waits, bounded)."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                for msg in self.status.get(run_id, []):
                    if msg.state in FINAL:
                        return msg
                left = deadline - time.monotonic()
                if left <= 0:
                    seen = [m.state for m in self.status.get(run_id, [])]
                    raise TimeoutError(f"run {run_id} did not end within {timeout} s; "
                                       f"states seen: {seen}")
                self.cond.wait(left)

    def wait_events(self, run_id: int, count: int, timeout: float = 10.0) -> list:
        """The run's subtask events once ``count`` have arrived: events and statuses come on
        two topics, so the final status may overtake the last events."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while len(self.events.get(run_id, [])) < count:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"run {run_id}: {len(self.events.get(run_id, []))} "
                                       f"of {count} subtask events within {timeout} s")
                self.cond.wait(left)
            return list(self.events[run_id])

    def end_time(self, run_id: int) -> float | None:
        with self.cond:
            return self.ended.get(run_id)

    def forget_before(self, run_id: int) -> None:
        """Drop what was collected for runs before ``run_id`` (long benchmarks)."""
        with self.cond:
            for store in (self.status, self.events, self.ended):
                for k in [k for k in store if k < run_id]:
                    del store[k]

    def states(self, run_id: int) -> list[str]:
        with self.cond:
            return [m.state for m in self.status.get(run_id, [])]

    def wait_connected(self, timeout: float = 10.0) -> None:
        wait_for(lambda: all(s.get_num_connections() > 0 for s in self.subs), timeout,
                 what="subscriptions to the task scheduler's topics")

    def close(self) -> None:
        for sub in self.subs:
            sub.unregister()


class TmsSystem:
    """``rosrun tms_bringup bringup`` in a process of its own, with a fresh database."""

    def __init__(self, tmp: Path, *launch_args: str) -> None:
        self.tmp = tmp
        self.db_path = tmp / "tms_db.sqlite"
        self.artifact_dir = tmp / "artifacts"
        self.log = tmp / "bringup.log"
        self.bag_dir = tmp / "bags"
        self.launch_args = launch_args
        self.proc = None

    def start(self, timeout: float = 40.0) -> TmsSystem:
        self.tmp.mkdir(parents=True, exist_ok=True)
        self.proc = rosrun("tms_bringup", "bringup", "--db", str(self.db_path),
                           "--artifact-dir", str(self.artifact_dir),
                           "--bag-dir", str(self.bag_dir), *self.launch_args,
                           log=self.log)
        try:
            wait_for(self._ready, timeout, interval=0.05, what="tms_bringup: ready")
        except TimeoutError:
            self.stop()
            raise RuntimeError(
                f"bringup did not come up:\n{self.log.read_text()[-3000:]}") from None
        return self

    def _ready(self) -> bool:
        if self.proc.poll() is not None:
            raise RuntimeError(f"bringup exited with {self.proc.returncode}:\n"
                               f"{self.log.read_text()[-3000:]}")
        return "tms_bringup: ready" in self.log.read_text(errors="replace")

    @property
    def bag_path(self) -> Path | None:
        """The bag this bringup records (from its log), or None."""
        for line in self.log.read_text(errors="replace").splitlines():
            if line.startswith("tms_bringup: recording "):
                return Path(line.split("tms_bringup: recording ", 1)[1].strip())
        return None

    def stop(self) -> None:
        if self.proc is not None:
            # roslaunch gives each node 15 s for SIGINT, then SIGTERM: let it finish its job
            stop_process(self.proc, timeout=45)


def request(rospy, task_id: int, robot_id: int = 0, object_id: int = 0, user_id: int = 0,
            place_id: int = 0, priority: int = 0):
    """Call /tms_ts_master once (bounded wait for it)."""
    from tms_msg_ts.srv import ts_req

    rospy.wait_for_service("/tms_ts_master", timeout=10)
    proxy = rospy.ServiceProxy("/tms_ts_master", ts_req)
    return proxy(rostime=0, task_id=task_id, robot_id=robot_id, object_id=object_id,
                 user_id=user_id, place_id=place_id, priority=priority)


def write_task(rospy, task_id: int, name: str, rpn: str, timeout: float = 10.0) -> None:
    """Write a task definition into the DB on tms_db_data and wait until the reader has it."""
    from tms_msg_db.msg import Tmsdb, TmsdbStamped
    from tms_msg_db.srv import TmsdbGetData

    pub = _publisher(rospy, "tms_db_data", TmsdbStamped)
    reader = rospy.ServiceProxy("/tms_db_reader", TmsdbGetData)
    msg = TmsdbStamped(tmsdb=[Tmsdb(id=task_id + 100000, type="task", name=name, etcdata=rpn)])

    def stored() -> bool:
        pub.publish(msg)
        rows = reader(Tmsdb(id=task_id + 100000)).tmsdb
        return bool(rows) and rows[0].etcdata == rpn

    wait_for(stored, timeout, interval=0.1, what=f"task {task_id} stored in the DB")


_pubs: dict = {}


def _publisher(rospy, topic: str, cls):
    if topic not in _pubs:
        _pubs[topic] = rospy.Publisher(topic, cls, queue_size=100)
        wait_for(lambda: _pubs[topic].get_num_connections() > 0, 10,
                 what=f"a subscriber on {topic}")
    return _pubs[topic]
