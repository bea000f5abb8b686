"""rp_cmd end to end on sim time: tms_db_manager (temp db), tms_sim_bridge (fast mode), both
controllers, the sensing nodes and tms_rp_node; /rp_cmd, /tms_rp/estimate and /tms_rp/stop are
called directly, as TS would.

One system per class (scenario ``shelf_fetch`` for SmartPal V, ``kxp_fetch`` for KXP); the
tests of a class run in order on it: estimate, move, grasp, give, then the failure cases, stop.
"""
from __future__ import annotations

import math
import re
import threading
import time

import pytest
from rosutil import rosrun, stop_process, wait_for

PI = math.pi
VICON, IC = 3001, 3002


def wrap(a: float) -> float:
    return (a + PI) % (2 * PI) - PI


@pytest.fixture(scope="module", autouse=True)
def sim_time(rospy_node):
    """/use_sim_time for the nodes this module starts; removed again for the other modules."""
    rospy_node.set_param("/use_sim_time", True)
    yield
    try:
        rospy_node.delete_param("/use_sim_time")
    except KeyError:
        pass


class System:
    """All the nodes of the individual layer for one scenario, and probes into them."""

    NODES = [
        ("tms_sim", "tms_sim_bridge", "tms_sim_bridge", {"realtime": "false"}),
        ("tms_rc", "smartpal5_controller", "smartpal5_controller", {"robot": "smartpal5_1"}),
        ("tms_rc", "kxp_controller", "kxp_controller", {"robot": "kxp"}),
        ("tms_ss", "tms_ss_vicon", "tms_ss_vicon", {}),
        ("tms_ss", "tms_ss_ic", "tms_ss_ic", {}),
        ("tms_rp", "tms_rp_node", "tms_rp", {}),
    ]

    def __init__(self, rospy, tmp, scenario: str) -> None:
        self.rospy, self.tmp, self.scenario = rospy, tmp, scenario
        self.procs: dict[str, object] = {}
        self.status = None
        self.objects = None
        self.lock = threading.Lock()

    def start(self) -> System:
        from nav_msgs.msg import Path

        from tms_db.client import DbClient
        from tms_msg_rp.srv import rp_cmd, rp_estimate, rp_stop
        from tms_msg_sim.msg import ObjectStates, SimStatus

        rospy = self.rospy
        self.procs["db"] = rosrun("tms_db", "tms_db_manager", name="tms_db_manager",
                                  params={"db_path": str(self.tmp / "db.sqlite")},
                                  log=self.tmp / "tms_db_manager.log")
        for pkg, exe, name, params in self.NODES:
            if name == "tms_sim_bridge":
                params = dict(params, scenario=self.scenario)
            self.procs[name] = rosrun(pkg, exe, name=name, params=params,
                                      log=self.tmp / f"{name}.log")
        for srv in ("/rp_cmd", "/tms_rp/estimate", "/tms_rp/stop", "/tms_db_reader",
                    "/tms_sim/attach",
                    "/smartpal5_1/rc_robot_control", "/kxp/tms_rc_pmove", "/kxp/tms_rc_katana"):
            rospy.wait_for_service(srv, timeout=90)
        self.subs = [rospy.Subscriber("/tms_sim/status", SimStatus, self._on_status),
                     rospy.Subscriber("/tms_sim/objects", ObjectStates, self._on_objects)]
        self.db = DbClient(timeout=5.0)
        self.rp = rospy.ServiceProxy("/rp_cmd", rp_cmd)
        self.estimate_srv = rospy.ServiceProxy("/tms_rp/estimate", rp_estimate)
        self.stop_srv = rospy.ServiceProxy("/tms_rp/stop", rp_stop)
        self.plans: dict[str, object] = {}
        self.subs.extend(rospy.Subscriber(f"/tms_rp/{n}/plan", Path, self._on_plan,
                                          callback_args=n) for n in ("smartpal5_1", "kxp"))
        wait_for(lambda: self.status is not None and self.objects is not None, 30,
                 what="/tms_sim/status and /tms_sim/objects")
        wait_for(lambda: self.db.current(2002, VICON) and self.db.current(2006, VICON)
                 and self.db.current(1001, VICON) and self.db.current(7001, IC), 60,
                 what="VICON and cabinet data in the DB")
        return self

    def stop(self) -> None:
        for sub in getattr(self, "subs", []):
            sub.unregister()
        if hasattr(self, "db"):
            self.db.close()
        for proc in reversed(list(self.procs.values())):
            stop_process(proc)

    def _on_status(self, msg) -> None:
        with self.lock:
            self.status = msg

    def _on_objects(self, msg) -> None:
        with self.lock:
            self.objects = msg

    def _on_plan(self, msg, robot: str) -> None:
        with self.lock:
            self.plans[robot] = msg

    # ---------------------------------------------------------------- probes

    def call(self, command: int, robot: int, args: list[float]):
        return self.rp(command, robot, args)

    def estimate(self, robot: int, subtasks: list[tuple[int, list[float]]]):
        from tms_msg_rp.msg import Subtask

        return self.estimate_srv(robot, [Subtask(c, a) for c, a in subtasks])

    def stop_robot(self, robot: int, reason: str):
        return self.stop_srv(robot, reason)

    def pose(self, rid: int) -> tuple[float, float, float]:
        rec = self.db.current(rid, VICON)
        return rec.x, rec.y, rec.ry

    def sim_time(self) -> float:
        with self.lock:
            return self.status.sim_time

    def contact_events(self) -> int:
        with self.lock:
            return self.status.contact_events

    def sim_object(self, oid: int):
        with self.lock:
            return next(o for o in self.objects.objects if o.id == oid)

    def wait_sim(self, seconds: float) -> None:
        """Let ``seconds`` of sim time pass (bounded in wall time)."""
        t0 = self.sim_time()
        wait_for(lambda: self.sim_time() >= t0 + seconds, 30, what=f"{seconds} s of sim time")

    def assert_stopped(self, rid: int) -> None:
        """The robot does not move: its VICON pose in the DB stays put over 1 s of sim time."""
        self.wait_sim(0.5)
        a = self.pose(rid)
        self.wait_sim(1.0)
        b = self.pose(rid)
        assert math.dist(a[:2], b[:2]) < 0.002 and abs(wrap(a[2] - b[2])) < 0.003, (a, b)


def _system(rospy, tmp_path_factory, scenario):
    system = System(rospy, tmp_path_factory.mktemp(f"rp_{scenario}"), scenario)
    try:
        system.start()
    except Exception:
        system.stop()
        raise
    return system


def fetch_and_check(s: System, rid: int, name: str, approach: tuple[float, float, float],
                    person: tuple[float, float]) -> None:
    """9001 move to the object, 9002 grasp, 9003 give, each checked against DB and sim."""
    contacts0, sim0, wall0 = s.contact_events(), s.sim_time(), time.monotonic()
    out = s.call(9001, rid, [7001])
    assert out.result == 1, out.message
    s.wait_sim(0.3)
    x, y, th = s.pose(rid)
    assert math.dist((x, y), approach[:2]) <= 0.02 and abs(wrap(th - approach[2])) <= \
        math.radians(3), (x, y, th)

    out = s.call(9002, rid, [7001])
    assert out.result == 1, out.message
    rec = s.db.current(7001)
    assert (rec.state, rec.place) == (2, rid)
    wait_for(lambda: s.sim_object(7001).held_by == name, 10, what=f"7001 held by {name}")

    out = s.call(9003, rid, [1001])
    assert out.result == 1, out.message
    rec = s.db.current(7001)
    assert (rec.state, rec.place) == (1, 1001)
    assert math.dist((rec.x, rec.y), person) < 0.6 and rec.z > 0.3
    wait_for(lambda: s.sim_object(7001).held_by == "person_1", 10, what="7001 with person_1")
    p = s.sim_object(7001).pose.position
    assert math.dist((p.x, p.y), person) < 0.6 and p.z > 0.3  # the sim agrees with the DB
    assert s.contact_events() == contacts0  # no robot touched furniture, walls or the person
    print(f"\nfetch by {name}: {s.sim_time() - sim0:.1f} s sim, "
          f"{time.monotonic() - wall0:.1f} s wall")


def failures_stop_the_robot(s: System, rid: int, name: str) -> None:
    cases = [
        (9100, [7001], "unknown command 9100"),
        (9004, [6010], f"open \\(9004\\) is not supported by robot {name}"),
        (9001, [6099], "unknown id 6099"),
        (9001, [-1, 4.15, 1.95, 0.0], "in collision"),
        (9002, [7099], "unknown object id 7099"),
        (9002, [7001], "is not placed: it is held by 1001 \\(person_1\\)"),
        (9003, [1001], f"{name} holds no object"),
    ]
    import re

    for command, args, match in cases:
        out = s.call(command, rid, args)
        assert out.result == 0 and re.search(match, out.message), (command, out.message)
        s.assert_stopped(rid)


@pytest.mark.timeout(600)
class TestSmartPal:
    @pytest.fixture(scope="class")
    def s(self, rospy_node, tmp_path_factory):
        system = _system(rospy_node, tmp_path_factory, "shelf_fetch")
        yield system
        system.stop()

    def test_estimate(self, s):
        fetch = [(9001, [7001]), (9002, [7001]), (9003, [1001])]
        start = s.pose(2002)
        sp = s.estimate(2002, fetch)
        assert sp.result == 1, sp.message
        assert len(sp.durations) == 3 and sp.duration == pytest.approx(sum(sp.durations))
        assert 0.5 < sp.path_length < 3.0
        kxp = s.estimate(2006, fetch)
        assert kxp.result == 1 and kxp.duration > sp.duration, kxp.message
        # bad input: result 0 with what was wrong, and the node keeps serving
        for robot, subtasks, match in [
                (2003, fetch, "unknown robot id 2003"),
                (2002, [], "no subtasks"),
                (2002, [(9001, [7001]), (9100, [1.0])], "subtask 1 \\(9100 unknown 1\\)"),
                (2002, [(9001, [math.nan])], "subtask 0 .*not an entity id"),
                (2002, [(9001, [-1, 1.0])], "subtask 0 .*-1 followed by x, y, th"),
                (2006, [(9004, [6010])], "open \\(9004\\) is not supported by robot kxp")]:
            out = s.estimate(robot, subtasks)
            assert out.result == 0 and re.search(match, out.message), (subtasks, out.message)
        assert s.estimate(2002, fetch).path_length == pytest.approx(sp.path_length)
        assert math.dist(s.pose(2002)[:2], start[:2]) < 0.002  # nothing moved

    def test_fetch(self, s):
        fetch_and_check(s, 2002, "smartpal5_1", (4.90, 1.65, PI), (6.50, 1.00))
        plan = s.plans["smartpal5_1"]  # the give's move, the last one planned
        assert plan.header.frame_id == "world" and len(plan.poses) >= 2
        end = plan.poses[-1].pose.position
        assert math.dist((end.x, end.y), s.pose(2002)[:2]) < 0.03

    def test_failures(self, s):
        failures_stop_the_robot(s, 2002, "smartpal5_1")

    def test_busy_robot_and_parallel_robots(self, s):
        box = {}
        t = threading.Thread(target=lambda: box.setdefault(
            "move", s.call(9001, 2002, [6010])))
        start = s.pose(2002)
        t.start()
        try:
            wait_for(lambda: math.dist(s.pose(2002)[:2], start[:2]) > 0.05 or not t.is_alive(),
                     60, what="smartpal5_1 moving")
            assert t.is_alive() or box["move"].result == 1, box["move"].message
            busy = s.call(9006, 2002, [7001])
            assert busy.result == 0 and "robot busy" in busy.message
            other = s.call(9001, 2006, [-1, 4.70, 0.55, 0.0])  # KXP meanwhile
            assert other.result == 1, other.message
            assert t.is_alive() or box["move"].result == 1
        finally:
            t.join(120)
        assert box["move"].result == 1, box["move"].message

    def test_stop(self, s):
        idle = s.stop_robot(2002, "nothing to stop")
        assert (idle.result, idle.interrupted) == (1, 0), idle.message
        unknown = s.stop_robot(2003, "x")
        assert unknown.result == 0 and "unknown robot id 2003" in unknown.message
        box = {}
        start = s.pose(2002)
        t = threading.Thread(target=lambda: box.setdefault("move", s.call(9001, 2002, [6011])))
        t.start()
        try:
            wait_for(lambda: math.dist(s.pose(2002)[:2], start[:2]) > 0.10 or not t.is_alive(),
                     60, what="smartpal5_1 moving")
            out = s.stop_robot(2002, "cancelled by the test")
            assert (out.result, out.interrupted) == (1, 1), out.message
        finally:
            t.join(60)
        assert box["move"].result == 0 and box["move"].message == \
            "stopped: cancelled by the test"
        s.assert_stopped(2002)
        assert s.call(9001, 2002, [6010]).result == 1  # back to the shelf: it still serves

    def test_rc_error(self, s):
        stop_process(s.procs.pop("kxp_controller"))
        # a goal away from where KXP stands, so the move needs its controller
        y = 0.55 if s.pose(2006)[1] > 0.675 else 0.80
        out = s.call(9001, 2006, [-1, 4.70, y, 0.0])
        assert out.result == 0 and "/kxp/tms_rc_pmove" in out.message
        s.assert_stopped(2006)


@pytest.mark.timeout(600)
class TestKxp:
    @pytest.fixture(scope="class")
    def s(self, rospy_node, tmp_path_factory):
        system = _system(rospy_node, tmp_path_factory, "kxp_fetch")
        yield system
        system.stop()

    def test_fetch(self, s):
        fetch_and_check(s, 2006, "kxp", (6.70, 1.90, PI / 2), (1.25, 3.00))

    def test_failures(self, s):
        failures_stop_the_robot(s, 2006, "kxp")
