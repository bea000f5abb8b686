"""ROS client of ``tms_db_reader`` for the task scheduler, the user request and anyone else.

One persistent connection per client (a new connection per call costs ~10x more), a bounded wait
for the service, one reconnect when the connection breaks (e.g. tms_db_manager restarted).
"""
from __future__ import annotations

import ast
import threading
import time
from typing import Any

import rospy
from rospy.exceptions import ROSInternalException

from tms_db.store import DEFINITION_OFFSET, FIELDS, DbError
from tms_msg_db.msg import Tmsdb
from tms_msg_db.srv import TmsdbGetData

__all__ = ["DbClient", "DbError", "DbUnavailable", "to_msg", "to_record"]

# What rospy puts in front of the message of a ServiceException raised by the handler.
_REMOTE_ERROR = "responded with an error: "
_HANDLER_PREFIXES = ("service cannot process request: ", "error processing request: ")


class DbUnavailable(RuntimeError):
    """``tms_db_reader`` cannot be reached within the client's bound."""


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
    return Tmsdb(**record)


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
    """One thread that runs ``on_expiry`` when an armed deadline passes (bounds a blocked call)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._deadline: float | None = None
        self._on_expiry: Any = None
        self._fired = False
        self._thread: threading.Thread | None = None

    def arm(self, timeout: float, on_expiry: Any) -> None:
        with self._cond:
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="DbClient-watchdog",
                                                daemon=True)
                self._thread.start()
            self._deadline = time.monotonic() + timeout
            self._on_expiry = on_expiry
            self._fired = False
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
                if self._deadline is None:
                    self._cond.wait()
                    continue
                remaining = self._deadline - time.monotonic()
                if remaining > 0:
                    self._cond.wait(remaining)
                    continue
                self._fired = True
                self._deadline = None
                try:
                    self._on_expiry()
                except Exception:  # best effort: unblock the caller
                    pass


class DbClient:
    """Reads the database over ``tms_db_reader`` (tms_msg_db/TmsdbGetData). Thread-safe.

    ``timeout`` bounds the wait for the service to appear (on first use and on a reconnect);
    ``call_timeout`` bounds one call on an established connection.
    """

    def __init__(self, service: str = "tms_db_reader", timeout: float = 2.0,
                 call_timeout: float = 10.0) -> None:
        self.service = service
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
        return rospy.ServiceProxy(self.service, TmsdbGetData, persistent=True)

    def _drop(self) -> None:
        if self._proxy is not None:
            try:
                self._proxy.close()
            except Exception:  # a broken transport may fail to close
                pass
            self._proxy = None

    def _call(self, proxy: rospy.ServiceProxy, query: Tmsdb) -> list[Tmsdb]:
        # closing the transport from the watchdog wakes a recv that would block forever
        self._watchdog.arm(self.call_timeout, proxy.close)
        try:
            response = proxy(query)
        except Exception:
            if self._watchdog.disarm():
                raise _CallTimeout() from None
            raise
        if self._watchdog.disarm():
            raise _CallTimeout()
        return list(response.tmsdb)

    def read(self, **fields: Any) -> list[Tmsdb]:
        """Query with Tmsdb fields (the reader's conventions); returns a list of Tmsdb.

        Raises DbError if the service rejects the query, DbUnavailable if it cannot be reached.
        """
        query = to_msg(fields)
        with self._lock:
            for attempt in (1, 2):
                if self._proxy is None:
                    self._proxy = self._connect()
                try:
                    return self._call(self._proxy, query)
                except _CallTimeout:
                    self._drop()
                    raise DbUnavailable(f"{self.service} did not answer within "
                                        f"{self.call_timeout:g} s") from None
                except rospy.ServiceException as exc:
                    remote = remote_message(exc)
                    if remote is not None:
                        raise DbError(remote) from None
                    self._drop()  # broken or refused connection: reconnect once
                    if attempt == 2:
                        raise DbUnavailable(f"{self.service}: {exc}") from None
                except rospy.ROSInterruptException:
                    self._drop()
                    raise DbUnavailable(f"{self.service}: node is shutting down") from None
                except rospy.ROSSerializationException as exc:
                    self._drop()  # the half-written request may be left in the transport
                    raise DbError(f"query cannot be sent: {exc}") from None
                except (OSError, rospy.ROSException, ROSInternalException) as exc:
                    self._drop()
                    if attempt == 2:
                        raise DbUnavailable(f"{self.service}: {exc}") from None
        raise AssertionError("unreachable")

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
        with self._lock:
            self._drop()
