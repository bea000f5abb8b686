"""Where ROS listens: loopback unless the user chose an address. Pure Python.

ROS 1 has no authentication: whoever reaches the master or a node's XML-RPC port can call its
services, publish, or shut it down. So the bringup keeps the whole graph on this host unless the
user sets ``ROS_IP`` or ``ROS_HOSTNAME`` (see README, "Across hosts"):

* with neither set, ``ROS_HOSTNAME`` becomes 127.0.0.1, so the master and every rospy node bind
  their XML-RPC and TCPROS servers to loopback (rosgraph's bind address follows it);
* roscpp's XML-RPC server binds to every interface regardless, so for the processes the bringup
  starts (rosout, ``rosbag record``) ``libtms_loopback.so`` is preloaded: it turns a bind to the
  wildcard address into a bind to loopback;
* a ``ROS_MASTER_URI`` on another host with no address of our own is refused: the nodes would
  advertise 127.0.0.1 to a master that cannot reach it.
"""
from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path
from urllib.parse import urlparse

LOOPBACK = "127.0.0.1"
LIBRARY = "libtms_loopback.so"

__all__ = ["LIBRARY", "LOOPBACK", "NetworkError", "configure", "find_library", "is_loopback"]


class NetworkError(ValueError):
    """The ROS network settings contradict each other; the message says what to set."""


def is_loopback(host: str) -> bool:
    """True for localhost, 127.0.0.0/8 and ::1."""
    if not isinstance(host, str):
        raise TypeError(f"a host name is a string, got {type(host).__name__}")
    host = host.strip().strip("[]").lower()
    return host == "localhost" or host.startswith("127.") or host == "::1"


def find_library(env: MutableMapping[str, str] = os.environ) -> Path | None:
    """``libtms_loopback.so`` of the workspace (devel or install space), or None."""
    dirs = [d for d in env.get("LD_LIBRARY_PATH", "").split(":") if d]
    dirs += [str(Path(p) / "lib") for p in env.get("CMAKE_PREFIX_PATH", "").split(":") if p]
    # this file is in <ws>/src/tms_bringup/src/tms_bringup/ when run from the devel space
    dirs.append(str(Path(__file__).resolve().parents[4] / "devel" / "lib"))
    for d in dirs:
        candidate = Path(d) / LIBRARY
        if candidate.is_file():
            return candidate
    return None


def configure(env: MutableMapping[str, str] = os.environ) -> str:
    """Make ``env`` keep ROS on loopback unless the user chose an address; say what was done.

    Raises NetworkError when ROS_MASTER_URI names another host but no address of ours is set.
    """
    chosen = env.get("ROS_IP") or env.get("ROS_HOSTNAME") or ""
    master_host = urlparse(env.get("ROS_MASTER_URI") or f"http://{LOOPBACK}:11311").hostname or ""
    if not chosen:
        if master_host and not is_loopback(master_host):
            raise NetworkError(
                f"ROS_MASTER_URI {env['ROS_MASTER_URI']} is on another host, but neither ROS_IP "
                "nor ROS_HOSTNAME is set: set ROS_IP to this host's address on the network that "
                "host can reach (README, 'Across hosts')")
        env["ROS_HOSTNAME"] = chosen = LOOPBACK
    if not is_loopback(chosen):
        return (f"ROS listens on {chosen} (ROS_IP/ROS_HOSTNAME): reachable from other hosts; "
                "ROS 1 has no authentication, keep that network trusted")
    lib = find_library(env)
    if lib is None:
        return (f"ROS listens on {chosen}; {LIBRARY} not found (run catkin_make): roscpp "
                "nodes (rosout, rosbag) still listen on every interface")
    preload = [p for p in env.get("LD_PRELOAD", "").split(":") if p]
    if str(lib) not in preload:
        env["LD_PRELOAD"] = ":".join([str(lib), *preload])
    return f"ROS listens on loopback only ({chosen}); set ROS_IP to reach other hosts"
