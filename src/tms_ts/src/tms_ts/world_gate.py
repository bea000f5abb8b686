"""The task scheduler's readiness gate: serve only once the DB holds the world that is there.

A simulator's room starts over from its scenario at every start, while the DB (a file that
persists) keeps the last run's dynamic state: a request served before the simulator has put its
room into the DB is planned in a world that is gone ("object 7001 is not placed: it is held by
1001"). So, with ``~world_topic`` set (``tms_sim.launch`` sets it to ``/tms_sim/world_ready``),
``tms_ts_master`` advertises its services only after a ``tms_msg_db/WorldState`` arrived on it
(latched: a scheduler respawned later hears the current one at once), waiting at most
``~world_timeout`` wall seconds; past that it logs an error and serves anyway (the DB may then not
follow the room). ``~world_topic`` "" (``tms_ts.launch``: real robots, your own planning) serves at
once. Journal recovery waits with the services: queued runs continue in the new world.

:func:`gate_params` and :func:`describe` are this ROS-free core; the wait itself is
``tms_ts.node.wait_for_world``.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

__all__ = ["DEFAULT_TIMEOUT", "describe", "gate_params"]

DEFAULT_TIMEOUT = 60.0  # wall s: the simulator builds its room first (a fleet of 50 takes long)


def gate_params(get_param: Callable[[str, Any], Any]) -> tuple[str, float]:
    """(topic, timeout) from ``~world_topic`` and ``~world_timeout``; ValueError naming the
    parameter and its value if one is unusable."""
    topic = get_param("~world_topic", "")
    if not isinstance(topic, str):
        raise ValueError(f"~world_topic = {topic!r} must be a topic name or ''")
    timeout = get_param("~world_timeout", DEFAULT_TIMEOUT)
    try:
        seconds = float(timeout) if not isinstance(timeout, bool | str) else math.nan
    except (TypeError, ValueError, OverflowError):
        seconds = math.nan
    if not (isinstance(timeout, int | float) and math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"~world_timeout = {timeout!r} must be a number of seconds > 0")
    return topic.strip(), seconds


def describe(msg: Any) -> str:
    """One line about a tms_msg_db/WorldState, for the log; TypeError if ``msg`` is none."""
    try:
        epoch, source, reason = msg.epoch, msg.source, msg.reason
        entities, records, stamp = msg.entities, msg.records, msg.header.stamp.to_sec()
    except AttributeError as exc:
        raise TypeError(f"not a tms_msg_db/WorldState: {exc}") from None
    try:
        at = f"{float(stamp):.3f} s"
    except (TypeError, ValueError, OverflowError):
        at = f"{stamp!r}"
    return (f"the DB holds the world: state reset {epoch} by {source or '?'} "
            f"({reason or 'no reason given'}), {entities} entities, {records} current rows, "
            f"at {at}")
