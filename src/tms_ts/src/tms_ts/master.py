"""The task scheduler's core behind ``tms_ts_master``: accept, choose, queue, run, cancel,
journal and recover. ROS-free: the node hands it its interfaces (DB lookup, robot planning's
estimate and stop, the journal, the reporter) and adapts messages.
"""
from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from tms_ts import clocks, journal, rpn, selection
from tms_ts.executor import Executor
from tms_ts.journal import JournalWriter
from tms_ts.prepare import PreparedTask, RequestError, field_of, prepare
from tms_ts.scheduler import ABORTED, FINAL_STATES, RUNNING, Run, Scheduler
from tms_ts.validate import check_ts_req, request_robot_id

_log = logging.getLogger("tms_ts.master")

# A run whose robot was named is estimated (for later choices) once it has been queued or
# running this long (s): a shorter run is over before a choice could wait for it, and its
# estimate does not compete with its first subtask for robot planning.
ESTIMATE_DELAY = 0.1
# After an estimate failed slowly (robot planning away or not answering: the estimator waited
# ~estimate_call_timeout), the runs due in the next this many seconds get none (later choices
# count them as 0 s) instead of each polling the master for the whole wait again.
ESTIMATE_BACKOFF = 10.0
ESTIMATE_SLOW = 1.0  # s: a failure that took longer is taken for robot planning being away
# the outcome of a run the scheduler was executing when it shut down
SHUT_DOWN = "task scheduler shut down"


class Lookup(Protocol):
    """The DB as the scheduler needs it (see :class:`tms_ts.prepare.Lookup`), plus robots."""

    def definition(self, entity_id: int) -> Any | None: ...

    def subtask_names(self) -> dict[int, str]: ...

    def subtask_deadlines(self) -> dict[int, float]: ...

    def robots(self) -> list[selection.RobotInfo]: ...


class JournalStore(Protocol):
    """The DB's journal: ``write`` raises journal.Unavailable / journal.Rejected."""

    def write(self, entries: list[dict]) -> None: ...

    def read_unfinished(self) -> tuple[list[dict], int]:
        """(unfinished runs oldest first, the largest run id ever journalled)."""


@dataclass
class Accepted:
    """What a request got: the fields of the ts_req response."""

    result: int
    message: str
    run_id: int = 0
    robot_id: int = 0
    candidates: list[selection.Candidate] = field(default_factory=list)


class _JournalingReporter:
    """The executor's reporter, with every subtask event also journalled."""

    def __init__(self, inner: Any, journal_event: Callable[..., None]) -> None:
        self._inner, self._journal_event = inner, journal_event

    def status(self, *args: Any) -> None:
        self._inner.status(*args)

    def script(self, *args: Any) -> None:
        self._inner.script(*args)

    def event(self, run: Run, label: str, command: int, args: list[float], event: str,
              message: str, duration: float) -> None:
        self._inner.event(run, label, command, args, event, message, duration)
        self._journal_event(run, label, command, args, event, message)


def _instant(run: Run) -> dict[str, Any]:
    """Journal fields (``stamp``, ``time``) for the instant the scheduler took for the run's
    start or end; {} for other changes (they are stamped when journalled)."""
    if run.state == RUNNING:
        ros, wall = run.started_at, run.started_wall
    elif run.state in FINAL_STATES:
        ros, wall = run.ended_at, run.ended_wall
    else:
        return {}
    if ros is None or wall is None:
        return {}
    return {"stamp": float(ros), "time": journal.iso_of(wall)}


class _LaterEstimates:
    """One thread estimating, in acceptance order, the runs whose robot was named.

    (A thread a run meant, with robot planning away, a thread per request polling the master
    for ``tms_rp/estimate`` for its whole wait: a load on the scheduler, on every run, and on
    the master.) A run that has ended by its turn is skipped, and so is every run for
    ``backoff`` s after an estimate failed slowly. ``estimate(run)`` returns whether it got one.
    """

    def __init__(self, estimate: Callable[[Run], bool], delay: float = ESTIMATE_DELAY,
                 backoff: float = ESTIMATE_BACKOFF) -> None:
        self._estimate, self._delay, self._backoff = estimate, delay, backoff
        self._skip_until = 0.0
        self._queue: deque[tuple[float, Run]] = deque()
        self._cond = threading.Condition()
        self._closed = False
        self._thread: threading.Thread | None = None

    def add(self, run: Run) -> None:
        with self._cond:
            if self._closed:
                return
            self._queue.append((time.monotonic() + self._delay, run))
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name="tms_ts_estimates",
                                                daemon=True)
                self._thread.start()
            self._cond.notify()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._queue.clear()
            self._cond.notify()

    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._closed:
                    if self._queue:
                        left = self._queue[0][0] - time.monotonic()
                        if left <= 0:
                            break
                        self._cond.wait(left)
                    else:
                        self._cond.wait()
                if self._closed:
                    return
                _, run = self._queue.popleft()
            if run.state in FINAL_STATES or time.monotonic() < self._skip_until:
                continue
            started = time.monotonic()
            try:
                ok = self._estimate(run)
            except Exception:  # noqa: BLE001 - only that run's estimate is missing
                _log.exception("run %s: estimate failed", run.run_id)
                ok = False
            now = time.monotonic()
            if not ok and now - started >= ESTIMATE_SLOW:
                self._skip_until = now + self._backoff


class TaskMaster:
    """Accepts requests, runs them through the scheduler and executor, journals everything."""

    def __init__(self, lookup: Lookup, executor: Executor, reporter: Any, *,
                 estimator: selection.Estimator | None = None,
                 stop_robot: Callable[[int, str], Any] | None = None,
                 journal_store: JournalStore | None = None,
                 clock: Callable[[], float] | None = None,
                 estimate_timeout: float = 10.0) -> None:
        self.lookup, self.executor, self.reporter = lookup, executor, reporter
        self.estimator = estimator
        self.stop_robot = stop_robot
        self.clock = clock or executor.monitor._clock
        self.estimate_timeout = estimate_timeout
        self.journal = JournalWriter(self._journal_sink) if journal_store else None
        self._journal_store = journal_store
        self._later = _LaterEstimates(self._estimate_now)
        # run id -> (state, message) of the end journalled at shutdown, ahead of the run's own
        self._ended_early: dict[int, tuple[str, str]] = {}
        self.scheduler = Scheduler(executor, self._changed, clock=self.clock)
        executor.reporter = _JournalingReporter(executor.reporter, self.subtask_event)

    # -- requests -----------------------------------------------------------------------------

    def request(self, req: Any) -> Accepted:
        """Check, choose a robot if asked to, journal and queue one request."""
        problem = check_ts_req(req)  # malformed fields: rejected before the DB is asked
        if problem is not None:
            return Accepted(0, problem, 0, request_robot_id(req))
        # No lock around choice and submit: requests are served in parallel, so one waiting
        # for robot planning's estimates never holds up another. Two choices at the same
        # instant may not see each other's run in the queues; each still gets a capable robot.
        try:
            task = prepare(req, self.lookup, self._choose if self.estimator else None)
            run = Run(run_id=self.scheduler.new_run_id(), task_id=task.task_id,
                      robot_id=task.robot_id, priority=int(field_of(req, "priority", 0)),
                      task_name=task.task_name, payload=task)
            chosen = next((c for c in task.candidates if c.robot_id == task.robot_id), None)
            if chosen is not None:
                run.estimate = chosen.duration
            self._journal_run(run, req, task)
            self.scheduler.submit(run)
        except selection.SelectionError as exc:
            return Accepted(0, str(exc), 0, 0, exc.candidates)
        except RequestError as exc:
            return Accepted(0, str(exc), 0, int(field_of(req, "robot_id", 0)))
        except RuntimeError as exc:  # shutting down
            return Accepted(0, str(exc), 0, int(field_of(req, "robot_id", 0)))
        if chosen is None and self.estimator is not None:
            self._estimate_later(run)
        text = f"run {run.run_id} accepted: task {task.task_id} {task.task_name} on robot " \
               f"{task.robot_id}"
        if task.candidates:
            clock = clocks.name_of(self.clock)  # estimates are the robot's time: ROS time
            text += f" (chosen of {len(task.candidates)}: estimated " \
                    f"{clocks.seconds(chosen.duration, clock)} + " \
                    f"{clocks.seconds(chosen.waiting, clock)} waiting, " \
                    f"{chosen.path_length:.2f} m)"
        return Accepted(1, text, run.run_id, task.robot_id, task.candidates)

    def _choose(self, req: Any, prepared: PreparedTask,
                tree_for: Callable[[int], rpn.Node]) -> tuple[int, list[selection.Candidate]]:
        priority = int(field_of(req, "priority", 0))
        return selection.choose(
            self.lookup.robots(), tree_for, self.estimator,
            lambda rid: self.scheduler.waiting(rid, priority), prepared.names,
            timeout=self.estimate_timeout)

    def _estimate_later(self, run: Run) -> None:
        """A run whose robot was named still needs an estimate, for later choices: soon, from
        one background thread (see :class:`_LaterEstimates`)."""
        self._later.add(run)

    def _estimate_now(self, run: Run) -> bool:
        task: PreparedTask = run.payload
        subtasks = [(leaf.subtask_id, [float(a) for a in leaf.args])
                    for leaf in rpn.leaves(task.tree)]
        try:
            est = self.estimator(task.robot_id, subtasks)
        except Exception as exc:  # noqa: BLE001 - only the estimate is missing
            _log.debug("run %s: no estimate: %s", run.run_id, exc)
            return False
        if est.ok:
            run.estimate = selection.task_duration(task.tree, est)
        else:
            _log.debug("run %s: no estimate: %s", run.run_id, est.message)
        return bool(est.ok)

    # -- cancel ---------------------------------------------------------------------------------

    def cancel(self, run_id: int, robot_id: int = 0) -> tuple[bool, str, list[int]]:
        """Cancel one run, or with run_id 0 every run of ``robot_id``."""
        if run_id:
            targets = [run_id]
        elif robot_id:
            targets = [r.run_id for r in self.scheduler.runs()
                       if r.robot_id == robot_id and r.state not in FINAL_STATES]
            if not targets:
                return False, f"robot {robot_id} has no queued or running run", []
        else:
            return False, "give a run_id, or run_id 0 and a robot_id", []
        done: list[int] = []
        messages: list[str] = []
        for rid in sorted(targets, key=lambda i: self._running_first(i)):
            run = self.scheduler.get(rid)
            was_running = run is not None and run.state == RUNNING
            ok, message = self.scheduler.cancel(rid)
            messages.append(message)
            if ok:
                done.append(rid)
                self._journal_event(run, "cancel requested", message)
                if was_running and self.stop_robot is not None:
                    # the preempt closes the rp_cmd call; robot planning must stop the robot
                    self._stop_now(run.robot_id, f"run {rid} cancelled")
        return bool(done), "; ".join(messages), done

    def _running_first(self, run_id: int) -> tuple[int, int]:
        run = self.scheduler.get(run_id)
        return (0 if run is not None and run.state == RUNNING else 1, run_id)

    def _stop_now(self, robot_id: int, reason: str) -> None:
        try:
            self.stop_robot(robot_id, reason)
        except Exception as exc:  # noqa: BLE001 - the cancel stands; say it
            _log.warning("stopping robot %s failed: %s", robot_id, exc)

    # -- journal ------------------------------------------------------------------------------

    def _journal_sink(self, entries: list[dict]) -> None:
        self._journal_store.write(entries)

    def _entry(self, kind: str, run: Run, **fields: Any) -> dict:
        entry = dict(kind=kind, run_id=run.run_id, stamp=float(self.clock()),
                     task_id=run.task_id, task_name=run.task_name, robot_id=run.robot_id,
                     priority=run.priority)
        entry.update(fields)
        return entry

    def _journal_run(self, run: Run, req: Any, task: PreparedTask) -> None:
        if self.journal is None:
            return
        request = journal.request_json(
            req, chosen_robot_id=task.robot_id,
            candidates=[c.__dict__ for c in task.candidates],
            deadlines={"run": task.deadlines.run,
                       "subtasks": {str(k): v for k, v in task.deadlines.per_type.items()}})
        self.journal.add(self._entry("run", run, state="", request=request,
                                     message="accepted"))

    def _journal_event(self, run: Run | None, event: str, message: str, **fields: Any) -> None:
        if self.journal is None or run is None:
            return
        self.journal.add(self._entry("event", run, event=event, message=message, **fields))

    def _changed(self, run: Run) -> None:
        """Scheduler callback: queued, running or a final state."""
        self.reporter.changed(run)
        if self._ended_early and run.state in FINAL_STATES and \
                self._ended_early.pop(run.run_id, None) == (run.state, run.message):
            return  # journalled at shutdown, before its robot was stopped (see shutdown)
        at = _instant(run)  # the journal's started/ended: the status's and message's instants
        self._journal_event(run, run.state, run.message or run.state, state=run.state, **at)
        if run.state in FINAL_STATES and self.journal is not None:
            # the run's row carries its outcome's message (events alone set only the state)
            self.journal.add(self._entry("run", run, state=run.state, message=run.message,
                                         **at))

    def subtask_event(self, run: Run, label: str, command: int, args: list[float], event: str,
                      message: str) -> None:
        """Reporter hook: journal one subtask event."""
        self._journal_event(run, event, message, label=label, subtask_id=command,
                            arg=list(args))

    # -- restart --------------------------------------------------------------------------------

    def recover(self) -> tuple[list[int], list[int]]:
        """Continue the runs a previous scheduler left queued, end the running ones aborted."""
        if self._journal_store is None:
            return [], []
        rows, max_id = self._journal_store.read_unfinished()
        self.scheduler.reserve_ids(max_id)

        def resubmit(row: dict) -> str | None:
            try:
                req = journal.parse_request(row.get("request", ""))
            except ValueError as exc:
                return f"journalled request unreadable: {exc}"
            req["robot_id"] = int(req.get("chosen_robot_id") or row.get("robot_id") or 0)
            try:
                task = prepare(req, self.lookup, self._choose if self.estimator else None)
            except (RequestError, selection.SelectionError) as exc:
                return str(exc)
            run = Run(run_id=int(row["run_id"]), task_id=task.task_id, robot_id=task.robot_id,
                      priority=int(row.get("priority", 0)), task_name=task.task_name,
                      payload=task)
            self.scheduler.submit(run)
            self._journal_event(run, journal.RESTARTED, "queued again after a restart")
            return None

        def end(row: dict, reason: str) -> None:
            run = Run(run_id=int(row["run_id"]), task_id=int(row.get("task_id", 0)),
                      robot_id=int(row.get("robot_id", 0)), priority=int(row.get("priority", 0)),
                      task_name=str(row.get("task_name", "")), state="aborted", message=reason)
            self._journal_event(run, journal.RESTARTED, reason, state="aborted")
            if self.journal is not None:
                self.journal.add(self._entry("run", run, state="aborted", message=reason))
            if row.get("state") == RUNNING and run.robot_id and self.stop_robot is not None:
                self._stop_now(run.robot_id, reason)
            self.reporter.changed(run)

        with self.scheduler.held():
            requeued, aborted = journal.recover(rows, resubmit, end)
        if requeued or aborted:
            _log.warning("recovered the journal: %d queued run(s) continue (%s), %d ended "
                         "aborted (%s)", len(requeued), requeued, len(aborted), aborted)
        return requeued, aborted

    # -- shutdown -------------------------------------------------------------------------------

    def shutdown(self, timeout: float = 5.0) -> None:
        """Stop serving: queued runs stay queued in the journal (they continue after a
        restart); running runs end aborted ("task scheduler shut down"), their ends journalled
        first, then they are preempted and their robots stopped."""
        queued = self.scheduler.close()
        self._later.close()
        running = self.scheduler.active()
        for run in running:
            run.abort_reason = SHUT_DOWN
        self._journal_ends_now(running)
        for run in running:
            self.cancel(run.run_id)
        for run in running:
            run.done.wait(timeout)
        if queued:
            _log.info("%d queued run(s) stay in the journal for the next start", len(queued))
        self.executor.close()
        if self.journal is not None:
            self.journal.close(timeout=2.0)

    def _journal_ends_now(self, runs: list[Run]) -> None:
        """Journal, at once, the end of each run whose state machine still executes: aborted,
        with its ``abort_reason``, at this instant (its status will carry the same). Its own end
        comes only after its robot is stopped, up to ~rp_timeout later with robot planning
        shutting down too, and by then a DB signalled with this node (a Ctrl-C of a launch) may
        have stopped serving (it waits ~0.5 s for writes, see tms_db.grace). A run that is not
        executing is left to journal its end itself: its outcome may be taken already."""
        if self.journal is None:
            return
        ros, wall = self.clock(), time.time()
        at = {"stamp": float(ros), "time": journal.iso_of(wall)}
        for run in runs:
            if not self.executor.executing(run.run_id):
                continue
            run.ended_at, run.ended_wall = ros, wall  # kept by the scheduler: one instant
            self._ended_early[run.run_id] = (ABORTED, run.abort_reason)
            self._journal_event(run, ABORTED, run.abort_reason, state=ABORTED, **at)
            self.journal.add(self._entry("run", run, state=ABORTED, message=run.abort_reason,
                                         **at))
