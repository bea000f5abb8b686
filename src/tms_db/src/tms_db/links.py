"""Publishers of a topic that have no connection to its subscriber (ROS-free core).

rospy's subscriber connects to a publisher when the master tells it about one, and never again:
once that connection has ended (the publisher closed it, or two publisher updates arriving
together made two connections that each end dropped the other of -- seen in a bringup, which
left the DB without sensing data), the subscriber stays deaf to that publisher until the
master's list of publishers changes. The DB must hear every writer, so its node asks each
publisher of ``tms_db_data`` over the ROS slave API (``getBusInfo``) whether it has a
connection to it, and acts when one has had none for ``grace`` checks in a row.

:func:`linked` reads a ``getBusInfo`` answer; :class:`LinkWatch` counts the misses and says
when to tell the subscriber about the publisher again and when to subscribe again;
:class:`BoundedTransport` / :func:`bounded_proxy` bound each XML-RPC call (the bringup uses them
too: tms_db is the lowest package of the workspace).
"""
from __future__ import annotations

import http.client
import xmlrpc.client
from collections.abc import Iterable, Sequence

__all__ = ["BoundedTransport", "LinkWatch", "bounded_proxy", "linked"]


def linked(bus_info: Iterable[Sequence[object]], topic: str, subscriber: str) -> bool:
    """True if a publisher's bus info has an outgoing connection on ``topic`` to
    ``subscriber`` (a node name); entries are [id, destination, direction, transport, topic,
    connected, ...] as the slave API gives them."""
    for entry in bus_info:
        if not isinstance(entry, list | tuple) or len(entry) < 6:
            continue  # not an entry of the slave API's form
        _, dest, direction, _, name, connected = entry[:6]
        if direction == "o" and name == topic and dest == subscriber and connected:
            return True
    return False


class LinkWatch:
    """Counts, per publisher, the checks in a row that found it without a link.

    After ``grace`` such checks the subscriber should be told about it again (a publisher
    update naming it: rospy then connects to it, its other connections untouched); after
    ``2 * grace`` checks, with that not having helped, it should subscribe again.
    """

    def __init__(self, grace: int = 2) -> None:
        if grace < 1:
            raise ValueError(f"grace must be at least 1 check, got {grace}")
        self.grace = grace
        self._misses: dict[str, int] = {}

    def update(self, unlinked: Iterable[str]) -> tuple[list[str], list[str]]:
        """One check's publishers without a link (the others were linked, or did not answer
        and are not counted). Returns (to connect again, to subscribe again for), sorted."""
        self._misses = {p: self._misses.get(p, 0) + 1 for p in set(unlinked)}
        nudge = sorted(p for p, n in self._misses.items() if n == self.grace)
        again = sorted(p for p, n in self._misses.items() if n >= 2 * self.grace)
        return nudge, again

    def reset(self) -> None:
        """Forget the counts (after subscribing again)."""
        self._misses.clear()


class BoundedTransport(xmlrpc.client.Transport):
    """XML-RPC over HTTP with a socket timeout: a hung peer costs at most ``timeout`` s."""

    def __init__(self, timeout: float) -> None:
        super().__init__()
        self.timeout = timeout

    def make_connection(self, host: object) -> http.client.HTTPConnection:
        conn = super().make_connection(host)
        conn.timeout = self.timeout
        return conn


def bounded_proxy(uri: str, timeout: float) -> xmlrpc.client.ServerProxy:
    """An XML-RPC proxy to ``uri`` whose every call gives up after ``timeout`` wall seconds.

    TypeError/ValueError for a ``uri`` that is not an http(s) URL string or a ``timeout`` that
    is not a number of seconds in (0, 1e9)."""
    if not isinstance(uri, str):
        raise TypeError(f"bounded_proxy: uri must be a string, got {type(uri).__name__}")
    # checked here, not at the first call: the socket would refuse nan (ValueError) or 1e400
    if isinstance(timeout, bool) or not isinstance(timeout, int | float) or not 0 < timeout < 1e9:
        raise ValueError(f"bounded_proxy: timeout must be seconds in (0, 1e9), got {timeout!r}")
    try:
        return xmlrpc.client.ServerProxy(uri, transport=BoundedTransport(timeout))
    except OSError as exc:  # xmlrpc's "unsupported XML-RPC protocol" for another scheme
        raise ValueError(f"bounded_proxy: {uri[:200]!r}: {exc}") from None
