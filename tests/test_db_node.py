"""tms_db_manager over ROS: reader conventions, writes on tms_db_data, errors, DbClient."""
from __future__ import annotations

import math
import os
import signal

import pytest
from rosutil import rosrun, stop_process, wait_for

from tms_db.client import DbClient, DbError, DbUnavailable
from tms_msg_db.msg import Tmsdb, TmsdbStamped
from tms_msg_db.srv import TmsdbGetData

START_TIMEOUT = 30.0  # generous bound for a cold rospy start on a loaded machine


def start_node(rospy, db_path, log, service="tms_db_reader", name="tms_db_manager"):
    # a node name of its own per start so a restart never races the old registration
    proc = rosrun("tms_db", "tms_db_manager", name=name, params={"db_path": str(db_path)},
                  log=log)
    try:
        rospy.wait_for_service(service, timeout=START_TIMEOUT)
    except rospy.ROSException:
        stop_process(proc)
        raise AssertionError(f"tms_db_manager did not serve {service}; log:\n"
                             f"{log.read_text(errors='replace')}") from None
    return proc


@pytest.fixture(scope="module")
def db_node(rospy_node, tmp_path_factory):
    base = tmp_path_factory.mktemp("tms_db_node")
    log = base / "node.log"
    proc = start_node(rospy_node, base / "ros_home" / "tms.sqlite", log)
    yield proc, log, base
    stop_process(proc)


@pytest.fixture(scope="module")
def reader(db_node, rospy_node):
    proxy = rospy_node.ServiceProxy("tms_db_reader", TmsdbGetData, persistent=True)
    yield lambda **f: list(proxy(Tmsdb(**f)).tmsdb)
    proxy.close()


@pytest.fixture(scope="module")
def publisher(db_node, rospy_node):
    pub = rospy_node.Publisher("tms_db_data", TmsdbStamped, queue_size=100)
    wait_for(lambda: pub.get_num_connections() > 0, 10.0, what="tms_db_data subscriber")
    yield pub
    pub.unregister()


def publish(pub, *records):
    pub.publish(TmsdbStamped(tmsdb=[Tmsdb(**r) for r in records]))


def test_db_file_created_and_start_logged(db_node):
    proc, log, base = db_node
    assert (base / "ros_home" / "tms.sqlite").is_file()
    text = wait_for(lambda: "definitions synced" in log.read_text(errors="replace")
                    and log.read_text(errors="replace"), 10.0, what="start log line")
    assert str(base / "ros_home" / "tms.sqlite") in text
    assert "seed.yaml" in text and "current states seeded" in text


def test_reader_conventions(reader):
    [task] = reader(id=108001)
    assert (task.id, task.type, task.name) == (8001, "task", "get_object")
    assert task.etcdata == "9001$oid 9002$oid + 9003$uid +"
    [chip] = reader(id=7001)
    assert (chip.place, chip.state, chip.name) == (6010, 1, "chipstar_red")
    assert [r.id for r in reader(name="SmartPalV")] == [2002]
    assert [r.id for r in reader(name="チップスター")] == [7001]
    assert [r.name for r in reader(type="subtask")] == [
        "move", "grasp", "give", "open", "close", "random_move", "sensing"]
    assert 7001 in [r.id for r in reader(place=6010)]
    assert reader(id=2002, sensor=3002) == []


def test_bad_query_gets_service_exception_and_node_keeps_serving(rospy_node, reader):
    for fields, needle in [({"id": 42}, "42 out of range"), ({}, "empty query"),
                           ({"type": "spaceship"}, "unknown type 'spaceship'")]:
        with pytest.raises(rospy_node.ServiceException) as err:
            reader(**fields)
        assert needle in str(err.value)
    assert reader(id=108005)[0].etcdata == "9001$oid +"


def test_write_on_topic_then_read_back(publisher, reader):
    publish(publisher, {"id": 6019, "sensor": 3001, "x": 2.75, "y": 2.25, "ry": 0.3})
    row = wait_for(lambda: reader(id=6019, sensor=3001), 10.0, what="wagon pose from vicon")[0]
    assert (row.x, row.y, row.ry, row.name, row.type) == (2.75, 2.25, 0.3, "wagon", "furniture")
    assert row.time.endswith("Z")
    assert [r.sensor for r in reader(id=6019)] == [3001, 0]


def test_bad_write_rejected_whole_and_node_still_serving(db_node, publisher, reader):
    _, log, _ = db_node
    before = reader(id=7002)
    publish(publisher, {"id": 7002, "state": 2, "place": 2006},
            {"id": 2006, "x": math.nan})
    # messages from one publisher are handled in order: once this marker is stored, the bad batch
    # before it has been handled too
    publish(publisher, {"id": 6020, "sensor": 3005, "x": 1.25})
    wait_for(lambda: reader(id=6020, sensor=3005), 10.0, what="marker write")
    assert reader(id=7002) == before
    text = wait_for(lambda: "rejected a batch" in log.read_text(errors="replace")
                    and log.read_text(errors="replace"), 10.0, what="rejection warning")
    assert "record 1 (id 2006)" in text and "'x' = nan is not finite" in text


def test_definition_write_on_topic_adds_a_task(publisher, reader):
    rpn = "9001$oid 9002$oid + 9003$uid +"
    publish(publisher, {"id": 108006, "name": "bring_tea", "etcdata": rpn, "note": "tea please"})
    [row] = wait_for(lambda: reader(id=108006), 10.0, what="new task definition")
    assert (row.type, row.name) == ("task", "bring_tea")
    assert [r.id for r in reader(name="Tea Please")] == [8006]


def test_db_client(db_node):
    client = DbClient()
    try:
        task = client.definition(8002)
        assert task.etcdata == "9001$rid 9006$oid 9007$oid | +"
        assert client.definition(8999) is None
        assert client.current(7001).place == 6010
        assert client.current(2002, 3002) is None
        assert [r.id for r in client.by_type("robot")] == [2002, 2006]
        assert [r.id for r in client.by_name("chipstar")] == [7001]
        with pytest.raises(DbError) as err:
            client.read(id=123)
        assert str(err.value).startswith("id 123 out of range")  # no rospy prefix
        with pytest.raises(DbError) as err:
            client.by_type("ロボット")
        assert str(err.value).startswith("unknown type 'ロボット'")
        with pytest.raises(DbError, match="unknown Tmsdb field"):
            client.read(colour="red")
        assert client.definition(8001).name == "get_object"  # still usable after errors
    finally:
        client.close()


def test_db_client_unavailable_within_its_bound(rospy_node):
    client = DbClient("tms_db_reader_nobody_serves", timeout=0.3)
    with pytest.raises(DbUnavailable) as err:
        client.definition(8001)
    assert str(err.value) == "tms_db_reader_nobody_serves not available within 0.3 s"


def test_restart_keeps_state_and_client_reconnects(rospy_node, tmp_path):
    service = "tms_db_restart/tms_db_reader"
    db, log = tmp_path / "tms.sqlite", tmp_path / "node.log"
    # a namespace of its own so it does not clash with the module's node
    env_ns = os.environ.get("ROS_NAMESPACE")
    os.environ["ROS_NAMESPACE"] = "tms_db_restart"
    try:
        proc = start_node(rospy_node, db, log, service=service)
        client = DbClient(service)
        pub = rospy_node.Publisher("tms_db_restart/tms_db_data", TmsdbStamped, queue_size=10)
        try:
            wait_for(lambda: pub.get_num_connections() > 0, 10.0, what="subscriber")
            publish(pub, {"id": 2002, "sensor": 3001, "x": 3.5, "y": 2.5})
            wait_for(lambda: client.current(2002, 3001), 10.0, what="robot pose")
            stop_process(proc)
            proc = start_node(rospy_node, db, log, service=service)
            row = client.current(2002)  # the old connection is gone: one reconnect
            assert (row.sensor, row.x, row.y) == (3001, 3.5, 2.5)
            assert client.current(7001).place == 6010
            # a frozen server: the call on the open connection is bounded by call_timeout
            client.call_timeout = 0.5
            os.killpg(proc.pid, signal.SIGSTOP)
            try:
                with pytest.raises(DbUnavailable, match="did not answer within 0.5 s"):
                    client.current(7001)
            finally:
                os.killpg(proc.pid, signal.SIGCONT)
            assert client.current(7001).place == 6010  # and it reconnects afterwards
        finally:
            pub.unregister()
            client.close()
            stop_process(proc)
    finally:
        if env_ns is None:
            os.environ.pop("ROS_NAMESPACE", None)
        else:
            os.environ["ROS_NAMESPACE"] = env_ns
