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
      :func:`route_smach_logs_to_rospy` or :func:`route_smach_logs_to_logging`.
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

__all__ = ["smach", "route_smach_logs_to_rospy", "route_smach_logs_to_logging",
           "empty_concurrences"]


def route_smach_logs_to_rospy(info_as_debug: bool = False) -> None:
    """Send smach's log calls to rospy (``/rosout``).

    ``info_as_debug=True`` demotes smach's per-transition info chatter to debug. Use it where
    speed matters: measured here, info-level routing costs about 1 ms per StateMachine transition
    (a ``/rosout`` message and a console line each), against ~0.05 ms for a whole pooled
    ServiceState call with it demoted.
    """
    import rospy  # lazy: this module stays importable without ROS

    info = rospy.logdebug if info_as_debug else rospy.loginfo
    smach.set_loggers(info, rospy.logwarn, rospy.logdebug, rospy.logerr)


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
