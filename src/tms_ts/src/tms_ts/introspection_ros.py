"""rospy adapter of :mod:`tms_ts.introspection`: smach_viewer's topics for tms_ts's runs.

``IntrospectionPublisher('/tms_ts')`` advertises ``/tms_ts/smach/container_structure`` and
``/tms_ts/smach/container_status`` (smach_msgs types, md5-identical to upstream). Like
upstream's server the topics are not latched: a latched topic keeps only its last message,
which would be one container of one run; the 2 s republish serves late viewers instead. The
queue is deeper than upstream's 1 because a tree goes out as a burst of one message per
container, which a queue of 1 would mostly drop. The ``container_init`` command topic is not
subscribed (see :mod:`tms_ts.introspection`). Needs an initialised rospy node.
"""
from __future__ import annotations

from typing import Any

import rosgraph.names
import rospy
from std_msgs.msg import Header

from smach_msgs.msg import SmachContainerStatus, SmachContainerStructure
from tms_ts.introspection import KEEP_ENDED, ROOT, STATUS_TOPIC, STRUCTURE_TOPIC, Introspector

__all__ = ["IntrospectionPublisher"]


class IntrospectionPublisher:
    """Publishes every added container tree on ``<server_name>/smach/...``, each as a child of
    the one root container ``root`` (``/ROS_TMS``), which also lists the last ``keep_ended``
    ended trees.

    ``add(path, container, local_data)``, ``remove(path, info)``, ``flush(timeout)`` and
    ``close(timeout)`` are :class:`~tms_ts.introspection.Introspector`'s; header stamps are
    ``rospy.Time.now()`` when each message is sent.
    """

    def __init__(self, server_name: str = "/tms_ts", period: float = 2.0,
                 queue_size: int = 100, root: str = ROOT,
                 keep_ended: int = KEEP_ENDED) -> None:
        name = server_name.rstrip("/") if isinstance(server_name, str) else server_name
        if not isinstance(name, str) or not name or not rosgraph.names.is_legal_name(name):
            raise ValueError(f"introspection server name {server_name!r} is not a legal ROS "
                             "name (e.g. '/tms_ts')")
        self.server_name = rospy.resolve_name(name)
        self.structure_topic = self.server_name + STRUCTURE_TOPIC
        self.status_topic = self.server_name + STATUS_TOPIC
        self._structure_pub = rospy.Publisher(self.structure_topic, SmachContainerStructure,
                                              queue_size=queue_size)
        self._status_pub = rospy.Publisher(self.status_topic, SmachContainerStatus,
                                           queue_size=queue_size)
        self.introspector = Introspector(self._send_structure, self._send_status,
                                         period=period, log=rospy.logwarn, root=root,
                                         keep_ended=keep_ended)

    def _send_structure(self, fields: dict) -> None:
        self._structure_pub.publish(
            SmachContainerStructure(header=Header(stamp=rospy.Time.now()), **fields))

    def _send_status(self, fields: dict) -> None:
        self._status_pub.publish(
            SmachContainerStatus(header=Header(stamp=rospy.Time.now()), **fields))

    def add(self, path: str, container: Any, local_data: dict[str, Any] | None = None) -> None:
        """Publish ``container``'s tree as the root's child ``path`` (see Introspector.add)."""
        self.introspector.add(path, container, local_data)

    def remove(self, path: str, info: str = "REMOVED") -> bool:
        """Final status of ``path``'s tree, kept among the ended (see Introspector.remove)."""
        return self.introspector.remove(path, info)

    def flush(self, timeout: float = 2.0) -> bool:
        """Wait until everything queued so far has been handed to the publishers."""
        return self.introspector.flush(timeout)

    def close(self, timeout: float = 2.0) -> bool:
        """Send what is queued, stop the worker, unadvertise. True if the worker stopped."""
        stopped = self.introspector.close(timeout)
        for pub in (self._structure_pub, self._status_pub):
            try:
                pub.unregister()
            except Exception as exc:  # noqa: BLE001 - shutting down anyway
                rospy.logdebug("introspection: unregister failed: %s", exc)
        return stopped
