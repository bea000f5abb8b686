"""Database engines behind :class:`tms_db.store.Store`: SQLite (embedded) and PostgreSQL (shared).

ROS-free. The rest of tms_db writes one SQL dialect: ``?`` placeholders, ``INSERT ... ON CONFLICT
(key) DO UPDATE SET c = excluded.c`` upserts (SQLite >= 3.24 and PostgreSQL >= 9.5 both take it),
and the column types of :attr:`Engine.types`. An engine only translates what differs: the
placeholder, the types, how a write transaction begins, how an inserted key comes back, and the
lock that serialises writers across hosts. Values never enter SQL text: every statement is
parameterised.

Locations: a file path or ``:memory:`` (SQLite), ``sqlite:///abs/path``, or
``postgresql://user[:password]@host:port/dbname`` (``postgres://`` too; libpq query parameters
such as ``?sslmode=require`` pass through).
"""
from __future__ import annotations

import os
import re
import sqlite3
import zlib
from collections.abc import Sequence
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

from tms_db.errors import DbConnectionError, DbError

_SCHEME_RE = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*)://")
PG_SCHEMES = ("postgresql", "postgres")
# bounds on a PostgreSQL server that stops answering (every wait has a bound)
PG_CONNECT_TIMEOUT = 5  # s, unless the URL sets connect_timeout
PG_STATEMENT_TIMEOUT_MS = 15000  # one statement, lock waits included


def redact(url: str) -> str:
    """``url`` with any password (in the user part or a ``password=`` parameter) as ``***``."""
    if not isinstance(url, str):
        raise TypeError(f"redact: a URL is a string, got {type(url).__name__}")
    try:
        parts = urlsplit(url)
    except ValueError:
        return "<unparsable URL>"
    netloc = parts.netloc
    if "@" in netloc:
        user, _, host = netloc.rpartition("@")
        if ":" in user:
            user = user.split(":", 1)[0] + ":***"
        netloc = f"{user}@{host}"
    query = parts.query
    if query:
        pairs = parse_qsl(query, keep_blank_values=True)
        if any(k == "password" for k, _ in pairs):
            query = urlencode([(k, "***" if k == "password" else v) for k, v in pairs], safe="*")
    return urlunsplit((parts.scheme, netloc, parts.path, query, parts.fragment))


def parse_location(spec: Any) -> tuple[str, str]:
    """(engine name, target) for a path or URL: ("sqlite", file path) or ("postgresql", url)."""
    if not isinstance(spec, str | os.PathLike):
        raise DbError(f"database location must be a path or URL string, got {spec!r}")
    text = os.fspath(spec)
    if not text.strip():
        raise DbError("database location is empty: give a file path, sqlite:///abs/path or "
                      "postgresql://user@host:port/dbname")
    m = _SCHEME_RE.match(text)
    if m is None:
        return "sqlite", text
    scheme = m.group(1).lower()
    if scheme == "sqlite":
        parts = urlsplit(text)
        if parts.netloc or not parts.path.startswith("/") or parts.query:
            raise DbError(f"SQLite URL {text!r}: use sqlite:///absolute/path/to/file "
                          f"(three slashes, no host, no parameters)")
        return "sqlite", parts.path
    if scheme in PG_SCHEMES:
        return "postgresql", text
    raise DbError(f"database URL {redact(text)!r}: unknown scheme {scheme!r}; use a file path, "
                  f"sqlite:///abs/path or postgresql://user@host:port/dbname")


def open_engine(spec: Any, check_same_thread: bool = False) -> Engine:
    """The engine for a path or URL (see :func:`parse_location`), connected."""
    name, target = parse_location(spec)
    if name == "sqlite":
        return SqliteEngine(target, check_same_thread=check_same_thread)
    return PostgresEngine(target)


class Engine:
    """One connection to a database. Not thread-safe by itself: Store serialises the calls."""

    name = ""
    #: column types by kind: text, int (32 bit), bigint, real (64-bit float), serial (key column)
    types: dict[str, str] = {}

    def __init__(self, location: str) -> None:
        #: where the data lives, for messages (a path, or the URL without its password)
        self.location = location

    def execute(self, sql: str, args: Sequence[Any] = ()) -> Any:
        """Run one statement (``?`` placeholders); a cursor whose rows map column -> value."""
        raise NotImplementedError

    def executemany(self, sql: str, rows: Sequence[Sequence[Any]]) -> None:
        """Run one statement once per row of arguments (few round trips)."""
        raise NotImplementedError

    def insert_id(self, sql: str, args: Sequence[Any], column: str) -> int:
        """Run an INSERT and return the value the database gave ``column`` (its serial key)."""
        raise NotImplementedError

    def begin(self) -> None:
        """Start a write transaction."""
        raise NotImplementedError

    def commit(self) -> None:
        self.execute("COMMIT")

    def rollback(self) -> None:
        self.execute("ROLLBACK")

    def lock(self, name: str) -> None:
        """Inside a transaction: serialise it with every other holder of ``name`` (any host)."""

    def close(self) -> None:
        raise NotImplementedError


class SqliteEngine(Engine):
    """An SQLite file in WAL mode (readers in other processes never block the writer)."""

    name = "sqlite"
    types = {"text": "TEXT", "int": "INTEGER", "bigint": "INTEGER", "real": "REAL",
             "serial": "INTEGER PRIMARY KEY AUTOINCREMENT"}

    def __init__(self, path: str, check_same_thread: bool = False) -> None:
        path = path if path == ":memory:" else os.path.expanduser(path)
        super().__init__(path)
        if path != ":memory:":
            os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        try:
            # autocommit mode: transactions are explicit (BEGIN IMMEDIATE ... COMMIT)
            self._conn = sqlite3.connect(path, check_same_thread=bool(check_same_thread),
                                         isolation_level=None, timeout=5.0)
            self._conn.row_factory = sqlite3.Row
            self._conn.execute("PRAGMA journal_mode=WAL")
            self._conn.execute("PRAGMA synchronous=NORMAL")
        except sqlite3.DatabaseError as exc:  # a directory, or a file that is not a database
            raise DbConnectionError(f"{path}: cannot open it as an SQLite database: "
                                    f"{exc}") from None

    def execute(self, sql: str, args: Sequence[Any] = ()) -> sqlite3.Cursor:
        return self._conn.execute(sql, tuple(args))

    def executemany(self, sql: str, rows: Sequence[Sequence[Any]]) -> None:
        self._conn.executemany(sql, [tuple(r) for r in rows])

    def insert_id(self, sql: str, args: Sequence[Any], column: str) -> int:
        return int(self._conn.execute(sql, tuple(args)).lastrowid)

    def begin(self) -> None:
        # IMMEDIATE takes the write lock now, so two writers never deadlock on an upgrade
        self._conn.execute("BEGIN IMMEDIATE")

    def close(self) -> None:
        self._conn.close()


class PostgresEngine(Engine):
    """A PostgreSQL database through psycopg2 (Debian's python3-psycopg2).

    One connection in autocommit mode with explicit transactions. A connection the server dropped
    fails the call in progress with :class:`DbConnectionError`; the next call reconnects.
    """

    name = "postgresql"
    types = {"text": "TEXT", "int": "INTEGER", "bigint": "BIGINT", "real": "DOUBLE PRECISION",
             "serial": "BIGSERIAL PRIMARY KEY"}

    def __init__(self, url: str) -> None:
        super().__init__(redact(url))
        try:
            import psycopg2
            import psycopg2.extensions
            import psycopg2.extras
        except ImportError:
            raise DbError(f"database URL {self.location}: PostgreSQL needs psycopg2, which is "
                          f"not installed (Debian package python3-psycopg2)") from None
        self._pg = psycopg2
        self._dict_cursor = psycopg2.extras.RealDictCursor
        self._batch = psycopg2.extras.execute_batch  # many statements per round trip
        try:
            given = psycopg2.extensions.parse_dsn(url)
        except psycopg2.ProgrammingError as exc:
            raise DbError(f"database URL {self.location} is not a valid PostgreSQL URL: "
                          f"{_first_line(exc)}") from None
        self._url = url
        self._extra = {} if "connect_timeout" in given else {"connect_timeout": PG_CONNECT_TIMEOUT}
        if "application_name" not in given:
            self._extra["application_name"] = "tms_db"
        self._conn: Any = None
        self._in_tx = False
        self._sql_cache: dict[str, str] = {}
        self._connect()

    def _connect(self) -> Any:
        try:
            conn = self._pg.connect(self._url, **self._extra)
        except self._pg.Error as exc:
            raise DbConnectionError(f"cannot connect to PostgreSQL database {self.location}: "
                                    f"{_first_line(exc)}") from None
        try:
            conn.autocommit = True
            conn.set_client_encoding("UTF8")
            with conn.cursor() as cur:
                cur.execute("SET statement_timeout = %s", (PG_STATEMENT_TIMEOUT_MS,))
        except self._pg.Error as exc:
            conn.close()
            raise DbConnectionError(f"PostgreSQL database {self.location}: cannot set up the "
                                    f"connection: {_first_line(exc)}") from None
        self._conn = conn
        return conn

    def _live(self) -> Any:
        if self._conn is not None and not self._conn.closed:
            return self._conn
        if self._in_tx:
            raise DbConnectionError(f"lost the connection to PostgreSQL database "
                                    f"{self.location} in a transaction (rolled back)")
        return self._connect()

    def _sql(self, sql: str) -> str:
        out = self._sql_cache.get(sql)
        if out is None:
            # statements are constant text: a '%' would be taken for a psycopg2 placeholder
            if "%" in sql:
                raise ValueError(f"SQL text must not contain '%': {sql!r}")
            out = self._sql_cache[sql] = sql.replace("?", "%s")
        return out

    def execute(self, sql: str, args: Sequence[Any] = ()) -> Any:
        conn = self._live()
        cur = conn.cursor(cursor_factory=self._dict_cursor)
        try:
            cur.execute(self._sql(sql), tuple(args))
        except (self._pg.OperationalError, self._pg.InterfaceError) as exc:
            lost = "lost the connection to " if conn.closed else ""
            raise DbConnectionError(f"{lost}PostgreSQL database {self.location}: "
                                    f"{_first_line(exc)}") from None
        return cur

    def executemany(self, sql: str, rows: Sequence[Sequence[Any]]) -> None:
        conn = self._live()
        try:
            with conn.cursor() as cur:
                self._batch(cur, self._sql(sql), [tuple(r) for r in rows], page_size=200)
        except (self._pg.OperationalError, self._pg.InterfaceError) as exc:
            lost = "lost the connection to " if conn.closed else ""
            raise DbConnectionError(f"{lost}PostgreSQL database {self.location}: "
                                    f"{_first_line(exc)}") from None

    def insert_id(self, sql: str, args: Sequence[Any], column: str) -> int:
        if not column.isidentifier():
            raise ValueError(f"bad column name {column!r}")
        return int(self.execute(f"{sql} RETURNING {column}", args).fetchone()[column])

    def begin(self) -> None:
        self._in_tx = False  # a broken connection may be replaced before the transaction starts
        self.execute("BEGIN")
        self._in_tx = True

    def commit(self) -> None:
        try:
            self.execute("COMMIT")
        finally:
            self._in_tx = False

    def rollback(self) -> None:
        self._in_tx = False
        if self._conn is None or self._conn.closed:
            return  # the server ended the transaction with the connection
        try:
            self._conn.cursor().execute("ROLLBACK")
        except self._pg.Error:
            pass  # keep the error that made us roll back

    def lock(self, name: str) -> None:
        key = zlib.crc32(f"tms_db:{name}".encode())
        self.execute("SELECT pg_advisory_xact_lock(?)", (key,))

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0].strip() if text else type(exc).__name__
