"""Robot selection for requests that leave the robot to the system (robot_id 0). ROS-free.

Which robots exist and what each can do comes from the DB (robots and their capabilities); what
a task would cost a robot comes from robot planning's estimate (path and time from the robot's
current pose through the subtasks' goals, nothing moved); how long a robot is busy comes from the
scheduler's queues. Nothing here knows any particular robot: the task scheduler never branches on
one.

Cost of a candidate = seconds until it could start (work running and queued ahead of this
request on it) + the task's estimated duration (series add up, parallel blocks take the longest).
The capable robot with the lowest cost is chosen; ties go to the shorter path, then the lower id.
"""
from __future__ import annotations

import concurrent.futures
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from tms_ts import clocks, rpn
from tms_ts.deadlines import critical_path

# Estimates asked at once (one rp_estimate call per candidate).
MAX_PARALLEL_ESTIMATES = 8


class SelectionError(ValueError):
    """No robot can do the task; the message says why for each robot, ``candidates`` has them."""

    def __init__(self, message: str, candidates: list[Candidate] | None = None) -> None:
        super().__init__(message)
        self.candidates = candidates or []


@dataclass(frozen=True)
class RobotInfo:
    """A robot from the DB: id, name and the subtask ids it can do (None = not declared)."""

    robot_id: int
    name: str
    capabilities: frozenset[int] | None


@dataclass
class Estimate:
    """Robot planning's answer for one robot: ``ok`` False when it cannot (``message``)."""

    ok: bool
    path_length: float = 0.0
    duration: float = 0.0
    durations: list[float] = field(default_factory=list)
    message: str = ""


@dataclass
class Candidate:
    """One robot considered, with the fields of tms_msg_ts/RobotCandidate."""

    robot_id: int
    name: str
    capable: bool
    path_length: float = 0.0
    duration: float = 0.0
    waiting: float = 0.0
    cost: float = 0.0
    message: str = ""


Estimator = Callable[[int, list[tuple[int, list[float]]]], Estimate]


def missing_capabilities(robot: RobotInfo, needed: set[int]) -> set[int]:
    """The subtask ids of ``needed`` that ``robot`` cannot do (all of them if undeclared)."""
    if robot.capabilities is None:
        return set(needed)
    return set(needed) - robot.capabilities


def task_duration(tree: rpn.Node, estimate: Estimate) -> float:
    """The task's duration from per-subtask estimates: parallel blocks overlap."""
    n = len(rpn.leaves(tree))
    if len(estimate.durations) != n:
        return estimate.duration
    # floats: an int beyond float64 would overflow the sum (TypeError/ValueError instead)
    durations = [clocks.real(d, f"estimate.durations[{i}]", "a number of seconds")
                 for i, d in enumerate(estimate.durations)]
    return critical_path(tree, lambda i, _leaf: max(0.0, durations[i]))


def choose(robots: Sequence[RobotInfo], tree_for: Callable[[int], rpn.Node],
           estimator: Estimator, waiting: Callable[[int], float],
           names: dict[int, str] | None = None, timeout: float = 5.0
           ) -> tuple[int, list[Candidate]]:
    """Choose the robot for a task; returns (robot id, every candidate in robot-id order).

    ``tree_for(robot_id)`` is the task bound for that robot (placeholders filled, ``rid`` with
    its id); ``estimator(robot_id, [(subtask id, args), ...])`` asks robot planning;
    ``waiting(robot_id)`` is the seconds of work ahead on it. Raises :class:`SelectionError`
    when no robot can do the task, naming each robot's reason.
    """
    if names is not None and not isinstance(names, Mapping):
        raise TypeError(f"names must be a mapping of subtask id -> name, "
                        f"not {type(names).__name__}")
    timeout = clocks.wait_bound(timeout)
    if not robots:
        raise SelectionError("no robot in the database")
    names = names or {}
    candidates: dict[int, Candidate] = {}
    trees: dict[int, rpn.Node] = {}
    for robot in sorted(robots, key=lambda r: r.robot_id):
        cand = Candidate(robot.robot_id, robot.name, False)
        candidates[robot.robot_id] = cand
        try:
            tree = tree_for(robot.robot_id)
        except ValueError as exc:
            cand.message = str(exc)
            continue
        needed = {leaf.subtask_id for leaf in rpn.leaves(tree)}
        missing = missing_capabilities(robot, needed)
        if missing:
            what = ", ".join(f"{sid} {names.get(sid, '')}".strip() for sid in sorted(missing))
            cand.message = ("no capabilities declared in the database"
                            if robot.capabilities is None else f"cannot do {what}")
            continue
        trees[robot.robot_id] = tree

    def ask(robot_id: int) -> Estimate:
        subtasks = [(leaf.subtask_id, [float(a) for a in leaf.args])
                    for leaf in rpn.leaves(trees[robot_id])]
        return estimator(robot_id, subtasks)

    if trees:
        workers = min(MAX_PARALLEL_ESTIMATES, len(trees))
        pool = concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix="tms_ts_est")
        try:
            futures = {rid: pool.submit(ask, rid) for rid in trees}
            done, _ = concurrent.futures.wait(futures.values(), timeout=max(timeout, 0.0))
            for rid, fut in futures.items():
                cand = candidates[rid]
                if fut not in done:
                    cand.message = f"no estimate within {timeout:g} s wall"
                    continue
                try:
                    est = fut.result()
                except Exception as exc:  # noqa: BLE001 - one robot's failure is its reason
                    cand.message = f"estimate failed: {exc}"
                    continue
                if not est.ok:
                    cand.message = est.message or "robot planning found no way"
                    continue
                cand.capable = True
                cand.path_length = float(est.path_length)
                cand.duration = task_duration(trees[rid], est)
                cand.waiting = max(0.0, float(waiting(rid)))
                cand.cost = cand.waiting + cand.duration
        finally:
            pool.shutdown(wait=False, cancel_futures=True)

    ordered = [candidates[rid] for rid in sorted(candidates)]
    capable = [c for c in ordered if c.capable]
    if not capable:
        reasons = "; ".join(f"{c.name or c.robot_id} ({c.robot_id}): {c.message}"
                            for c in ordered)
        raise SelectionError(f"no robot can do it: {reasons}", ordered)
    best = min(capable, key=lambda c: (c.cost, c.path_length, c.robot_id))
    return best.robot_id, ordered
