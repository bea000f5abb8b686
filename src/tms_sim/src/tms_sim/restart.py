"""What a respawned simulator bridge takes over from the one before it.

The bridge is the system's clock (``/clock``). A bridge that died and is respawned (the launch
files respawn it) builds its world again from the scenario: robots at their start poses, objects
where the scenario puts them. Its clock must not start again at 0, though: every node on
``use_sim_time`` would see time jump back (rospy raises ROSTimeMovedBackwardsException in sleeps,
deadlines counted in sim time break, sensing would take new poses for old ones).

So the clock continues. The bridge holds a *lease* on the master: the parameter
:data:`CLOCK_PARAM` holds a sim time up to which it may publish; it renews the lease (to now +
``lease``) before reaching it, every ``lease / 2`` s of sim time. A respawned bridge starts its
clock at the lease, so time jumps forward by at most ``lease`` and never back. A bridge that stops
because it was asked to (Ctrl-C, roslaunch shutting down) deletes the parameter, and the Python
bringup deletes it before it starts a system: a fresh system starts at 0.

This module is ROS-free except :func:`forget_stale_registration` (rosgraph/rosnode, imported when
called).
"""
from __future__ import annotations

import math
import sys
import xmlrpc.client
from collections.abc import Callable

CLOCK_PARAM = "/tms_sim/last_time"
LEASE = 2.0  # s of sim time a renewal covers; a restart jumps the clock forward by at most this


def resume_time(value: object) -> float:
    """The sim time a respawned bridge starts its clock at, from :data:`CLOCK_PARAM`'s value;
    ValueError naming the value if it is not a finite number >= 0."""
    # a range, not math.isfinite: that raises OverflowError for an int beyond float64
    if isinstance(value, bool) or not isinstance(value, int | float) or \
            not 0 <= value <= sys.float_info.max:
        raise ValueError(f"{CLOCK_PARAM} = {value!r} is not a sim time (a number >= 0 s)")
    return float(value)


class ClockLease:
    """The bound of the sim time published so far, kept in a store (the master's parameter).

    ``store(bound)`` writes the bound (it may raise OSError or any error of the parameter
    server); :meth:`keep` is called with each time about to be published.
    """

    def __init__(self, store: Callable[[float], None], lease: float = LEASE) -> None:
        if not (isinstance(lease, int | float) and 0 < lease <= sys.float_info.max):
            raise ValueError(f"clock lease {lease!r} must be a positive number of seconds")
        self.store = store
        self.lease = float(lease)
        self.bound = -math.inf
        self.failures = 0  # renewals the store refused (the master away)

    def keep(self, t: float) -> str | None:
        """Renew the lease if ``t`` is within half a lease of the bound; returns the store's
        error message if the renewal failed (then the next call tries again), else None."""
        if t + 0.5 * self.lease < self.bound:
            return None
        new = t + self.lease
        try:
            self.store(new)
        except Exception as exc:  # the master away: keep simulating, try again next time
            self.failures += 1
            return f"{type(exc).__name__}: {exc}"
        self.bound = new
        return None


class _BoundedTransport(xmlrpc.client.Transport):
    """XML-RPC over HTTP with a bound on connect and read."""

    def __init__(self, timeout: float) -> None:
        super().__init__()
        self._timeout = timeout

    def make_connection(self, host):
        conn = super().make_connection(host)
        conn.timeout = self._timeout
        return conn


class MasterParam:
    """One parameter on the ROS master, every call over XML-RPC bounded by ``timeout`` wall s
    (a master that hangs must not hang the simulation). Errors: OSError, xmlrpc.client.Error,
    or RuntimeError with the master's message."""

    def __init__(self, master_uri: str, key: str, caller: str, timeout: float = 1.0) -> None:
        self.key, self.caller = key, caller
        self._proxy = xmlrpc.client.ServerProxy(master_uri, transport=_BoundedTransport(timeout))

    def _call(self, method: str, *args: object) -> object:
        code, msg, value = getattr(self._proxy, method)(self.caller, self.key, *args)
        if code != 1:
            raise RuntimeError(f"{method} {self.key}: {msg}")
        return value

    def get(self) -> object | None:
        """The value, or None if the parameter is not set."""
        if not self._call("hasParam"):
            return None
        return self._call("getParam")

    def set(self, value: object) -> None:
        self._call("setParam", value)

    def delete(self) -> None:
        """Delete the parameter if it is set."""
        if self._call("hasParam"):
            self._call("deleteParam")


def forget_stale_registration(name: str, caller: str, timeout: float = 1.0) -> bool:
    """Drop the master's registrations of node ``name`` if that node no longer answers as
    ``name`` (it was killed). Call before ``init_node`` of a respawned node.

    Without this, the master answers the new registration by sending "shutdown" to the old
    node's XML-RPC address; if the OS has since given that port to another node, that node
    exits. True if something was dropped; False if nothing was registered, the old node is
    alive (the ROS way then replaces it), or the master did not answer.
    """
    import rosgraph
    import rosnode

    name = "/" + name.lstrip("/")
    master = rosgraph.Master(caller)
    try:
        api = master.lookupNode(name)
    except (rosgraph.MasterError, OSError):
        return False
    try:
        code, _, answered = xmlrpc.client.ServerProxy(
            api, transport=_BoundedTransport(timeout)).getName(caller)
        if code == 1 and answered == name:
            return False
    except (OSError, xmlrpc.client.Error):
        pass  # nothing listens there any more (or it hangs): stale
    try:
        rosnode.cleanup_master_blacklist(master, [name])
    except (rosgraph.MasterError, OSError):
        return False
    return True
