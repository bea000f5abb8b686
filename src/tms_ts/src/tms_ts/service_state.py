"""A smach state that calls a ROS service: smach_ros ``ServiceState`` compatible, bounded, fast.

Constructor and semantics follow smach_ros's ``ServiceState`` (the package is not available on
this platform), with these differences:

* Every wait is bounded: ``wait_timeout`` for the service to be advertised, ``call_timeout`` for
  the call. Expiry gives ``'aborted'`` with a message in :attr:`ServiceState.last_message`.
* A preempt interrupts a call in flight: the connection is closed, which wakes the blocked
  receive, and ``execute`` returns ``'preempted'``.
* Without a ``response_cb``, a response with an integer field ``result`` (rp_cmd's) is judged:
  ``result == 0`` gives ``'aborted'`` carrying the response's ``message``. Responses without such
  a field keep smach_ros's behaviour (``'succeeded'`` whatever they say).
* ``execute`` never raises (smach 2.5.0 would leave ``is_running()`` true): any error, including
  a ``ServiceException``, gives ``'aborted'`` with the reason.
* ``request_key``, ``request_slots`` and a ``request_cb``'s return value shape the request of
  one execute only; upstream stored them into the state, so one execute leaked into the next.
  (The request object handed to ``request_cb`` is still the constructor's one, as upstream.)
* An optional observer hears ``subtask_started`` / ``subtask_ended`` for the timing control.

Speed: calls reuse persistent connections from a module-level pool keyed by (resolved service
name, service class); an idle pooled connection skips the master lookup. Before a pooled
connection is reused, ``poll()`` on its socket must show no event: a service server never sends
unsolicited data, so readability means the peer closed it (e.g. the server restarted) and the
connection is replaced *before* the request is sent. A request is never sent twice. Any error
drops the connection. Deadlines are kept by one shared watchdog thread (a heap of deadlines under
a condition variable) that closes overdue connections.

The module imports without a ROS master; nothing here calls ``init_node``.
"""
from __future__ import annotations

import copy
import heapq
import itertools
import logging
import math
import select
import threading
import time
import traceback
import xmlrpc.client
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import rosgraph
import rospy
import rospy.core
from rospy.impl.tcpros_base import TCPROSTransport, TransportInitError

from tms_ts.smach_compat import smach

__all__ = ["ServiceState", "SubtaskObserver", "call_service", "close_all_connections",
           "pool_stats"]

_log = logging.getLogger("tms_ts.service_state")

# Bound on connecting to a newly found server (TCP connect + TCPROS handshake), seconds.
CONNECT_TIMEOUT = 5.0
# Bound on one master lookup (XML-RPC), seconds.
LOOKUP_TIMEOUT = 2.0
# Polling of the master while a service is not advertised yet: start fast, back off to 0.1 s so a
# preempt is still seen at least every 0.1 s (it is seen at once: the wait is on an Event).
_WAIT_FIRST_POLL = 0.005
_WAIT_MAX_POLL = 0.1
# Idle persistent connections kept per (service, class); extra ones are closed on release.
MAX_IDLE_PER_SERVICE = 16

_INT_TYPES = frozenset(
    ("int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "byte", "char"))
# response class -> (an integer ``result`` field?, a string ``message`` field?), worked out once
_RESULT_FIELDS: dict[type, tuple[bool, bool]] = {}


def _result_fields(resp_cls: type) -> tuple[bool, bool]:
    got = _RESULT_FIELDS.get(resp_cls)
    if got is None:
        types = dict(zip(resp_cls.__slots__, resp_cls._slot_types, strict=True))
        got = (types.get("result") in _INT_TYPES, types.get("message") == "string")
        _RESULT_FIELDS[resp_cls] = got
    return got


class SubtaskObserver(Protocol):
    """What ServiceState calls on its observer (all exceptions from it are logged, not raised)."""

    def subtask_started(self, label: str, request: Any) -> None: ...

    def subtask_ended(self, label: str, outcome: str, message: str, duration: float) -> None: ...


# --------------------------------------------------------------------------------------------
# Connections and their pool


class _Connection:
    """One persistent TCPROS connection, wrapped in a persistent rospy.ServiceProxy.

    rospy's persistent ServiceProxy keeps its TCPROSTransport in ``proxy.transport`` and reuses it
    on every ``call``; ``TCPROSTransport.close()`` does ``socket.shutdown(SHUT_RDWR)``, which
    wakes a thread blocked in ``recv`` on it, so any thread may close a connection in use.
    """

    __slots__ = ("key", "proxy", "closed", "timed_out", "__weakref__")

    def __init__(self, key: tuple, resolved_name: str, spec: type) -> None:
        self.key = key
        self.proxy = rospy.ServiceProxy(resolved_name, spec, persistent=True)
        self.closed = False
        self.timed_out = False  # set by the watchdog (under its lock) before it closes us

    def connect(self, uri: str, timeout: float) -> None:
        """Open the TCP connection and do the TCPROS handshake (raises TransportInitError)."""
        host, port = rospy.core.parse_rosrpc_uri(uri)
        proxy = self.proxy
        transport = TCPROSTransport(proxy.protocol, proxy.resolved_name)
        transport.buff_size = proxy.buff_size
        # Publish the transport before connecting so a preempt or the watchdog can close it
        # during the handshake (the TCP connect itself is bounded by ``timeout``).
        proxy.transport = transport
        try:
            transport.connect(host, port, uri, timeout=timeout)
        except BaseException:
            sock = transport.socket
            if sock is not None:  # close() is a no-op once done; do not leak the socket
                try:
                    sock.close()
                except OSError:
                    pass
            raise
        if self.closed or transport.done:
            raise TransportInitError("connection closed during the handshake")
        with _POOL_LOCK:
            _LIVE.add(self)

    def usable(self) -> bool:
        """True if the connection is open and its peer has not closed it (no pending event)."""
        if self.closed:
            return False
        transport = self.proxy.transport
        if transport is None or transport.done:
            return False
        sock = transport.socket
        if sock is None:
            return False
        try:
            poller = select.poll()
            poller.register(sock, select.POLLIN | select.POLLPRI)
            return not poller.poll(0)
        except (OSError, ValueError):
            return False

    def close(self) -> None:
        """Close the connection; safe from any thread, idempotent."""
        self.closed = True
        transport = self.proxy.transport
        if transport is not None:
            try:
                transport.close()
            except Exception:  # noqa: BLE001 - closing must never fail the caller
                pass
        with _POOL_LOCK:
            _LIVE.discard(self)


_POOL_LOCK = threading.Lock()
_IDLE: dict[tuple, list[_Connection]] = {}
_LIVE: set[_Connection] = set()  # every open connection, idle or in use
_STATS = {"created": 0, "reused": 0, "stale": 0, "dropped": 0}


def _acquire(key: tuple) -> _Connection | None:
    """An idle pooled connection for ``key`` whose peer is still there, or None."""
    while True:
        with _POOL_LOCK:
            idle = _IDLE.get(key)
            if not idle:
                return None
            conn = idle.pop()  # LIFO: the most recently used connection is the warmest
        usable = conn.usable()
        with _POOL_LOCK:
            _STATS["reused" if usable else "stale"] += 1
        if usable:
            return conn
        conn.close()  # the server went away or restarted since the last call


def _release(conn: _Connection) -> None:
    with _POOL_LOCK:
        if conn in _LIVE:
            idle = _IDLE.setdefault(conn.key, [])
            if len(idle) < MAX_IDLE_PER_SERVICE:
                idle.append(conn)
                return
    conn.close()


def _drop(conn: _Connection) -> None:
    with _POOL_LOCK:
        _STATS["dropped"] += 1
    conn.close()


def close_all_connections() -> int:
    """Close every pooled and in-use connection (calls in flight then abort); return how many."""
    with _POOL_LOCK:
        conns = list(_LIVE)
        _IDLE.clear()
    for conn in conns:
        conn.close()
    return len(conns)


def pool_stats() -> dict[str, int]:
    """Counters of the connection pool (created, reused, stale, dropped, idle, live)."""
    with _POOL_LOCK:
        stats = dict(_STATS)
        stats["idle"] = sum(len(v) for v in _IDLE.values())
        stats["live"] = len(_LIVE)
    return stats


# --------------------------------------------------------------------------------------------
# The shared watchdog


class _Watchdog:
    """One daemon thread closing connections whose deadline passed.

    Entries are ``[deadline, seq, conn]``; cancel and fire both set ``conn`` to None under the
    lock, so exactly one of them wins. Cancelled entries stay in the heap until they reach the
    top or a compaction, which keeps ``cancel`` O(1).
    """

    def __init__(self) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._heap: list[list] = []
        self._cancelled = 0
        self._seq = itertools.count()
        self._thread: threading.Thread | None = None

    def add(self, deadline: float, conn: _Connection) -> list:
        entry = [deadline, next(self._seq), conn]
        with self._cond:
            if self._thread is None:
                self._thread = threading.Thread(
                    target=self._run, name="tms_ts-service-watchdog", daemon=True)
                self._thread.start()
            # Wake the thread only if it sleeps past the new deadline.
            wake = not self._heap or deadline < self._heap[0][0]
            heapq.heappush(self._heap, entry)
            if wake:
                self._cond.notify()
        return entry

    def cancel(self, entry: list) -> bool:
        """Withdraw a deadline; False if the watchdog already fired it."""
        with self._cond:
            if entry[2] is None:
                return False
            entry[2] = None
            self._cancelled += 1
            if self._cancelled > 512 and 2 * self._cancelled > len(self._heap):
                self._heap = [e for e in self._heap if e[2] is not None]
                heapq.heapify(self._heap)
                self._cancelled = 0
        return True

    def _run(self) -> None:
        while True:
            with self._cond:
                while True:
                    heap = self._heap
                    while heap and heap[0][2] is None:
                        heapq.heappop(heap)
                        self._cancelled -= 1
                    if not heap:
                        self._cond.wait()
                        continue
                    delay = heap[0][0] - time.monotonic()
                    if delay <= 0:
                        break
                    self._cond.wait(delay)
                entry = heapq.heappop(self._heap)
                conn = entry[2]
                entry[2] = None
                conn.timed_out = True
            try:
                conn.close()
            except Exception:  # noqa: BLE001 - the watchdog must survive anything
                _log.exception("watchdog failed to close a connection")

    def pending(self) -> int:
        """Deadlines not yet cancelled or fired (for tests)."""
        with self._cond:
            return sum(1 for e in self._heap if e[2] is not None)


_WATCHDOG = _Watchdog()


# --------------------------------------------------------------------------------------------
# Master lookup with a bounded XML-RPC call


class _TimeoutTransport(xmlrpc.client.Transport):
    def __init__(self, timeout: float) -> None:
        super().__init__()
        self._timeout = timeout

    def make_connection(self, host):  # noqa: ANN001, ANN201 - xmlrpc.client signature
        conn = super().make_connection(host)
        conn.timeout = self._timeout
        return conn


def _lookup_service(resolved_name: str, timeout: float) -> tuple[str | None, str]:
    """(URI, '') of the service, or (None, why not)."""
    try:
        with xmlrpc.client.ServerProxy(rosgraph.get_master_uri(),
                                       transport=_TimeoutTransport(timeout)) as master:
            code, msg, uri = master.lookupService(rospy.get_caller_id(), resolved_name)
    except (OSError, xmlrpc.client.Error) as exc:
        return None, f"ROS master unreachable: {exc}"
    if code != 1 or not uri:
        return None, f"not advertised ({msg})"
    return uri, ""


# --------------------------------------------------------------------------------------------
# The state


class _Preempted(Exception):
    pass


def _is_callable_or_none(cb: object) -> bool:
    return cb is None or callable(cb)


def _fmt_seconds(value: float) -> str:
    return f"{value} s wall"  # the state's own bounds are wall time (a sim may stop)


class ServiceState(smach.State):
    """Call ``service_name`` (of type ``service_spec``) once per execute.

    Outcomes: ``succeeded``, ``aborted``, ``preempted`` plus ``outcomes`` and those of a
    ``@smach.cb_interface``-decorated ``response_cb``. See the module docstring for the
    differences from smach_ros. After each execute, :attr:`last_message` says why it aborted or
    was preempted (``''`` on success) and :attr:`last_response` holds the response (or None).
    When one instance runs in several threads at once these two attributes are last-writer-wins.

    Extras (keyword-only):

    * ``wait_timeout`` (s, None = forever): bound on waiting for the service to be advertised
      (and for connecting to it); a preempt ends the wait at once.
    * ``call_timeout`` (s, None = none): deadline on the request/response exchange; on expiry the
      connection is closed and the outcome is ``'aborted'``. Connecting to a newly found server
      is bounded by ``min(call_timeout, CONNECT_TIMEOUT)``.
    * ``observer``: ``observer.subtask_started(label, request)`` is called once the request is
      built, before waiting for and calling the service; ``observer.subtask_ended(label,
      outcome, message, duration)`` exactly once per execute on every path, also the ones that
      end before ``subtask_started`` (preempted before the start, no valid request).
      ``duration`` is seconds since execute began. Observer exceptions are logged, not raised.
    * ``label`` (default: ``service_name``): the name given to the observer and in log lines.
    """

    def __init__(
        self,
        service_name: str,
        service_spec: type,
        request: Any = None,
        request_cb: Callable | None = None,
        request_cb_args: Sequence = [],  # noqa: B006 - smach_ros's signature; never mutated
        request_cb_kwargs: dict = {},  # noqa: B006
        request_key: str | None = None,
        request_slots: Sequence[str] = [],  # noqa: B006
        response_cb: Callable | None = None,
        response_cb_args: Sequence = [],  # noqa: B006
        response_cb_kwargs: dict = {},  # noqa: B006
        response_key: str | None = None,
        response_slots: Sequence[str] = [],  # noqa: B006
        input_keys: Sequence[str] = [],  # noqa: B006
        output_keys: Sequence[str] = [],  # noqa: B006
        outcomes: Sequence[str] = [],  # noqa: B006
        *,
        wait_timeout: float | None = 5.0,
        call_timeout: float | None = 60.0,
        observer: SubtaskObserver | None = None,
        label: str | None = None,
    ) -> None:
        smach.State.__init__(self, outcomes=["succeeded", "aborted", "preempted"])
        if not isinstance(service_name, str) or not service_name:
            raise smach.InvalidStateError(
                f"ServiceState: service_name must be a non-empty string, got {service_name!r}")
        req_cls = getattr(service_spec, "_request_class", None)
        resp_cls = getattr(service_spec, "_response_class", None)
        if req_cls is None or resp_cls is None:
            raise smach.InvalidStateError(
                f"ServiceState '{service_name}': service_spec {service_spec!r} is not a "
                "generated service class")
        for what, cb in (("request_cb", request_cb), ("response_cb", response_cb)):
            if not _is_callable_or_none(cb):
                raise smach.InvalidStateError(
                    f"ServiceState '{service_name}': {what} {cb!r} is not callable")
        for what, value in (("wait_timeout", wait_timeout), ("call_timeout", call_timeout)):
            if value is not None and (not isinstance(value, int | float) or math.isnan(value)
                                      or value < 0):
                raise smach.InvalidStateError(
                    f"ServiceState '{service_name}': {what} must be None or a number >= 0 "
                    f"seconds, got {value!r}")
        for what, slots, cls in (("request_slots", request_slots, req_cls),
                                 ("response_slots", response_slots, resp_cls)):
            for slot in slots:
                if slot not in cls.__slots__:
                    raise smach.InvalidStateError(
                        f"ServiceState '{service_name}': {what} names '{slot}', which is not a "
                        f"field of {cls._type} (fields: {', '.join(cls.__slots__)})")
        if request is not None and getattr(request, "_type", None) != req_cls._type:
            raise smach.InvalidStateError(
                f"ServiceState '{service_name}': request must be a {req_cls._type}, "
                f"got {type(request).__name__}")

        self._service_name = service_name
        self._service_spec = service_spec
        self._request = request if request is not None else req_cls()
        self._request_slots = list(request_slots)
        self._request_key = request_key
        self._request_cb = request_cb
        self._request_cb_args = request_cb_args
        self._request_cb_kwargs = request_cb_kwargs
        self._response_cb = response_cb
        self._response_cb_args = response_cb_args
        self._response_cb_kwargs = response_cb_kwargs
        self._response_key = response_key
        self._response_slots = list(response_slots)

        # Userdata interface, registered as smach_ros does.
        if smach.has_smach_interface(request_cb):
            self._request_cb_input_keys = list(request_cb.get_registered_input_keys())
            self._request_cb_output_keys = list(request_cb.get_registered_output_keys())
            self.register_input_keys(self._request_cb_input_keys)
            self.register_output_keys(self._request_cb_output_keys)
        else:
            self._request_cb_input_keys = list(input_keys)
            self._request_cb_output_keys = list(output_keys)
        # (each register_* makes a new set: a task's build makes thousands of states, so
        # nothing is registered that is empty)
        if request_key is not None:
            self.register_input_keys([request_key])
        if self._request_slots:
            self.register_input_keys(self._request_slots)
        if smach.has_smach_interface(response_cb):
            self._response_cb_input_keys = list(response_cb.get_registered_input_keys())
            self._response_cb_output_keys = list(response_cb.get_registered_output_keys())
            self.register_input_keys(self._response_cb_input_keys)
            self.register_output_keys(self._response_cb_output_keys)
            self.register_outcomes(response_cb.get_registered_outcomes())
        else:
            self._response_cb_input_keys = list(input_keys)
            self._response_cb_output_keys = list(output_keys)
        if input_keys:
            self.register_input_keys(list(input_keys))
        if output_keys:
            self.register_output_keys(list(output_keys))
        if outcomes:
            self.register_outcomes(list(outcomes))
        if response_key is not None:
            self.register_output_keys([response_key])
        if self._response_slots:
            self.register_output_keys(self._response_slots)

        # Judge responses that carry an integer ``result`` (rp_cmd) when no response_cb does.
        int_result, self._has_message = _result_fields(resp_cls)
        self._judge_result = response_cb is None and int_result

        self.wait_timeout = None if wait_timeout is None else float(wait_timeout)
        self.call_timeout = None if call_timeout is None else float(call_timeout)
        self.observer = observer
        self.label = label if label is not None else service_name
        self.last_message = ""
        self.last_response: Any = None

        self._lock = threading.Lock()
        self._inflight: set[_Connection] = set()
        # made when a wait first needs it (a third of this constructor's time otherwise)
        self._preempt_event: threading.Event | None = None
        self._abort_reason = ""
        self._resolved: tuple[str, str] | None = None  # (caller id, resolved name)

    # -- preemption ---------------------------------------------------------------------------

    def request_preempt(self) -> None:
        """Flag the preempt and close any connection in use, which ends a call in flight."""
        smach.State.request_preempt(self)
        with self._lock:
            event = self._preempt_event
            conns = list(self._inflight)
        if event is not None:
            event.set()
        for conn in conns:
            conn.close()

    def abort(self, reason: str) -> None:
        """End the execute in progress (or the next one) ``'aborted'`` with ``reason``: a
        preempt whose outcome is an abort, for deadlines. A response already received wins."""
        self._abort_reason = reason or "aborted"
        self.request_preempt()

    def service_preempt(self) -> None:
        smach.State.service_preempt(self)
        event = self._preempt_event
        if event is not None:
            event.clear()

    def recall_preempt(self) -> None:
        smach.State.recall_preempt(self)
        event = self._preempt_event
        if event is not None:
            event.clear()

    def _wait_event(self) -> threading.Event:
        """The event a preempt sets, made on first use; set if a preempt is pending (a
        request_preempt reads it after flagging, under the same lock, so none is lost)."""
        with self._lock:
            if self._preempt_event is None:
                self._preempt_event = threading.Event()
                if self._preempt_requested:
                    self._preempt_event.set()
            return self._preempt_event

    # -- execution ----------------------------------------------------------------------------

    def execute(self, ud: Any) -> str:
        """Run one call; returns an outcome and never raises (see module docstring)."""
        t0 = time.monotonic()
        try:
            outcome, message, response = self._execute(ud)
        except Exception as exc:  # noqa: BLE001 - smach would leave is_running() true
            outcome, message, response = "aborted", f"internal error: {exc!r}", None
            _log.error("ServiceState %s: %s\n%s", self.label, message, traceback.format_exc())
        reason = self._abort_reason
        if reason:
            self._abort_reason = ""
            if outcome != "succeeded":
                outcome, message = "aborted", reason
            self.service_preempt()
        self.last_message = message
        self.last_response = response
        if message:
            rospy.logwarn("%s (%s): %s -> %s", self.label, self._service_name, message, outcome)
        if self.observer is not None:
            try:
                self.observer.subtask_ended(self.label, outcome, message, time.monotonic() - t0)
            except Exception:  # noqa: BLE001 - an observer must not break the state
                _log.exception("observer.subtask_ended failed for %s", self.label)
        return outcome

    def _resolved_name(self) -> str:
        caller = rospy.get_caller_id()
        cached = self._resolved
        if cached is None or cached[0] != caller:  # init_node may change the namespace
            cached = (caller, rospy.resolve_name(self._service_name))
            self._resolved = cached
        return cached[1]

    def _execute(self, ud: Any) -> tuple[str, str, Any]:
        if self.preempt_requested():
            self.service_preempt()
            return "preempted", "preempted before the call", None

        request, error = self._build_request(ud)
        if error:
            return "aborted", error, None

        if self.observer is not None:
            try:
                self.observer.subtask_started(self.label, request)
            except Exception:  # noqa: BLE001 - an observer must not break the state
                _log.exception("observer.subtask_started failed for %s", self.label)

        name = self._resolved_name()
        key = (name, self._service_spec)
        conn = _acquire(key)
        if conn is None:
            conn, outcome, message = self._wait_and_connect(key, name)
            if conn is None:
                return outcome, message, None

        response = None
        error_text = ""
        entry = None
        if self.call_timeout is not None:
            entry = _WATCHDOG.add(time.monotonic() + self.call_timeout, conn)
        with self._lock:
            self._inflight.add(conn)
        try:
            if self._preempt_requested:
                conn.close()
                raise _Preempted
            response = conn.proxy.call(request)
        except _Preempted:
            pass
        except rospy.ServiceException as exc:
            error_text = str(exc)
        except Exception as exc:  # noqa: BLE001 - a bad request type, serialization, shutdown
            error_text = f"{type(exc).__name__}: {exc}"
        finally:
            with self._lock:
                self._inflight.discard(conn)
            fired = entry is not None and not _WATCHDOG.cancel(entry)
            if response is not None and not fired and not conn.closed:
                _release(conn)
            else:
                _drop(conn)

        if response is None:
            if conn.timed_out:
                return ("aborted", f"service {name} call exceeded its "
                        f"{_fmt_seconds(self.call_timeout)} deadline", None)
            if self._preempt_requested:
                self.service_preempt()
                return "preempted", f"preempted during the call to {name}", None
            return "aborted", f"service {name} call failed: {error_text}", None
        return self._handle_response(ud, name, response)

    def _build_request(self, ud: Any) -> tuple[Any, str]:
        request = self._request
        if self._request_key is not None:
            if self._request_key not in ud:
                return None, (f"request key '{self._request_key}' not in userdata "
                              f"(keys: {sorted(ud.keys())})")
            request = ud[self._request_key]
        if self._request_slots:
            if request is self._request:  # do not write one execute's slots into the template
                request = copy.copy(request)
            for slot in self._request_slots:
                if slot not in ud:
                    return None, (f"request slot '{slot}' not in userdata "
                                  f"(keys: {sorted(ud.keys())})")
                setattr(request, slot, ud[slot])
        if self._request_cb is not None:
            try:
                update = self._request_cb(
                    smach.Remapper(ud, self._request_cb_input_keys,
                                   self._request_cb_output_keys, {}),
                    request, *self._request_cb_args, **self._request_cb_kwargs)
            except Exception as exc:  # noqa: BLE001 - user code
                return None, f"request_cb raised {type(exc).__name__}: {exc}"
            if update is not None:
                request = update
        if request is None:
            return None, "no request to send"
        return request, ""

    def _wait_and_connect(self, key: tuple, name: str) -> tuple[_Connection | None, str, str]:
        """Wait (bounded, preemptible) until ``name`` is advertised and connect to it."""
        start = time.monotonic()
        deadline = math.inf if self.wait_timeout is None else start + self.wait_timeout
        poll = _WAIT_FIRST_POLL
        why = ""
        while True:
            if self._preempt_requested:
                self.service_preempt()
                return None, "preempted", f"preempted while waiting for service {name}"
            if rospy.is_shutdown():
                return None, "aborted", f"node shutting down while waiting for service {name}"
            remaining = deadline - time.monotonic()
            uri, why = _lookup_service(name, max(0.05, min(LOOKUP_TIMEOUT, remaining)))
            if uri is not None:
                conn, why, fatal = self._connect(key, name, uri)
                if conn is not None:
                    return conn, "", ""
                if self._preempt_requested:
                    continue  # reported at the top of the loop
                if fatal:
                    return None, "aborted", f"cannot connect to service {name}: {why}"
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                message = (f"service {name} not available within "
                           f"{_fmt_seconds(self.wait_timeout)}")
                if uri is not None or why.startswith("ROS master"):  # not just unadvertised
                    message += f" ({why})"
                return None, "aborted", message
            self._wait_event().wait(min(poll, remaining))
            poll = min(poll * 2, _WAIT_MAX_POLL)

    def _connect(self, key: tuple, name: str, uri: str) -> tuple[_Connection | None, str, bool]:
        """(connection, '', False) or (None, why, fatal?) for one connection attempt."""
        conn = _Connection(key, name, self._service_spec)
        limit = CONNECT_TIMEOUT if self.call_timeout is None else min(
            CONNECT_TIMEOUT, self.call_timeout)
        entry = _WATCHDOG.add(time.monotonic() + limit, conn)
        with self._lock:
            self._inflight.add(conn)
        try:
            if self._preempt_requested:
                raise _Preempted
            conn.connect(uri, timeout=max(limit, 0.001))
        except _Preempted:
            conn.close()
            return None, "preempted", False
        except Exception as exc:  # noqa: BLE001 - TransportInitError, socket errors
            conn.close()
            if conn.timed_out:
                return None, f"handshake with {uri} exceeded {_fmt_seconds(limit)}", False
            text = str(exc)
            # A different service type (md5sum mismatch) cannot get better by retrying. Refused
            # or reset connections and "not a provider" (the server is just re-advertising) are
            # retried until wait_timeout.
            return None, text, "md5sum" in text
        finally:
            with self._lock:
                self._inflight.discard(conn)
            _WATCHDOG.cancel(entry)
        with _POOL_LOCK:
            _STATS["created"] += 1
        return conn, "", False

    def _handle_response(self, ud: Any, name: str, response: Any) -> tuple[str, str, Any]:
        outcome = None
        if self._response_cb is not None:
            try:
                outcome = self._response_cb(
                    smach.Remapper(ud, self._response_cb_input_keys,
                                   self._response_cb_output_keys, {}),
                    response, *self._response_cb_args, **self._response_cb_kwargs)
            except Exception as exc:  # noqa: BLE001 - user code
                return "aborted", f"response_cb raised {type(exc).__name__}: {exc}", response
            if outcome is not None and outcome not in self._outcomes:
                return ("aborted", f"response_cb returned unregistered outcome {outcome!r} "
                        f"(registered: {sorted(self._outcomes)})", response)
        if self._response_key is not None:
            ud[self._response_key] = response
        for slot in self._response_slots:
            ud[slot] = getattr(response, slot)
        if outcome is not None:
            return outcome, "", response
        if self._judge_result and response.result == 0:
            text = response.message if self._has_message else ""
            return "aborted", text or f"service {name} returned result 0", response
        return "succeeded", "", response


def _any_response(ud: Any, response: Any) -> str:
    return "succeeded"


def call_service(service_name: str, service_spec: type, request: Any, *,
                 wait_timeout: float = 5.0, call_timeout: float = 10.0) -> Any:
    """One call of a service through the same pool, bounds and error handling as a
    ServiceState (an idle pooled connection skips the master lookup); returns the response
    whatever it says, or raises RuntimeError with the reason (not advertised within
    ``wait_timeout``, no answer within ``call_timeout``, connection or server errors)."""
    state = ServiceState(service_name, service_spec, request=request, response_cb=_any_response,
                         wait_timeout=wait_timeout, call_timeout=call_timeout)
    state.execute(None)
    if state.last_response is None:
        raise RuntimeError(state.last_message or f"service {service_name} call failed")
    return state.last_response
