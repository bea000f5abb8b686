"""The ``tms_ts_master`` node: a thin rospy adapter around the scheduler core.

Services: ``tms_ts_master`` (tms_msg_ts/ts_req), ``tms_ts/cancel`` (ts_cancel),
``tms_ts_state_control`` (ts_state_control, the timing control). Topics: ``tms_ts/task_status``
(TaskStatus, at every change), ``tms_ts/subtask_event`` (SubtaskEvent), ``tms_ts/script``
(TaskScript, each run's emitted SMACH script), ``tms_ts/request_event`` (TsRequestEvent, each
served ts_req call with its response, so that a rosbag holds the requests).
"""
from __future__ import annotations

import os
import socket
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable
from typing import Any

import rospy

from tms_db.client import DbClient, DbError, DbUnavailable, JournalClient
from tms_db.store import DbError as StoreError
from tms_db.store import capabilities_of, deadline_of
from tms_msg_rp.msg import Subtask
from tms_msg_rp.srv import rp_estimate, rp_estimateRequest, rp_stop, rp_stopRequest
from tms_msg_ts.msg import RobotCandidate, SubtaskEvent, TaskScript, TaskStatus, TsRequestEvent
from tms_msg_ts.srv import (
    ts_cancel,
    ts_cancelResponse,
    ts_req,
    ts_reqResponse,
    ts_state_control,
    ts_state_controlRequest,
    ts_state_controlResponse,
)
from tms_ts import clocks, journal, rpn, service_state, status_memory, world_gate
from tms_ts.executor import Executor
from tms_ts.introspection_ros import IntrospectionPublisher
from tms_ts.master import Accepted, TaskMaster
from tms_ts.scheduler import FINAL_STATES, RUNNING, Run
from tms_ts.selection import Estimate, RobotInfo
from tms_ts.smach_compat import route_smach_logs_to_rospy
from tms_ts.timing import TimingControl

# runs read back from the journal at start (every unfinished one)
JOURNAL_READ_LIMIT = 1_000_000


def ros_time() -> float:
    """``rospy.get_time()`` without the two Time objects it makes a call: the clock is read
    about seven times a subtask (a fifth of a subtask's own cost in the scheduler). Same
    answer as rospy's ``get_rostime``: the time /clock last set under sim time, else the wall
    clock."""
    current = rospy.rostime._rostime_current
    return time.time() if current is None else current.to_sec()


if not hasattr(rospy.rostime, "_rostime_current"):  # another rospy: its own way, slower
    ros_time = rospy.get_time  # noqa: F811


class DbLookup:
    """The database as :func:`tms_ts.prepare.prepare` needs it, over ``tms_db_reader``."""

    def __init__(self, client: DbClient) -> None:
        self.client = client

    def definition(self, entity_id: int):
        return self.client.definition(entity_id)

    def subtask_names(self) -> dict[int, str]:
        return {int(r.id): r.name for r in self.client.by_type("subtask")}

    def subtasks(self) -> tuple[dict[int, str], dict[int, float]]:
        """Names and deadlines from one read of the subtask rows (a request needs both)."""
        rows = self.client.by_type("subtask")
        return {int(r.id): r.name for r in rows}, self.subtask_deadlines(rows)

    def subtask_deadlines(self, rows: list | None = None) -> dict[int, float]:
        out: dict[int, float] = {}
        for r in self.client.by_type("subtask") if rows is None else rows:
            try:
                seconds = deadline_of(r.etcdata)
            except StoreError as exc:  # a bad row must not block every request
                rospy.logwarn_throttle(60, "subtask %d: bad deadline in the DB: %s", r.id, exc)
                continue
            if seconds is not None:
                out[int(r.id)] = seconds
        return out

    def robots(self) -> list[RobotInfo]:
        out = []
        for r in self.client.by_type("robot"):
            try:
                caps = capabilities_of(r.etcdata)
            except StoreError as exc:
                rospy.logwarn_throttle(60, "robot %d: bad capabilities in the DB: %s", r.id, exc)
                caps = None
            out.append(RobotInfo(int(r.id), r.name, caps))
        return out


class RpEstimator:
    """Robot planning's ``tms_rp/estimate`` as a :data:`tms_ts.selection.Estimator`."""

    def __init__(self, service: str, timeout: float) -> None:
        self.service, self.timeout = service, timeout

    def __call__(self, robot_id: int, subtasks: list[tuple[int, list[float]]]) -> Estimate:
        req = rp_estimateRequest(robot_id=robot_id,
                                 subtasks=[Subtask(command=c, arg=a) for c, a in subtasks])
        try:
            resp = service_state.call_service(self.service, rp_estimate, req,
                                              wait_timeout=self.timeout,
                                              call_timeout=self.timeout)
        except RuntimeError as exc:
            return Estimate(False, message=str(exc))
        return Estimate(bool(resp.result), resp.path_length, resp.duration, list(resp.durations),
                        resp.message)


class RpStopper:
    """Robot planning's ``tms_rp/stop``: stop a robot now (bounded)."""

    def __init__(self, service: str, timeout: float) -> None:
        self.service, self.timeout = service, timeout

    def __call__(self, robot_id: int, reason: str) -> tuple[bool, str]:
        resp = service_state.call_service(
            self.service, rp_stop, rp_stopRequest(robot_id=robot_id, reason=reason),
            wait_timeout=self.timeout, call_timeout=self.timeout)
        if not resp.result:
            rospy.logwarn("stopping robot %d: %s", robot_id, resp.message)
        return bool(resp.result), resp.message


class RosJournal:
    """The DB's journal services as a :class:`tms_ts.master.JournalStore`."""

    def __init__(self, timeout: float) -> None:
        self.client = JournalClient(timeout=timeout)

    def write(self, entries: list[dict]) -> None:
        try:
            # the entries are the scheduler's own, made from checked requests and runs; the DB
            # node checks each on arrival and names a bad one (the writer then skips it alone)
            self.client.write(entries, check=False)
        except DbUnavailable as exc:
            raise journal.Unavailable(str(exc)) from None
        except DbError as exc:
            raise journal.Rejected(str(exc)) from None

    def read_unfinished(self) -> tuple[list[dict], int]:
        runs, _, max_id = self.client.read(state="unfinished", limit=JOURNAL_READ_LIMIT)
        return runs, max_id


def candidate_msgs(candidates: list[Any]) -> list[RobotCandidate]:
    return [RobotCandidate(robot_id=c.robot_id, name=c.name, capable=c.capable,
                           path_length=c.path_length, duration=c.duration, waiting=c.waiting,
                           cost=c.cost, message=c.message) for c in candidates]


class OrderedPublisher:
    """Publishes from one background thread, in the order things happened.

    rospy's queued ``publish`` ends with ``time.sleep(0)`` to hand over to its writer thread,
    about 0.1 ms a message on two cores; four of them a subtask would triple the per-subtask
    overhead. Here the run's thread only appends to a deque; this thread serialises and writes
    (a slow subscriber delays only it, never a run); order across topics is kept.
    Woken, it lets messages gather for COALESCE s: in bench_ts's series, 10 ms batches gave a
    subtask's p50 a quarter to a third less than 2 ms ones did (fewer wake-ups competing with the
    run for the interpreter); a status or event reaches subscribers at most that much later.
    """

    COALESCE = 0.01  # s

    def __init__(self) -> None:
        self._queue: deque = deque()
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._loop, name="tms_ts_publisher", daemon=True)
        self._thread.start()

    def publish(self, pub: rospy.Publisher, cls, stamp: rospy.Time | float, fields: dict,
                after: Any = None) -> None:
        """Queue a message (``stamp`` a rospy.Time or ROS time in seconds); ``after(msg)``, if
        given, runs in this thread once it is sent."""
        with self._cond:
            self._queue.append((pub, cls, stamp, fields, after))
            if len(self._queue) == 1:
                self._cond.notify()

    def call(self, fn: Any) -> None:
        """Run ``fn()`` in this thread, in order with the messages queued before it."""
        with self._cond:
            self._queue.append((None, fn, None, None, None))
            if len(self._queue) == 1:
                self._cond.notify()

    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._closed:
                    self._cond.wait()
                if not self._queue:
                    return
            # Let a few messages gather: one wake-up a batch instead of one a message keeps
            # this thread from taking the GIL between a run's subtasks.
            time.sleep(self.COALESCE)
            with self._cond:
                batch = list(self._queue)
                self._queue.clear()
            for pub, cls, stamp, fields, after in batch:
                if pub is None:  # a call(): e.g. the statuses for a late subscriber
                    try:
                        cls()
                    except Exception as exc:  # noqa: BLE001 - must not stop the publishing
                        rospy.logwarn("tms_ts publisher: %s", exc)
                    continue
                msg = cls()  # defaults, then the fields: a third of genpy's keyword constructor
                for name, value in fields.items():
                    setattr(msg, name, value)
                if isinstance(stamp, float):  # ROS time in seconds, from the run's thread:
                    # set on this message's own default stamp (as Time.from_sec would split it)
                    secs = int(stamp)
                    msg.header.stamp.secs = secs
                    msg.header.stamp.nsecs = int((stamp - secs) * 1_000_000_000)
                else:
                    msg.header.stamp = stamp
                try:
                    pub.publish(msg)
                except rospy.ROSException as exc:  # shutting down: nothing left to tell
                    rospy.logdebug("publish on %s failed: %s", pub.name, exc)
                if after is not None:
                    after(msg)

    def close(self, timeout: float = 2.0) -> None:
        """Publish what is queued (bounded), then stop."""
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout)


class LateSubscriber(rospy.SubscribeListener):
    """Sends a subscriber that connects to ``tms_ts/task_status`` the kept statuses (every
    queued and running run, the last ended ones) at once, to it alone."""

    def __init__(self, reporter: RosReporter) -> None:
        self.reporter = reporter

    def peer_subscribe(self, topic_name: str, topic_publish: Any, peer_publish: Any) -> None:
        # From rospy's connection thread; sent from the publisher's thread, in order with the
        # statuses around it (a publisher's buffer is not safe to share between two threads).
        def send() -> None:
            for msg in self.reporter.memory.snapshot():
                peer_publish(msg)

        self.reporter.out.call(send)


class RosReporter:
    """Publishes a run's status, subtask events and script."""

    def __init__(self, sim_time: bool = False,
                 keep_ended: int = status_memory.DEFAULT_KEEP_ENDED) -> None:
        self.sim_time = sim_time  # ROS time is the simulator's: durations say "sim"
        self.memory = status_memory.StatusMemory(keep_ended)
        # Everything LateSubscriber uses exists before the status topic does: a subscriber
        # already waiting (rostopic echo, a recorder) connects the moment it is advertised, and
        # an exception in peer_subscribe makes rospy drop that connection for good.
        self.out = OrderedPublisher()
        self._progress: dict[int, tuple[int, int]] = {}
        self._candidates: dict[int, list[RobotCandidate]] = {}  # made once a run
        self._lock = threading.Lock()
        # Synchronous publishers: OrderedPublisher's thread is the queue, so rospy's own
        # queue thread (and its hand-over) would only add a second hop.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.status_pub = rospy.Publisher("tms_ts/task_status", TaskStatus, queue_size=None,
                                              subscriber_listener=LateSubscriber(self))
            self.event_pub = rospy.Publisher("tms_ts/subtask_event", SubtaskEvent,
                                             queue_size=None)
            self.script_pub = rospy.Publisher("tms_ts/script", TaskScript, queue_size=None)
            # services are not recordable: each ts_req call goes out as an event for rosbag
            self.request_pub = rospy.Publisher("tms_ts/request_event", TsRequestEvent,
                                               queue_size=None)

    def status(self, run: Run, state: str, active: list[str], done: int, total: int,
               message: str, at: tuple[float, float] | None = None) -> None:
        """Publish a status; ``at`` = (ROS time, wall time) of the change, default now."""
        task = run.payload
        with self._lock:
            # every status of a run carries its candidates: their messages are made once
            candidates = self._candidates.get(run.run_id)
            if candidates is None:
                candidates = candidate_msgs(task.candidates) if task is not None else []
            if state in FINAL_STATES:
                self._progress.pop(run.run_id, None)
                self._candidates.pop(run.run_id, None)
            else:
                self._progress[run.run_id] = (done, total)
                self._candidates[run.run_id] = candidates
        ros_now, wall_now = at if at is not None else (ros_time(), time.time())
        duration = wall_duration = 0.0
        if run.started_at is not None and run.started_wall is not None:
            duration = max(0.0, ros_now - run.started_at)
            wall_duration = max(0.0, wall_now - run.started_wall)
        self.out.publish(self.status_pub, TaskStatus, float(ros_now), dict(
            run_id=run.run_id, task_id=run.task_id, task_name=run.task_name,
            robot_id=run.robot_id, priority=run.priority, state=state, active=active,
            done=done, total=total, message=message, candidates=candidates,
            duration=duration, wall_duration=wall_duration, sim_time=self.sim_time),
            after=lambda msg: self.memory.note(msg.run_id, msg.state, msg))

    def changed(self, run: Run) -> None:
        """Scheduler callback: queued, running, or a final state."""
        with self._lock:
            done, total = self._progress.get(run.run_id, (0, _total_of(run)))
        self.status(run, run.state, [], done, total, run.message or run.state,
                    at=instant_of(run))
        if run.state in FINAL_STATES:
            self.log(rospy.loginfo if run.state == "succeeded" else rospy.logwarn,
                     "run %d (task %d on robot %d) %s: %s", run.run_id, run.task_id,
                     run.robot_id, run.state, run.message)

    def log(self, log: Any, text: str, *args: Any) -> None:
        """Log a run's line from the publisher's thread, in order with its statuses: a log
        line (console, file, /rosout) costs ~0.3 ms of the interpreter, which a request would
        otherwise take from its run's way to the first rp_cmd."""
        self.out.call(lambda: log(text, *args))

    def event(self, run: Run, label: str, command: int, args: list[float], event: str,
              message: str, duration: float) -> None:
        self.out.publish(self.event_pub, SubtaskEvent, ros_time(), dict(
            run_id=run.run_id, task_id=run.task_id, robot_id=run.robot_id, label=label,
            subtask_id=command, arg=args, event=event, message=message, duration=duration))

    def request(self, req, resp, stamp: rospy.Time, wall_duration: float) -> None:
        """One served ts_req call, request and response."""
        self.out.publish(self.request_pub, TsRequestEvent, stamp, dict(
            rostime=req.rostime, task_id=req.task_id, robot_id=req.robot_id,
            object_id=req.object_id, user_id=req.user_id, place_id=req.place_id,
            priority=req.priority, run_timeout=req.run_timeout,
            timeout_subtask_ids=req.timeout_subtask_ids, timeout_seconds=req.timeout_seconds,
            result=resp.result, message=resp.message, run_id=resp.run_id,
            chosen_robot_id=resp.robot_id, candidates=resp.candidates,
            wall_duration=wall_duration))

    def script(self, run: Run, text: str, path: str) -> None:
        self.out.publish(self.script_pub, TaskScript, rospy.Time.now(), dict(
            run_id=run.run_id, task_id=run.task_id, robot_id=run.robot_id,
            rpn=run.payload.rpn, script=text, path=path))


def instant_of(run: Run) -> tuple[float, float] | None:
    """(ROS time, wall time) the scheduler took for the run's start or end, if this change
    is one: its status carries the same instant as the journal and the run's message."""
    if run.state == RUNNING and run.started_at is not None and run.started_wall is not None:
        return run.started_at, run.started_wall
    if run.state in FINAL_STATES and run.ended_at is not None and run.ended_wall is not None:
        return run.ended_at, run.ended_wall
    return None


def _total_of(run: Run) -> int:
    return len(rpn.leaves(run.payload.tree)) if run.payload is not None else 0


def default_artifact_dir() -> str:
    base = os.environ.get("TMS_BAGS_DIR") or os.path.join(
        os.environ.get("ROS_HOME", os.path.expanduser("~/.ros")), "tms_bags")
    return os.path.join(base, time.strftime("%Y%m%d-%H%M%S") + "_tms_ts")


class TaskSchedulerNode:
    """Wires ROS services and topics to the :class:`~tms_ts.master.TaskMaster` core."""

    def __init__(self, before_serving: Callable[[], object] | None = None) -> None:
        """``before_serving``: called once the topics are advertised, before the journal's
        recovery and the services (the world gate: a recorder that holds the simulator until
        it is connected to every publisher is then connected to ours before the first request
        can come)."""
        route_smach_logs_to_rospy(info_as_debug=True)  # per-transition info lines cost ~1 ms
        self.db = DbClient(rospy.get_param("~db_service", "tms_db_reader"),
                           timeout=float(rospy.get_param("~db_timeout", 2.0)))
        self.lookup = DbLookup(self.db)
        self.timing = TimingControl()
        # ROS time is sim time under the simulator: durations and deadlines then say "sim"
        sim_time = bool(rospy.get_param("/use_sim_time", False))
        clock = clocks.NamedClock(ros_time, clocks.SIM if sim_time else clocks.WALL)
        self.reporter = RosReporter(sim_time, int(rospy.get_param(
            "~status_keep_ended", status_memory.DEFAULT_KEEP_ENDED)))
        artifact_dir = rospy.get_param("~artifact_dir", "") or default_artifact_dir()
        rp_timeout = float(rospy.get_param("~rp_timeout", 2.0))
        stopper = RpStopper(rospy.get_param("~stop_service", "tms_rp/stop"), rp_timeout)
        estimator = None
        if rospy.get_param("~robot_selection", True):
            estimator = RpEstimator(rospy.get_param("~estimate_service", "tms_rp/estimate"),
                                    float(rospy.get_param("~estimate_call_timeout", 5.0)))
        self.introspection = None
        if rospy.get_param("~introspection", True):
            self.introspection = IntrospectionPublisher(
                rospy.get_param("~smach_server", "/tms_ts"),
                root=rospy.get_param("~smach_root", "/ROS_TMS"),
                keep_ended=rospy.get_param("~smach_keep_ended", 3))
        self.executor = Executor(
            self.timing, self.reporter,
            service_name=rospy.get_param("~rp_service", "rp_cmd"),
            wait_timeout=float(rospy.get_param("~service_wait_timeout", 5.0)),
            call_timeout=float(rospy.get_param("~subtask_timeout", 300.0)),
            judge_timeout=float(rospy.get_param("~judge_timeout", 5.0)),
            artifact_dir=artifact_dir, clock=clock, stop_robot=stopper,
            introspector=self.introspection)
        store = None
        if rospy.get_param("~journal", True):
            store = RosJournal(float(rospy.get_param("~db_timeout", 2.0)))
        self.master = TaskMaster(self.lookup, self.executor, self.reporter, estimator=estimator,
                                 stop_robot=stopper, journal_store=store, clock=clock,
                                 estimate_timeout=float(rospy.get_param("~estimate_timeout",
                                                                        10.0)))
        self.scheduler = self.master.scheduler
        self._db_timeout = float(rospy.get_param("~db_timeout", 2.0))
        # requests are served only once the previous scheduler's runs are back in the queues
        self._recovered = threading.Event()
        if before_serving is not None:
            before_serving()  # before the recovery too: queued runs continue in today's world
        if store is None:
            self._recovered.set()
        else:
            threading.Thread(target=self._recover, name="tms_ts_recover", daemon=True,
                             args=(float(rospy.get_param("~journal_wait", 30.0)),)).start()
        self._services = [
            rospy.Service("tms_ts_master", ts_req, self.handle_request),
            rospy.Service("tms_ts/cancel", ts_cancel, self.handle_cancel),
            rospy.Service("tms_ts_state_control", ts_state_control, self.handle_state_control),
        ]
        rospy.on_shutdown(self.shutdown)
        rospy.loginfo("tms_ts_master ready; scripts of runs go to %s", artifact_dir)

    def _recover(self, wait: float) -> None:
        """Before serving: continue the queued runs of a previous scheduler, end its running
        ones. Waits (bounded) for the DB's journal."""
        deadline = time.monotonic() + wait
        try:
            while not rospy.is_shutdown():
                try:
                    requeued, aborted = self.master.recover()
                    if requeued or aborted:
                        rospy.logwarn("journal: %d queued run(s) continue, %d that were "
                                      "running ended aborted (scheduler restarted)",
                                      len(requeued), len(aborted))
                    return
                except (DbUnavailable, DbError, RuntimeError) as exc:
                    if time.monotonic() >= deadline:
                        rospy.logerr("journal not readable within %g s wall (%s): runs a previous "
                                     "scheduler left are not recovered; run ids may repeat",
                                     wait, exc)
                        return
                    time.sleep(0.2)
        finally:
            self._recovered.set()

    def handle_request(self, req) -> ts_reqResponse:
        stamp, wall0 = rospy.Time.now(), time.monotonic()
        resp = self._serve_request(req)
        self.reporter.request(req, resp, stamp, time.monotonic() - wall0)
        return resp

    def _serve_request(self, req) -> ts_reqResponse:
        if not self._recovered.wait(self._db_timeout):
            got = Accepted(0, "database not reachable: the task scheduler is still waiting "
                              "for tms_db/journal_read to read back the runs it had queued",
                           0, req.robot_id)
            rospy.logwarn("request for task %d rejected: %s", req.task_id, got.message)
            return ts_reqResponse(result=0, message=got.message, robot_id=req.robot_id)
        try:
            got = self.master.request(req)
        except DbUnavailable as exc:
            got = Accepted(0, f"database not reachable: {exc}", 0, req.robot_id)
        except DbError as exc:
            got = Accepted(0, f"database error: {exc}", 0, req.robot_id)
        if got.result:
            self.reporter.log(rospy.loginfo, "%s", got.message)
        else:
            rospy.logwarn("request for task %d rejected: %s", req.task_id, got.message)
        return ts_reqResponse(result=got.result, message=got.message, run_id=got.run_id,
                              robot_id=got.robot_id, candidates=candidate_msgs(got.candidates))

    def handle_cancel(self, req) -> ts_cancelResponse:
        ok, message, ids = self.master.cancel(int(req.run_id), int(req.robot_id))
        return ts_cancelResponse(result=int(ok), message=message, run_ids=ids)

    def handle_state_control(self, req) -> ts_state_controlResponse:
        run_id, kind = int(req.run_id), int(req.type)
        try:
            if kind == ts_state_controlRequest.TYPE_JUDGE:
                j = self.timing.judge(run_id, self.executor.judge_timeout)
                ok, message = j.ok, j.message
                if ok and req.cc_subtasks and req.cc_subtasks != j.finished:
                    ok, message = False, (f"counts disagree: {j.finished} finished, "
                                          f"caller expects {req.cc_subtasks}")
                return ts_state_controlResponse(result=int(ok), message=message,
                                                running=j.running, finished=j.finished,
                                                failed=j.failed)
            if kind == ts_state_controlRequest.TYPE_UPDATE:
                if not req.label:
                    raise ValueError("update needs the subtask's label")
                self.timing.ended(run_id, req.label, req.state == 1, req.error_msg)
                return ts_state_controlResponse(result=1, message="updated")
            if kind == ts_state_controlRequest.TYPE_ABORT:
                ok, message, _ = self.master.cancel(run_id)
                return ts_state_controlResponse(result=int(ok), message=message)
            raise ValueError(f"unknown type {kind}: use 0 judge, 1 update, 2 abort")
        except (KeyError, ValueError) as exc:
            return ts_state_controlResponse(result=0, message=str(exc).strip("'\""))

    def shutdown(self) -> None:
        self.master.shutdown(timeout=5.0)
        if self.introspection is not None:
            self.introspection.close()
        self.reporter.out.close()
        service_state.close_all_connections()


def widen_listen_backlog(backlog: int = socket.SOMAXCONN) -> None:
    """Let a burst of new clients queue for the services instead of waiting for SYN retries.

    rospy's TCPROS server listens with a backlog of 5, so when many clients connect at once the
    kernel drops the rest and each waits a retransmit (1 s, then 3 s). listen() again on the
    bound socket widens the queue.
    """
    from rospy.impl import tcpros_base

    try:
        tcpros_base._tcpros_server.tcp_ros_server.server_sock.listen(backlog)
    except (AttributeError, OSError) as exc:  # another rospy layout: keep its default
        rospy.logwarn("tms_ts_master: cannot widen the TCPROS listen backlog: %s", exc)


def wait_for_world() -> bool:
    """Before advertising the services: wait (bounded) for the world on ``~world_topic``
    (tms_ts.world_gate); True if it came (or no topic is set), False if the bound passed
    (logged as an error)."""
    from tms_msg_db.msg import WorldState

    try:
        topic, timeout = world_gate.gate_params(rospy.get_param)
    except ValueError as exc:
        rospy.logerr("tms_ts_master: %s; serving without waiting for the world", exc)
        return False
    if not topic:
        return True
    rospy.loginfo("tms_ts_master: waiting up to %g s for the world to be in the DB (%s) "
                  "before serving", timeout, topic)
    t0 = time.monotonic()
    try:
        msg = rospy.wait_for_message(topic, WorldState, timeout=timeout)  # a wall-clock bound
    except rospy.ROSInterruptException:
        raise
    except rospy.ROSException:
        rospy.logerr("tms_ts_master: no world on %s within %g s: serving anyway; the DB may "
                     "not follow the simulated room (is the simulator bridge's "
                     "~db_reset_service set?)", topic, timeout)
        return False
    rospy.loginfo("tms_ts_master: %s (waited %.1f s)", world_gate.describe(msg),
                  time.monotonic() - t0)
    return True


def main() -> None:
    rospy.init_node("tms_ts_master")
    # ~world_topic: serve only once the DB holds the room; the topics are up before
    TaskSchedulerNode(before_serving=wait_for_world)
    widen_listen_backlog()  # the services exist now, so the TCPROS server is listening
    rospy.spin()


if __name__ == "__main__":
    main()
