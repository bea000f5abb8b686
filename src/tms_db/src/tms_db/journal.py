"""The task-run journal: every run from request to outcome, in tms_db's database. ROS-free.

Two tables next to the entity tables (same SQLite file or PostgreSQL database):

* ``runs`` -- one row per run, the fields of tms_msg_db/JournalRun;
* ``run_events`` -- append-only, the fields of tms_msg_db/JournalEntry plus ``seq`` (write order)
  and ``digest`` (what makes a retried entry recognisable).

Writing (:meth:`Journal.write`, service tms_db/journal_write) takes a batch of entries (dicts with
JournalEntry field names; missing fields take the message defaults), validates all of them, then
applies them in order in one transaction: a bad entry rejects the batch, and the message names the
entry index, the run and the field.

* kind ``run`` creates the run's row or updates it: a field given as 0 / '' keeps the stored value
  (a new run without a state is ``queued``).
* kind ``event`` appends one line to the run's log; with ``state`` set it also sets the run's
  state. The run must exist (created by an earlier entry, possibly in the same batch).
* State times: the first time a run is stored, ``submitted`` (and ``submitted_stamp``) is set;
  the first time it is ``running``, ``started``; the first time it is ``succeeded``, ``aborted``
  or ``preempted``, ``ended``. The time is the entry's ``time`` (ISO 8601; empty = when stored),
  the stamp its ``stamp`` (ROS time).
* States only move forward: queued -> running -> one end state. An entry naming a state the
  run has passed already (a replayed entry) leaves the run's state and times as they are; an
  entry naming a different end state than the one the run ended with is rejected.
* Retries: writing a batch again (say after a timeout whose batch was in fact stored) changes
  nothing. A ``run`` entry is an upsert anyway; an event identical in every field to an event
  already stored for that run is taken as a retry and not stored again (so a writer that logs the
  same thing twice on purpose should let ``time`` or ``stamp`` differ).

Limits (longer is rejected, never cut): 10000 entries per batch; ``message`` and ``request``
64 KiB (UTF-8); ``task_name``, ``event``, ``label`` 256 bytes; ``time`` 64; 64 ``arg`` values;
no NUL characters. ``request`` is '' or a JSON object (no NaN/Infinity). Ids: ``run_id`` 1..2^32-1,
``task_id`` 0 or 8000..8999, ``robot_id`` 0 or 2000..2999, ``subtask_id`` 0 or 9000..9999;
``stamp`` finite and >= 0; ``arg`` finite.
"""
from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from datetime import datetime
from typing import Any

from tms_db.engine import Engine
from tms_db.errors import DbError
from tms_db.store import INT32_MAX, INT32_MIN, Store, check_text, now_iso

KIND_RUN, KIND_EVENT = "run", "event"
STATES = ("queued", "running", "succeeded", "aborted", "preempted")
FINAL_STATES = ("succeeded", "aborted", "preempted")
UNFINISHED = "unfinished"  # read filter: queued or running
UNFINISHED_STATES = ("queued", "running")

# JournalEntry fields in message order, with their defaults.
ENTRY_FIELDS: dict[str, Any] = {
    "kind": "", "run_id": 0, "time": "", "stamp": 0.0, "task_id": 0, "task_name": "",
    "robot_id": 0, "priority": 0, "state": "", "event": "", "label": "", "subtask_id": 0,
    "arg": [], "message": "", "request": "",
}
# JournalRun fields in message order, with their defaults.
RUN_FIELDS: dict[str, Any] = {
    "run_id": 0, "task_id": 0, "task_name": "", "robot_id": 0, "priority": 0, "state": "",
    "message": "", "request": "", "submitted": "", "started": "", "ended": "",
    "submitted_stamp": 0.0, "started_stamp": 0.0, "ended_stamp": 0.0,
}
# Fields a 'run' entry updates when given (0 / '' = keep).
_RUN_UPDATES = ("task_id", "task_name", "robot_id", "priority", "message", "request")
# states only move forward: queued -> running -> one end state
_RANK = {"queued": 0, "running": 1, "succeeded": 2, "aborted": 2, "preempted": 2}
# the time column a state sets (with its _stamp column); "submitted" goes with any state
_STATE_TIMES = {"running": "started", "succeeded": "ended", "aborted": "ended",
                "preempted": "ended"}

RUN_ID_MAX = 2 ** 32 - 1
MAX_ENTRIES = 10000
MAX_LONG_TEXT = 65536  # message, request
MAX_SHORT_TEXT = 256  # task_name, label
MAX_TIME_TEXT = 64
MAX_ARGS = 64
DEFAULT_READ_LIMIT, MAX_READ_LIMIT = 100, 2 ** 32 - 1  # limit is a uint32 of JournalRead
_TEXT_LIMITS = {"kind": MAX_SHORT_TEXT, "time": MAX_TIME_TEXT, "task_name": MAX_SHORT_TEXT,
                "state": MAX_SHORT_TEXT, "event": MAX_SHORT_TEXT, "label": MAX_SHORT_TEXT,
                "message": MAX_LONG_TEXT,
                "request": MAX_LONG_TEXT}
_ID_RANGES = {"task_id": (8000, 8999), "robot_id": (2000, 2999), "subtask_id": (9000, 9999)}


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def check_entry(raw: Any, index: int) -> dict[str, Any]:
    """A full, checked copy of one journal entry; DbError naming the entry, run and field.

    Only what needs no database is checked here (the writer's client checks the same before it
    sends); whether the run exists and its state may change is checked on writing.
    """
    if not isinstance(raw, Mapping):
        raise DbError(f"entry {index}: not a journal entry (a dict of JournalEntry fields) but "
                      f"{type(raw).__name__}")
    rid = raw.get("run_id")
    where = f"entry {index} (run {rid})" if _is_int(rid) else f"entry {index}"
    unknown = sorted(str(k) for k in set(raw) - set(ENTRY_FIELDS))
    if unknown:
        raise DbError(f"{where}: unknown field(s) {', '.join(unknown)}")
    out = {k: (list(v) if isinstance(v, list) else v) for k, v in ENTRY_FIELDS.items()}
    for name, value in raw.items():
        default = ENTRY_FIELDS[name]
        if isinstance(default, str):
            if not isinstance(value, str):
                raise DbError(f"{where}: field {name!r} must be a string, got {value!r}")
            check_text(value, where, name, _TEXT_LIMITS[name])
        elif isinstance(default, int):
            if not _is_int(value):
                raise DbError(f"{where}: field {name!r} must be an integer, got {value!r}")
            if name != "run_id" and not INT32_MIN <= value <= INT32_MAX:
                raise DbError(f"{where}: field {name!r} = {value} is out of the int32 range")
        elif isinstance(default, float):
            value = _finite(value, where, f"field {name!r}")
            if value < 0:
                raise DbError(f"{where}: field {name!r} = {value!r} is negative (a ROS time)")
        else:  # arg
            if isinstance(value, str | bytes) or not isinstance(value, Sequence):
                raise DbError(f"{where}: field 'arg' must be a list of numbers, got {value!r}")
            if len(value) > MAX_ARGS:
                raise DbError(f"{where}: field 'arg' has {len(value)} values; the limit is "
                              f"{MAX_ARGS}")
            value = [_finite(v, where, f"arg[{k}]") for k, v in enumerate(value)]
        out[name] = value
    if out["kind"] not in (KIND_RUN, KIND_EVENT):
        raise DbError(f"{where}: field 'kind' = {out['kind']!r} is neither {KIND_RUN!r} nor "
                      f"{KIND_EVENT!r}")
    if not 1 <= out["run_id"] <= RUN_ID_MAX:
        raise DbError(f"{where}: field 'run_id' = {out['run_id']} is not a run id "
                      f"(1..{RUN_ID_MAX})")
    if out["state"] and out["state"] not in STATES:
        raise DbError(f"{where}: field 'state' = {out['state']!r} is not a state: use '' "
                      f"(unchanged) or one of {', '.join(STATES)}")
    for name, (lo, hi) in _ID_RANGES.items():
        if out[name] and not lo <= out[name] <= hi:
            raise DbError(f"{where}: field {name!r} = {out[name]} out of range: 0 or {lo}..{hi}")
    if out["time"]:
        try:
            datetime.fromisoformat(out["time"])
        except ValueError:
            raise DbError(f"{where}: field 'time' = {out['time']!r} is not an ISO 8601 time "
                          f"(e.g. 2015-06-01T10:00:00.000000Z; '' = when stored)") from None
    if out["request"]:
        try:
            request = json.loads(out["request"], parse_constant=_reject_constant)
        except ValueError as exc:
            raise DbError(f"{where}: field 'request' is not valid JSON: {exc}") from None
        if not isinstance(request, dict):
            raise DbError(f"{where}: field 'request' must be a JSON object, got "
                          f"{type(request).__name__}")
    return out


def check_entries(entries: Any) -> list[dict[str, Any]]:
    """Checked copies of a batch (see :func:`check_entry`); DbError for a bad batch."""
    if isinstance(entries, str | bytes | Mapping) or not isinstance(entries, Iterable):
        raise DbError(f"journal write: expected a list of entries, got {type(entries).__name__}")
    entries = list(entries)
    if len(entries) > MAX_ENTRIES:
        raise DbError(f"journal write: {len(entries)} entries in one batch; the limit is "
                      f"{MAX_ENTRIES}")
    return [check_entry(e, k) for k, e in enumerate(entries)]


def check_read_args(run_id: Any, state: Any, robot_id: Any, limit: Any, events: Any) -> None:
    """DbError naming the argument of a journal read that is out of its range or type."""
    if not _is_int(run_id) or not 0 <= run_id <= RUN_ID_MAX:
        raise DbError(f"journal read: run_id {run_id!r} must be 0 (any) or 1..{RUN_ID_MAX}")
    if not isinstance(state, str) or state not in ("", UNFINISHED, *STATES):
        raise DbError(f"journal read: state {state!r} is not '' (any), {UNFINISHED!r} or "
                      f"one of {', '.join(STATES)}")
    if not _is_int(robot_id) or not INT32_MIN <= robot_id <= INT32_MAX:
        raise DbError(f"journal read: robot_id {robot_id!r} must be an integer (0 = any)")
    if not _is_int(limit) or not 0 <= limit <= MAX_READ_LIMIT:
        raise DbError(f"journal read: limit {limit!r} must be 0 (= {DEFAULT_READ_LIMIT}) "
                      f"to {MAX_READ_LIMIT}")
    if not isinstance(events, bool):
        raise DbError(f"journal read: events {events!r} must be true or false")


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _finite(value: Any, where: str, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DbError(f"{where}: {what} must be a number, got {value!r}")
    try:
        out = float(value)
    except OverflowError:
        raise DbError(f"{where}: {what} = {value} is not finite") from None
    if not math.isfinite(out):
        raise DbError(f"{where}: {what} = {out!r} is not finite")
    return out


def _digest(entry: dict[str, Any]) -> str:
    text = json.dumps(entry, sort_keys=True, ensure_ascii=False, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


class Journal:
    """The journal on an open :class:`~tms_db.store.Store` (same database, same lock)."""

    def __init__(self, store: Store) -> None:
        """Create the journal's tables if they are missing."""
        self.store = store
        with store.transaction(lock="schema") as db:
            t = db.types
            run_cols = ", ".join(f"{k} {_col_type(t, v)} NOT NULL"
                                 for k, v in RUN_FIELDS.items() if k != "run_id")
            db.execute(f"CREATE TABLE IF NOT EXISTS runs (run_id {t['bigint']} PRIMARY KEY, "
                       f"{run_cols})")
            event_cols = ", ".join(f"{k} {_col_type(t, v)} NOT NULL"
                                   for k, v in ENTRY_FIELDS.items() if k != "run_id")
            db.execute(f"CREATE TABLE IF NOT EXISTS run_events (seq {t['serial']}, "
                       f"run_id {t['bigint']} NOT NULL, {event_cols}, digest TEXT NOT NULL)")
            db.execute("CREATE UNIQUE INDEX IF NOT EXISTS run_events_once "
                       "ON run_events (run_id, digest)")
            db.execute("CREATE INDEX IF NOT EXISTS run_events_by_run ON run_events (run_id, seq)")
            db.execute("CREATE INDEX IF NOT EXISTS runs_by_state ON runs (state, run_id)")
            db.execute("CREATE INDEX IF NOT EXISTS runs_by_robot ON runs (robot_id, run_id)")

    # ----------------------------------------------------------------- writing

    def write(self, entries: list[dict[str, Any]]) -> int:
        """Store a batch of entries atomically (semantics in the module docstring).

        Returns how many entries the batch had (all of them are in the journal now, retried
        events included). Raises DbError naming the entry index, run and field.
        """
        checked = check_entries(entries)
        now = now_iso()  # "when stored" for the entries without a time: one instant per batch
        with self.store.transaction(lock="journal") as db:
            for index, entry in enumerate(checked):
                where = f"entry {index} (run {entry['run_id']})"
                if entry["kind"] == KIND_RUN:
                    self._put_run(db, entry, where, now)
                else:
                    self._put_event(db, entry, where, now)
        return len(checked)

    def _put_run(self, db: Engine, entry: dict[str, Any], where: str, now: str) -> None:
        row = db.execute("SELECT * FROM runs WHERE run_id = ?", (entry["run_id"],)).fetchone()
        run = dict(RUN_FIELDS, run_id=entry["run_id"]) if row is None else _run_record(row)
        for name in _RUN_UPDATES:
            if entry[name]:
                run[name] = entry[name]
        state = entry["state"] or ("queued" if row is None else "")
        if state:
            _set_state(run, state, entry, where, now)
        values = [run[k] for k in RUN_FIELDS]
        if row is None:
            db.execute(_INSERT_RUN, values)
        else:
            db.execute(_UPDATE_RUN, [*values[1:], run["run_id"]])

    def _put_event(self, db: Engine, entry: dict[str, Any], where: str, now: str) -> None:
        row = db.execute("SELECT * FROM runs WHERE run_id = ?", (entry["run_id"],)).fetchone()
        if row is None:
            raise DbError(f"{where}: an event for run {entry['run_id']}, which was never "
                          f"created (write a {KIND_RUN!r} entry for it first)")
        digest = _digest(entry)
        if db.execute("SELECT 1 FROM run_events WHERE run_id = ? AND digest = ?",
                      (entry["run_id"], digest)).fetchone():
            return  # a retried entry: stored already
        if entry["state"]:
            run = _run_record(row)
            _set_state(run, entry["state"], entry, where, now)
            values = [run[k] for k in RUN_FIELDS]
            db.execute(_UPDATE_RUN, [*values[1:], run["run_id"]])
        stored = dict(entry, time=entry["time"] or now, arg=json.dumps(entry["arg"]))
        db.execute(_INSERT_EVENT, [*(stored[k] for k in ENTRY_FIELDS), digest])

    # ----------------------------------------------------------------- reading

    def read(self, run_id: int = 0, state: str = "", robot_id: int = 0, limit: int = 0,
             events: bool = False) -> tuple[list[dict[str, Any]], list[dict[str, Any]], int]:
        """(runs, events, max_run_id) as tms_msg_db/JournalRead defines them.

        Filters combine: ``run_id`` 0 = any, else that run; ``state`` '' = any, 'unfinished' =
        queued or running, or one state; ``robot_id`` 0 = any. At most ``limit`` runs (0 = 100;
        a uint32), newest first, except 'unfinished': oldest first (its order of submission).
        ``events``: also the events of the runs returned, in write order.
        Runs are dicts of JournalRun fields, events dicts of JournalEntry fields.
        """
        check_read_args(run_id, state, robot_id, limit, events)
        where, args = [], []
        if run_id:
            where.append("run_id = ?")
            args.append(run_id)
        if state == UNFINISHED:
            where.append("state IN (?, ?)")
            args.extend(UNFINISHED_STATES)
        elif state:
            where.append("state = ?")
            args.append(state)
        if robot_id:
            where.append("robot_id = ?")
            args.append(robot_id)
        sql = "SELECT * FROM runs"
        if where:
            sql += " WHERE " + " AND ".join(where)
        sql += " ORDER BY run_id " + ("ASC" if state == UNFINISHED else "DESC") + " LIMIT ?"
        args.append(limit or DEFAULT_READ_LIMIT)
        with self.store.lock:
            db = self.store.engine
            runs = [_run_record(r) for r in db.execute(sql, args).fetchall()]
            found: list[dict[str, Any]] = []
            if events and runs:
                ids = [r["run_id"] for r in runs]
                for k in range(0, len(ids), 500):  # bounded statement size
                    chunk = ids[k:k + 500]
                    found.extend(db.execute(
                        "SELECT * FROM run_events WHERE run_id IN "
                        f"({', '.join('?' * len(chunk))}) ORDER BY seq", chunk).fetchall())
                found.sort(key=lambda r: r["seq"])
            top = db.execute("SELECT MAX(run_id) AS top FROM runs").fetchone()["top"]
        return runs, [_event_record(r) for r in found], int(top or 0)

    def stats(self) -> dict[str, int]:
        """{"runs": n, "unfinished": queued or running, "max_run_id": largest run id or 0}."""
        with self.store.lock:
            db = self.store.engine
            row = db.execute("SELECT COUNT(*) AS n, MAX(run_id) AS top FROM runs").fetchone()
            open_row = db.execute("SELECT COUNT(*) AS n FROM runs WHERE state IN (?, ?)",
                                  UNFINISHED_STATES).fetchone()
        return {"runs": int(row["n"]), "unfinished": int(open_row["n"]),
                "max_run_id": int(row["top"] or 0)}


def _col_type(types: dict[str, str], default: Any) -> str:
    if isinstance(default, float):
        return types["real"]
    if isinstance(default, int):
        return types["int"]
    return types["text"]  # strings, and arg as a JSON list


def _set_state(run: dict[str, Any], state: str, entry: dict[str, Any], where: str,
               now: str) -> None:
    """Move ``run`` forward to ``state`` (queued -> running -> an end state), with its times."""
    old = run["state"]
    if old and _RANK[state] < _RANK[old]:
        return  # a state the run has passed: a replayed entry, the run stays where it is
    if old in FINAL_STATES and state != old:
        raise DbError(f"{where}: field 'state' = {state!r}: run {run['run_id']} has ended "
                      f"{old!r} already, it cannot end differently")
    run["state"] = state
    when = entry["time"] or now
    slots = ["submitted"]
    if state in _STATE_TIMES:
        slots.append(_STATE_TIMES[state])
    for slot in slots:
        if not run[slot]:  # the first time only: a retry keeps the original time
            run[slot] = when
            run[f"{slot}_stamp"] = entry["stamp"]


def _run_record(row: Mapping[str, Any]) -> dict[str, Any]:
    return {k: row[k] for k in RUN_FIELDS}


def _event_record(row: Mapping[str, Any]) -> dict[str, Any]:
    rec = {k: row[k] for k in ENTRY_FIELDS}
    rec["arg"] = [float(v) for v in json.loads(rec["arg"])]
    return rec


_INSERT_RUN = (f"INSERT INTO runs ({', '.join(RUN_FIELDS)}) "
               f"VALUES ({', '.join('?' * len(RUN_FIELDS))})")
_UPDATE_RUN = ("UPDATE runs SET " + ", ".join(f"{k} = ?" for k in RUN_FIELDS if k != "run_id")
               + " WHERE run_id = ?")
_INSERT_EVENT = (f"INSERT INTO run_events ({', '.join(ENTRY_FIELDS)}, digest) "
                 f"VALUES ({', '.join('?' * (len(ENTRY_FIELDS) + 1))})")
