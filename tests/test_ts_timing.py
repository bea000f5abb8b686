"""Timing control: per-run counts and the completion judgement (ROS-free)."""
import threading

from tms_ts.timing import TimingControl


def test_run_complete_only_when_all_ended_normally():
    tc = TimingControl()
    tc.open_run(1, total=2)
    tc.started(1, "move")
    tc.ended(1, "move", ok=True)
    tc.started(1, "grasp")
    assert not tc.judge(1, timeout=0.01).ok  # grasp still running
    tc.ended(1, "grasp", ok=True)
    j = tc.judge(1, timeout=1.0)
    assert j.ok and (j.running, j.finished, j.failed) == (0, 2, 0)


def test_error_carries_the_subtask_message():
    tc = TimingControl()
    tc.open_run(7, total=3)
    tc.started(7, "move")
    tc.ended(7, "move", ok=False, message="path blocked")
    j = tc.judge(7, timeout=1.0)
    assert not j.ok and "move" in j.message and "path blocked" in j.message


def test_runs_never_mix_their_counts():
    tc = TimingControl()
    tc.open_run(1, total=1)
    tc.open_run(2, total=1)
    tc.started(1, "move")
    tc.started(2, "move")
    tc.ended(2, "move", ok=True)
    assert tc.judge(2, timeout=1.0).ok
    assert not tc.judge(1, timeout=0.01).ok
    tc.ended(1, "move", ok=True)
    assert tc.judge(1, timeout=1.0).ok


def test_counts_must_agree():
    tc = TimingControl()
    tc.open_run(3, total=2)
    tc.started(3, "move")
    tc.ended(3, "move", ok=True)
    tc.ended(3, "ghost", ok=True)  # never started
    j = tc.judge(3, timeout=0.5)
    assert not j.ok and "ghost" in j.message


def test_fewer_finished_than_expected_is_not_complete():
    tc = TimingControl()
    tc.open_run(4, total=3)
    tc.started(4, "a")
    tc.ended(4, "a", ok=True)
    j = tc.judge(4, timeout=0.05)
    assert not j.ok


def test_judge_wakes_when_the_last_subtask_ends():
    tc = TimingControl()
    tc.open_run(5, total=1)
    tc.started(5, "a")
    threading.Timer(0.05, tc.ended, args=(5, "a", True)).start()
    assert tc.judge(5, timeout=10.0).ok


def test_unknown_run():
    tc = TimingControl()
    assert "unknown run 9" in tc.judge(9, timeout=0.01).message
    try:
        tc.started(9, "a")
    except KeyError as exc:
        assert "no run 9" in str(exc)
    else:
        raise AssertionError("started() on an unknown run must fail")
