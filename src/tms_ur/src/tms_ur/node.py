"""``tms_ur_text``: plain-text requests over ROS (a speech or chat front end publishes text).

Subscribes ``tms_ur/request_text`` (std_msgs/String), resolves the sentence through the DB's
names and aliases (tms_ur.text), sends the request to ``tms_ts_master`` and publishes what became
of it on ``tms_ur/response`` (std_msgs/String): the run id it was accepted as, or why not.
"""
from __future__ import annotations

import threading

import rospy
from std_msgs.msg import String

from tms_db.client import DbClient, DbError, DbUnavailable
from tms_msg_ts.srv import ts_req, ts_reqRequest
from tms_ur.text import ROLE_OF_TYPE, UnresolvedRequest, Vocabulary, resolve


class TextRequestNode:
    """Thin adapter: text in, a ts_req out, a one-line answer back."""

    def __init__(self) -> None:
        self.default_user = int(rospy.get_param("~default_user", 1001))
        self.timeout = float(rospy.get_param("~service_timeout", 5.0))
        self.db = DbClient(timeout=self.timeout)
        self.pub = rospy.Publisher("tms_ur/response", String, queue_size=10)
        self.lock = threading.Lock()  # one sentence at a time, in arrival order
        self.sub = rospy.Subscriber("tms_ur/request_text", String, self.on_text, queue_size=10)

    def on_text(self, msg: String) -> None:
        with self.lock:
            answer = self.handle(msg.data)
        rospy.loginfo("tms_ur: %r -> %s", msg.data, answer)
        self.pub.publish(String(data=answer))

    def handle(self, text: str) -> str:
        try:
            rows = [row for kind in ROLE_OF_TYPE for row in self.db.by_type(kind)]
            req = resolve(text, Vocabulary.from_tmsdb(rows), default_user=self.default_user)
        except UnresolvedRequest as exc:
            return f"not understood: {exc}"
        except (DbUnavailable, DbError) as exc:
            return f"database not available: {exc}"
        try:
            rospy.wait_for_service("tms_ts_master", timeout=self.timeout)
            resp = rospy.ServiceProxy("tms_ts_master", ts_req)(ts_reqRequest(
                task_id=req.task_id, robot_id=req.robot_id, object_id=req.object_id,
                user_id=req.user_id, place_id=req.place_id))
        except (rospy.ROSException, rospy.ServiceException) as exc:
            return f"task scheduler not available: {exc}"
        if resp.result != 1:
            return f"rejected ({req.explain()}): {resp.message}"
        return f"accepted as run {resp.run_id}: {req.explain()}"


def main() -> None:
    rospy.init_node("tms_ur_text")
    TextRequestNode()
    rospy.spin()
