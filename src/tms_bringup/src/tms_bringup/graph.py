"""Registrations that dead nodes left at the master, and dropping them.

A node killed without shutting down (SIGKILL, a crash, a lost host) stays registered at the
master. When a node of the same name registers later (a respawn, the next bringup), the master
sends "shutdown" to the old node's XML-RPC address, and if the OS has since given that port to
another node, that other node exits. Dropping the dead node's registrations first prevents it.
"""
from __future__ import annotations

import http.client
import xmlrpc.client
from concurrent.futures import ThreadPoolExecutor

import rosgraph
import rosnode

from tms_db.links import bounded_proxy

__all__ = ["bounded_proxy", "forget_stale_nodes", "stale_nodes"]

_CALLER = "/tms_bringup_graph"


def _answers_as(name: str, api: str, timeout: float) -> bool:
    """True if the node at ``api`` is alive and, as far as it can tell us, is ``name``.

    rospy nodes answer ``getName``; roscpp nodes (rosout, rosbag) do not have it (an XML-RPC
    fault), so for them a ``getPid`` answer is all we can check.
    """
    proxy = bounded_proxy(api, timeout)
    try:
        code, _, answered = proxy.getName(_CALLER)
        return code == 1 and answered == name
    except xmlrpc.client.Fault:
        pass  # no getName: a roscpp node
    except (OSError, xmlrpc.client.Error, http.client.HTTPException):
        return False
    try:
        code, _, _ = proxy.getPid(_CALLER)
    except (OSError, xmlrpc.client.Error, http.client.HTTPException):
        return False
    return code == 1


def stale_nodes(master: rosgraph.Master | None = None, timeout: float = 1.0,
                names: list[str] | None = None) -> list[str]:
    """Registered nodes (all, or those in ``names``) whose address does not answer as them."""
    master = master or rosgraph.Master(_CALLER)
    if names is None:
        pubs, subs, srvs = master.getSystemState()
        names = sorted({n for _, nodes in (*pubs, *subs, *srvs) for n in nodes})
    apis = {}
    for name in names:
        try:
            apis[name] = master.lookupNode(name)
        except rosgraph.MasterError:
            continue  # not registered
    if not apis:
        return []
    with ThreadPoolExecutor(max_workers=min(8, len(apis))) as pool:
        alive = dict(zip(apis, pool.map(lambda n: _answers_as(n, apis[n], timeout), apis),
                         strict=True))
    return [n for n, ok in alive.items() if not ok]


def forget_stale_nodes(master: rosgraph.Master | None = None, timeout: float = 1.0,
                       names: list[str] | None = None) -> list[str]:
    """Drop the registrations of every stale node (see :func:`stale_nodes`); return their names.

    Raises OSError / rosgraph.MasterError when the master itself cannot be reached.
    """
    master = master or rosgraph.Master(_CALLER)
    stale = stale_nodes(master, timeout, names)
    if stale:
        rosnode.cleanup_master_blacklist(master, stale)
    return stale
