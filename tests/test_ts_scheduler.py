"""The run queue: priority then arrival, one run per robot, robots concurrent (ROS-free)."""
import threading
import time

from tms_ts.scheduler import Run, Scheduler


class Recorder:
    """An executor that records the order runs start and blocks each until released."""

    def __init__(self, block: bool = False):
        self.started: list[int] = []
        self.release: dict[int, threading.Event] = {}
        self.block = block
        self.lock = threading.Lock()
        self.concurrent = 0
        self.max_concurrent = 0

    def __call__(self, run: Run):
        with self.lock:
            self.started.append(run.run_id)
            self.concurrent += 1
            self.max_concurrent = max(self.max_concurrent, self.concurrent)
            ev = self.release.setdefault(run.run_id, threading.Event())
        if self.block:
            assert ev.wait(10), "test never released the run"
        with self.lock:
            self.concurrent -= 1
        return "succeeded", "ok"


def make(sched, robot, priority=0):
    run = Run(run_id=sched.new_run_id(), task_id=8001, robot_id=robot, priority=priority)
    sched.submit(run)
    return run


def wait_started(rec, n):
    deadline = time.monotonic() + 10
    while len(rec.started) < n:
        assert time.monotonic() < deadline, f"only {rec.started} started"
        time.sleep(0.005)


def test_same_robot_serialises_in_priority_then_arrival_order():
    rec = Recorder(block=True)
    states = []
    sched = Scheduler(rec, lambda r: states.append((r.run_id, r.state)))
    first = make(sched, 2002)
    wait_started(rec, 1)
    low = make(sched, 2002, priority=0)
    high = make(sched, 2002, priority=5)
    low2 = make(sched, 2002, priority=0)
    assert [r.run_id for r in sched.queued_for(2002)] == [high.run_id, low.run_id, low2.run_id]
    for run in (first, high, low, low2):
        rec.release.setdefault(run.run_id, threading.Event()).set()
        assert run.done.wait(10)
    assert rec.started == [first.run_id, high.run_id, low.run_id, low2.run_id]
    assert rec.max_concurrent == 1
    assert (low2.run_id, "queued") in states and (low2.run_id, "succeeded") in states


def test_different_robots_run_concurrently():
    rec = Recorder(block=True)
    sched = Scheduler(rec)
    a, b = make(sched, 2002), make(sched, 2006)
    wait_started(rec, 2)
    assert rec.concurrent == 2
    for run in (a, b):
        rec.release[run.run_id].set()
        assert run.done.wait(10)


def test_no_slot_limit_and_robot_freed_after_failure():
    calls = []

    def flaky(run):
        calls.append(run.run_id)
        if run.run_id % 2:
            raise RuntimeError("boom")
        return "succeeded", "ok"

    sched = Scheduler(flaky)
    runs = [make(sched, 2002) for _ in range(60)]  # the original stopped accepting after 30
    for run in runs:
        assert run.done.wait(10)
    assert len(calls) == 60
    assert runs[0].state == "aborted" and "boom" in runs[0].message
    assert runs[1].state == "succeeded"


def test_cancel_queued_run_never_starts():
    rec = Recorder(block=True)
    sched = Scheduler(rec)
    first = make(sched, 2002)
    wait_started(rec, 1)
    second = make(sched, 2002)
    ok, msg = sched.cancel(second.run_id)
    assert ok and second.state == "preempted"
    rec.release[first.run_id].set()
    assert first.done.wait(10)
    time.sleep(0.05)
    assert second.run_id not in rec.started
    assert sched.cancel(12345)[0] is False


def test_cancel_running_run_preempts_its_machine():
    class Handle:
        def __init__(self):
            self.preempted = threading.Event()

        def request_preempt(self):
            self.preempted.set()

    def execute(run):
        run.handle = Handle()
        assert run.handle.preempted.wait(10)
        return "preempted", "cancelled"

    sched = Scheduler(execute)
    run = make(sched, 2002)
    deadline = time.monotonic() + 10
    while run.handle is None:
        assert time.monotonic() < deadline
        time.sleep(0.005)
    assert sched.cancel(run.run_id)[0]
    assert run.done.wait(10) and run.state == "preempted"


def test_run_threads_are_kept_for_the_next_runs_and_survive_a_failing_run():
    threads: list[threading.Thread] = []  # the objects, kept: an ident may be reused
    calls = []

    def execute(run: Run):
        threads.append(threading.current_thread())
        calls.append(run.run_id)
        if run.run_id == 1:
            raise RuntimeError("an executor that fails")
        return "succeeded", "ok"

    sched = Scheduler(execute, lambda r: None)
    first = make(sched, 2002)
    assert first.done.wait(10)
    assert first.state == "aborted"
    # the robot's next runs, one after another, are taken by the thread already there
    later = [make(sched, 2002) for _ in range(3)]
    for run in later:
        assert run.done.wait(10)
    assert [r.state for r in later] == ["succeeded"] * 3
    assert calls == [1, *(r.run_id for r in later)]
    assert len(set(threads)) == 1, threads
