"""A throw-away PostgreSQL server for the DB tests, from Debian's server packages (postgresql-NN).

``initdb`` into a fresh temporary directory, then ``postgres`` on a free loopback port (TCP on
127.0.0.1 only, its unix socket in the same directory), trust authentication, fsync off (the data
is thrown away). As root the server runs as the ``postgres`` user (``runuser``), as PostgreSQL
refuses to run as root. One server per pytest session; each test gets a fresh schema of its own
(looks like an empty database to it), or a database of its own where it needs one.

Used as a pytest plugin (``pytest_plugins = ["pgserver"]`` in a test module), it provides the
fixtures ``pg_server`` (session) and ``db_location`` (per test, parametrised over the engines:
an SQLite file path, or the URL of a fresh PostgreSQL database). Without the server binaries the
PostgreSQL cases fail with a message saying what to install; they are never skipped.
"""
from __future__ import annotations

import atexit
import glob
import itertools
import os
import pwd
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import pytest
from rosutil import free_port

BIN_GLOB = "/usr/lib/postgresql/*/bin"
SUPERUSER = "postgres"
START_TIMEOUT = 30.0  # s, server start on a loaded machine
INITDB_TIMEOUT = 120.0
STOP_TIMEOUT = 15.0
ENGINES = ("sqlite", "postgresql")


class PgUnavailable(RuntimeError):
    """The PostgreSQL server cannot be set up here; the message says why and what to install."""


def find_bindir() -> Path:
    """The newest ``/usr/lib/postgresql/<version>/bin`` that has initdb and postgres."""
    found = []
    for d in glob.glob(BIN_GLOB):
        path = Path(d)
        if (path / "initdb").is_file() and (path / "postgres").is_file():
            try:
                found.append((float(path.parent.name), path))
            except ValueError:
                found.append((0.0, path))
    if not found:
        raise PgUnavailable(f"PostgreSQL server binaries (initdb, postgres) not found under "
                            f"{BIN_GLOB}: install Debian's 'postgresql' package (listed in "
                            f"catkin_config/apt-packages.txt; `make setup` installs it)")
    return max(found)[1]


class PgServer:
    """One PostgreSQL server in a temporary directory; :meth:`stop` removes everything."""

    def __init__(self) -> None:
        self.bindir = find_bindir()
        self.port = 0
        self.dir: Path | None = None
        self.proc: subprocess.Popen | None = None
        self._names = itertools.count(1)
        self._admin = None
        self._shared_db = None

    # ----------------------------------------------------------------- lifecycle

    def _as_server_user(self) -> list[str]:
        if os.geteuid() != 0:
            return []
        try:
            pwd.getpwnam(SUPERUSER)
        except KeyError:
            raise PgUnavailable(f"running as root, but there is no '{SUPERUSER}' user to run the "
                                f"server as (Debian's postgresql package creates it)") from None
        return ["runuser", "-u", SUPERUSER, "--"]

    def start(self) -> PgServer:
        """initdb + start; returns when the server accepts connections (bounded)."""
        prefix = self._as_server_user()
        self.dir = Path(tempfile.mkdtemp(prefix="tms_pg_"))
        data, sock, log = self.dir / "data", self.dir / "sock", self.dir / "server.log"
        sock.mkdir()
        if prefix:
            entry = pwd.getpwnam(SUPERUSER)
            for p in (self.dir, sock):
                os.chown(p, entry.pw_uid, entry.pw_gid)
        try:
            init = subprocess.run(
                [*prefix, str(self.bindir / "initdb"), "-D", str(data), "-U", SUPERUSER,
                 "-A", "trust", "-E", "UTF8", "--locale=C", "--no-sync"],
                cwd=self.dir, capture_output=True, text=True, timeout=INITDB_TIMEOUT)
        except subprocess.TimeoutExpired:
            self._cleanup()
            raise PgUnavailable(f"initdb did not finish within {INITDB_TIMEOUT:g} s") from None
        if init.returncode != 0:
            self._cleanup()
            raise PgUnavailable(f"initdb failed ({init.returncode}): "
                                f"{(init.stderr or init.stdout).strip()[-2000:]}")
        self.port = free_port()
        with open(log, "ab") as out:
            self.proc = subprocess.Popen(
                [*prefix, str(self.bindir / "postgres"), "-D", str(data), "-p", str(self.port),
                 "-c", "listen_addresses=127.0.0.1", "-c", f"unix_socket_directories={sock}",
                 "-c", "fsync=off", "-c", "synchronous_commit=off",
                 "-c", "full_page_writes=off", "-c", "max_connections=200"],
                cwd=self.dir, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + START_TIMEOUT
        while True:
            try:
                self._admin = self._connect("postgres")
                return self
            except Exception as exc:  # not up yet
                error = exc
            if self.proc.poll() is not None or time.monotonic() > deadline:
                text = log.read_text(errors="replace")[-2000:] if log.exists() else ""
                why = (f"exited with {self.proc.returncode}" if self.proc.poll() is not None
                       else f"did not accept connections within {START_TIMEOUT:g} s ({error})")
                self.stop()
                raise PgUnavailable(f"PostgreSQL server on port {self.port} {why}; log:\n{text}")
            time.sleep(0.05)

    def _connect(self, dbname: str):
        import psycopg2

        conn = psycopg2.connect(host="127.0.0.1", port=self.port, user=SUPERUSER, dbname=dbname,
                                connect_timeout=2)
        conn.autocommit = True
        with conn.cursor() as cur:  # a DROP waiting on a lock a test left must not hang
            cur.execute("SET lock_timeout = '10s'")
        return conn

    def stop(self) -> None:
        """Fast shutdown (SIGINT), SIGKILL if it does not end in time, then remove the files."""
        for conn in (self._shared_db, self._admin):
            if conn is not None:
                try:
                    conn.close()
                except Exception:
                    pass
        self._admin = self._shared_db = None
        if self.proc is not None and self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGINT)
                self.proc.wait(STOP_TIMEOUT)
            except ProcessLookupError:
                pass
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self.proc = None
        self._cleanup()

    def _cleanup(self) -> None:
        if self.dir is not None:
            shutil.rmtree(self.dir, ignore_errors=True)
            self.dir = None

    # ----------------------------------------------------------------- databases

    def url(self, dbname: str) -> str:
        return f"postgresql://{SUPERUSER}@127.0.0.1:{self.port}/{dbname}"

    def create_database(self) -> str:
        """A new, empty database; its URL."""
        name = f"tms_test_{os.getpid()}_{next(self._names)}"
        with self._admin.cursor() as cur:
            cur.execute(f'CREATE DATABASE "{name}"')  # a name we made, not input
        return self.url(name)

    def create_schema(self) -> str:
        """A new, empty schema in the shared database ``tms_test``: the URL of a database that
        looks fresh to its user (its search_path is the new schema). Much cheaper than a
        database per test."""
        if not self._shared_db:
            with self._admin.cursor() as cur:
                cur.execute('CREATE DATABASE "tms_test"')
            self._shared_db = self._connect("tms_test")
        name = f"t{os.getpid()}_{next(self._names)}"
        with self._shared_db.cursor() as cur:
            cur.execute(f'CREATE SCHEMA "{name}"')  # a name we made, not input
        return f"{self.url('tms_test')}?options=-csearch_path%3D{name}"

    def drop_schema(self, url: str) -> None:
        """Drop a schema made by :meth:`create_schema` with everything in it."""
        name = url.rsplit("%3D", 1)[1]
        if not name.startswith("t") or not name.replace("_", "").isalnum():
            raise ValueError(f"not a test schema: {name!r}")
        with self._shared_db.cursor() as cur:
            cur.execute(f'DROP SCHEMA "{name}" CASCADE')

    def drop_database(self, url: str) -> None:
        """Drop a database made by :meth:`create_database`, closing what is still connected."""
        name = url.rsplit("/", 1)[1]
        if not name.startswith("tms_test_") or not name.replace("_", "").isalnum():
            raise ValueError(f"not a test database: {name!r}")
        with self._admin.cursor() as cur:
            cur.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')

    def execute(self, dbname_or_url: str, sql: str) -> None:
        """Run one statement on a database as the superuser (tests that break things)."""
        conn = self._connect(dbname_or_url.rsplit("/", 1)[-1])
        try:
            with conn.cursor() as cur:
                cur.execute(sql)
        finally:
            conn.close()


_shared: PgServer | None = None
_shared_error: str | None = None


def shared() -> PgServer:
    """The session's server, started on first use (a failure is remembered, not retried)."""
    global _shared, _shared_error
    if _shared_error is not None:
        raise PgUnavailable(_shared_error)
    if _shared is None:
        try:
            _shared = PgServer().start()
        except PgUnavailable as exc:
            _shared_error = str(exc)
            raise
        atexit.register(stop_shared)  # also when the session ends without the fixture teardown
    return _shared


def stop_shared() -> None:
    global _shared
    if _shared is not None:
        _shared.stop()
        _shared = None


# ----------------------------------------------------------------- pytest fixtures (as a plugin)

@pytest.fixture(scope="session")
def pg_server():
    """The session's PostgreSQL server; fails (never skips) the test when it cannot start."""
    try:
        server = shared()
    except PgUnavailable as exc:
        pytest.fail(f"PostgreSQL test server unavailable: {exc}", pytrace=False)
    yield server
    stop_shared()


@pytest.fixture(params=ENGINES)
def db_location(request, tmp_path):
    """Where a test's database lives, once per engine: an SQLite file path (its directory not
    yet created) or the URL of a fresh, empty PostgreSQL schema (dropped afterwards)."""
    if request.param == "sqlite":
        yield str(tmp_path / "db" / "tms.sqlite")
        return
    server = request.getfixturevalue("pg_server")
    url = server.create_schema()
    yield url
    server.drop_schema(url)
