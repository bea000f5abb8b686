"""tms_bringup.recording: topic list, bag names, rosbag record start/stop, crash repair."""
from __future__ import annotations

import itertools
import os
import random
import signal
import time
import xmlrpc.client
from pathlib import Path

import pytest
from rosbags.rosbag1 import Reader
from rosutil import free_port, wait_for

from tms_bringup import recording
from tms_bringup.recording import Recorder, bag_name, record_topics, repair_active

BASE = ["/clock", "/rosout", "/tf", "/tf_static", "/tms_db_data", "/tms_rp/cmd_event",
        "/tms_ts/request_event", "/tms_ts/script", "/tms_ts/subtask_event", "/tms_ts/task_status",
        "/tms_ur/request_text", "/tms_ur/response"]
WORLD = {
    "world": "tms_room", "scenario": "smartpal_fetch",
    "robots": [{"name": "smartpal5_1", "id": 2002, "start": [1.0, 2.0, 0.0]},
               {"name": "kxp", "id": 2006, "start": [3.0, 1.0, 0.0]}],
    "vicon_subjects": {"smartpal5_1": 2002, "kxp": 2006, "wagon": 6019, "person_1": 1001},
}
_names = itertools.count()


def _node() -> str:
    return f"test_recorder_{os.getpid()}_{next(_names)}"


def _messages(path: Path, topic: str) -> list:
    import rosbag

    with rosbag.Bag(str(path)) as bag:
        return [m for _, m, _ in bag.read_messages(topics=[topic])]


# ---------------------------------------------------------------- pure helpers


def test_record_topics_without_world_is_the_ts_set():
    assert record_topics(None) == BASE


def test_record_topics_with_world_adds_sim_vicon_and_robot_topics():
    topics = record_topics(WORLD)
    assert topics == sorted(set(topics))
    extra = set(topics) - set(BASE)
    assert extra == {
        "/tms_sim/status", "/tms_sim/objects", "/tms_sim/world", "/tms_sim/snapshot/compressed",
        "/vicon/smartpal5_1/smartpal5_1", "/vicon/kxp/kxp", "/vicon/wagon/wagon",
        "/vicon/person_1/person_1",
        "/smartpal5_1/odom", "/smartpal5_1/joint_states", "/smartpal5_1/cmd_vel",
        "/kxp/odom", "/kxp/joint_states", "/kxp/cmd_vel"}


@pytest.mark.parametrize("world, what", [
    ({"vicon_subjects": {"bad name": 1}}, "'bad name'"),
    ({"robots": [{"id": 2002}]}, "world.robots[0]"),
    ({"robots": [{"name": "2robot"}]}, "world.robots[0].name"),
    ("tms_room", "expected a dict"),
])
def test_record_topics_rejects_bad_world_naming_the_field(world, what):
    with pytest.raises(ValueError) as err:
        record_topics(world)
    assert what in str(err.value)


def test_bag_name_is_local_start_time_and_clean_label():
    start = 1797111900.0
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(start))
    assert bag_name(start, "smartpal_fetch") == f"{stamp}_smartpal_fetch.bag"
    assert bag_name(start, " two words/../x-1 ") == f"{stamp}_two_words_x-1.bag"
    assert bag_name(start, "???") == f"{stamp}_run.bag"
    with pytest.raises(ValueError, match="start"):
        bag_name(float("nan"), "x")


def test_filter_log_drops_only_the_known_noise():
    log = (
        "\x1b[0m[ INFO] [1797112234.909091825]: Subscribing to /x\x1b[0m\n"
        "\x1b[33m[ WARN] [1797113950.9]: /use_sim_time set to true and no clock published.  "
        "Still waiting for valid time...\x1b[0m\n"
        "Traceback (most recent call last):\n"
        '  File "/usr/bin/rosbag", line 35, in <module>\n'
        "    rosbag.rosbagmain()\n"
        "TypeError: 'Handlers' object is not callable\n"
        "Traceback (most recent call last):\n"
        '  File "/usr/bin/rosbag", line 35, in <module>\n'
        "KeyboardInterrupt\n"
        "[ WARN] [1797113950.9]: disk almost full\n"
        "Traceback (most recent call last):\n"
        '  File "/usr/bin/rosbag", line 35, in <module>\n'
        "OSError: [Errno 28] No space left on device\n")
    assert recording.filter_log(log).splitlines() == [
        "[ WARN] [1797113950.9]: disk almost full",
        "Traceback (most recent call last):",
        '  File "/usr/bin/rosbag", line 35, in <module>',
        "OSError: [Errno 28] No space left on device"]


@pytest.mark.parametrize("kwargs, what", [
    ({"bag_path": Path("/tmp/x.db")}, "must end in .bag"),
    ({"topics": ["no_slash"]}, "'no_slash'"),
    ({"topics": []}, "non-empty"),
    ({"chunksize_kb": 0}, "chunksize_kb"),
    ({"node_name": "a/b"}, "node_name"),
])
def test_recorder_rejects_bad_arguments(kwargs, what):
    args = {"bag_path": Path("/tmp/x.bag"), "topics": ["/x"], **kwargs}
    with pytest.raises(ValueError) as err:
        Recorder(args.pop("bag_path"), args.pop("topics"), **args)
    assert what in str(err.value)


_NOISE = random.Random(20000).randbytes(20000)  # the same on every run and in every worker


@pytest.mark.parametrize("head, why", [
    (b"", "not a ROS bag (it is empty)"),
    (_NOISE, "not a ROS bag (it does not start with '#ROSBAG V2.0')"),
    (b"#ROSBAG V2.0\n" + _NOISE, "no chunk rosbag reindex could read"),
], ids=["empty", "noise", "header_then_noise"])
def test_garbage_active_is_reported_and_kept(tmp_path, head, why):
    (tmp_path / "sub").mkdir()
    bad = tmp_path / "sub" / "20261212-214500_junk.bag.active"
    bad.write_bytes(head)
    reports = repair_active(tmp_path)
    assert len(reports) == 1
    rep = reports[0]
    assert not rep.ok and rep.repaired is None
    assert rep.message == (f"could not repair 20261212-214500_junk.bag.active: {why}; "
                           "kept as 20261212-214500_junk.bag.broken")
    kept = tmp_path / "sub" / "20261212-214500_junk.bag.broken"
    assert kept.read_bytes() == head
    assert sorted(p.name for p in (tmp_path / "sub").iterdir()) == [kept.name]
    assert repair_active(tmp_path) == []  # not retried at the next start


def test_stop_of_a_recorder_never_started_reports(tmp_path):
    rep = Recorder(tmp_path / "x.bag", ["/x"]).stop()
    assert not rep.clean and "never started" in rep.message


# ---------------------------------------------------------------- with rosbag record


def _publish(rospy, pub, msg_type, n: int, rate: float, payload: int = 0) -> list[float]:
    """Publish ``n`` stamped messages at ``rate`` Hz; return their stamps."""
    stamps = []
    t0 = time.monotonic()
    for i in range(n):
        msg = msg_type()
        msg.header.stamp = rospy.Time.from_sec(time.time())
        if payload:
            msg.data = bytes(payload)
        pub.publish(msg)
        stamps.append(msg.header.stamp.to_sec())
        time.sleep(max(0.0, t0 + (i + 1) / rate - time.monotonic()))
    return stamps


def test_records_every_message_and_closes_the_bag(tmp_path, rospy_node):
    from geometry_msgs.msg import TransformStamped

    rospy = rospy_node
    topic, idle = "/test_rec/clean/a", "/test_rec/clean/b"
    rec = Recorder(tmp_path / "clean.bag", [topic, idle], node_name=_node())
    rec.start()
    pub = None
    try:
        assert rec.wait_subscribed(10.0) == []
        assert rec.running and rec.pid
        # a publisher the recorder is not connected to is reported, by topic and node (this
        # node registered for a topic it does not serve); one whose node does not answer (dead,
        # left registered at the master) is not waited for: it cannot publish
        master = xmlrpc.client.ServerProxy(os.environ["ROS_MASTER_URI"])
        fake = f"http://127.0.0.1:{free_port()}/"
        me, my_uri = rospy.get_name(), rospy.core.get_node_uri()
        master.registerPublisher("/test_fake_pub", idle, "std_msgs/String", fake)
        master.registerPublisher(me, idle, "std_msgs/String", my_uri)
        try:
            assert rec.unconnected(0.3) == [f"{idle} <- {me}"]
        finally:
            master.unregisterPublisher("/test_fake_pub", idle, fake)
            master.unregisterPublisher(me, idle, my_uri)
        pub = rospy.Publisher(topic, TransformStamped, queue_size=200)
        assert rec.unconnected(10.0) == []
        assert pub.get_num_connections() == 1  # the publisher side is ready to send too
        stamps = _publish(rospy, pub, TransformStamped, 150, 100.0)
        time.sleep(0.2)  # the last messages in flight on loopback
    finally:
        report = rec.stop()
        if pub is not None:
            pub.unregister()
    bag = tmp_path / "clean.bag"
    assert report.clean and report.path == bag and not report.repaired, report
    assert report.messages == 150
    assert report.duration == pytest.approx(stamps[-1] - stamps[0], abs=0.2)
    assert not rec.running
    got = _messages(bag, topic)
    assert [m.header.stamp.to_sec() for m in got] == pytest.approx(stamps)
    # no .active; the log held only noise and is gone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clean.bag"]
    # a closed bag has no open chunk to close
    data = bag.read_bytes()
    assert recording.close_open_chunk(bag) == 0 and bag.read_bytes() == data


def _kill(rec: Recorder) -> None:
    os.killpg(rec.pid, signal.SIGKILL)
    wait_for(lambda: not rec.running, 5.0, what="the killed recorder to end")


def _stream_and_kill(tmp_path, rospy, name: str) -> tuple[Recorder, list[float], str]:
    """Record a 100 Hz x 1 KB topic with 16 KB chunks (several closed, one open) and SIGKILL
    the recorder right after the last message; return the recorder and the stamps."""
    from sensor_msgs.msg import CompressedImage

    topic = f"/test_rec/{name}"
    rec = Recorder(tmp_path / f"{name}.bag", [topic], node_name=_node(), chunksize_kb=16)
    rec.start()
    pub = rospy.Publisher(topic, CompressedImage, queue_size=200)
    try:
        assert rec.wait_subscribed(10.0) == []
        assert rec.unconnected(10.0) == []
        stamps = _publish(rospy, pub, CompressedImage, 120, 100.0, payload=1000)
        active = tmp_path / f"{name}.bag.active"
        # a live recorder's bag is left alone
        live = repair_active(tmp_path)
        assert [r.ok for r in live] == [False] and "still open" in live[0].message
        _kill(rec)
    except BaseException:
        rec.stop()
        raise
    finally:
        pub.unregister()
    assert active.exists() and not (tmp_path / f"{name}.bag").exists()
    return rec, stamps, topic


def test_sigkilled_recorder_is_repaired_at_next_start(tmp_path, rospy_node):
    rec, stamps, topic = _stream_and_kill(tmp_path, rospy_node, "killed")
    reports = repair_active(tmp_path)
    assert len(reports) == 1 and reports[0].ok, reports
    rep = reports[0]
    bag = tmp_path / "killed.bag"
    assert rep.repaired == bag and rep.original == tmp_path / "killed.bag.active"
    got = _messages(bag, topic)
    assert len(got) == rep.messages
    with Reader(bag) as reader:  # the report's reader reads it too
        assert sum(1 for _ in reader.messages()) == rep.messages
    last = got[-1].header.stamp.to_sec()
    assert stamps[-1] - last <= 1.0  # at most about a second lost
    assert rep.salvaged > 0  # the open chunk was closed, not dropped
    assert rep.message.startswith(f"recovered killed.bag: {rep.messages} messages, ")
    assert not (tmp_path / "killed.bag.active").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".reindex")]
    # stop() of the dead recorder still reports
    late = rec.stop()
    assert not late.clean and late.path == bag and "exited by itself" in late.message


def test_stop_of_a_killed_recorder_repairs_its_bag(tmp_path, rospy_node):
    rec, stamps, topic = _stream_and_kill(tmp_path, rospy_node, "dead")
    report = rec.stop()
    bag = tmp_path / "dead.bag"
    assert report.repaired and not report.clean and report.path == bag, report
    assert "recovered dead.bag" in report.message and "recorder exited" in report.message
    got = _messages(bag, topic)
    assert len(got) == report.messages and stamps[-1] - got[-1].header.stamp.to_sec() <= 1.0
    assert not (tmp_path / "dead.bag.active").exists()
