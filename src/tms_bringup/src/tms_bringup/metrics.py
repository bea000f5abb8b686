"""Numbers of a task run from its recorded messages: pure functions, no I/O, no ROS.

Inputs are the plain records of :mod:`tms_bringup.bagdata` (anything with the same attribute
names will do): task statuses, subtask events, VICON tracks ``[(t, x, y, yaw), ...]`` per
subject, the /tms_sim/world dict, and optionally the requests, the simulator's object states and
the DB writes (where a run's object ended).

Durations name their clock. A run's figures are the scheduler's own, from its final task
status: ``duration`` in ROS time (sim time under the simulator) and ``wall_duration``, the same
figures ``rosrun tms_ur history`` and the status message give. A bag from before the status
carried them gives the ROS-time span of the status stamps and no wall figure.
"""
from __future__ import annotations

import bisect
import functools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["FINAL_STATES", "UNFINISHED", "RunSummary", "SubtaskSpan", "assign_rows",
           "describe_object", "object_end", "path_length", "robot_names", "run_summaries"]

FINAL_STATES = ("succeeded", "aborted", "preempted")
UNFINISHED = "unfinished"
_EPS = 1e-9  # s; a subtask starting the instant another ends may share its row
# ROS stamps below this are sim time (the simulator's clock starts near 0), above it the wall
# clock: 1e8 s is three years of sim time and 1973 as a date
SIM_STAMP_LIMIT = 1e8
_DB_LAG = 1.0  # s after a run's end in which a DB write still tells where its object ended


def _checked(fn):
    """``fn``, raising TypeError / ValueError (the module's contract) for input it cannot walk:
    records without the fields it reads (AttributeError, KeyError, IndexError inside), a number
    beyond float64 (OverflowError), lists nested too deeply (RecursionError)."""
    @functools.wraps(fn)
    def checked(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (AttributeError, KeyError, IndexError) as exc:
            raise TypeError(f"{fn.__name__}: input of another form than documented "
                            f"({type(exc).__name__})") from exc
        except (OverflowError, RecursionError) as exc:
            raise ValueError(f"{fn.__name__}: a number beyond float64, or nested too deeply "
                             f"({type(exc).__name__})") from exc
    return checked


@_checked
def path_length(track: Sequence[tuple[float, ...]], t0: float, t1: float) -> float:
    """Metres travelled in the plane: the sum of the hops between consecutive samples
    ``(t, x, y, ...)`` with ``t0 <= t <= t1``. ``track`` must be sorted by t."""
    if not track or t1 < t0:
        return 0.0
    lo = bisect.bisect_left(track, t0, key=lambda p: p[0])
    hi = bisect.bisect_right(track, t1, key=lambda p: p[0])
    total = 0.0
    for a, b in zip(track[lo:hi - 1], track[lo + 1:hi], strict=True):
        total += math.hypot(b[1] - a[1], b[2] - a[2])
    return total


@_checked
def vicon_until(tracks: Mapping[str, Sequence[tuple[float, ...]]], t: float) -> dict[str, int]:
    """VICON samples per subject stamped before ``t`` (the bridge publishes a frame stamped at
    a status's own instant after that status, so such a frame is not in the status's count)."""
    return {s: sum(1 for p in track if p[0] < t - 1e-6) for s, track in tracks.items()}


@dataclass
class SubtaskSpan:
    """One subtask of a run from its start to its end; ``row`` separates parallel subtasks."""

    label: str
    subtask_id: int
    start: float
    end: float
    outcome: str
    message: str = ""
    row: int = 0
    wall_duration: float | None = None  # wall-clock s, from the ending event (None: unknown)

    @property
    def duration(self) -> float:
        """ROS-time seconds (sim time under the simulator) from start to end."""
        return self.end - self.start


@dataclass
class RunSummary:
    """A task run: who, what, how it ended, how long, how far the robot went, where its object
    ended.

    ``duration`` is ROS time (sim time when ``sim_time``), ``wall_duration`` the wall clock
    (None: the bag does not say). ``path_length`` is None when the bag has no VICON track of the
    robot; ``object_end`` is '' when the run names no object or the bag does not say."""

    run_id: int
    task_id: int
    task_name: str
    robot_id: int
    robot: str
    outcome: str
    message: str
    start: float
    end: float
    duration: float
    path_length: float | None
    subtasks: list[SubtaskSpan] = field(default_factory=list)
    wall_duration: float | None = None
    sim_time: bool = False
    object_id: int = 0
    object_end: str = ""

    @property
    def sim_duration(self) -> float | None:
        """Sim seconds of the run (None when it ran on the wall clock)."""
        return self.duration if self.sim_time else None

    @property
    def real_time_factor(self) -> float | None:
        """Sim seconds per wall second over the run (None without both figures)."""
        if not self.sim_time or not self.wall_duration or self.wall_duration <= 0:
            return None
        return self.duration / self.wall_duration

    @property
    def rows(self) -> int:
        """How many timeline rows the run's subtasks need (1 when it has none)."""
        return max((s.row for s in self.subtasks), default=0) + 1


@_checked
def robot_names(world: Mapping[str, Any] | None) -> dict[int, str]:
    """Robot id -> name from the world's robots (then its VICON subject table)."""
    names: dict[int, str] = {}
    if not world:
        return names
    for subject, ident in (world.get("vicon_subjects") or {}).items():
        if isinstance(ident, int) and 2000 <= ident <= 2999:
            names[ident] = str(subject)
    for r in world.get("robots") or []:
        if isinstance(r, Mapping) and isinstance(r.get("id"), int) and r.get("name"):
            names[r["id"]] = str(r["name"])
    return names


@_checked
def assign_rows(spans: list[SubtaskSpan]) -> None:
    """Greedy interval partitioning: in order of start, each span takes the lowest row that is
    free by then, so overlapping (parallel) subtasks get rows of their own. Sets ``row``."""
    row_ends: list[float] = []
    for span in sorted(spans, key=lambda s: s.start):  # stable: start order among equals
        for row, end in enumerate(row_ends):
            if end <= span.start + _EPS:
                span.row, row_ends[row] = row, span.end
                break
        else:
            span.row = len(row_ends)
            row_ends.append(span.end)


def _spans(events: Iterable[Any], run_end: float) -> list[SubtaskSpan]:
    """Pair each subtask's start with its end event; a start without an end is unfinished at
    ``run_end``, an end without a start began ``duration`` s before it."""
    spans: list[SubtaskSpan] = []
    open_: dict[str, SubtaskSpan] = {}
    for ev in events:
        if ev.event == "started":
            span = SubtaskSpan(ev.label, ev.subtask_id, ev.stamp, math.nan, UNFINISHED)
            open_[ev.label] = span
            spans.append(span)
            continue
        span = open_.pop(ev.label, None)
        if span is None:
            span = SubtaskSpan(ev.label, ev.subtask_id, ev.stamp - max(ev.duration, 0.0),
                               math.nan, UNFINISHED)
            spans.append(span)
        span.end, span.outcome, span.message = ev.stamp, ev.event, ev.message
        wall = getattr(ev, "duration", None)
        span.wall_duration = float(wall) if isinstance(wall, int | float) and wall > 0 else None
    for span in spans:
        if math.isnan(span.end):
            span.end = max(run_end, span.start)
    spans.sort(key=lambda s: s.start)
    assign_rows(spans)
    return spans


def _id(value: object) -> int | None:
    """An entity id (a plain int, not a bool), else None."""
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def _names(world: Mapping[str, Any] | None) -> dict[int, str]:
    """Entity id -> name: robots, furniture, the person, objects of the world (entries that are
    not ``{"id": int, "name": str}`` are skipped: a report must not fail on an odd world)."""
    if world is None:
        return {}
    if not isinstance(world, Mapping):
        raise TypeError(f"world: expected the /tms_sim/world dict or None, got "
                        f"{type(world).__name__}")
    names: dict[int, str] = {}
    for key in ("furniture", "objects", "robots"):
        entries = world.get(key)
        for f in entries if isinstance(entries, list | tuple) else ():
            if isinstance(f, Mapping) and _id(f.get("id")) is not None \
                    and isinstance(f.get("name"), str) and f["name"]:
                names[f["id"]] = f["name"]
    person = world.get("person")
    if isinstance(person, Mapping) and _id(person.get("id")) is not None \
            and isinstance(person.get("name"), str) and person["name"]:
        names[person["id"]] = person["name"]
    return names


def _real(value: object, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{what}: expected a number, got {type(value).__name__}")
    try:
        return float(value)
    except OverflowError:
        raise ValueError(f"{what}: an int of {value.bit_length()} bits is outside float64's "
                         "range") from None


def describe_object(state: Any, world: Mapping[str, Any] | None = None) -> str:
    """Where a simulated object is (an ``ObjectState``): ``'chipstar_red held by person_1 at
    (6.05, 1.00, 1.00) m'``, ``'... on small_table (6003) at ...'``, ``'... on the floor ...'``.
    TypeError / ValueError when ``state`` is not an object state (or ``world`` not a dict)."""
    fields = ("id", "name", "x", "y", "z", "furniture_id", "held_by")
    if not all(hasattr(state, f) for f in fields):
        raise TypeError(f"describe_object: state must be an ObjectState ({', '.join(fields)}), "
                        f"got {type(state).__name__}")
    if not isinstance(state.name, str) or not isinstance(state.held_by, str):
        raise TypeError("describe_object: an ObjectState's name and held_by are str")
    furniture = _id(state.furniture_id)
    if furniture is None:
        raise TypeError(f"describe_object: furniture_id must be an int, got "
                        f"{type(state.furniture_id).__name__}")
    x, y, z = (_real(getattr(state, k), f"describe_object: {k}") for k in ("x", "y", "z"))
    names = _names(world)
    if state.held_by:
        where = f"held by {state.held_by}"
    elif furniture:
        name = names.get(furniture)
        where = f"on {name} ({furniture})" if name else f"on {furniture}"
    else:
        where = "on the floor" if z < 0.1 else "not on any furniture"
    return f"{state.name} {where} at ({x:.2f}, {y:.2f}, {z:.2f}) m"


def _states_at(objects: Sequence[tuple[float, Mapping[int, Any]]], t: float
               ) -> Mapping[int, Any] | None:
    """The object states of the first message at or after ``t`` (else the last one)."""
    if isinstance(objects, str | bytes) or not isinstance(objects, Sequence):
        raise TypeError(f"objects: expected a list of (stamp, {{id: ObjectState}}), got "
                        f"{type(objects).__name__}")
    stamps = []
    for item in objects:
        if not (isinstance(item, tuple | list) and len(item) == 2
                and isinstance(item[1], Mapping)):
            raise TypeError("objects: each item must be (stamp, {id: ObjectState})")
        stamps.append(_real(item[0], "objects: a stamp"))
    if not stamps:
        return None
    i = bisect.bisect_left(stamps, t - 1e-6)
    return objects[i][1] if i < len(objects) else objects[-1][1]


def object_end(object_id: int, t: float, objects: Sequence[tuple[float, Mapping[int, Any]]],
               db_writes: Iterable[Any] = (), world: Mapping[str, Any] | None = None) -> str:
    """Where object ``object_id`` was when a run ended at ``t``: the simulator's first object
    states at or after ``t`` (else its last ones), else the last DB write of the object until
    ``t`` + 1 s; '' when neither says (or ``object_id`` is 0). ``objects`` must be sorted by
    stamp, ``db_writes`` (``DbWrite``: stamp, records) too. TypeError / ValueError for
    arguments of another kind."""
    if _id(object_id) is None:
        raise TypeError(f"object_end: object_id must be an int, got {type(object_id).__name__}")
    t = _real(t, "object_end: t")
    seen = _states_at(objects, t)
    if not object_id:
        return ""
    if seen is not None and object_id in seen:
        return describe_object(seen[object_id], world)
    if isinstance(db_writes, str | bytes | Mapping) or not isinstance(db_writes, Iterable):
        raise TypeError(f"object_end: db_writes must be a list of DbWrite, got "
                        f"{type(db_writes).__name__}")
    last = None
    for w in db_writes:
        records = getattr(w, "records", None)
        if not hasattr(w, "stamp") or not isinstance(records, list | tuple):
            raise TypeError("object_end: db_writes must hold DbWrite records (stamp, records)")
        if _real(w.stamp, "object_end: a DB write's stamp") > t + _DB_LAG:
            break
        for rec in records:
            if isinstance(rec, Mapping) and _id(rec.get("id")) == object_id:
                last = rec
    if last is None:
        return ""
    names = _names(world)
    name = last.get("name") if isinstance(last.get("name"), str) and last.get("name") else (
        names.get(object_id) or str(object_id))
    place = _id(last.get("place")) or 0
    code = _id(last.get("state")) or 0
    state = {1: "present", 2: "grasped"}.get(code, f"state {code}")
    where = f"{names[place]} ({place})" if place in names else str(place)
    return f"{name}: {state}, place {where} (DB)"


def _published(final: Any) -> bool:
    """Whether a final status carries the scheduler's durations (0 and 0: a bag from before)."""
    d, w = getattr(final, "duration", math.nan), getattr(final, "wall_duration", math.nan)
    return any(isinstance(v, int | float) and math.isfinite(v) and v > 0 for v in (d, w))


@_checked
def run_summaries(statuses: Iterable[Any], events: Iterable[Any],
                  vicon: Mapping[str, Sequence[tuple[float, ...]]],
                  world: Mapping[str, Any] | None, until: float | None = None, *,
                  requests: Iterable[Any] = (),
                  objects: Sequence[tuple[float, Mapping[int, Any]]] = (),
                  db_writes: Sequence[Any] = ()) -> list[RunSummary]:
    """One :class:`RunSummary` per run id seen in ``statuses`` or ``events`` (both in stamp
    order), ordered by start. A run without a final status is "unfinished" and ends at
    ``until`` (the end of the recording) if given, else at its last message. ``requests``
    (``RequestEvent``) name each run's object; ``objects`` / ``db_writes`` say where it ended."""
    by_run_status: dict[int, list[Any]] = {}
    by_run_events: dict[int, list[Any]] = {}
    for st in statuses:
        by_run_status.setdefault(st.run_id, []).append(st)
    for ev in events:
        by_run_events.setdefault(ev.run_id, []).append(ev)
    object_of = {int(r.run_id): int(r.object_id) for r in requests
                 if getattr(r, "result", 1) == 1 and getattr(r, "run_id", 0)}
    names = robot_names(world)
    out: list[RunSummary] = []
    for run_id in set(by_run_status) | set(by_run_events):
        sts, evs = by_run_status.get(run_id, []), by_run_events.get(run_id, [])
        first = sts[0] if sts else evs[0]
        final = next((s for s in reversed(sts) if s.state in FINAL_STATES), None)
        running = next((s for s in sts if s.state == "running"), None)
        start = (running or first).stamp
        wall: float | None = None
        sim = 0.0 < start < SIM_STAMP_LIMIT
        if final is not None:
            end, outcome, message = final.stamp, final.state, final.message
            duration = end - start
            if _published(final):  # the scheduler's own figures
                duration, wall = float(final.duration), float(final.wall_duration)
                if getattr(final, "sim_time", None) is not None:
                    sim = bool(final.sim_time)
        else:
            last = max([s.stamp for s in sts] + [e.stamp for e in evs])
            end = until if until is not None and until >= last else last
            outcome, message = UNFINISHED, sts[-1].message if sts else ""
            duration = end - start
        if not sim and wall is None and final is not None:
            wall = duration  # ROS time is the wall clock
        robot_id = int(first.robot_id)
        robot = names.get(robot_id, "")
        track = vicon.get(robot) if robot else None
        object_id = object_of.get(run_id, 0)
        out.append(RunSummary(
            run_id=run_id, task_id=int(first.task_id),
            task_name=str(getattr(first, "task_name", "") or ""), robot_id=robot_id,
            robot=robot, outcome=outcome, message=message, start=start, end=end,
            duration=duration,
            path_length=path_length(track, start, end) if track else None,
            subtasks=_spans(evs, end), wall_duration=wall, sim_time=sim, object_id=object_id,
            object_end=object_end(object_id, end, objects, db_writes, world)))
    out.sort(key=lambda r: (r.start, r.run_id))
    return out
