"""The ROS-TMS database. ROS-free: records are plain dicts with the Tmsdb field names.

The engine is SQLite (a file, the embedded default) or PostgreSQL (a URL; several hosts share one
database), see :mod:`tms_db.engine`. Three tables:

* ``definitions`` -- the static ID table (one row per id: type, name, aliases in ``note``,
  ``etcdata`` such as a task's subtask string or a furniture's approach poses);
* ``current`` -- the latest state per (id, sensor);
* ``history`` -- every data write, in write order, with its time and sensor.

The reader follows the original's conventions, see :meth:`Store.read`. The task-run journal
(:mod:`tms_db.journal`) keeps its tables in the same database.

Objects are in one place at a time (the rule of which row is authoritative when):

* a current row with ``state`` 0 *locates nothing* (a sensor's "not seen by me": the
  intelligent cabinet writes it for an object on none of its furniture); ``state`` 1 (present
  on/with ``place``) or 2 (grasped, ``place`` = the robot) locates the object;
* the latest write that locates an object wins: storing it marks every other sensor's current
  row of that object that locates it elsewhere (another ``place`` or ``state``) as locating
  nothing (``state`` 0, ``place`` 0, its last pose kept). So no two current rows ever place one
  object in two places; the history keeps what each sensor said;
* the current data of an entity (a plain id read, the merged rows of name/type reads, place
  reads) is its latest row that locates it, else its latest row.

:meth:`Store.reset_state` replaces the current rows of a set of entities at once (a simulator
whose room starts over from its scenario); the ID table, the history and the journal stay.
"""
from __future__ import annotations

import json
import math
import os
import re
import threading
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from tms_db.engine import Engine, open_engine
from tms_db.errors import DbConnectionError, DbError

__all__ = ["DbConnectionError", "DbError", "Store", "approach_poses", "capabilities_of",
           "deadline_of", "check_etcdata", "default_db_path", "default_seed_path"]

# Tmsdb fields in message order, with their kind.
FIELD_KINDS: dict[str, type] = {
    "time": str, "type": str, "id": int, "name": str,
    "x": float, "y": float, "z": float, "rr": float, "rp": float, "ry": float,
    "offset_x": float, "offset_y": float, "offset_z": float,
    "joint": str, "weight": float, "rfid": str, "etcdata": str, "place": int, "extfile": str,
    "sensor": int, "probability": float, "state": int, "task": str, "note": str, "tag": str,
}
FIELDS: tuple[str, ...] = tuple(FIELD_KINDS)
_DEFAULTS: dict[str, Any] = {k: kind() for k, kind in FIELD_KINDS.items()}

# Entity type per thousand of the id (1xxx persons ... 9xxx subtasks).
TYPES: dict[int, str] = {
    1: "person", 2: "robot", 3: "sensor", 4: "structure", 5: "space",
    6: "furniture", 7: "object", 8: "task", 9: "subtask",
}
ID_MIN, ID_MAX = 1000, 9999
DEFINITION_OFFSET = 100000  # id + 100000 addresses the ID table

# Fields of the state (what changes); a seed row giving one of them also seeds the current state.
STATE_FIELDS = ("x", "y", "z", "rr", "rp", "ry", "place", "state")
# Strings a current row borrows from the definition when it has none of its own.
_INHERITED = ("type", "name", "etcdata", "note", "tag", "rfid", "extfile")

_SQL_KIND = {str: "text", int: "int", float: "real"}
_SCHEMA_VERSION = "1"

# Field limits (the message types are int32 and string): bigger values are rejected, not cut.
INT32_MIN, INT32_MAX = -(2 ** 31), 2 ** 31 - 1
MAX_TEXT_BYTES = 65536  # one string field, UTF-8 encoded
# Tighter limits of the short string fields (UTF-8 bytes): a name, an RFID tag, a type or an ISO
# time longer than this is a bug of the writer, not data.
TEXT_LIMITS: dict[str, int] = {"time": 64, "type": 64, "name": 256, "rfid": 256}
MAX_BATCH = 10000  # records of one write (a bigger batch would hold the database for long)
HISTORY_LIMIT_MAX = 1_000_000

# etcdata is a ';'-separated list of key;value pairs. These keys hold values of their own; any
# other key of a furniture (or robot) row is a robot name with its approach pose x,y,yaw.
CAPABILITIES_KEY, DEADLINE_KEY = "capabilities", "deadline"
RESERVED_ETCDATA_KEYS = (CAPABILITIES_KEY, DEADLINE_KEY, "size")
SUBTASK_MIN, SUBTASK_MAX = 9001, 9999
OBJECT_MIN, OBJECT_MAX = 7000, 7999

# The current row that speaks for an entity: one that locates it (state != 0) before one that
# does not, then the latest (see the module doc). As an ORDER BY, and as a rank for comparisons.
_LOCATES = "(CASE WHEN {t}state = 0 THEN 0 ELSE 1 END)"
_PREFERRED_ORDER = f"{_LOCATES.format(t='')} DESC, seq DESC"


def default_db_path() -> str:
    """``$ROS_HOME/tms_db.sqlite`` (ROS_HOME defaults to ``~/.ros``)."""
    home = os.environ.get("ROS_HOME") or os.path.join(os.path.expanduser("~"), ".ros")
    return os.path.join(home, "tms_db.sqlite")


def default_seed_path() -> str:
    """The package's ``config/seed.yaml``."""
    # modules live in src/tms_db/src/tms_db/, so the package root is two levels up
    here = Path(__file__).resolve().parents[2] / "config" / "seed.yaml"
    if here.is_file():
        return str(here)
    try:  # installed layout: ask rospkg where the package is
        import rospkg

        return os.path.join(rospkg.RosPack().get_path("tms_db"), "config", "seed.yaml")
    except Exception:  # rospkg missing or package not found: report the source path
        return str(here)


def type_of_id(entity_id: int) -> str:
    """The entity type an id in 1000..9999 belongs to."""
    if not ID_MIN <= entity_id <= ID_MAX:
        raise DbError(f"id {entity_id} out of range {ID_MIN}..{ID_MAX}")
    return TYPES[entity_id // 1000]


def now_iso() -> str:
    """The current time, ISO 8601 UTC with microseconds."""
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def blank_record(**fields: Any) -> dict[str, Any]:
    """A record with every Tmsdb field at its default, updated with ``fields``."""
    rec = dict(_DEFAULTS)
    rec.update(fields)
    return rec


def aliases(note: str) -> list[str]:
    """The spoken names in a definition's ``note`` (a ``;``-separated list)."""
    return [a.strip() for a in _text_arg(note or "", "note").split(";") if a.strip()]


def normalise_name(name: str) -> str:
    """Case-insensitive form of a name: casefolded, ``_`` as space, spaces collapsed."""
    return " ".join(_text_arg(name, "name").replace("_", " ").casefold().split())


def _text_arg(value: Any, what: str) -> str:
    """``value`` if it is a string, else DbError naming ``what`` (not an AttributeError)."""
    if not isinstance(value, str):
        raise DbError(f"{what} must be a string, got {type(value).__name__}")
    return value


def approach_poses(etcdata: str) -> dict[str, tuple[float, float, float]]:
    """Parse furniture ``etcdata`` ``name;x,y,yaw;name;x,y,yaw`` (m, rad) into {name: pose}.

    Pairs under a reserved key (``capabilities``, ``deadline``, ``size``) are not poses and are
    skipped, so a robot row may hold its capabilities and approach poses side by side.
    """
    parts = [p.strip() for p in _text_arg(etcdata or "", "approach poses").split(";")]
    while parts and not parts[-1]:
        parts.pop()  # tolerate a trailing ';' and an empty string
    if len(parts) % 2:
        raise DbError(f"approach poses {_clip(etcdata)}: expected name;x,y,yaw pairs, "
                      f"got {len(parts)} ';'-separated items")
    poses: dict[str, tuple[float, float, float]] = {}
    for k in range(0, len(parts), 2):
        name, text = parts[k], parts[k + 1]
        if not name:
            raise DbError(f"approach poses {_clip(etcdata)}: empty robot name at item {k}")
        if name in RESERVED_ETCDATA_KEYS:
            continue
        values = text.split(",")
        try:
            pose = tuple(float(v) for v in values)
        except ValueError:
            raise DbError(f"approach poses {_clip(etcdata)}: pose of {name!r} is not numbers: "
                          f"{text!r}") from None
        if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
            raise DbError(f"approach poses {_clip(etcdata)}: pose of {name!r} must be 3 finite "
                          f"numbers x,y,yaw, got {text!r}")
        poses[name] = pose  # type: ignore[assignment]
    return poses


def _clip(text: str, limit: int = 80) -> str:
    """``repr(text)``, cut to about ``limit`` characters for a message."""
    return repr(text) if len(text) <= limit else repr(text[:limit]) + f"... ({len(text)} chars)"


def _etcdata_value(etcdata: Any, key: str) -> str | None:
    """The value under ``key`` in ``key;value;key;value`` etcdata, or None if it has none."""
    if not isinstance(etcdata, str):
        raise DbError(f"etcdata must be a string, got {etcdata!r}")
    parts = [p.strip() for p in etcdata.split(";")]
    if len(parts) % 2 and not parts[-1]:
        parts.pop()  # a trailing ';' (and the empty string); "key;" is a key with an empty value
    if not parts:
        return None
    if len(parts) % 2:
        raise DbError(f"etcdata {_clip(etcdata)}: expected key;value pairs, got {len(parts)} "
                      f"';'-separated items")
    found = None
    for k in range(0, len(parts), 2):
        if parts[k] == key:
            if found is not None:
                raise DbError(f"etcdata {_clip(etcdata)}: key {key!r} is given twice")
            found = parts[k + 1]
    return found


def capabilities_of(etcdata: str) -> frozenset[int] | None:
    """The subtask ids a robot can do, from ``capabilities;9001,9002,...`` in its etcdata.

    None when the etcdata declares no capabilities; ``capabilities;`` (nothing) is the empty
    set. Raises DbError on malformed text or an id outside 9001..9999.
    """
    value = _etcdata_value(etcdata, CAPABILITIES_KEY)
    if value is None:
        return None
    if not value:
        return frozenset()
    ids = set()
    for k, token in enumerate(value.split(",")):
        token = token.strip()
        if not token.isdigit() or not token.isascii():
            raise DbError(f"etcdata {_clip(etcdata)}: capability {k} = {_clip(token)} is not a "
                          f"subtask id")
        sid = int(token)
        if not SUBTASK_MIN <= sid <= SUBTASK_MAX:
            raise DbError(f"etcdata {_clip(etcdata)}: capability {k} = {sid} is not a subtask id "
                          f"({SUBTASK_MIN}..{SUBTASK_MAX})")
        ids.add(sid)
    return frozenset(ids)


def deadline_of(etcdata: str) -> float | None:
    """A subtask's deadline in seconds (ROS time), from ``deadline;<seconds>`` in its etcdata.

    None when the etcdata declares none. Raises DbError on malformed text or a value that is
    not a finite number > 0.
    """
    value = _etcdata_value(etcdata, DEADLINE_KEY)
    if value is None:
        return None
    try:
        seconds = float(value)
    except ValueError:
        seconds = math.nan
    if not (math.isfinite(seconds) and seconds > 0):
        raise DbError(f"etcdata {_clip(etcdata)}: deadline {_clip(value)} must be a finite "
                      f"number of seconds > 0")
    return seconds


def format_capabilities(ids: Any) -> str:
    """``capabilities;9001,9002`` for subtask ids (sorted); checked like :func:`capabilities_of`."""
    text = f"{CAPABILITIES_KEY};" + ",".join(str(i) for i in sorted(set(ids)))
    capabilities_of(text)
    return text


def format_deadline(seconds: float) -> str:
    """``deadline;180`` (integral seconds without a fraction); checked like :func:`deadline_of`."""
    try:
        value = float(seconds)
    except OverflowError:  # an int beyond float64: infinite, which deadline_of rejects
        value = math.inf
    text = f"{DEADLINE_KEY};" + (str(int(value)) if value.is_integer() and abs(value) < 1e15
                                 else repr(value))
    deadline_of(text)
    return text


def check_etcdata(type: str, etcdata: str, where: str) -> None:
    """Reject (DbError) what robot planning and the scheduler would fail on later: a robot's
    malformed capabilities, a furniture's or robot's malformed approach poses, a subtask's
    malformed deadline."""
    try:
        if type == "robot":
            capabilities_of(etcdata)
            approach_poses(etcdata)
        elif type == "furniture":
            approach_poses(etcdata)
        elif type == "subtask":
            deadline_of(etcdata)
    except DbError as exc:
        raise DbError(f"{where}: field 'etcdata': {exc}") from None


def format_approach_poses(poses: dict[str, Any]) -> str:
    """The inverse of :func:`approach_poses` (values rounded to 1e-5 m / rad); DbError for
    poses that are not a dict of name -> numbers."""
    if not isinstance(poses, dict):
        raise DbError(f"approach poses must be a dict of name -> (x, y, yaw), got "
                      f"{type(poses).__name__}")
    items = []
    for name, pose in poses.items():
        items.append(str(name))
        try:
            items.append(",".join(repr(round(float(v), 5)) for v in pose))
        except OverflowError:
            raise DbError(f"approach pose of {name!r}: a number beyond float64") from None
    return ";".join(items)


def check_text(value: str, where: str, name: str, limit: int = MAX_TEXT_BYTES) -> None:
    """Reject a string no engine can store as given: a NUL, a lone surrogate, over ``limit``."""
    _text_arg(value, f"{where}: field {name!r}")
    try:
        size = len(value.encode("utf-8"))
    except UnicodeEncodeError as exc:
        raise DbError(f"{where}: field {name!r} is not valid Unicode text (character "
                      f"{exc.start} is a lone surrogate)") from None
    if size > limit:
        raise DbError(f"{where}: field {name!r} is {size} bytes long; the limit is {limit}")
    if "\x00" in value:
        raise DbError(f"{where}: field {name!r} contains a NUL character at position "
                      f"{value.index(chr(0))}")


def check_record(rec: Any, where: str) -> dict[str, Any]:
    """A full, type-checked copy of ``rec``; raises DbError naming ``where``, field and value."""
    if not isinstance(rec, dict):
        raise DbError(f"{where}: not a record (a dict of Tmsdb fields) but {type(rec).__name__}")
    unknown = sorted(str(k) for k in set(rec) - set(FIELDS))
    if unknown:
        raise DbError(f"{where}: unknown field(s) {', '.join(unknown)}")
    out = dict(_DEFAULTS)
    for name, value in rec.items():
        kind = FIELD_KINDS[name]
        if kind is str:
            if not isinstance(value, str):
                raise DbError(f"{where}: field {name!r} must be a string, got {value!r}")
            check_text(value, where, name, TEXT_LIMITS.get(name, MAX_TEXT_BYTES))
        elif kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise DbError(f"{where}: field {name!r} must be an integer, got {value!r}")
            if not INT32_MIN <= value <= INT32_MAX:
                raise DbError(f"{where}: field {name!r} = {value} is out of the int32 range")
        else:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise DbError(f"{where}: field {name!r} must be a number, got {value!r}")
            try:
                value = float(value)
            except OverflowError:  # an int too big for a float
                raise DbError(f"{where}: field {name!r} = {value} is not finite") from None
            if not math.isfinite(value):
                raise DbError(f"{where}: field {name!r} = {value!r} is not finite")
        out[name] = value
    return out


class Store:
    """The database: one connection (SQLite file in WAL mode, or PostgreSQL) guarded by a lock."""

    def __init__(self, path: str, seed_path: str | None = "", check_same_thread: bool = False):
        """Open (creating dirs and schema) ``path`` and synchronise it from ``seed_path``.

        ``path`` is a file path or ``:memory:`` (SQLite), ``sqlite:///abs/path`` or
        ``postgresql://user@host:port/dbname`` (see :mod:`tms_db.engine`).
        ``seed_path`` "" (the default) means the package's seed file, None means no seeding.
        After the sync ``seed_stats`` holds {"definitions": n, "current": m}.
        """
        self._lock = threading.RLock()
        self._engine: Engine | None = open_engine(path, check_same_thread=check_same_thread)
        #: the engine's name, "sqlite" or "postgresql"
        self.engine_name = self._engine.name
        #: the file path, or the URL without its password
        self.path = self._engine.location
        self.seed_path = default_seed_path() if seed_path == "" else seed_path
        self.seed_stats = {"definitions": 0, "current": 0}
        try:
            self._create_schema()
            if self.seed_path is not None:
                self.seed_stats = self.sync_seed(self.seed_path)
        except BaseException:
            self.close()
            raise

    # ----------------------------------------------------------------- setup

    def _create_schema(self) -> None:
        types = self._db().types
        cols = {k: f"{k} {types[_SQL_KIND[kind]]} NOT NULL" for k, kind in FIELD_KINDS.items()}
        rest = ", ".join(v for k, v in cols.items() if k not in ("id", "sensor"))
        num = types["int"]
        with self.transaction(lock="schema") as db:
            db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT)")
            db.execute("INSERT INTO meta (key, value) VALUES ('schema', ?) "
                       "ON CONFLICT (key) DO NOTHING", (_SCHEMA_VERSION,))
            db.execute(f"CREATE TABLE IF NOT EXISTS definitions (id {num} PRIMARY KEY, "
                       f"sensor {num} NOT NULL, {rest})")
            db.execute(f"CREATE TABLE IF NOT EXISTS current (id {num} NOT NULL, "
                       f"sensor {num} NOT NULL, seq {types['bigint']} NOT NULL, {rest}, "
                       f"PRIMARY KEY (id, sensor))")
            db.execute(f"CREATE TABLE IF NOT EXISTS history (seq {types['serial']}, "
                       f"id {num} NOT NULL, sensor {num} NOT NULL, {rest})")
            db.execute("CREATE INDEX IF NOT EXISTS history_by_id ON history (id, sensor, seq)")
            db.execute("CREATE INDEX IF NOT EXISTS current_by_seq ON current (id, seq)")

    def sync_seed(self, seed_path: str) -> dict[str, int]:
        """Upsert every seed row into the ID table; seed the current state of ids without one."""
        from tms_db.seed import load_seed

        rows = load_seed(seed_path)
        # one seeding at a time, also when several hosts start on one PostgreSQL database
        with self.transaction(lock="schema") as db:
            db.executemany(_UPSERT_DEFINITION,
                           [[r["definition"][k] for k in FIELDS] for r in rows])
            have = {r["id"] for r in db.execute("SELECT DISTINCT id FROM current").fetchall()}
            seeded = 0
            for rec in rows:
                state = rec["state"]
                if state is None or state["id"] in have:
                    continue  # a restart keeps the latest state
                where = f"seed {seed_path}: id {state['id']}"
                self._check_sensor(state, where)
                self._put_data(state)
                seeded += 1
        return {"definitions": len(rows), "current": seeded}

    def close(self) -> None:
        """Close the connection; later calls raise DbError."""
        with self._lock:
            if self._engine is not None:
                self._engine.close()
                self._engine = None

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _db(self) -> Engine:
        if self._engine is None:
            raise DbError(f"the database {self.path} is closed")
        return self._engine

    # ----------------------------------------------------------------- for tms_db's own modules

    @property
    def lock(self) -> threading.RLock:
        """The lock every use of the connection holds (re-entrant)."""
        return self._lock

    @property
    def engine(self) -> Engine:
        """The open engine (DbError if closed); hold :attr:`lock` while using it."""
        return self._db()

    @contextmanager
    def transaction(self, lock: str | None = None) -> Iterator[Engine]:
        """Hold the lock, begin a write transaction, commit on success, roll back on any error.

        ``lock`` names a lock that also serialises writers on other hosts (PostgreSQL; SQLite's
        write transaction is exclusive anyway).
        """
        with self._lock:
            db = self._db()
            db.begin()
            try:
                if lock:
                    db.lock(lock)
                yield db
                db.commit()
            except BaseException:
                db.rollback()
                raise

    # ----------------------------------------------------------------- reading

    def read(self, query: dict[str, Any]) -> list[dict[str, Any]]:
        """Answer a Tmsdb-like query with the original's conventions.

        id > 100000: the ID-table row of id - 100000; id (+ sensor): current data (every sensor,
        latest first, if sensor is 0); else name (name or alias, case-insensitive); else type;
        else place (entities whose current place is ``place``).
        """
        q = check_record(query, "query")
        qid, sensor = q["id"], q["sensor"]
        if qid > DEFINITION_OFFSET:
            row = self.definition(qid - DEFINITION_OFFSET, what=f"query id {qid}")
            return [row] if row else []
        if qid:
            return self.current(qid, sensor)
        if q["name"].strip():
            return self.by_name(q["name"])
        if q["type"].strip():
            return self.by_type(q["type"].strip())
        if q["place"]:
            return self.by_place(q["place"])
        raise DbError("empty query: set id (current data; id + 100000 for the ID table), "
                      "name, type or place")

    def definition(self, id: int, what: str | None = None) -> dict[str, Any] | None:
        """The ID-table row of ``id`` (1000..9999), or None."""
        self._check_id(id, what)
        with self._lock:
            row = self._db().execute("SELECT * FROM definitions WHERE id = ?", (id,)).fetchone()
        return _to_record(row) if row else None

    def current(self, id: int, sensor: int = 0) -> list[dict[str, Any]]:
        """The current data of ``id``: from ``sensor``, or one row per sensor if 0, the rows
        that locate the entity (state != 0) first, each group latest first."""
        self._check_id(id)
        self._check_query_sensor(sensor)
        sql, args = "SELECT * FROM current WHERE id = ?", [id]
        if sensor:
            sql += " AND sensor = ?"
            args.append(sensor)
        with self._lock:
            db = self._db()
            rows = db.execute(sql + f" ORDER BY {_PREFERRED_ORDER}", args).fetchall()
            defn = db.execute("SELECT * FROM definitions WHERE id = ?", (id,)).fetchone()
        return [_inherit(_to_record(r), defn) for r in rows]

    def current_all(self) -> dict[tuple[int, int], dict[str, Any]]:
        """Every current row, keyed by (id, sensor): the state a run leaves behind."""
        with self._lock:
            rows = self._db().execute("SELECT * FROM current ORDER BY id, sensor").fetchall()
        return {(r["id"], r["sensor"]): _to_record(r) for r in rows}

    def by_name(self, name: str) -> list[dict[str, Any]]:
        """ID-table rows whose name or an alias matches ``name`` (case-insensitive), merged
        with the latest current state where there is one."""
        if not isinstance(name, str) or not name.strip():
            raise DbError(f"name query {name!r}: name must be a non-empty string")
        key = normalise_name(name)
        with self._lock:
            rows = self._db().execute("SELECT * FROM definitions ORDER BY id").fetchall()
            hits = [r for r in rows
                    if key in {normalise_name(n) for n in [r["name"], *aliases(r["note"])]}]
            return [self._merged(r) for r in hits]

    def by_type(self, type: str) -> list[dict[str, Any]]:
        """ID-table rows of entity type ``type``, merged with their latest current state."""
        if type not in TYPES.values():
            raise DbError(f"unknown type {type!r}; types are {', '.join(TYPES.values())}")
        with self._lock:
            rows = self._db().execute(
                "SELECT * FROM definitions WHERE type = ? ORDER BY id", (type,)).fetchall()
            return [self._merged(r) for r in rows]

    def by_place(self, place: int) -> list[dict[str, Any]]:
        """The current data of every entity whose current data (the row :meth:`current`
        gives first) has ``place``."""
        if isinstance(place, bool) or not isinstance(place, int) or not -2**63 <= place < 2**63:
            raise DbError(f"place query {place!r}: place must be an integer id")
        c, d = _LOCATES.format(t="c."), _LOCATES.format(t="d.")
        with self._lock:
            db = self._db()
            rows = db.execute(
                "SELECT c.* FROM current c WHERE c.place = ? AND NOT EXISTS (SELECT 1 FROM "
                f"current d WHERE d.id = c.id AND ({d} > {c} OR ({d} = {c} AND d.seq > c.seq)))"
                " ORDER BY c.id", (place,)).fetchall()
            return [_inherit(_to_record(r), self._definition_row(r["id"])) for r in rows]

    def history(self, id: int, sensor: int = 0, limit: int = 100) -> list[dict[str, Any]]:
        """Past data writes of ``id`` (from ``sensor``, or every sensor if 0), latest first."""
        self._check_id(id)
        self._check_query_sensor(sensor)
        if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
            raise DbError(f"history limit {limit!r} must be a positive integer")
        if limit > HISTORY_LIMIT_MAX:
            raise DbError(f"history limit {limit} is above the maximum {HISTORY_LIMIT_MAX}")
        sql, args = "SELECT * FROM history WHERE id = ?", [id]
        if sensor:
            sql += " AND sensor = ?"
            args.append(sensor)
        with self._lock:
            rows = self._db().execute(sql + " ORDER BY seq DESC LIMIT ?", [*args, limit]).fetchall()
        return [_to_record(r) for r in rows]

    # ----------------------------------------------------------------- writing

    def write(self, records: list[dict[str, Any]]) -> int:
        """Validate and store ``records`` atomically (all or nothing); returns how many.

        A record with id + 100000 upserts the ID-table definition of id; any other record is data
        for (id, sensor): it replaces the current state and is appended to the history.
        """
        if not isinstance(records, list | tuple):
            raise DbError(f"write: expected a list of records, got {type(records).__name__}")
        if len(records) > MAX_BATCH:
            raise DbError(f"write: a batch of {len(records)} records; at most {MAX_BATCH} a "
                          f"batch (send them in several)")
        with self.transaction():
            for index, raw in enumerate(records):
                rid = raw.get("id") if isinstance(raw, dict) else None
                where = f"record {index} (id {rid})" if rid is not None else f"record {index}"
                rec = check_record(raw, where)
                if rec["id"] > DEFINITION_OFFSET:
                    rec["id"] -= DEFINITION_OFFSET
                    self._fill_type(rec, where)
                    if not rec["name"].strip():
                        raise DbError(f"{where}: a definition needs a name")
                    check_etcdata(rec["type"], rec["etcdata"], where)
                    self._put_definition(rec)
                else:
                    self._fill_type(rec, where)
                    self._check_sensor(rec, where)
                    defn = self._definition_row(rec["id"])
                    if not rec["name"] and defn is not None:
                        rec["name"] = defn["name"]
                    self._put_data(rec)
        return len(records)

    def reset_state(self, ids: Any, records: Any, source: str = "",
                    reason: str = "") -> dict[str, Any]:
        """Replace the current state of entities at once (a room that starts over).

        In one transaction: every current row (of every sensor) of each id in ``ids`` and of
        each record's id is deleted, then ``records`` (data, checked like :meth:`write`) are
        stored, appended to the history too. The ID table, the history and the journal are
        kept. One bad id or record raises DbError and nothing changes. Returns ``{"removed":
        rows deleted, "stored": records stored, "epoch": resets of this database so far}``;
        ``source`` and ``reason`` are kept with the epoch (:meth:`last_reset`).
        """
        if not isinstance(ids, list | tuple):
            raise DbError(f"reset: ids must be a list of entity ids, got {type(ids).__name__}")
        if not isinstance(records, list | tuple):
            raise DbError(f"reset: expected a list of records, got {type(records).__name__}")
        for name, value in (("source", source), ("reason", reason)):
            if not isinstance(value, str):
                raise DbError(f"reset: {name} must be a string, got {value!r}")
            check_text(value, "reset", name, 256)
        if len(ids) > MAX_BATCH or len(records) > MAX_BATCH:
            raise DbError(f"reset: {len(ids)} ids and {len(records)} records; at most "
                          f"{MAX_BATCH} of each")
        wanted: set[int] = set()
        for index, eid in enumerate(ids):
            if isinstance(eid, bool) or not isinstance(eid, int) or not ID_MIN <= eid <= ID_MAX:
                raise DbError(f"reset: ids[{index}] = {eid!r} is not an entity id "
                              f"({ID_MIN}..{ID_MAX})")
            wanted.add(eid)
        with self.transaction() as db:
            checked = []
            for index, raw in enumerate(records):
                rid = raw.get("id") if isinstance(raw, dict) else None
                where = f"reset record {index} (id {rid})" if rid is not None \
                    else f"reset record {index}"
                rec = check_record(raw, where)
                if rec["id"] > DEFINITION_OFFSET:
                    raise DbError(f"{where}: a reset stores data; a definition (id + "
                                  f"{DEFINITION_OFFSET}) is written with write()")
                self._fill_type(rec, where)
                self._check_sensor(rec, where)
                defn = self._definition_row(rec["id"])
                if not rec["name"] and defn is not None:
                    rec["name"] = defn["name"]
                checked.append(rec)
                wanted.add(rec["id"])
            removed = 0
            for eid in sorted(wanted):
                row = db.execute("SELECT COUNT(*) AS n FROM current WHERE id = ?",
                                 (eid,)).fetchone()
                removed += int(row["n"])
            db.executemany("DELETE FROM current WHERE id = ?", [(eid,) for eid in sorted(wanted)])
            for rec in checked:
                self._put_data(rec)
            row = db.execute("SELECT value FROM meta WHERE key = 'state_resets'").fetchone()
            epoch = (int(row["value"]) if row is not None else 0) + 1
            info = {"epoch": epoch, "time": now_iso(), "source": source, "reason": reason,
                    "entities": len(wanted), "removed": removed, "stored": len(checked)}
            for key, value in (("state_resets", str(epoch)), ("last_reset", json.dumps(info))):
                db.execute("INSERT INTO meta (key, value) VALUES (?, ?) ON CONFLICT (key) "
                           "DO UPDATE SET value = excluded.value", (key, value))
        return {"removed": removed, "stored": len(checked), "epoch": epoch}

    def last_reset(self) -> dict[str, Any] | None:
        """What the latest :meth:`reset_state` did (epoch, time, source, reason, entities,
        removed, stored), or None if this database was never reset."""
        with self._lock:
            row = self._db().execute("SELECT value FROM meta WHERE key = 'last_reset'").fetchone()
        return json.loads(row["value"]) if row is not None else None

    # ----------------------------------------------------------------- internals

    @staticmethod
    def _check_id(entity_id: Any, what: str | None = None) -> None:
        label = what or f"id {entity_id!r}"
        if isinstance(entity_id, bool) or not isinstance(entity_id, int):
            raise DbError(f"{label} must be an integer")
        if not ID_MIN <= entity_id <= ID_MAX:
            lo, hi = ID_MIN + DEFINITION_OFFSET, ID_MAX + DEFINITION_OFFSET
            raise DbError(f"{label} out of range: use {ID_MIN}..{ID_MAX} for current data, "
                          f"{lo}..{hi} for the ID table")

    @staticmethod
    def _check_query_sensor(sensor: Any) -> None:
        if isinstance(sensor, bool) or not isinstance(sensor, int):
            raise DbError(f"sensor {sensor!r} must be an integer")
        if sensor and not 3000 <= sensor <= 3999:
            raise DbError(f"sensor {sensor} is not a sensor id (0 or 3000..3999)")

    def _fill_type(self, rec: dict[str, Any], where: str) -> None:
        try:
            expected = type_of_id(rec["id"])
        except DbError:
            raise DbError(f"{where}: field 'id' = {rec['id']} out of range: use {ID_MIN}..{ID_MAX}"
                          f" for data, {ID_MIN + DEFINITION_OFFSET}..{ID_MAX + DEFINITION_OFFSET}"
                          f" for a definition") from None
        if not rec["type"]:
            rec["type"] = expected
        elif rec["type"] != expected:
            raise DbError(f"{where}: field 'type' = {rec['type']!r} does not fit id {rec['id']} "
                          f"(ids {rec['id'] // 1000}xxx are {expected!r})")

    def _check_sensor(self, rec: dict[str, Any], where: str) -> None:
        sensor = rec["sensor"]
        if sensor == 0:
            return
        row = None
        if 3000 <= sensor <= 3999:
            row = self._db().execute(
                "SELECT 1 FROM definitions WHERE id = ? AND type = 'sensor'", (sensor,)).fetchone()
        if row is None:
            raise DbError(f"{where}: field 'sensor' = {sensor} is not a defined sensor "
                          f"(0 or the id of a sensor in the ID table)")

    def _definition_row(self, entity_id: int) -> Mapping[str, Any] | None:
        return self._db().execute(
            "SELECT * FROM definitions WHERE id = ?", (entity_id,)).fetchone()

    def _put_definition(self, rec: dict[str, Any]) -> None:
        self._db().execute(_UPSERT_DEFINITION, [rec[k] for k in FIELDS])

    def _put_data(self, rec: dict[str, Any]) -> None:
        if not rec["time"]:
            rec["time"] = now_iso()
        db = self._db()
        seq = db.insert_id(_INSERT_HISTORY, [rec[k] for k in FIELDS], "seq")
        db.execute(_UPSERT_CURRENT, [seq, *(rec[k] for k in FIELDS)])
        if OBJECT_MIN <= rec["id"] <= OBJECT_MAX and rec["state"] != 0:
            # an object is in one place: the other sensors' rows placing it elsewhere are
            # outdated by this write (module doc)
            db.execute(_SUPERSEDE, (rec["id"], rec["sensor"], rec["place"], rec["state"]))

    def _merged(self, defn: Mapping[str, Any]) -> dict[str, Any]:
        """A definition with the state fields of its current data (:meth:`current`'s first
        row), if any."""
        rec = _to_record(defn)
        row = self._db().execute(
            f"SELECT * FROM current WHERE id = ? ORDER BY {_PREFERRED_ORDER} LIMIT 1",
            (defn["id"],)).fetchone()
        if row is not None:
            for k in (*STATE_FIELDS, "time", "sensor", "probability", "joint"):
                rec[k] = row[k]
        return rec


def _upsert(table: str, cols: tuple[str, ...], key: tuple[str, ...]) -> str:
    """``INSERT ... ON CONFLICT (key) DO UPDATE`` replacing every other column (both engines)."""
    updates = ", ".join(f"{c} = excluded.{c}" for c in cols if c not in key)
    return (f"INSERT INTO {table} ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))}) "
            f"ON CONFLICT ({', '.join(key)}) DO UPDATE SET {updates}")


_SUPERSEDE = ("UPDATE current SET state = 0, place = 0 WHERE id = ? AND sensor <> ? AND "
              "state <> 0 AND (place <> ? OR state <> ?)")
_UPSERT_DEFINITION = _upsert("definitions", FIELDS, ("id",))
_UPSERT_CURRENT = _upsert("current", ("seq", *FIELDS), ("id", "sensor"))
_INSERT_HISTORY = (f"INSERT INTO history ({', '.join(FIELDS)}) "
                   f"VALUES ({', '.join('?' * len(FIELDS))})")


def _to_record(row: Mapping[str, Any]) -> dict[str, Any]:
    return {k: row[k] for k in FIELDS}


def _inherit(rec: dict[str, Any], defn: Mapping[str, Any] | None) -> dict[str, Any]:
    """Fill a current row's empty descriptive strings from its definition."""
    if defn is not None:
        for k in _INHERITED:
            if not rec[k]:
                rec[k] = defn[k]
    return rec


# [sign] [factor [*]] pi [/ divisor]
_PI_RE = re.compile(
    r"^\s*([+-]?)\s*(\d+(?:\.\d*)?|\.\d+)?\s*\*?\s*pi\s*(?:/\s*(\d+(?:\.\d*)?))?\s*$")


def parse_angle(value: Any) -> float:
    """A number, or a string such as ``pi``, ``-pi/2``, ``3*pi/4``, ``0.5pi`` (radians)."""
    if isinstance(value, bool):
        raise ValueError(f"{value!r} is not a number")
    if isinstance(value, int | float):
        try:
            return float(value)
        except OverflowError:
            raise ValueError("an integer beyond float64's range is not an angle") from None
    if isinstance(value, str):
        m = _PI_RE.match(value)
        if m:
            sign = -1.0 if m.group(1) == "-" else 1.0
            factor = float(m.group(2)) if m.group(2) else 1.0
            divisor = float(m.group(3)) if m.group(3) else 1.0
            if divisor == 0:
                raise ValueError(f"{value!r} divides by zero")
            return sign * factor * math.pi / divisor
        try:
            return float(value)
        except ValueError:
            pass
    raise ValueError(f"{value!r} is not a number or an expression like pi/2")
