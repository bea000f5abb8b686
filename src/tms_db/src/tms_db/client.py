"""ROS clients of tms_db_manager: ``tms_db_reader`` (DbClient) and the journal (JournalClient).

One persistent connection per service (a new connection per call costs ~10x more), a bounded wait
for the service, one reconnect when the connection breaks (e.g. tms_db_manager restarted).
"""
from __future__ import annotations

import ast
import threading
import time
from typing import Any

import genpy
import rospy
from rospy.exceptions import ROSInternalException

from tms_db.journal import ENTRY_FIELDS, RUN_FIELDS, check_entries, check_read_args
from tms_db.store import DEFINITION_OFFSET, FIELDS, DbError
from tms_msg_db.msg import JournalEntry, JournalRun, Tmsdb
from tms_msg_db.srv import (
    JournalRead,
    JournalReadRequest,
    JournalWrite,
    JournalWriteRequest,
    TmsdbGetData,
    TmsdbResetState,
    TmsdbResetStateRequest,
)

__all__ = ["DB_FAULT_PREFIX", "DbClient", "DbError", "DbUnavailable", "JournalClient",
           "entry_to_dict", "entry_to_msg", "remote_error", "reset_state", "run_to_dict",
           "run_to_msg", "to_msg", "to_record"]

# How tms_db_manager begins the message of a fault of the database itself (not of the request).
DB_FAULT_PREFIX = "database error: "

# What rospy puts in front of the message of a ServiceException raised by the handler.
_REMOTE_ERROR = "responded with an error: "
_HANDLER_PREFIXES = ("service cannot process request: ", "error processing request: ")


class DbUnavailable(RuntimeError):
    """A tms_db service cannot be reached within the client's bound, or the database behind it
    failed (a retry later may succeed)."""


class _CallTimeout(Exception):
    """A call on an established connection outlived ``call_timeout``."""


def to_record(msg: Tmsdb) -> dict[str, Any]:
    """A Tmsdb message as a plain record dict."""
    return {k: getattr(msg, k) for k in FIELDS}


def to_msg(record: dict[str, Any]) -> Tmsdb:
    """A record dict (Tmsdb field names) as a Tmsdb message."""
    unknown = sorted(set(record) - set(FIELDS))
    if unknown:
        raise DbError(f"unknown Tmsdb field(s) {', '.join(unknown)}")
    msg = Tmsdb()  # the defaults, then the given fields: faster than genpy's keywords
    for name, value in record.items():
        setattr(msg, name, value)
    return msg


def remote_message(exc: Exception) -> str | None:
    """The handler's own message if ``exc`` is an error the service sent back, else None."""
    text = str(exc)
    pos = text.find(_REMOTE_ERROR)
    if pos < 0:
        return None
    text = text[pos + len(_REMOTE_ERROR):]
    # rospy on Python 3 formats the error it read as a bytes literal: b'...'
    if len(text) >= 3 and text[0] == "b" and text[1] in "'\"" and text[-1] == text[1]:
        try:
            text = ast.literal_eval(text).decode("utf-8", errors="replace")
        except (ValueError, SyntaxError, AttributeError):
            pass
    for prefix in _HANDLER_PREFIXES:
        if text.startswith(prefix):
            return text[len(prefix):]
    return text


class _Watchdog:
    """One thread that runs ``on_expiry`` when an armed deadline passes (bounds a blocked call).

    The thread sleeps until the deadline armed last, also once it is disarmed: a call armed
    meanwhile has a later deadline, which the thread finds when it wakes, so arming wakes it
    only when it sleeps without a deadline (a wake-up a call would cost every DB call a thread
    switch).
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._deadline: float | None = None
        self._on_expiry: Any = None
        self._fired = False
        self._thread: threading.Thread | None = None
        self._wake_at: float | None = None  # when the thread's wait ends (None: never)

    def arm(self, timeout: float, on_expiry: Any) -> None:
        with self._cond:
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="DbClient-watchdog",
                                                daemon=True)
                self._thread.start()
            self._deadline = time.monotonic() + timeout
            self._on_expiry = on_expiry
            self._fired = False
            if self._wake_at is None or self._deadline < self._wake_at:
                self._cond.notify()

    def disarm(self) -> bool:
        """Stop watching; True if the deadline had passed (``on_expiry`` ran)."""
        with self._cond:
            self._deadline = None
            self._on_expiry = None
            return self._fired

    def _run(self) -> None:
        with self._cond:
            while True:
                now = time.monotonic()
                if self._deadline is None or self._deadline > now:
                    # disarmed: on until the last deadline (or for ever once that has passed)
                    target = self._deadline if self._deadline is not None else self._wake_at
                    self._wake_at = target if target is not None and target > now else None
                    self._cond.wait(None if self._wake_at is None else self._wake_at - now)
                    continue
                self._fired = True
                self._deadline = None
                try:
                    self._on_expiry()
                except Exception:  # best effort: unblock the caller
                    pass


class _Channel:
    """A persistent connection to one service: bounded waits, one reconnect. Thread-safe.

    ``timeout`` bounds the wait for the service to appear (on first use and on a reconnect);
    ``call_timeout`` bounds one call on an established connection.
    """

    def __init__(self, service: str, srv_type: Any, timeout: float, call_timeout: float) -> None:
        self.service = service
        self.srv_type = srv_type
        self.timeout = float(timeout)
        self.call_timeout = float(call_timeout)
        self._proxy: rospy.ServiceProxy | None = None
        self._lock = threading.Lock()
        self._watchdog = _Watchdog()

    def _connect(self) -> rospy.ServiceProxy:
        try:
            rospy.wait_for_service(self.service, timeout=self.timeout)
        except rospy.ROSInterruptException:
            raise DbUnavailable(f"{self.service}: node is shutting down") from None
        except rospy.ROSException:
            raise DbUnavailable(
                f"{self.service} not available within {self.timeout:g} s") from None
        return rospy.ServiceProxy(self.service, self.srv_type, persistent=True)

    def _drop(self) -> None:
        if self._proxy is not None:
            try:
                self._proxy.close()
            except Exception:  # a broken transport may fail to close
                pass
            self._proxy = None

    def _call_once(self, proxy: rospy.ServiceProxy, request: Any) -> Any:
        # closing the transport from the watchdog wakes a recv that would block forever
        self._watchdog.arm(self.call_timeout, proxy.close)
        try:
            response = proxy(request)
        except Exception:
            if self._watchdog.disarm():
                raise _CallTimeout() from None
            raise
        if self._watchdog.disarm():
            raise _CallTimeout()
        return response

    def call(self, request: Any, what: str) -> Any:
        """The response to ``request``; DbError if the service rejects it (or ``what`` cannot
        be sent), DbUnavailable if the service cannot be reached or reports a database fault."""
        with self._lock:
            for attempt in (1, 2):
                if self._proxy is None:
                    self._proxy = self._connect()
                try:
                    return self._call_once(self._proxy, request)
                except _CallTimeout:
                    self._drop()
                    raise DbUnavailable(f"{self.service} did not answer within "
                                        f"{self.call_timeout:g} s") from None
                except rospy.ServiceException as exc:
                    remote = remote_message(exc)
                    if remote is not None:
                        raise remote_error(remote) from None
                    self._drop()  # broken or refused connection: reconnect once
                    if attempt == 2:
                        raise DbUnavailable(f"{self.service}: {exc}") from None
                except rospy.ROSInterruptException:
                    self._drop()
                    raise DbUnavailable(f"{self.service}: node is shutting down") from None
                except (rospy.ROSSerializationException, genpy.SerializationError) as exc:
                    self._drop()  # the half-written request may be left in the transport
                    raise DbError(f"{what} cannot be sent: {exc}") from None
                except (OSError, rospy.ROSException, ROSInternalException) as exc:
                    self._drop()
                    if attempt == 2:
                        raise DbUnavailable(f"{self.service}: {exc}") from None
        raise AssertionError("unreachable")

    def close(self) -> None:
        with self._lock:
            self._drop()


def remote_error(message: str) -> DbError | DbUnavailable:
    """The exception for an error message from tms_db_manager: a database fault (the message
    starts with ``database error:``) is DbUnavailable, a rejected request DbError."""
    if message.startswith(DB_FAULT_PREFIX):
        return DbUnavailable(message)
    return DbError(message)


class DbClient:
    """Reads the database over ``tms_db_reader`` (tms_msg_db/TmsdbGetData). Thread-safe.

    ``timeout`` bounds the wait for the service to appear (on first use and on a reconnect);
    ``call_timeout`` bounds one call on an established connection.
    """

    def __init__(self, service: str = "tms_db_reader", timeout: float = 2.0,
                 call_timeout: float = 10.0) -> None:
        self._channel = _Channel(service, TmsdbGetData, timeout, call_timeout)

    service = property(lambda self: self._channel.service)
    timeout = property(lambda self: self._channel.timeout,
                       lambda self, v: setattr(self._channel, "timeout", float(v)))
    call_timeout = property(lambda self: self._channel.call_timeout,
                            lambda self, v: setattr(self._channel, "call_timeout", float(v)))

    def read(self, **fields: Any) -> list[Tmsdb]:
        """Query with Tmsdb fields (the reader's conventions); returns a list of Tmsdb.

        Raises DbError if the service rejects the query, DbUnavailable if it cannot be reached.
        """
        query = to_msg(fields)
        return list(self._channel.call(query, "query").tmsdb)

    def definition(self, id: int) -> Tmsdb | None:
        """The ID-table row of ``id`` (read as id + 100000), or None."""
        rows = self.read(id=int(id) + DEFINITION_OFFSET)
        return rows[0] if rows else None

    def current(self, id: int, sensor: int = 0) -> Tmsdb | None:
        """The latest current data of ``id`` (from ``sensor`` if not 0), or None."""
        rows = self.read(id=int(id), sensor=int(sensor))
        return rows[0] if rows else None

    def by_type(self, type: str) -> list[Tmsdb]:
        """Every entity of ``type`` (ID-table rows merged with their current state)."""
        return self.read(type=type)

    def by_name(self, name: str) -> list[Tmsdb]:
        """Entities whose name or an alias is ``name`` (case-insensitive)."""
        return self.read(name=name)

    def close(self) -> None:
        """Close the persistent connection (a later call reconnects)."""
        self._channel.close()


def entry_to_msg(entry: dict[str, Any]) -> JournalEntry:
    """A journal entry dict (JournalEntry field names; missing = default) as a message."""
    unknown = sorted(str(k) for k in entry.keys() - ENTRY_FIELDS.keys())
    if unknown:
        raise DbError(f"unknown JournalEntry field(s) {', '.join(unknown)}")
    # the defaults, then the given fields: a fifth of genpy's keyword constructor's time (the
    # scheduler journals two entries a subtask)
    msg = JournalEntry()
    for name, value in entry.items():
        setattr(msg, name, value)
    return msg


def entry_to_dict(msg: JournalEntry) -> dict[str, Any]:
    """A JournalEntry message as a dict (``arg`` a list of floats)."""
    rec = {k: getattr(msg, k) for k in ENTRY_FIELDS}
    rec["arg"] = [float(v) for v in rec["arg"]]
    return rec


def run_to_msg(run: dict[str, Any]) -> JournalRun:
    """A journal run dict (JournalRun field names) as a message."""
    unknown = sorted(str(k) for k in set(run) - set(RUN_FIELDS))
    if unknown:
        raise DbError(f"unknown JournalRun field(s) {', '.join(unknown)}")
    return JournalRun(**run)


def run_to_dict(msg: JournalRun) -> dict[str, Any]:
    """A JournalRun message as a dict."""
    return {k: getattr(msg, k) for k in RUN_FIELDS}


class JournalClient:
    """Writes and reads the task-run journal over ``tms_db/journal_write`` and
    ``tms_db/journal_read``. Thread-safe; bounded like DbClient (``timeout`` for the service to
    appear, ``call_timeout`` for one call).

    A write that timed out may have been stored: writing the same batch again is harmless
    (see :mod:`tms_db.journal`).
    """

    def __init__(self, timeout: float = 2.0, call_timeout: float = 10.0,
                 write_service: str = "tms_db/journal_write",
                 read_service: str = "tms_db/journal_read") -> None:
        self._write = _Channel(write_service, JournalWrite, timeout, call_timeout)
        self._read = _Channel(read_service, JournalRead, timeout, call_timeout)

    def write(self, entries: list[dict[str, Any]], check: bool = True) -> None:
        """Store a batch of entries (dicts of JournalEntry fields) atomically.

        Raises DbError (naming entry index, run and field) if the batch is invalid or rejected,
        DbUnavailable if the service cannot be reached, times out or reports a database fault.
        ``check=False`` leaves the checks to the node (its rejection names the entry just the
        same): for a writer whose entries are its own, made from checked data, that sends many
        of them (the task scheduler's journal: the client-side check is ~80 us an entry).
        """
        # the same checks as the node's, before sending
        checked = check_entries(entries) if check else entries
        request = JournalWriteRequest(entries=[entry_to_msg(e) for e in checked])
        response = self._write.call(request, "journal entries")
        if response.result != 1:
            raise remote_error(response.message or "journal write rejected (no reason given)")

    def read(self, run_id: int = 0, state: str = "", robot_id: int = 0, limit: int = 0,
             events: bool = False) -> tuple[list[dict[str, Any]], list[dict[str, Any]], int]:
        """(runs, events, max_run_id) as dicts; arguments as :meth:`tms_db.journal.Journal.read`.

        Raises DbError if the request is rejected, DbUnavailable if the service cannot be
        reached or reports a database fault.
        """
        check_read_args(run_id, state, robot_id, limit, events)  # as the node would
        request = JournalReadRequest(run_id=run_id, state=state, robot_id=robot_id, limit=limit,
                                     events=events)
        response = self._read.call(request, "journal read request")
        if response.result != 1:
            raise remote_error(response.message or "journal read rejected (no reason given)")
        return ([run_to_dict(r) for r in response.runs],
                [entry_to_dict(e) for e in response.events], int(response.max_run_id))

    def close(self) -> None:
        """Close both persistent connections (a later call reconnects)."""
        self._write.close()
        self._read.close()


def reset_state(ids: list[int], records: list[dict[str, Any]], source: str = "",
                reason: str = "", service: str = "tms_db/reset_state", timeout: float = 2.0,
                call_timeout: float = 10.0) -> Any:
    """Replace the current state of ``ids`` (and of the records' ids) by ``records`` over
    ``tms_db/reset_state`` (see :meth:`tms_db.store.Store.reset_state`); the response
    (``removed``, ``stored``, ``epoch``, ``message``).

    ``timeout`` bounds the wait for the service, ``call_timeout`` the call. Raises DbError if
    the request is rejected (nothing changed), DbUnavailable if the service cannot be reached,
    does not answer in time or reports a database fault (then the reset may or may not have
    happened; calling again gives the same state).
    """
    request = TmsdbResetStateRequest(source=source, reason=reason, ids=[int(i) for i in ids],
                                     tmsdb=[to_msg(r) for r in records])
    channel = _Channel(service, TmsdbResetState, timeout, call_timeout)
    try:
        response = channel.call(request, "reset request")
    finally:
        channel.close()
    if response.result != 1:
        raise remote_error(response.message or "reset rejected (no reason given)")
    return response
