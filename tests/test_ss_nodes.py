"""tms_ss nodes over ROS: VICON and odometry into a real tms_db_manager; the intelligent cabinet.

The simulator is the kinematic double (tests/doubles/sim_double.py, publishes /clock); the DB is a
real tms_db_manager on a temporary database file. The test drives SmartPal V by publishing on
its cmd_vel and checks that the DB's current state follows the VICON poses.
"""
from __future__ import annotations

import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from rosutil import rosrun, stop_process, wait_for

from tms_db.client import DbClient
from tms_ss.vicon import DEFAULT_ODOM_SUBJECTS, DEFAULT_SUBJECTS

HERE = Path(__file__).resolve().parent
START_TIMEOUT = 30.0


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


SUBJECTS = DEFAULT_SUBJECTS  # tms_ss_vicon's defaults: the nodes here run with them
ODOM_SUBJECTS = tuple(DEFAULT_ODOM_SUBJECTS.values())


class Topics:
    """Ground truth from the simulator (VICON poses, objects, /clock) and every DB batch."""

    def __init__(self, rospy):
        from geometry_msgs.msg import TransformStamped
        from rosgraph_msgs.msg import Clock

        from tms_msg_db.msg import TmsdbStamped
        from tms_msg_sim.msg import ObjectStates

        self.lock = threading.Lock()
        self.poses: dict[str, tuple[float, float, float, float]] = {}
        self.objects = None
        self.clock = 0.0
        self.batches: list = []
        self.subs = [rospy.Subscriber(f"/vicon/{s}/{s}", TransformStamped, self._vicon, s,
                                      queue_size=1) for s in SUBJECTS]
        from geometry_msgs.msg import Twist

        # one publisher for the module: re-creating one right after unregistering it can leave
        # rospy without a connection for a long while
        self.cmd_vel = rospy.Publisher("/smartpal5_1/cmd_vel", Twist, queue_size=1)
        self.subs += [
            rospy.Subscriber("/tms_sim/objects", ObjectStates, self._objects, queue_size=1),
            rospy.Subscriber("/clock", Clock, self._clock, queue_size=1),
            rospy.Subscriber("/tms_db_data", TmsdbStamped, self._batch, queue_size=1000)]

    @property
    def vicon(self):
        return self.poses.get("smartpal5_1")

    def _vicon(self, msg, subject):
        t, q = msg.transform.translation, msg.transform.rotation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        self.poses[subject] = (t.x, t.y, t.z, yaw)

    def _objects(self, msg):
        self.objects = msg

    def _clock(self, msg):
        self.clock = msg.clock.to_sec()

    def _batch(self, msg):
        with self.lock:
            self.batches.append(msg)

    def close(self):
        for s in self.subs:
            s.unregister()
        self.cmd_vel.unregister()


BRIDGE = HERE.parent / "src" / "tms_sim" / "scripts" / "tms_sim_bridge"


def start_simulator(kind, base):
    if kind == "double":
        sim_log = open(base / "sim.log", "ab")  # noqa: SIM115 - the child owns it
        proc = subprocess.Popen(
            [sys.executable, str(HERE / "doubles" / "sim_double.py"), "--rtf", "4",
             "--vicon-rate", "50"], stdout=sim_log, stderr=subprocess.STDOUT,
            start_new_session=True)
        sim_log.close()
        return proc
    return rosrun("tms_sim", "tms_sim_bridge", name="tms_sim_bridge",
                  params={"scenario": "shelf_fetch", "realtime": "false", "vicon_rate": 50},
                  log=base / "sim.log")


@pytest.fixture(scope="module", params=["double", "bridge"])
def system(request, rospy_node, tmp_path_factory):
    kind = request.param
    if kind == "bridge" and not BRIDGE.is_file():
        pytest.skip("tms_sim_bridge is not there yet")
    base = tmp_path_factory.mktemp(f"ss_nodes_{kind}")
    procs = []

    def logs():
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-4000:]}"
                         for p in base.glob("*.log"))

    try:
        procs.append(rosrun("tms_db", "tms_db_manager", name="ss_test_db",
                            params={"db_path": str(base / "tms.sqlite")}, log=base / "db.log"))
        # as in the launch file: every node started here (the simulator too) is on sim time
        rospy_node.set_param("/use_sim_time", True)
        procs.append(start_simulator(kind, base))
        procs.append(rosrun("tms_ss", "tms_ss_vicon", name="tms_ss_vicon", log=base / "vicon.log"))
        procs.append(rosrun("tms_ss", "tms_ss_ic", name="tms_ss_ic", log=base / "ic.log"))
        try:
            rospy_node.wait_for_service("tms_db_reader", timeout=START_TIMEOUT)
            rospy_node.wait_for_service("/tms_sim/set_joint_targets", timeout=START_TIMEOUT)
        except rospy_node.ROSException:
            raise AssertionError(f"DB or simulator did not come up:\n{logs()}") from None
        topics = Topics(rospy_node)
        db = DbClient("tms_db_reader", timeout=5.0)
        try:
            # every source connected: each subscription of tms_ss_vicon is made on its own (a
            # simulator running flat out may accept one a second after another), so one
            # robot's odometry in the DB says nothing of the other's
            wait_for(lambda: all(db.current(i, sensor=3001) for i in SUBJECTS.values())
                     and all(db.current(i, sensor=3003) for i in ODOM_SUBJECTS)
                     and db.current(7001, sensor=3002)
                     and len(topics.poses) == len(SUBJECTS) and topics.objects, START_TIMEOUT,
                     what="first VICON, odometry and cabinet records in the DB")
        except TimeoutError:
            raise AssertionError(f"no tms_ss records in the DB:\n{logs()}") from None
        finally:
            rospy_node.delete_param("/use_sim_time")  # the nodes read it at start only
        yield db, topics, base
        topics.close()
        db.close()
    finally:
        if rospy_node.has_param("/use_sim_time"):
            rospy_node.delete_param("/use_sim_time")
        for p in reversed(procs):
            stop_process(p)


def drive(rospy, vx, vy, wz, sim_seconds, topics):
    """Publish a twist on SmartPal's cmd_vel for ``sim_seconds`` of sim time, then zero."""
    from geometry_msgs.msg import Twist

    pub = topics.cmd_vel
    wait_for(lambda: pub.get_num_connections() > 0, 10.0, what="cmd_vel subscriber")
    cmd = Twist()
    cmd.linear.x, cmd.linear.y, cmd.angular.z = vx, vy, wz
    t_end = topics.clock + sim_seconds
    while topics.clock < t_end:
        pub.publish(cmd)
        time.sleep(0.005)  # well inside the simulator's 0.5 s (sim) cmd_vel watchdog
    pub.publish(Twist())
    time.sleep(0.1)
    return t_end


def close_to(row, pose, tol=1e-3):
    x, y, z, yaw = pose
    return (row is not None and math.dist((row.x, row.y, row.z), (x, y, z)) <= tol
            and abs(wrap(row.ry - yaw)) <= tol)


def test_db_follows_the_vicon_pose(rospy_node, system):
    db, topics, _ = system
    start = topics.vicon
    assert close_to(db.current(2002, sensor=3001), start, tol=0.01)
    drive(rospy_node, 0.25, 0.1, 0.3, 2.0, topics)
    moved = topics.vicon
    assert math.dist(start[:2], moved[:2]) > 0.3
    # the DB catches up with where VICON sees the robot now (and the ID table named it)
    row = wait_for(lambda: (lambda r: r if close_to(r, topics.vicon) else None)(
        db.current(2002, sensor=3001)), 10.0, what="DB pose of 2002 equal to its VICON pose")
    assert (row.type, row.name, row.place, row.sensor) == ("robot", "smartpal5_1", 5001, 3001)


def test_odometry_is_written_in_the_room_frame(rospy_node, system):
    db, topics, _ = system
    # no drift: placed through world -> odom, the odometry equals the VICON pose
    wait_for(lambda: close_to(db.current(2002, sensor=3003), topics.vicon), 10.0,
             what="DB odometry pose of 2002 equal to its VICON pose")
    kxp, truth = db.current(2006, sensor=3003), topics.poses["kxp"]
    assert math.dist((kxp.x, kxp.y), truth[:2]) < 1e-3 and abs(wrap(kxp.ry - truth[3])) < 1e-3


def test_wagon_and_person_marker(system):
    db, topics, _ = system
    # standing subjects are written at least once a second (sim); wait for the first write
    wait_for(lambda: close_to(db.current(6019, sensor=3001), topics.poses["wagon"])
             and close_to(db.current(1001, sensor=3001), topics.poses["person_1"]), 30,
             what="the wagon's and the person's VICON poses in the DB")
    wagon, person = db.current(6019, sensor=3001), db.current(1001, sensor=3001)
    assert wagon.type == "furniture" and person.type == "person"
    assert person.z == pytest.approx(1.60, abs=0.01)  # the smart-glasses marker at head height


def test_batches_hold_every_moved_subject_and_stationary_ones_once_a_second(rospy_node, system):
    db, topics, _ = system
    with topics.lock:
        topics.batches.clear()
    t0 = topics.clock
    # SmartPal turns, the rest stands still; count from 0.2 s on (the first command reaches the
    # simulator only then)
    t1 = drive(rospy_node, 0.0, 0.0, 0.3, 3.0, topics)
    with topics.lock:
        batches = [b for b in topics.batches if t0 + 0.2 <= b.header.stamp.to_sec() <= t1]
    per_id: dict[tuple[int, int], int] = {}
    for b in batches:
        for r in b.tmsdb:
            per_id[(r.id, r.sensor)] = per_id.get((r.id, r.sensor), 0) + 1
    span = t1 - t0 - 0.2
    # standing: refreshed once a second; moving: at up to 10 Hz sim -- fewer when the machine
    # cannot keep up with a simulator running flat out, but still far more often
    standing = span + 1
    assert 1 <= per_id.get((6019, 3001), 0) <= standing, per_id
    assert 1 <= per_id.get((2006, 3003), 0) <= standing, per_id
    assert 2 * standing <= per_id.get((2002, 3001), 0) <= span * 10 + 1, per_id
    assert any(len(b.tmsdb) > 1 for b in batches)  # one message carries several subjects


def test_ic_writes_objects_on_furniture_with_their_place(system):
    db, topics, _ = system
    on_furniture = [o for o in topics.objects.objects if o.furniture_id and not o.held_by]
    held = [o for o in topics.objects.objects if o.held_by]
    assert 7001 in [o.id for o in on_furniture]  # the chipstar on the shelf, both simulators
    for o in on_furniture:
        row = wait_for(lambda o=o: db.current(o.id, sensor=3002), 5.0, what=f"{o.id} in the DB")
        p = o.pose.position
        assert (row.place, row.state, row.type) == (o.furniture_id, 1, "object")
        assert math.dist((row.x, row.y, row.z), (p.x, p.y, p.z)) < 2e-3
    chip = db.current(7001, sensor=3002)
    assert (chip.place, chip.name) == (6010, "chipstar_red")
    # an object someone holds is absent from the cabinet (the double has one)
    for o in held:
        row = wait_for(lambda o=o: db.current(o.id, sensor=3002), 5.0, what=f"{o.id} in the DB")
        assert (row.place, row.state) == (0, 0)
    # the reader's plain current data (every sensor, latest first) starts with the cabinet's
    assert db.current(7001).sensor == 3002
