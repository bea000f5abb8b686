"""Executes one prepared run: build the SMACH machine, save its script, run it, judge it. ROS-free.

The ROS adapter (the ``tms_ts_master`` node) supplies a :class:`Reporter` that publishes task
status, subtask events and the emitted script; tests can supply their own.
"""
from __future__ import annotations

import logging
import re
import threading
import time
from pathlib import Path
from typing import Any, Protocol

from tms_ts import builder, emitter, rpn
from tms_ts.prepare import PreparedTask
from tms_ts.scheduler import ABORTED, PREEMPTED, RUNNING, SUCCEEDED, Run
from tms_ts.timing import TimingControl

_log = logging.getLogger("tms_ts.executor")


class Reporter(Protocol):
    """Where a run's progress goes."""

    def status(self, run: Run, state: str, active: list[str], done: int, total: int,
               message: str) -> None: ...

    def event(self, run: Run, label: str, command: int, args: list[float], event: str,
              message: str, duration: float) -> None: ...

    def script(self, run: Run, text: str, path: str) -> None: ...


class RunObserver:
    """Handed to every ServiceState of a run: feeds timing control and the status."""

    def __init__(self, run: Run, total: int, timing: TimingControl, reporter: Reporter) -> None:
        self.run, self.total, self.timing, self.reporter = run, total, timing, reporter
        self._lock = threading.Lock()
        self._active: dict[str, tuple[int, list[float]]] = {}
        self.done = 0

    def subtask_started(self, label: str, request: Any) -> None:
        command, args = int(request.command), list(request.arg)
        self.timing.started(self.run.run_id, label)
        with self._lock:
            self._active[label] = (command, args)
            active, done = sorted(self._active), self.done
        self.reporter.event(self.run, label, command, args, "started", "", 0.0)
        self.reporter.status(self.run, RUNNING, active, done, self.total, f"{label} started")

    def subtask_ended(self, label: str, outcome: str, message: str, duration: float) -> None:
        ok = outcome == SUCCEEDED
        self.timing.ended(self.run.run_id, label, ok, message)
        with self._lock:
            command, args = self._active.pop(label, (0, []))
            if ok:
                self.done += 1
            active, done = sorted(self._active), self.done
        self.reporter.event(self.run, label, command, args, outcome, message, duration)
        text = f"{label} {outcome}" + (f": {message}" if message else "")
        self.reporter.status(self.run, RUNNING, active, done, self.total, text)


class Executor:
    """Callable given to the :class:`~tms_ts.scheduler.Scheduler` to execute each run."""

    def __init__(self, timing: TimingControl, reporter: Reporter, *,
                 service_name: str = "rp_cmd", wait_timeout: float = 5.0,
                 call_timeout: float = 300.0, judge_timeout: float = 5.0,
                 artifact_dir: str | None = None) -> None:
        self.timing, self.reporter = timing, reporter
        self.service_name = service_name
        self.wait_timeout, self.call_timeout = wait_timeout, call_timeout
        self.judge_timeout = judge_timeout
        self.artifact_dir = Path(artifact_dir) if artifact_dir else None

    def script_path(self, run: Run) -> Path | None:
        if self.artifact_dir is None:
            return None
        name = re.sub(r"[^A-Za-z0-9_]+", "_", run.task_name or "task")
        return self.artifact_dir / f"run_{run.run_id:04d}_{run.task_id}_{name}_{run.robot_id}.py"

    def __call__(self, run: Run) -> tuple[str, str]:
        task: PreparedTask = run.payload
        observer = RunObserver(run, len(rpn.leaves(task.tree)), self.timing, self.reporter)
        machine = builder.build(task.tree, task.robot_id, task.names,
                                service_name=self.service_name, observer=observer,
                                wait_timeout=self.wait_timeout, call_timeout=self.call_timeout)
        self.timing.open_run(run.run_id, machine.total)
        try:
            self._save_script(run, task)
            run.handle = machine.sm
            if run.cancel_requested:
                return PREEMPTED, "cancelled before it started"
            started = time.monotonic()
            try:
                outcome = machine.sm.execute()
            except Exception as exc:  # noqa: BLE001 - reported as the run's failure
                _log.exception("run %s: state machine raised", run.run_id)
                self.timing.abort(run.run_id, f"state machine raised: {exc}")
                outcome = ABORTED
            judgement = self.timing.judge(run.run_id, self.judge_timeout)
            elapsed = time.monotonic() - started
            if outcome == SUCCEEDED and judgement.ok:
                return SUCCEEDED, (f"all {machine.total} subtasks ended normally "
                                   f"in {elapsed:.3f} s")
            if outcome == PREEMPTED or run.cancel_requested:
                return PREEMPTED, "cancelled" + (f": {judgement.message}"
                                                 if not judgement.ok else "")
            if outcome == SUCCEEDED:
                return ABORTED, f"timing control disagrees: {judgement.message}"
            return ABORTED, judgement.message if not judgement.ok else f"outcome {outcome}"
        finally:
            self.timing.close_run(run.run_id)

    def _save_script(self, run: Run, task: PreparedTask) -> None:
        text = emitter.emit(task.tree, task.robot_id, task.names, task_id=task.task_id,
                            task_name=task.task_name, rpn=task.rpn,
                            service_name=self.service_name)
        path = self.script_path(run)
        if path is not None:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(text)
            except OSError as exc:  # a full disk must not stop the robot; say so
                _log.warning("run %s: cannot save script to %s: %s", run.run_id, path, exc)
                path = None
        self.reporter.script(run, text, str(path) if path else "")

