"""The ``tms_ts_master`` node: a thin rospy adapter around the scheduler core.

Services: ``tms_ts_master`` (tms_msg_ts/ts_req), ``tms_ts/cancel`` (ts_cancel),
``tms_ts_state_control`` (ts_state_control, the timing control). Topics: ``tms_ts/task_status``
(TaskStatus, at every change), ``tms_ts/subtask_event`` (SubtaskEvent), ``tms_ts/script``
(TaskScript, each run's emitted SMACH script), ``tms_ts/request_event`` (TsRequestEvent, each
served ts_req call with its response, so that a rosbag holds the requests).
"""
from __future__ import annotations

import os
import threading
import time
import warnings
from collections import deque

import rospy

from tms_db.client import DbClient, DbError, DbUnavailable
from tms_msg_ts.msg import SubtaskEvent, TaskScript, TaskStatus, TsRequestEvent
from tms_msg_ts.srv import (
    ts_cancel,
    ts_cancelResponse,
    ts_req,
    ts_reqResponse,
    ts_state_control,
    ts_state_controlRequest,
    ts_state_controlResponse,
)
from tms_ts import service_state
from tms_ts.executor import Executor
from tms_ts.prepare import RequestError, prepare
from tms_ts.scheduler import FINAL_STATES, Run, Scheduler
from tms_ts.smach_compat import route_smach_logs_to_rospy
from tms_ts.timing import TimingControl


class DbLookup:
    """The database as :func:`tms_ts.prepare.prepare` needs it, over ``tms_db_reader``."""

    def __init__(self, client: DbClient) -> None:
        self.client = client

    def definition(self, entity_id: int):
        return self.client.definition(entity_id)

    def subtask_names(self) -> dict[int, str]:
        return {int(r.id): r.name for r in self.client.by_type("subtask")}


class OrderedPublisher:
    """Publishes from one background thread, in the order things happened.

    rospy's queued ``publish`` ends with ``time.sleep(0)`` to hand over to its writer thread,
    about 0.1 ms a message on two cores; four of them a subtask would triple the per-subtask
    overhead. Here the run's thread only appends to a deque; this thread serialises and writes
    (a slow subscriber delays only it, never a run); order across topics is kept.
    """

    COALESCE = 0.002  # s

    def __init__(self) -> None:
        self._queue: deque = deque()
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._loop, name="tms_ts_publisher", daemon=True)
        self._thread.start()

    def publish(self, pub: rospy.Publisher, cls, stamp: rospy.Time, fields: dict) -> None:
        with self._cond:
            self._queue.append((pub, cls, stamp, fields))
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
            for pub, cls, stamp, fields in batch:
                msg = cls(**fields)
                msg.header.stamp = stamp
                try:
                    pub.publish(msg)
                except rospy.ROSException as exc:  # shutting down: nothing left to tell
                    rospy.logdebug("publish on %s failed: %s", pub.name, exc)

    def close(self, timeout: float = 2.0) -> None:
        """Publish what is queued (bounded), then stop."""
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout)


class RosReporter:
    """Publishes a run's status, subtask events and script."""

    def __init__(self) -> None:
        # Synchronous publishers: OrderedPublisher's thread is the queue, so rospy's own
        # queue thread (and its hand-over) would only add a second hop.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.status_pub = rospy.Publisher("tms_ts/task_status", TaskStatus, queue_size=None)
            self.event_pub = rospy.Publisher("tms_ts/subtask_event", SubtaskEvent,
                                             queue_size=None)
            self.script_pub = rospy.Publisher("tms_ts/script", TaskScript, queue_size=None)
            # services are not recordable: each ts_req call goes out as an event for rosbag
            self.request_pub = rospy.Publisher("tms_ts/request_event", TsRequestEvent,
                                               queue_size=None)
        self.out = OrderedPublisher()
        self._progress: dict[int, tuple[int, int]] = {}
        self._lock = threading.Lock()

    def status(self, run: Run, state: str, active: list[str], done: int, total: int,
               message: str) -> None:
        with self._lock:
            if state in FINAL_STATES:
                self._progress.pop(run.run_id, None)
            else:
                self._progress[run.run_id] = (done, total)
        self.out.publish(self.status_pub, TaskStatus, rospy.Time.now(), dict(
            run_id=run.run_id, task_id=run.task_id, task_name=run.task_name,
            robot_id=run.robot_id, priority=run.priority, state=state, active=active,
            done=done, total=total, message=message))

    def changed(self, run: Run) -> None:
        """Scheduler callback: queued, running, or a final state."""
        with self._lock:
            done, total = self._progress.get(run.run_id, (0, _total_of(run)))
        self.status(run, run.state, [], done, total, run.message or run.state)
        if run.state in FINAL_STATES:
            log = rospy.loginfo if run.state == "succeeded" else rospy.logwarn
            log("run %d (task %d on robot %d) %s: %s", run.run_id, run.task_id, run.robot_id,
                run.state, run.message)

    def event(self, run: Run, label: str, command: int, args: list[float], event: str,
              message: str, duration: float) -> None:
        self.out.publish(self.event_pub, SubtaskEvent, rospy.Time.now(), dict(
            run_id=run.run_id, task_id=run.task_id, robot_id=run.robot_id, label=label,
            subtask_id=command, arg=args, event=event, message=message, duration=duration))

    def request(self, req, resp, stamp: rospy.Time, wall_duration: float) -> None:
        """One served ts_req call, request and response."""
        self.out.publish(self.request_pub, TsRequestEvent, stamp, dict(
            rostime=req.rostime, task_id=req.task_id, robot_id=req.robot_id,
            object_id=req.object_id, user_id=req.user_id, place_id=req.place_id,
            priority=req.priority, result=resp.result, message=resp.message,
            run_id=resp.run_id, chosen_robot_id=resp.robot_id, wall_duration=wall_duration))

    def script(self, run: Run, text: str, path: str) -> None:
        self.out.publish(self.script_pub, TaskScript, rospy.Time.now(), dict(
            run_id=run.run_id, task_id=run.task_id, robot_id=run.robot_id,
            rpn=run.payload.rpn, script=text, path=path))


def _total_of(run: Run) -> int:
    from tms_ts import rpn
    return len(rpn.leaves(run.payload.tree)) if run.payload is not None else 0


def default_artifact_dir() -> str:
    base = os.environ.get("TMS_BAGS_DIR") or os.path.join(
        os.environ.get("ROS_HOME", os.path.expanduser("~/.ros")), "tms_bags")
    return os.path.join(base, time.strftime("%Y%m%d-%H%M%S") + "_tms_ts")


class TaskSchedulerNode:
    """Wires ROS services and topics to the scheduler, executor and timing control."""

    def __init__(self) -> None:
        route_smach_logs_to_rospy(info_as_debug=True)  # per-transition info lines cost ~1 ms
        self.db = DbClient(rospy.get_param("~db_service", "tms_db_reader"),
                           timeout=float(rospy.get_param("~db_timeout", 2.0)))
        self.lookup = DbLookup(self.db)
        self.timing = TimingControl()
        self.reporter = RosReporter()
        artifact_dir = rospy.get_param("~artifact_dir", "") or default_artifact_dir()
        self.executor = Executor(
            self.timing, self.reporter,
            service_name=rospy.get_param("~rp_service", "rp_cmd"),
            wait_timeout=float(rospy.get_param("~service_wait_timeout", 5.0)),
            call_timeout=float(rospy.get_param("~subtask_timeout", 300.0)),
            judge_timeout=float(rospy.get_param("~judge_timeout", 5.0)),
            artifact_dir=artifact_dir)
        self.scheduler = Scheduler(self.executor, self.reporter.changed)
        self._services = [
            rospy.Service("tms_ts_master", ts_req, self.handle_request),
            rospy.Service("tms_ts/cancel", ts_cancel, self.handle_cancel),
            rospy.Service("tms_ts_state_control", ts_state_control, self.handle_state_control),
        ]
        rospy.on_shutdown(self.shutdown)
        rospy.loginfo("tms_ts_master ready; scripts of runs go to %s", artifact_dir)

    def handle_request(self, req) -> ts_reqResponse:
        stamp, wall0 = rospy.Time.now(), time.monotonic()
        resp = self._serve_request(req)
        self.reporter.request(req, resp, stamp, time.monotonic() - wall0)
        return resp

    def _serve_request(self, req) -> ts_reqResponse:
        try:
            task = prepare(req, self.lookup)
        except RequestError as exc:
            return self._reject(req, str(exc))
        except DbUnavailable as exc:
            return self._reject(req, f"database not reachable: {exc}")
        except DbError as exc:
            return self._reject(req, f"database error: {exc}")
        run = Run(run_id=self.scheduler.new_run_id(), task_id=task.task_id,
                  robot_id=task.robot_id, priority=int(req.priority), task_name=task.task_name,
                  payload=task)
        try:
            self.scheduler.submit(run)
        except RuntimeError as exc:
            return self._reject(req, str(exc))
        rospy.loginfo("run %d accepted: task %d %s on robot %d", run.run_id, task.task_id,
                      task.task_name, task.robot_id)
        return ts_reqResponse(result=1, run_id=run.run_id, robot_id=task.robot_id,
                              message=f"run {run.run_id} accepted: task {task.task_id} "
                                      f"{task.task_name} on robot {task.robot_id}")

    @staticmethod
    def _reject(req, message: str) -> ts_reqResponse:
        rospy.logwarn("request for task %d rejected: %s", req.task_id, message)
        return ts_reqResponse(result=0, run_id=0, robot_id=req.robot_id, message=message)

    def handle_cancel(self, req) -> ts_cancelResponse:
        ok, message = self.scheduler.cancel(int(req.run_id))
        return ts_cancelResponse(result=int(ok), message=message)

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
                ok, message = self.scheduler.cancel(run_id)
                return ts_state_controlResponse(result=int(ok), message=message)
            raise ValueError(f"unknown type {kind}: use 0 judge, 1 update, 2 abort")
        except (KeyError, ValueError) as exc:
            return ts_state_controlResponse(result=0, message=str(exc).strip("'\""))

    def shutdown(self) -> None:
        self.scheduler.shutdown(timeout=5.0)
        self.reporter.out.close()
        service_state.close_all_connections()


def main() -> None:
    rospy.init_node("tms_ts_master")
    TaskSchedulerNode()
    rospy.spin()


if __name__ == "__main__":
    main()
