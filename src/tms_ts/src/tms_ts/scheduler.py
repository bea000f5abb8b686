"""The run queue of the task scheduler: priority, then arrival; one run at a time per robot.

Runs for different robots execute concurrently, each in a thread of its own (threads are kept
for the next runs: see :class:`_Workers`); runs for the same robot wait their turn. There is no
fixed number of slots, and a finished run always frees its robot (the original's worker slots
were never freed). ROS-free.
"""
from __future__ import annotations

import contextlib
import heapq
import itertools
import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

_log = logging.getLogger("tms_ts.scheduler")

# seconds an idle run thread waits for another run before it ends
WORKER_IDLE = 60.0

QUEUED, RUNNING, SUCCEEDED, ABORTED, PREEMPTED = (
    "queued", "running", "succeeded", "aborted", "preempted")
FINAL_STATES = (SUCCEEDED, ABORTED, PREEMPTED)


class _Workers:
    """Threads that execute runs, kept for the next ones.

    A new thread waits for its first time slice behind whatever else runs (on two busy cores,
    1-4 ms: Linux places a new task after the running ones), a waiting thread is woken in ~10 us;
    a request's first rp_cmd comes ~4 ms after it arrives, so runs are handed to a waiting
    thread when there is one. A thread that has waited :data:`WORKER_IDLE` s ends.
    """

    def __init__(self, work: Callable[[Run], None]) -> None:
        self._work = work
        self._cond = threading.Condition()
        self._jobs: deque[Run] = deque()
        self._idle = 0

    def run(self, run: Run, from_worker: bool = False) -> None:
        """Execute ``run`` in a waiting thread, or a new one. ``from_worker``: called by a run
        thread about to finish, which takes the run itself when it is done."""
        with self._cond:
            self._jobs.append(run)
            if from_worker:
                return
            if self._idle >= len(self._jobs):
                self._cond.notify()
                return
        threading.Thread(target=self._loop, name=f"tms_ts_run_{run.run_id}",
                         daemon=True).start()

    def _loop(self) -> None:
        me = threading.current_thread()
        while True:
            with self._cond:
                self._idle += 1
                until = time.monotonic() + WORKER_IDLE
                while not self._jobs:
                    left = until - time.monotonic()
                    if left <= 0:
                        self._idle -= 1
                        return
                    self._cond.wait(left)
                self._idle -= 1
                run = self._jobs.popleft()
            me.name = f"tms_ts_run_{run.run_id}"  # for logs and profiles
            try:
                self._work(run)
            except Exception:  # noqa: BLE001 - the thread stays to take the robot's next run
                _log.exception("run %s: its thread failed", run.run_id)


@dataclass
class Run:
    """One accepted task request and its progress."""

    run_id: int
    task_id: int
    robot_id: int
    priority: int = 0
    task_name: str = ""
    payload: Any = None          # what the executor needs (tree, names, ...)
    state: str = QUEUED
    message: str = ""
    cancel_requested: bool = False
    seq: int = 0
    handle: Any = None           # the executing machine, for cancel
    estimate: float = 0.0        # expected duration (s of the scheduler's clock), for selection
    # when it started and ended, on the scheduler's clock (ROS time) and the wall clock
    # (time.time()): the one pair of instants its status, journal and reports all time it by
    started_at: float | None = None
    started_wall: float | None = None
    ended_at: float | None = None
    ended_wall: float | None = None
    abort_reason: str = ""       # set when a deadline ends the run: it ends aborted with this
    done: threading.Event = field(default_factory=threading.Event, repr=False)


class Scheduler:
    """Queues runs and hands each to ``execute(run)`` when its robot is free.

    ``execute`` runs in a fresh thread and returns ``(state, message)`` with state one of
    succeeded/aborted/preempted; it may raise, which counts as aborted.
    ``on_change(run)`` is called at every state change (queued, running, final).
    """

    def __init__(self, execute: Callable[[Run], tuple[str, str]],
                 on_change: Callable[[Run], None] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._execute = execute
        self._clock = clock
        self._on_change = on_change or (lambda run: None)
        self._lock = threading.Lock()
        self._queues: dict[int, list[tuple[int, int, Run]]] = {}
        self._busy: dict[int, Run] = {}
        self._runs: dict[int, Run] = {}
        self._seq = itertools.count(1)
        self._ids = itertools.count(1)
        self._closed = False
        self._held = 0
        self._workers = _Workers(self._work)
        self.keep_ended = 1000  # ended runs kept for get() / cancel() answers

    def new_run_id(self) -> int:
        with self._lock:
            return next(self._ids)

    def reserve_ids(self, last_used: int) -> None:
        """Make new run ids start after ``last_used`` (ids stay unique across restarts)."""
        with self._lock:
            current = next(self._ids)
            self._ids = itertools.count(max(current, last_used + 1))

    def waiting(self, robot_id: int, priority: int = 0) -> float:
        """Seconds of work ahead of a new run of ``priority`` on ``robot_id``: the rest of the
        running run's estimate and every queued run that would start first."""
        with self._lock:
            total = 0.0
            running = self._busy.get(robot_id)
            if running is not None:
                elapsed = self._clock() - (running.started_at or self._clock())
                total += max(0.0, running.estimate - elapsed)
            for _, _, run in self._queues.get(robot_id, []):
                if run.priority >= priority:
                    total += run.estimate
            return total

    def submit(self, run: Run) -> None:
        """Queue ``run``; it starts at once when its robot is idle."""
        with self._lock:
            if self._closed:
                raise RuntimeError("scheduler is shutting down")
            run.seq = next(self._seq)
            run.state = QUEUED
            self._runs[run.run_id] = run
            heapq.heappush(self._queues.setdefault(run.robot_id, []),
                           (-run.priority, run.seq, run))
        self._notify(run)
        self._dispatch(run.robot_id)

    def get(self, run_id: int) -> Run | None:
        with self._lock:
            return self._runs.get(run_id)

    def queued_for(self, robot_id: int) -> list[Run]:
        """The runs waiting for ``robot_id``, in the order they will start."""
        with self._lock:
            return [r for _, _, r in sorted(self._queues.get(robot_id, []))]

    def active(self) -> list[Run]:
        with self._lock:
            return list(self._busy.values())

    def cancel(self, run_id: int) -> tuple[bool, str]:
        """Cancel a queued run (it never starts) or preempt a running one."""
        with self._lock:
            run = self._runs.get(run_id)
            if run is None:
                return False, f"unknown run {run_id}"
            if run.state in FINAL_STATES:
                return False, f"run {run_id} already ended: {run.state}"
            run.cancel_requested = True
            if run.state == QUEUED:
                queue = self._queues.get(run.robot_id, [])
                queue[:] = [e for e in queue if e[2] is not run]
                heapq.heapify(queue)
                run.state, run.message = PREEMPTED, "cancelled before it started"
                run.done.set()
                handle = None
            else:
                handle = run.handle
        if handle is None and run.state == PREEMPTED:
            self._notify(run)
            return True, f"run {run_id} cancelled before it started"
        if handle is not None:
            try:
                handle.request_preempt()
            except Exception as exc:  # noqa: BLE001 - report, keep serving
                return False, f"run {run_id}: preempt failed: {exc}"
        return True, f"run {run_id}: preempt requested"

    def cancel_robot(self, robot_id: int) -> list[tuple[int, bool, str]]:
        """Cancel every queued and running run of ``robot_id``: [(run id, ok, message)]."""
        with self._lock:
            ids = [r.run_id for _, _, r in self._queues.get(robot_id, [])]
            running = self._busy.get(robot_id)
        out = [(run_id, *self.cancel(run_id)) for run_id in sorted(ids)]
        if running is not None:
            out.insert(0, (running.run_id, *self.cancel(running.run_id)))
        return out

    def runs(self) -> list[Run]:
        """Every run known to this scheduler (queued, running and ended), by id."""
        with self._lock:
            return [self._runs[k] for k in sorted(self._runs)]

    def forget_ended(self, keep: int = 1000) -> int:
        """Drop ended runs beyond the newest ``keep`` (the journal holds them); return how many."""
        with self._lock:
            ended = sorted(k for k, r in self._runs.items() if r.state in FINAL_STATES)
            drop = ended[:max(0, len(ended) - keep)]
            for k in drop:
                del self._runs[k]
            return len(drop)

    def close(self) -> list[Run]:
        """Refuse new runs and take the queued ones out without ending them (a journal keeps
        them for the next start); running runs go on. Returns the queued runs."""
        with self._lock:
            self._closed = True
            queued = [r for q in self._queues.values() for _, _, r in sorted(q)]
            self._queues.clear()
        return queued

    def shutdown(self, timeout: float = 5.0) -> None:
        """Refuse new runs, drop queued ones, preempt running ones and wait (bounded)."""
        with self._lock:
            self._closed = True
            queued = [r for q in self._queues.values() for _, _, r in q]
            self._queues.clear()
            running = list(self._busy.values())
        for run in queued:
            run.state, run.message = PREEMPTED, "task scheduler shut down"
            run.done.set()
            self._notify(run)
        for run in running:
            self.cancel(run.run_id)
        for run in running:
            run.done.wait(timeout)

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        """Queue without starting anything until the block ends (a restart re-queues its
        journalled runs all at once, so priority orders them, not re-queue order)."""
        with self._lock:
            self._held += 1
        try:
            yield
        finally:
            with self._lock:
                self._held -= 1
                robots = list(self._queues) if not self._held else []
            for robot_id in robots:
                self._dispatch(robot_id)

    def _dispatch(self, robot_id: int, from_worker: bool = False) -> None:
        with self._lock:
            if self._held or robot_id in self._busy or not self._queues.get(robot_id):
                return
            _, _, run = heapq.heappop(self._queues[robot_id])
            self._busy[robot_id] = run
            run.state = RUNNING
            run.started_at, run.started_wall = self._clock(), time.time()
        self._notify(run)
        self._workers.run(run, from_worker)

    def _work(self, run: Run) -> None:
        try:
            state, message = self._execute(run)
            if state not in FINAL_STATES:
                state, message = ABORTED, f"executor returned unknown state {state!r}"
        except Exception as exc:  # noqa: BLE001 - a broken run must still free its robot
            _log.exception("run %s failed", run.run_id)
            state, message = ABORTED, f"internal error: {exc}"
        with self._lock:
            run.state, run.message = state, message
            if run.ended_at is None:  # the executor may have taken the end with its message
                run.ended_at, run.ended_wall = self._clock(), time.time()
            run.handle = None
            self._busy.pop(run.robot_id, None)
            prune = len(self._runs) > self.keep_ended + 100
        run.done.set()
        self._notify(run)
        self._dispatch(run.robot_id, from_worker=True)  # this thread takes the robot's next run
        if prune:  # memory stays flat however many runs pass; the journal keeps them all
            self.forget_ended(self.keep_ended)

    def _notify(self, run: Run) -> None:
        try:
            self._on_change(run)
        except Exception:  # noqa: BLE001 - observers must not break the queue
            _log.exception("status callback failed for run %s", run.run_id)
