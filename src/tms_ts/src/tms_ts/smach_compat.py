"""The one place the task scheduler imports SMACH: ``from tms_ts.smach_compat import smach``.

The ``smach`` on this platform is PyPI ``standalone-smach`` 0.0.9, i.e. upstream smach 2.5.0
unchanged. Importing it through this module applies the single compatibility fix it needs on
Python >= 3.9 and documents the defects that remain, so callers know what to avoid.

Fixed here
    * ``Concurrence.execute`` polls ``Thread.isAlive()``, removed in Python 3.9: it raises
      ``AttributeError`` after the children ran. We alias ``threading.Thread.isAlive`` to
      ``is_alive`` (only when missing) before importing smach.

Known defects of smach 2.5.0 that remain (read from its source)
    * An empty ``Concurrence`` hangs forever: ``execute`` waits on a condition without timeout
      that only a finishing child notifies. :func:`empty_concurrences` finds such containers before
      they run.
    * A concurrent child that returns ``None``, or a ``child_termination_cb`` that raises, raises in
      the worker thread without notifying the condition: the Concurrence hangs too.
    * When a state raises inside ``StateMachine.execute``, the exception skips the reset of
      ``_is_running``: ``is_running()`` stays true forever. ``tms_ts.service_state.ServiceState``
      therefore never raises out of ``execute``.
    * ``StateMachine.execute`` returns ``None`` (after only a log line) when its consistency check
      fails, instead of raising.
    * After the last concurrent child finishes, ``Concurrence`` polls thread liveness with
      ``wait(0.1)`` while nothing notifies again: if the child thread has not quite exited at the
      first check, the container adds up to 0.1 s of latency.
    * ``CBInterface`` (``@smach.cb_interface``) drops ``io_keys`` (the result of ``set.union`` is
      discarded); declare such keys as both ``input_keys`` and ``output_keys``.
    * The default loggers ``print`` every transition to stdout; route them with
      :func:`route_smach_logs_to_rospy` (info chatter as debug) or
      :func:`route_smach_logs_to_logging`.

A defect of rospy (Debian's noetic) handled here
    * Every ``rospy.loginfo``/``logwarn``/``logerr`` looks up the parameter
      ``/rosout_disable_topics_generation`` with ``get_param_cached``, which caches nothing
      while the parameter is unset (ros/ros_comm#2337): each log line is an XML-RPC round trip
      to the master, ~1 ms here and a load on the master. :func:`cache_rosout_flag` (applied by
      :func:`route_smach_logs_to_rospy` once the node is initialised) puts its default in the
      cache; the subscription the first lookup made keeps the cache current if it is set later.
    * The wheel installs a stray top-level package named ``tests`` into site-packages, so a
      project's own ``tests/`` directory must not be imported as a package called ``tests``.
"""
from __future__ import annotations

import logging
import threading

# Must run before smach is imported anywhere: Concurrence looks the method up at call time, but
# keeping the alias next to the only import makes the dependency explicit.
if not hasattr(threading.Thread, "isAlive"):
    threading.Thread.isAlive = threading.Thread.is_alive  # type: ignore[attr-defined]

import smach  # noqa: E402

__all__ = ["smach", "cache_rosout_flag", "route_smach_logs_to_rospy",
           "route_smach_logs_to_logging", "empty_concurrences"]

ROSOUT_FLAG = "/rosout_disable_topics_generation"


def route_smach_logs_to_rospy(info_as_debug: bool = True) -> None:
    """Send smach's log calls to rospy (``/rosout``): warnings and errors as they are, its
    per-transition info chatter ("State machine transitioning ...") as debug.

    A run's subtask events already say every start and end, and at info each transition cost
    ~1 ms (a ``/rosout`` message, a console line and, unless :func:`cache_rosout_flag` ran, a
    master lookup), against ~0.05 ms for a whole pooled ServiceState call. ``info_as_debug=False``
    keeps smach's info lines at info. Called after ``rospy.init_node``, this also applies
    :func:`cache_rosout_flag`.
    """
    import rospy  # lazy: this module stays importable without ROS

    # rospy.logX(text) is logging.getLogger("rosout").X(text) plus a logger lookup under the
    # logging module's lock a call; smach logs a few lines a transition, so they go straight
    # to rospy's logger (same records, handlers and /rosout; a dropped debug line costs ~0.3 us)
    log = logging.getLogger("rosout")
    info = log.debug if info_as_debug else log.info
    smach.set_loggers(info, log.warning, log.debug, log.error)
    if rospy.core.is_initialized():
        cache_rosout_flag()


def cache_rosout_flag() -> bool:
    """Make rospy's log calls stop asking the master for ``/rosout_disable_topics_generation``
    (see the module docstring). Needs an initialised node; returns True if the cache was
    filled here, False if it already held a value. A master that cannot be asked leaves the
    cache as it was (rospy asks again at the next log line, as it would anyway)."""
    import rospy
    from rospy.impl import paramserver

    try:
        rospy.get_param_cached(ROSOUT_FLAG)  # subscribes: later changes reach the cache
        return False  # set on the master: cached by rospy itself
    except KeyError:
        pass  # unset: the cache holds rospy's "subscribed, no value" marker, an empty dict
    except Exception:  # noqa: BLE001 - master unreachable: nothing to cache
        return False
    cache = paramserver.get_param_server_cache()
    with cache.lock:  # a paramUpdate that arrived meanwhile has a real value: keep it
        tree = cache.d
        name = ROSOUT_FLAG.strip("/")
        if isinstance(tree, dict) and tree.get(name) == {}:
            tree[name] = False  # rospy's default for the unset parameter
            return True
    return False


def route_smach_logs_to_logging(logger: logging.Logger | None = None) -> None:
    """Send smach's log calls to a standard :mod:`logging` logger (default ``"smach"``)."""
    log = logger if logger is not None else logging.getLogger("smach")
    smach.set_loggers(log.info, log.warning, log.debug, log.error)


def empty_concurrences(container: smach.State, path: str = "") -> list[str]:
    """Paths (``/``-joined labels) of every ``Concurrence`` without children in ``container``.

    smach 2.5.0 hangs forever executing such a container; callers should refuse to run it.
    The container itself is reported as ``path`` (``""`` at the top).
    """
    found: list[str] = []
    if isinstance(container, smach.Concurrence) and not container.get_children():
        found.append(path or "/")
    if isinstance(container, smach.Container):
        for label, child in container.get_children().items():
            found.extend(empty_concurrences(child, f"{path}/{label}"))
    return found
