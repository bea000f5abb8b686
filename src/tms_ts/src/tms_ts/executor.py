"""Executes one prepared run: build the SMACH machine, save its script, run it, judge it. ROS-free.

The ROS adapter (the ``tms_ts_master`` node) supplies a :class:`Reporter` that publishes task
status, subtask events and the emitted script; tests can supply their own.
"""
from __future__ import annotations

import logging
import re
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from tms_ts import builder, clocks, emitter, introspection, rpn
from tms_ts.deadlines import DeadlineMonitor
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
    """Handed to every ServiceState of a run: feeds timing control, deadlines and the status."""

    def __init__(self, run: Run, total: int, timing: TimingControl, reporter: Reporter,
                 monitor: DeadlineMonitor | None = None) -> None:
        self.run, self.total, self.timing, self.reporter = run, total, timing, reporter
        self.monitor = monitor
        self._lock = threading.Lock()
        self._active: dict[str, tuple[int, list[float]]] = {}
        self.done = 0
        self.started = 0

    def active_labels(self) -> list[str]:
        with self._lock:
            return sorted(self._active)

    def subtask_started(self, label: str, request: Any) -> None:
        command, args = int(request.command), list(request.arg)
        self.timing.started(self.run.run_id, label)
        if self.monitor is not None:
            task: PreparedTask = self.run.payload
            self.monitor.watch(self.run.run_id, label, task.deadlines.of(command), label)
        with self._lock:
            self._active[label] = (command, args)
            self.started += 1
            active, done = sorted(self._active), self.done
        self.reporter.event(self.run, label, command, args, "started", "", 0.0)
        self.reporter.status(self.run, RUNNING, active, done, self.total, f"{label} started")

    def subtask_ended(self, label: str, outcome: str, message: str, duration: float) -> None:
        ok = outcome == SUCCEEDED
        if self.monitor is not None:
            self.monitor.unwatch(self.run.run_id, label)
        self.timing.ended(self.run.run_id, label, ok, message)
        with self._lock:
            command, args = self._active.pop(label, (0, []))
            if ok:
                self.done += 1
            active, done = sorted(self._active), self.done
        self.reporter.event(self.run, label, command, args, outcome, message, duration)
        text = f"{label} {outcome}" + (f": {message}" if message else "")
        self.reporter.status(self.run, RUNNING, active, done, self.total, text)


class _ScriptSaver:
    """One thread that emits, saves and reports each run's script, off the run's thread.

    Code generation and a file write are ~0.5 ms of a request's ~4 ms to its first rp_cmd; the
    run starts without waiting for them. :meth:`save` returns an Event set once the script is
    saved (or failed); the executor waits for it, bounded, before a run's outcome, so the file is
    there by the run's final status.
    """

    def __init__(self, work: Callable[[Run, PreparedTask], None]) -> None:
        self._work = work
        self._queue: deque[tuple[Run, PreparedTask, threading.Event]] = deque()
        self._cond = threading.Condition()
        self._closed = False
        self._thread: threading.Thread | None = None

    def save(self, run: Run, task: PreparedTask) -> threading.Event:
        done = threading.Event()
        with self._cond:
            closed = self._closed
            if not closed:
                self._queue.append((run, task, done))
                if self._thread is None:
                    self._thread = threading.Thread(target=self._loop, name="tms_ts_scripts",
                                                    daemon=True)
                    self._thread.start()
                self._cond.notify()
        if closed:  # shutting down: saved here, at once
            self._do(run, task, done)
        return done

    def close(self) -> None:
        """Save what is queued, then stop the thread (it is a daemon: never waited for)."""
        with self._cond:
            self._closed = True
            self._cond.notify()

    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._closed:
                    self._cond.wait()
                if not self._queue:
                    return
                run, task, done = self._queue.popleft()
            self._do(run, task, done)

    def _do(self, run: Run, task: PreparedTask, done: threading.Event) -> None:
        try:
            self._work(run, task)
        except Exception:  # noqa: BLE001 - a script that cannot be made must not stop runs
            _log.exception("run %s: saving its script failed", run.run_id)
        finally:
            done.set()


class Executor:
    """Callable given to the :class:`~tms_ts.scheduler.Scheduler` to execute each run.

    ``clock`` is the run's time (ROS time: sim time under the simulator) for deadlines;
    ``stop_robot(robot_id, reason)`` asks robot planning to stop a robot (after a run ends
    other than succeeded, since a preempted rp_cmd call does not stop the robot by itself);
    ``introspector`` (``add(path, container, local_data)`` / ``remove(path)``) publishes the
    running machine for smach_viewer.
    """

    def __init__(self, timing: TimingControl, reporter: Reporter, *,
                 service_name: str = "rp_cmd", wait_timeout: float = 5.0,
                 call_timeout: float = 300.0, judge_timeout: float = 5.0,
                 artifact_dir: str | None = None, clock: Callable[[], float] = time.monotonic,
                 stop_robot: Callable[[int, str], Any] | None = None,
                 introspector: Any = None) -> None:
        self.timing, self.reporter = timing, reporter
        self.service_name = service_name
        self.wait_timeout, self.call_timeout = wait_timeout, call_timeout
        self.judge_timeout = judge_timeout
        self.artifact_dir = Path(artifact_dir) if artifact_dir else None
        self.stop_robot = stop_robot
        self.introspector = introspector
        self.clock = clock  # a tms_ts.clocks.NamedClock says whether it is sim time
        self.monitor = DeadlineMonitor(clock, self._overrun)
        self._scripts = _ScriptSaver(self._save_script)
        self._lock = threading.Lock()
        self._live: dict[int, tuple[Run, Any, dict[str, Any], RunObserver]] = {}

    def script_path(self, run: Run) -> Path | None:
        if self.artifact_dir is None:
            return None
        name = re.sub(r"[^A-Za-z0-9_]+", "_", run.task_name or "task")
        return self.artifact_dir / f"run_{run.run_id:04d}_{run.task_id}_{name}_{run.robot_id}.py"

    @staticmethod
    def introspection_path(run: Run) -> str:
        # the viewer shows only a path's last segment: id and task name both belong in it
        return introspection.run_path(run.run_id, run.task_name)

    def __call__(self, run: Run) -> tuple[str, str]:
        path = self.introspection_path(run)
        result: tuple[str, str] | None = None
        try:
            result = self._execute(run, path)
            return result
        finally:
            self._introspect("remove", path, result)

    def _execute(self, run: Run, path: str) -> tuple[str, str]:
        task: PreparedTask = run.payload
        observer = RunObserver(run, len(rpn.leaves(task.tree)), self.timing, self.reporter,
                               self.monitor)
        machine = builder.build(task.tree, task.robot_id, task.names,
                                service_name=self.service_name, observer=observer,
                                wait_timeout=self.wait_timeout, call_timeout=self.call_timeout)
        self.timing.open_run(run.run_id, machine.total)
        states = leaf_states(machine.sm)
        saved: threading.Event | None = None
        try:
            saved = self._scripts.save(run, task)
            run.handle = machine.sm
            if run.cancel_requested:
                return PREEMPTED, "cancelled before it started"
            with self._lock:
                self._live[run.run_id] = (run, machine.sm, states, observer)
            if task.deadlines.run > 0:
                self.monitor.watch(run.run_id, None, task.deadlines.run, "the run")
            self._introspect("add", path, machine.sm, run)
            started, started_wall = self.clock(), time.time()
            try:
                outcome = machine.sm.execute()
            except Exception as exc:  # noqa: BLE001 - reported as the run's failure
                _log.exception("run %s: state machine raised", run.run_id)
                self.timing.abort(run.run_id, f"state machine raised: {exc}")
                outcome = ABORTED
            self.monitor.forget(run.run_id)
            with self._lock:
                self._live.pop(run.run_id, None)
            judgement = self.timing.judge(run.run_id, self.judge_timeout)
            if outcome == SUCCEEDED and judgement.ok and not run.abort_reason:
                # the run's end is taken here, with its message, so that the message, its final
                # status and the journal all give it the same duration, each clock named
                run.ended_at, run.ended_wall = self.clock(), time.time()
                took = clocks.span(
                    run.ended_at - (started if run.started_at is None else run.started_at),
                    run.ended_wall - (run.started_wall or started_wall),
                    clocks.name_of(self.clock) == clocks.SIM)
                return SUCCEEDED, f"all {machine.total} subtasks ended normally in {took}"
            if observer.started:  # a robot may be moving: a preempted call does not stop it
                self._stop(run, run.abort_reason or ("cancelled" if run.cancel_requested
                                                     else f"run {run.run_id} ended"))
            if run.abort_reason:
                return ABORTED, run.abort_reason
            if outcome == PREEMPTED or run.cancel_requested:
                return PREEMPTED, "cancelled" + (f": {judgement.message}"
                                                 if not judgement.ok else "")
            if outcome == SUCCEEDED:
                return ABORTED, f"timing control disagrees: {judgement.message}"
            return ABORTED, judgement.message if not judgement.ok else f"outcome {outcome}"
        finally:
            self.monitor.forget(run.run_id)
            with self._lock:
                self._live.pop(run.run_id, None)
            self.timing.close_run(run.run_id)
            if saved is not None and not saved.wait(self.judge_timeout):
                _log.warning("run %s: its script was not saved within %g s wall", run.run_id,
                             self.judge_timeout)

    def _stop(self, run: Run, reason: str) -> None:
        if self.stop_robot is None:
            return
        try:
            self.stop_robot(run.robot_id, reason)
        except Exception as exc:  # noqa: BLE001 - the run's outcome stands; say it
            _log.warning("run %s: stopping robot %s failed: %s", run.run_id, run.robot_id, exc)

    def _introspect(self, what: str, path: str, *args: Any) -> None:
        if self.introspector is None:
            return
        try:
            if what == "add":
                sm, run = args
                self.introspector.add(path, sm, {"run_id": run.run_id, "task_id": run.task_id,
                                                 "task_name": run.task_name,
                                                 "robot_id": run.robot_id})
            else:
                (result,) = args
                self.introspector.remove(path, info=f"ENDED {result[0]}: {result[1]}"
                                         if result else "ENDED")
        except Exception:  # noqa: BLE001 - the live view must never break a run
            _log.exception("introspection %s failed for %s", what, path)

    def _overrun(self, run_id: int, label: str | None, reason: str) -> None:
        """Deadline monitor callback: abort the subtask (or the whole run) with ``reason``."""
        with self._lock:
            live = self._live.get(run_id)
        if live is None:
            return
        run, sm, states, observer = live
        if label is not None:
            state = states.get(label)
            if state is not None:
                run.abort_reason = run.abort_reason or f"deadline: {reason}"
                state.abort(f"deadline: {reason}")
            return
        run.abort_reason = f"deadline: {reason}"
        for active in observer.active_labels():
            state = states.get(active)
            if state is not None:
                state.abort(run.abort_reason)
        try:
            sm.request_preempt()  # no further subtask starts
        except Exception:  # noqa: BLE001
            _log.exception("run %s: preempt after its deadline failed", run_id)

    def close(self) -> None:
        self.monitor.close()
        self._scripts.close()

    def executing(self, run_id: int) -> bool:
        """True while the run's state machine executes: its outcome is not taken yet, so an
        ``abort_reason`` set before this call is the outcome's message (the executor reads it
        only after the machine has returned)."""
        with self._lock:
            return run_id in self._live

    def _save_script(self, run: Run, task: PreparedTask) -> None:
        text = emitter.emit(task.tree, task.robot_id, task.names, task_id=task.task_id,
                            task_name=task.task_name, rpn=task.rpn,
                            service_name=self.service_name)
        path = self.script_path(run)
        if path is not None:
            try:
                try:
                    path.write_text(text)
                except FileNotFoundError:  # the first run's directory (one syscall less a run)
                    path.parent.mkdir(parents=True, exist_ok=True)
                    path.write_text(text)
            except OSError as exc:  # a full disk must not stop the robot; say so
                _log.warning("run %s: cannot save script to %s: %s", run.run_id, path, exc)
                path = None
        self.reporter.script(run, text, str(path) if path else "")



def leaf_states(container: Any) -> dict[str, Any]:
    """Every leaf state of a machine by label (labels are unique across a machine)."""
    if not callable(getattr(container, "get_children", None)):
        raise TypeError(f"container must be a smach container, not {type(container).__name__}")
    out: dict[str, Any] = {}
    todo = [container]
    while todo:
        node = todo.pop()
        for label, child in node.get_children().items():
            if hasattr(child, "get_children"):
                todo.append(child)
            else:
                out[label] = child
    return out
