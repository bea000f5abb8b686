"""The two SMACH containers a task is built from: a series (StateMachine) and a parallel block
(Concurrence) with the task scheduler's outcome policy. No ROS needed.

Parallel policy: the block succeeds when every child succeeded. When a child ends with anything
but success (aborted, preempted), its still-running siblings are preempted and the block aborts
(or ends preempted if nothing aborted). A child that finishes first *with success* leaves its
siblings running (the original ROS-TMS preempted them, cutting the slower subtask short).

smach 2.5.0 pitfalls handled here:
- an empty Concurrence waits forever for a child to finish: ours raises instead;
- a preempt requested before (or just as) a Concurrence starts waiting is lost, so the children
  run to the end: ours checks for it on entry and passes it straight on to unfinished children;
- a StateMachine that fails its consistency check returns None, which inside a Concurrence
  thread leaves the Concurrence waiting forever: ours raises, and the Concurrence reports it;
- ``is_running()`` stays true after a state raised: ours clears it.
"""
from __future__ import annotations

import threading
from collections.abc import Mapping

from tms_ts.smach_compat import smach

__all__ = ["OUTCOMES", "ParallelContainer", "SeriesContainer", "parallel", "series"]

SUCCEEDED, ABORTED, PREEMPTED = "succeeded", "aborted", "preempted"
OUTCOMES = [SUCCEEDED, ABORTED, PREEMPTED]


def parallel_outcome(child_outcomes: dict[str, str | None]) -> str:
    """The block's outcome from its children's: any abort wins, then any preempt."""
    if not isinstance(child_outcomes, Mapping):
        raise TypeError(f"child_outcomes must be a mapping of child label -> outcome, "
                        f"not {type(child_outcomes).__name__}")
    values = list(child_outcomes.values())
    if values and all(v == SUCCEEDED for v in values):
        return SUCCEEDED
    if ABORTED in values:
        return ABORTED
    if PREEMPTED in values:
        return PREEMPTED
    return ABORTED  # unfinished children (shutdown) or an outcome we do not know


class SeriesContainer(smach.StateMachine):
    """A StateMachine with outcomes succeeded/aborted/preempted that fails loudly."""

    def __init__(self) -> None:
        super().__init__(outcomes=list(OUTCOMES))

    def execute(self, parent_ud=None):  # noqa: D102 - smach interface
        try:
            outcome = super().execute(smach.UserData() if parent_ud is None else parent_ud)
        finally:
            self._is_running = False
        if outcome is None:
            # upstream logs a failed consistency check (or stops at shutdown) and returns None,
            # which would leave an enclosing Concurrence waiting forever: raise instead
            self.check_consistency()
            raise smach.InvalidStateError("series ended without an outcome (shutdown)")
        return outcome


class ParallelContainer(smach.Concurrence):
    """A Concurrence with the scheduler's policy (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__(outcomes=list(OUTCOMES), default_outcome=ABORTED,
                         outcome_cb=parallel_outcome,
                         child_termination_cb=self._child_ended)
        self._running = False
        self._run_lock = threading.Lock()

    def _child_ended(self, child_outcomes: dict[str, str | None]) -> bool:
        # True = preempt the unfinished siblings; must never raise (smach would hang)
        if self.preempt_requested():
            return True
        return any(o is not None and o != SUCCEEDED for o in child_outcomes.values())

    def check_consistency(self) -> None:  # noqa: D102 - smach interface
        if not self._states:
            raise smach.InvalidStateError("parallel block has no children")
        super().check_consistency()

    def execute(self, parent_ud=None):  # noqa: D102 - smach interface
        self.check_consistency()
        with self._run_lock:
            if self.preempt_requested():
                # preempted before it started: run nothing
                self.service_preempt()
                return PREEMPTED
            self._running = True
        try:
            return super().execute(smach.UserData() if parent_ud is None else parent_ud)
        finally:
            with self._run_lock:
                self._running = False

    def request_preempt(self) -> None:
        """Preempt the block: its unfinished children are told directly, so the request cannot
        be lost in the window before upstream's execute starts waiting."""
        with self._run_lock:
            super().request_preempt()
            if self._running:
                outcomes = self._child_outcomes
                for label, state in list(self._states.items()):
                    if outcomes.get(label) is None:
                        state.request_preempt()


def series() -> SeriesContainer:
    """An empty series container; add children with ``smach.StateMachine.add`` inside ``with``."""
    return SeriesContainer()


def parallel() -> ParallelContainer:
    """An empty parallel container; add children with ``smach.Concurrence.add`` inside ``with``.

    It must get at least one child before it runs.
    """
    return ParallelContainer()
