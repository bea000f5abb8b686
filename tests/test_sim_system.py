"""The paper's fetch experiments through the whole simulated system (tms_sim.launch, fast mode).

Everything real: DB, task scheduler, robot planning, controllers, sensing, the PyBullet bridge,
all on sim time; the request goes to tms_ts_master exactly as a user's would.
"""
from __future__ import annotations

import math
import threading

import pytest
from rosutil import wait_for
from tms_system import StatusLog, TmsSystem, request

EXPERIMENTS = {"smartpal_fetch": 2002, "kxp_fetch": 2006}
ROBOT_NAMES = {2002: "smartpal5_1", 2006: "kxp"}


class SimWatch:
    """Latest /tms_sim/objects, /tms_sim/status and VICON pose of each robot."""

    def __init__(self, rospy) -> None:
        from geometry_msgs.msg import TransformStamped

        from tms_msg_sim.msg import ObjectStates, SimStatus

        self.lock = threading.Lock()
        self.objects = self.status = None
        self.vicon: dict[str, TransformStamped] = {}
        self.subs = [
            rospy.Subscriber("/tms_sim/objects", ObjectStates, self._set("objects")),
            rospy.Subscriber("/tms_sim/status", SimStatus, self._set("status")),
        ] + [rospy.Subscriber(f"/vicon/{n}/{n}", TransformStamped, self._vicon, queue_size=1)
             for n in (*ROBOT_NAMES.values(), "person_1")]

    def _set(self, attr):
        def cb(msg):
            with self.lock:
                setattr(self, attr, msg)
        return cb

    def _vicon(self, msg) -> None:
        with self.lock:
            self.vicon[msg.child_frame_id.split("/")[-1]] = msg

    def object(self, object_id: int):
        with self.lock:
            return next(o for o in self.objects.objects if o.id == object_id)

    def close(self) -> None:
        for sub in self.subs:
            sub.unregister()


def run_fetch(rospy_node, tmp_path, scenario: str) -> dict:
    robot_id = EXPERIMENTS[scenario]
    system = TmsSystem(tmp_path, "--sim", "--fast", "--scenario", scenario).start(timeout=90)
    log = watch = None
    try:
        log = StatusLog(rospy_node)
        log.wait_connected()
        watch = SimWatch(rospy_node)
        wait_for(lambda: watch.status is not None and watch.objects is not None, 30,
                 what="the simulator's status and objects")
        events_before = watch.status.contact_events
        resp = request(rospy_node, 8001, robot_id, 7001, 1001)
        assert resp.result == 1, resp.message
        final = log.final(resp.run_id, timeout=400)
        rospy_node.sleep(1.0)  # one more objects/status message after the run ended
        from tms_db.client import DbClient

        db = DbClient()
        robot = ROBOT_NAMES[robot_id]
        db_pose = db.current(robot_id, sensor=3001)
        return {
            "final": final,
            "chipstar": watch.object(7001),
            "person": watch.vicon["person_1"].transform.translation,
            "robot_vicon": watch.vicon[robot].transform.translation,
            "robot_db": db_pose,
            "contacts": watch.status.contact_events - events_before,
            "labels": [e.label for e in log.wait_events(resp.run_id, 6) if e.event == "started"]
            if final.state == "succeeded" else [],
        }
    finally:
        if watch:
            watch.close()
        if log:
            log.close()
        system.stop()
        # tms_sim.launch sets /use_sim_time on the shared master; later modules run on wall time
        if rospy_node.has_param("/use_sim_time"):
            rospy_node.delete_param("/use_sim_time")


# each experiment's first run, so that the determinism test below runs it only once more
FIRST_RUNS: dict[str, dict] = {}


@pytest.mark.parametrize("scenario", sorted(EXPERIMENTS))
def test_paper_experiment_fetches_the_chipstar(rospy_node, tmp_path, scenario):
    out = FIRST_RUNS[scenario] = run_fetch(rospy_node, tmp_path, scenario)
    assert out["final"].state == "succeeded", out["final"].message
    assert out["labels"] == ["move", "grasp", "give"]
    can, person = out["chipstar"], out["person"]
    assert can.held_by == "person_1"
    dist = math.hypot(can.pose.position.x - person.x, can.pose.position.y - person.y)
    assert dist < 0.6, f"chipstar {dist:.2f} m from the person"
    assert can.pose.position.z > 0.3  # in the person's hand, above the floor
    assert out["contacts"] == 0, "a robot touched furniture, a wall or the person"
    # the DB follows the VICON pose of the robot (written at 10 Hz sim by tms_ss)
    db, vicon = out["robot_db"], out["robot_vicon"]
    assert db is not None and math.hypot(db.x - vicon.x, db.y - vicon.y) < 0.02


def test_same_scenario_twice_gives_the_same_outcome(rospy_node, tmp_path):
    first = FIRST_RUNS.get("smartpal_fetch") or run_fetch(rospy_node, tmp_path / "a",
                                                         "smartpal_fetch")
    second = run_fetch(rospy_node, tmp_path / "b", "smartpal_fetch")
    assert first["final"].state == second["final"].state == "succeeded"
    a, b = first["chipstar"].pose.position, second["chipstar"].pose.position
    assert math.dist((a.x, a.y, a.z), (b.x, b.y, b.z)) < 0.05
