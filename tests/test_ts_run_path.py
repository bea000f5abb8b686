"""What keeps tms_ts's run path cheap (issue 13, point 8), as behaviour: the journal's batches,
one estimate thread that skips ended runs, smach's chatter at debug through rospy's logger, and
rospy's log lines no longer asking the master for /rosout_disable_topics_generation."""
from __future__ import annotations

import logging
import threading
import time

from tms_ts import journal, master
from tms_ts.scheduler import RUNNING, SUCCEEDED, Run
from tms_ts.smach_compat import ROSOUT_FLAG, cache_rosout_flag, route_smach_logs_to_rospy, smach

BOUND = 10.0  # s: a hang guard, never a margin a test passes by


class Sink:
    """A journal sink that records every batch."""

    def __init__(self) -> None:
        self.batches: list[list[dict]] = []

    def __call__(self, batch: list[dict]) -> None:
        self.batches.append(list(batch))


def test_journal_entries_gather_into_one_db_call(monkeypatch):
    # the writer gathers entries for COALESCE s, or until a batch is full: with a gathering
    # time no test reaches, ten entries (a full batch here) make exactly one call
    monkeypatch.setattr(journal, "COALESCE", 3600.0)
    monkeypatch.setattr(journal, "BATCH", 10)
    sink = Sink()
    writer = journal.JournalWriter(sink)
    for i in range(10):
        writer.add({"kind": "event", "run_id": 1, "message": str(i)})
    assert writer.flush(BOUND)
    assert [len(b) for b in sink.batches] == [10]  # one DB call, not one an entry
    stored = sink.batches[0]
    assert [e["message"] for e in stored] == [str(i) for i in range(10)]
    # stamped when added (a float), stored as ISO 8601 text made by the writer
    assert all(isinstance(e["time"], str) and e["time"].endswith("+00:00") for e in stored)
    assert writer.close(BOUND)


def test_a_given_journal_time_is_kept():
    sink = Sink()
    writer = journal.JournalWriter(sink)
    writer.add({"kind": "event", "run_id": 1, "time": "2015-06-01T10:00:00.000000+00:00"})
    assert writer.close(BOUND)
    assert sink.batches[0][0]["time"] == "2015-06-01T10:00:00.000000+00:00"


def _run(run_id: int, state: str) -> Run:
    return Run(run_id=run_id, task_id=8001, robot_id=2002, state=state)


def test_later_estimates_come_from_one_thread_and_skip_ended_runs():
    asked: list[tuple[int, str]] = []
    done = threading.Event()

    def estimate(run: Run) -> bool:
        asked.append((run.run_id, threading.current_thread().name))
        if run.run_id == 3:
            done.set()
        return True

    later = master._LaterEstimates(estimate, delay=0.0)
    try:
        later.add(_run(1, SUCCEEDED))  # over before its turn: nothing to estimate
        later.add(_run(2, RUNNING))
        later.add(_run(3, RUNNING))
        assert done.wait(BOUND)
    finally:
        later.close()
    assert [a[0] for a in asked] == [2, 3]
    assert {a[1] for a in asked} == {"tms_ts_estimates"}


def test_after_a_slow_failed_estimate_the_next_runs_get_none(monkeypatch):
    monkeypatch.setattr(master, "ESTIMATE_SLOW", 0.0)  # every failure counts as slow
    asked: list[int] = []

    def estimate(run: Run) -> bool:
        asked.append(run.run_id)
        return False  # robot planning away

    later = master._LaterEstimates(estimate, delay=0.0, backoff=3600.0)
    try:
        later.add(_run(1, RUNNING))
        later.add(_run(2, RUNNING))
        later.add(_run(3, RUNNING))
        # the queue drains (runs 2 and 3 skipped); wait until the worker took run 3
        deadline = time.monotonic() + BOUND
        while later._queue and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not later._queue
    finally:
        later.close()
    assert asked == [1]


class Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


def test_smach_chatter_goes_to_rospy_as_debug_and_warnings_stay(rospy_node):
    saved = (smach.loginfo, smach.logwarn, smach.logdebug, smach.logerr)
    rosout = logging.getLogger("rosout")
    handler = Records()
    rosout.addHandler(handler)
    try:
        route_smach_logs_to_rospy()
        smach.loginfo("State machine transitioning 'a':'succeeded'-->'b' 100%")
        smach.logwarn("a warning")
        smach.logerr("an error")
    finally:
        rosout.removeHandler(handler)
        smach.set_loggers(*saved)
    # handlers see a record only when the logger's level lets it through: the info chatter is
    # dropped at rospy's default INFO level, before any formatting or /rosout message
    got = [(r.levelno, r.getMessage()) for r in handler.records]
    assert got == [(logging.WARNING, "a warning"), (logging.ERROR, "an error")]


def test_rospy_log_lines_stop_asking_the_master_for_the_rosout_flag(rospy_node):
    from rospy.impl import paramserver

    route_smach_logs_to_rospy()  # applies cache_rosout_flag() in an initialised node
    cache = paramserver.get_param_server_cache()
    assert cache.get(ROSOUT_FLAG) is False  # answered from the cache: no master call
    assert cache_rosout_flag() is False  # already cached: nothing to do
    # still subscribed: a value set on the master reaches the cache
    rospy_node.set_param(ROSOUT_FLAG, True)
    try:
        deadline = time.monotonic() + BOUND
        while cache.get(ROSOUT_FLAG) is not True and time.monotonic() < deadline:
            time.sleep(0.01)
        assert cache.get(ROSOUT_FLAG) is True
    finally:
        rospy_node.set_param(ROSOUT_FLAG, False)
