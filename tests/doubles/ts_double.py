"""A stand-in task scheduler for the user-request tests, run inside the pytest node.

Serves ``tms_ts_master`` and ``/tms_ts/cancel`` and publishes ``/tms_ts/task_status`` and
``/tms_ts/subtask_event`` like tms_ts does, following a scripted outcome instead of running
anything:

* ``succeeded``: queued, then move, grasp, give one after another, then succeeded;
* ``aborted``: grasp fails with ``FAIL_MESSAGE``; a different run's success is published
  first, which a client must ignore;
* ``hang``: running [move] and then nothing until the run is cancelled (-> preempted);
* ``reject``: the request is rejected with ``REJECT_MESSAGE``.
"""
from __future__ import annotations

import threading
import time

from tms_msg_ts.msg import SubtaskEvent, TaskStatus
from tms_msg_ts.srv import ts_cancel, ts_cancelResponse, ts_req, ts_reqResponse

FAIL_MESSAGE = "rp_cmd 9002 failed: object 7001 out of reach"
REJECT_MESSAGE = "task 8999 is not in the database"
LABELS = ("move", "grasp", "give")
STEP = 0.02  # s between the scripted messages (only to keep their order readable in logs)


class FakeScheduler:
    """In-process fake of the tms_ts_master node; records requests and cancels."""

    def __init__(self, rospy, outcome: str = "succeeded") -> None:
        self.rospy = rospy
        self.outcome = outcome
        self.requests: list = []
        self.cancels: list[int] = []
        self._next_run = 41
        self._cancelled = threading.Event()
        self._closed = False
        self.status_pub = rospy.Publisher("/tms_ts/task_status", TaskStatus, queue_size=100)
        self.event_pub = rospy.Publisher("/tms_ts/subtask_event", SubtaskEvent, queue_size=100)
        self.master = rospy.Service("tms_ts_master", ts_req, self._on_request)
        self.cancel = rospy.Service("/tms_ts/cancel", ts_cancel, self._on_cancel)

    def close(self) -> None:
        self._closed = True
        self._cancelled.set()
        self.master.shutdown("test over")
        self.cancel.shutdown("test over")
        self.status_pub.unregister()
        self.event_pub.unregister()

    # -- services --------------------------------------------------------------------------
    def _on_request(self, req):
        self.requests.append(req)
        if self.outcome == "reject":
            return ts_reqResponse(result=0, message=REJECT_MESSAGE, run_id=0, robot_id=0)
        self._next_run += 1
        run_id = self._next_run
        threading.Thread(target=self._play, args=(run_id, req), daemon=True).start()
        return ts_reqResponse(result=1, message="queued", run_id=run_id, robot_id=req.robot_id)

    def _on_cancel(self, req):
        self.cancels.append(req.run_id)
        self._cancelled.set()
        return ts_cancelResponse(result=1, message=f"run {req.run_id} cancelled")

    # -- the scripted run ------------------------------------------------------------------
    def _status(self, run_id, req, state, active=(), done=0, message=""):
        self.status_pub.publish(TaskStatus(
            run_id=run_id, task_id=req.task_id, task_name="get_object", robot_id=req.robot_id,
            priority=req.priority, state=state, active=list(active), done=done,
            total=len(LABELS), message=message))
        time.sleep(STEP)

    def _event(self, run_id, req, label, event, message="", duration=0.0):
        self.event_pub.publish(SubtaskEvent(
            run_id=run_id, task_id=req.task_id, robot_id=req.robot_id, label=label,
            event=event, message=message, duration=duration))
        time.sleep(STEP)

    def _play(self, run_id, req) -> None:
        self._status(run_id, req, "queued")
        if self.outcome == "hang":
            self._status(run_id, req, "running", ["move"], 0)
            self._event(run_id, req, "move", "started")
            if self._cancelled.wait(30.0) and not self._closed:
                self._event(run_id, req, "move", "preempted", "cancelled", 0.5)
                self._status(run_id, req, "preempted", [], 0, "cancelled by request")
            return
        if self.outcome == "aborted":
            # another run's success must not end the client's wait
            self._status(run_id + 100, req, "succeeded", [], 3, "someone else's run")
        for done, label in enumerate(LABELS):
            self._status(run_id, req, "running", [label], done)
            self._event(run_id, req, label, "started")
            if self.outcome == "aborted" and label == "grasp":
                self._event(run_id, req, label, "aborted", FAIL_MESSAGE, 0.25)
                self._status(run_id, req, "aborted", [], done,
                             f"subtask grasp aborted: {FAIL_MESSAGE}")
                return
            self._event(run_id, req, label, "succeeded", "", 0.1)
        self._status(run_id, req, "succeeded", [], len(LABELS), "task complete")
