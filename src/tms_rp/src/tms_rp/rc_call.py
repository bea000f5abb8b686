"""Robot planning's calls to the robot controllers (and the simulator bridge): bounded in wall
time, and watched for a server that stops answering.

A motion may take long, so the overall bound of one call (``~rc_timeout``) is generous; a hung
controller (stopped, deadlocked, its host frozen) must not hold a subtask that long. While a
call waits longer than ``probe_after``, the server is probed every ``probe_period``: a TCPROS
probe (a new connection, the handshake header only) that the server's process must answer -- a
stopped process does not, although the kernel still accepts the connection. No answer within
``alive_timeout`` ends the call with "<node> did not answer within N s (hung?)".

Giving up closes the call's connection (a shutdown, which wakes the waiting thread and tells the
server the caller left), and a request not yet sent is never sent: when the server resumes, the
stale request finds its caller gone (tms_rc's leased commands then refuse it) instead of moving
the robot for nobody. A server found hung is probed (``recheck_timeout``, short) before the
next call to it, so a stop sent to a hung controller fails in a fraction of a second instead of
waiting out another ``alive_timeout``.

Probes are shared: one probe per server process (URI) and ``probe_period``, whatever the number
of calls waiting on it (a fleet's base_controller serves every base from one process).
"""
from __future__ import annotations

import io
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any

import rosgraph
import rosgraph.network
import rospy
import rospy.core
from rospy.impl.tcpros_base import TCPROSTransport
from rospy.impl.tcpros_service import TCPROSServiceClient

__all__ = ["RcCallConfig", "call_bounded", "configure", "probe"]


@dataclass
class RcCallConfig:
    """Wall seconds."""

    alive_timeout: float = 3.0  # a probe unanswered this long: the server is hung
    probe_after: float = 1.0  # calls shorter than this are never probed
    probe_period: float = 1.0  # between two probes of one server
    recheck_timeout: float = 0.5  # probe before calling a server found hung
    connect_timeout: float = 10.0  # TCP connect + handshake of the call itself (a hung server
    # is found by the probes first)


CONFIG = RcCallConfig()
_lock = threading.Lock()
_probe_locks: dict[str, threading.Lock] = {}
_probed: dict[str, tuple[float, bool]] = {}  # uri -> (when, answered)
_hung: dict[str, float] = {}  # service -> when it was found not answering


def configure(**values: float) -> RcCallConfig:
    """Set fields of the module's :class:`RcCallConfig` (ValueError naming a bad one)."""
    for name, value in values.items():
        if not hasattr(CONFIG, name):
            raise ValueError(f"rc_call: unknown setting {name!r}")
        value = float(value)
        if not value > 0:
            raise ValueError(f"rc_call: {name} = {value!r} must be > 0 s")
        setattr(CONFIG, name, value)
    return CONFIG


def _lookup(service: str) -> str:
    """The service's rosrpc URI; RuntimeError saying why not (the caller names the service)."""
    try:
        return rosgraph.Master(rospy.get_name()).lookupService(service)
    except rosgraph.MasterError:
        raise RuntimeError("not advertised (is its node running?)") from None
    except OSError as exc:
        raise RuntimeError(f"ROS master unreachable: {exc}") from None


def _provider(service: str) -> str:
    """The name of the node serving ``service`` (for messages), else the service name."""
    try:
        _, _, services = rosgraph.Master(rospy.get_name()).getSystemState()
        for name, nodes in services:
            if name == service and nodes:
                return nodes[0].lstrip("/")
    except Exception:  # noqa: BLE001 - only the message loses the node's name
        pass
    return service


def probe(uri: str, service: str, timeout: float) -> bool:
    """True if the process serving ``uri`` answers a TCPROS probe within ``timeout``; a refused
    connection counts as answered (a dead server is not hung: the call fails on its own)."""
    deadline = time.monotonic() + timeout
    try:
        host, port = rospy.core.parse_rosrpc_uri(uri)
        with socket.create_connection((host, port), timeout) as s:
            s.settimeout(max(0.01, deadline - time.monotonic()))
            rosgraph.network.write_ros_handshake_header(
                s, {"probe": "1", "md5sum": "*", "callerid": rospy.get_caller_id(),
                    "service": service})
            rosgraph.network.read_ros_handshake_header(s, io.BytesIO(), 65536)
        return True
    except TimeoutError:  # socket.timeout is TimeoutError
        return False
    except Exception:  # noqa: BLE001 - refused, reset, a bad header: not a hang
        return True


def _alive(uri: str, service: str, timeout: float, max_age: float) -> bool:
    """A probe's answer, shared by every caller of the same server within ``max_age``."""
    with _lock:
        lock = _probe_locks.setdefault(uri, threading.Lock())
    with lock:
        with _lock:
            seen = _probed.get(uri)
        if seen is not None and time.monotonic() - seen[0] < max_age:
            return seen[1]
        ok = probe(uri, service, timeout)
        with _lock:
            _probed[uri] = (time.monotonic(), ok)
        return ok


class _Call:
    """One request on a connection of its own, which another thread can cut."""

    def __init__(self, service: str, srv_type: Any, request: Any) -> None:
        self.service, self.srv_type, self.request = service, srv_type, request
        self.uri = ""
        self.response: Any = None
        self.error: str = ""
        self._lock = threading.Lock()
        self._cancelled = False
        self._transport: TCPROSTransport | None = None

    def run(self) -> None:
        transport = None
        try:
            self.uri = _lookup(self.service)
            host, port = rospy.core.parse_rosrpc_uri(self.uri)
            transport = TCPROSTransport(TCPROSServiceClient(self.service, self.srv_type),
                                        self.service)
            with self._lock:
                if self._cancelled:
                    return
                self._transport = transport
            transport.connect(host, port, self.uri, timeout=CONFIG.connect_timeout)
            transport.socket.settimeout(None)  # the call itself is bounded by the caller
            with self._lock:
                if self._cancelled:  # given up while connecting: never send it
                    return
            transport.send_message(self.request, 1)
            responses = transport.receive_once()
            if len(responses) != 1:
                raise RuntimeError(f"{len(responses)} responses")
            self.response = responses[0]
        except Exception as exc:  # noqa: BLE001 - reported to the waiting thread
            self.error = str(exc) or type(exc).__name__
        finally:
            if transport is not None:
                transport.close()

    def cancel(self) -> None:
        """Give up: cut the connection (the server sees its caller leave); never send."""
        with self._lock:
            self._cancelled = True
            transport = self._transport
        sock = getattr(transport, "socket", None)
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass


def call_bounded(service: str, srv_type: Any, request: Any, timeout: float) -> Any:
    """Call ``service`` once on a connection of its own, at most ``timeout`` wall seconds, and
    end it early if the server stops answering (see the module docstring); RuntimeError naming
    the service (and its node when hung) on any failure."""
    cfg = CONFIG
    service = rospy.resolve_name(service)
    with _lock:
        since = _hung.get(service)
    if since is not None:  # found hung before: is it back?
        try:
            uri = _lookup(service)
        except RuntimeError as exc:
            raise RuntimeError(f"{service}: {exc}") from None
        if not _alive(uri, service, cfg.recheck_timeout, 0.0):
            raise RuntimeError(f"{service}: {_provider(service)} still not answering (hung for "
                               f"{time.monotonic() - since + cfg.alive_timeout:.1f} s)")
        with _lock:
            _hung.pop(service, None)
    call = _Call(service, srv_type, request)
    worker = threading.Thread(target=call.run, name=f"call {service}", daemon=True)
    start = time.monotonic()
    worker.start()
    deadline = start + timeout
    next_probe = start + min(cfg.probe_after, timeout)
    while True:
        worker.join(max(0.0, min(deadline, next_probe) - time.monotonic()))
        if not worker.is_alive():
            break
        now = time.monotonic()
        if now >= deadline:
            call.cancel()
            raise RuntimeError(f"{service}: no answer within {timeout:g} s")
        if call.uri and not _alive(call.uri, service, cfg.alive_timeout, cfg.probe_period):
            if not worker.is_alive():
                break  # answered while the probe waited
            call.cancel()
            with _lock:
                _hung[service] = time.monotonic()
            raise RuntimeError(f"{service}: {_provider(service)} did not answer within "
                               f"{cfg.alive_timeout:g} s (hung?)")
        next_probe = time.monotonic() + cfg.probe_period
    if call.response is None:
        raise RuntimeError(f"{service}: {call.error or 'no response'}")
    with _lock:
        _hung.pop(service, None)
    return call.response
