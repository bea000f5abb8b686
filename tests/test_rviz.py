"""The RViz view: the markers core, the tms_markers node, config/tms.rviz, launch/rviz.launch, and
rviz itself under Xvfb against the simulator (skipped when rviz or Xvfb is not installed)."""
from __future__ import annotations

import json
import math
import os
import select
import shutil
import subprocess
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from rosutil import WS, rosrun, stop_process, wait_for

from tms_bringup import markers as mk
from tms_sim.describe import describe_scenario

PKG = WS / "src" / "tms_bringup"
RVIZ_CONFIG = PKG / "config" / "tms.rviz"
RVIZ_LAUNCH = PKG / "launch" / "rviz.launch"
SIM_LAUNCH = PKG / "launch" / "tms_sim.launch"
URDF = {"smartpal5_1": WS / "sim_worlds" / "robots" / "smartpal5.urdf",
        "kxp": WS / "sim_worlds" / "robots" / "kxp.urdf"}
# rviz 1.14 from Debian asks rospack for a package of its own build that is not packaged; it
# prints these two lines at every start, whatever the config
RVIZ_NOISE = ("[rospack] Error: no such package media_export",
              "[librospack]: error while executing command")


def default_world() -> dict:
    return json.loads(json.dumps(describe_scenario("default")))


def urdf_links(robot: str) -> list[str]:
    return [link.get("name") for link in ET.parse(URDF[robot]).getroot().findall("link")]


def rviz_config() -> dict:
    return yaml.safe_load(RVIZ_CONFIG.read_text())


def displays(cfg: dict, cls: str) -> list[dict]:
    return [d for d in cfg["Visualization Manager"]["Displays"] if d["Class"] == cls]


# ---------------------------------------------------------------------------- the core


def test_room_markers_from_the_default_scenario():
    d = default_world()
    world = mk.parse_world(json.dumps(d))
    by = {(s.ns, s.id): s for s in mk.room_markers(world)}
    floor = by[("floor", 0)]
    assert floor.shape == "cube" and floor.scale[:2] == (8.0, 4.5)
    assert (floor.pose.x, floor.pose.y) == (4.0, 2.25)
    walls = [s for (ns, _), s in by.items() if ns == "walls"]
    assert len(walls) == 4
    for w in walls:  # outside the floor, touching it
        lo_x, hi_x = w.pose.x - w.scale[0] / 2, w.pose.x + w.scale[0] / 2
        lo_y, hi_y = w.pose.y - w.scale[1] / 2, w.pose.y + w.scale[1] / 2
        assert hi_x <= 1e-9 or lo_x >= 8.0 - 1e-9 or hi_y <= 1e-9 or lo_y >= 4.5 - 1e-9
    assert len(d["furniture"]) == 18
    for f in d["furniture"]:
        box = by[("furniture", f["id"])]
        assert (box.pose.x, box.pose.y, box.pose.yaw) == (f["x"], f["y"], f["yaw"])
        assert box.pose.z == pytest.approx(f["size"][2] / 2)
        assert list(box.scale) == f["size"] and list(box.rgba) == f["rgba"]
        label = by[("furniture_names", f["id"])]
        assert label.shape == "text" and label.text == f"{f['name']} ({f['id']})"
        assert label.pose.z > f["size"][2]
    shelf = by[("furniture", 6010)]
    assert (shelf.pose.x, shelf.pose.y) == (4.15, 1.95)
    assert shelf.pose.yaw == pytest.approx(math.pi / 2)
    # the description does not place the person: drawn only once VICON has seen them
    assert not any(ns.startswith("person") for ns, _ in by)


def test_room_follows_tracked_poses_of_movable_things_only():
    world = mk.parse_world(json.dumps(default_world()))
    tracked = {"wagon": mk.Pose(2.5, 1.0, 0.0, 0.3), "shelf": mk.Pose(1.0, 1.0, 0.0, 0.0),
               "person_1": mk.Pose(6.5, 1.0, 1.6, math.pi)}
    objects = [mk.ObjectPose(7001, "chipstar_red", mk.Pose(6.7, 2.56, 0.5675))]
    by = {(s.ns, s.id): s for s in mk.room_markers(world, tracked, objects)}
    wagon = by[("furniture", 6019)]
    assert (wagon.pose.x, wagon.pose.y, wagon.pose.yaw) == (2.5, 1.0, 0.3)
    assert (by[("furniture", 6010)].pose.x, by[("furniture", 6010)].pose.y) == (4.15, 1.95)
    person = by[("person", 1001)]
    assert (person.pose.x, person.pose.y) == (6.5, 1.0)
    assert person.scale[2] == pytest.approx(1.7) and person.pose.z == pytest.approx(0.85)
    assert by[("person_names", 1001)].text == "person_1 (1001)"
    can = by[("objects", 7001)]
    assert can.shape == "cylinder" and (can.pose.x, can.pose.y, can.pose.z) == (6.7, 2.56, 0.5675)
    assert by[("object_names", 7001)].text == "chipstar_red (7001)"


def _broken(change) -> str:
    d = default_world()
    change(d)
    return json.dumps(d)


@pytest.mark.parametrize("text, expected", [
    ("{not json", "not JSON"),
    (b"\xff\xfe", "not JSON"),
    ("[1, 2]", "must be a JSON object, got list"),
    ("{}", "description: missing key 'room'"),
    (_broken(lambda d: d["room"].update(size=[8.0, -1])), "room.size must be positive"),
    (_broken(lambda d: d["furniture"][8].update(size=[1, 2])),
     "furniture[8] (shelf).size must be a list of 3 numbers"),
    (_broken(lambda d: d["furniture"][0].pop("x")), "furniture[0] (big_sofa): missing key 'x'"),
    (_broken(lambda d: d["furniture"][1].update(yaw="pi")),
     "furniture[1] (mini_sofa).yaw must be a finite number, got 'pi'"),
    (_broken(lambda d: d["robots"][1].update(id="2006")),
     "robots[1] (kxp).id must be an integer, got '2006'"),
    (_broken(lambda d: d.update(person=[1])), "person must be an object or null"),
], ids=["syntax", "utf8", "list", "no_room", "room_size", "furniture_size", "furniture_x",
        "furniture_yaw", "robot_id", "person"])
def test_bad_room_descriptions_name_the_field(text, expected):
    with pytest.raises(mk.WorldError) as err:
        mk.parse_world(text)
    assert expected in str(err.value)


def rec(run_id, state, robot_id=2002, **kw) -> mk.RunRecord:
    kw.setdefault("task_id", 8001)
    kw.setdefault("task_name", "get_object")
    kw.setdefault("total", 3)
    return mk.RunRecord(run_id=run_id, robot_id=robot_id, state=state, **kw)


def test_status_board_shows_the_run_a_robot_works_on():
    b = mk.StatusBoard()
    assert b.for_robot(2002) == (None, 0)
    assert b.update(rec(1, "queued"))
    assert b.for_robot(2002)[0].run_id == 1
    b.update(rec(2, "queued"))
    cur, waiting = b.for_robot(2002)
    assert (cur.run_id, waiting) == (1, 1)
    assert b.update(rec(2, "running", active=("move",)))  # a later run may start first
    cur, waiting = b.for_robot(2002)
    assert (cur.run_id, cur.state, waiting) == (2, "running", 1)
    assert not b.update(rec(2, "running", active=("move",)))  # nothing new
    b.update(rec(2, "succeeded", done=3))
    b.update(rec(1, "running", active=("move",)))
    assert b.for_robot(2002)[0].run_id == 1
    b.update(rec(1, "aborted", done=1, message="grasp failed"))
    cur, waiting = b.for_robot(2002)  # nothing left to do: the run that ended last
    assert (cur.run_id, cur.state, waiting) == (1, "aborted", 0)
    assert b.for_robot(2006) == (None, 0)


def test_status_board_robot_selection_restart_and_bound():
    b = mk.StatusBoard(keep=3)
    b.update(rec(5, "queued", robot_id=0))
    assert [r.run_id for r in b.unassigned({2002, 2006})] == [5]
    b.update(rec(5, "running", robot_id=2006, active=("move",)))  # the robot was chosen
    assert b.unassigned({2002, 2006}) == [] and b.for_robot(2006)[0].run_id == 5
    b.update(rec(6, "running", robot_id=2099))  # a robot the room does not know
    assert [r.run_id for r in b.unassigned({2002, 2006})] == [6]
    for k in range(10, 20):
        b.update(rec(k, "succeeded"))
    finished = sorted(r.run_id for r in b.runs.values() if r.state == "succeeded")
    assert finished == [17, 18, 19] and 5 in b.runs and 6 in b.runs
    # a restarted scheduler counts from 1 again: the newer status of run 1 replaces the old
    b.update(rec(1, "succeeded", robot_id=2006))
    b.update(rec(1, "running", robot_id=2002, active=("give",)))
    assert b.runs[1].robot_id == 2002 and b.for_robot(2002)[0].active == ("give",)


def test_status_texts_above_each_robot():
    world = mk.parse_world(json.dumps(default_world()))
    b = mk.StatusBoard()
    b.update(rec(7, "running", active=("move",)))
    b.update(rec(8, "queued"))
    specs = mk.status_markers(world, b, {"smartpal5_1": mk.Pose(5.0, 1.6, 0.0, 3.1)})
    by = {s.text.splitlines()[0]: s for s in specs}
    sp, kxp = by["smartpal5_1 (2002)"], by["kxp (2006)"]
    assert sp.text.splitlines()[1:] == ["run 7 get_object: running 0/3", "> move", "+1 waiting"]
    assert sp.rgba == mk.STATE_RGBA["running"] and sp.shape == "text"
    assert (sp.pose.x, sp.pose.y) == (5.0, 1.6 + mk.STATUS_DY)
    assert sp.pose.z > 1.325  # above SmartPal V
    assert kxp.text == "kxp (2006)\nidle"  # not tracked: at its start pose
    assert (kxp.pose.x, kxp.pose.y) == (4.7, 0.8 + mk.STATUS_DY)
    assert kxp.rgba == mk.STATE_RGBA["idle"] and len(specs) == 2
    b.update(rec(9, "aborted", robot_id=2006, done=1,
                 message="rp_cmd 9002 (grasp) on 2006: the chipstar is out of reach " * 3))
    b.update(rec(10, "queued", robot_id=0, task_id=8003, task_name="test_task"))
    specs = mk.status_markers(world, b, {})
    kxp = next(s for s in specs if s.text.startswith("kxp"))
    lines = kxp.text.splitlines()
    assert lines[1] == "run 9 get_object: aborted 1/3" and lines[2].endswith("...")
    assert len(lines[2]) == mk.MESSAGE_CHARS and kxp.rgba == mk.STATE_RGBA["aborted"]
    pending = next(s for s in specs if s.ns == "task_status_unassigned")
    assert pending.text == "runs without a robot:\nrun 10 test_task: queued 0/3"
    assert 0 <= pending.pose.x <= 8.0 and pending.pose.y < 0  # in front of the room
    # before the room is known every run is listed, where the view looks
    alone = mk.status_markers(None, b)
    assert len(alone) == 1 and alone[0].text.startswith("task runs:")
    assert (alone[0].pose.x, alone[0].pose.y) == (4.0, 2.25)
    assert "run 7 get_object: running 0/3 robot 2002" in alone[0].text


# ---------------------------------------------------------------------------- ROS helpers


class Latest:
    """Keeps every message of a topic."""

    def __init__(self, rospy, topic: str, cls) -> None:
        self.msgs: list = []
        self.lock = threading.Lock()
        self.sub = rospy.Subscriber(topic, cls, self._cb, queue_size=100)

    def _cb(self, msg) -> None:
        with self.lock:
            self.msgs.append(msg)

    def wait(self, pred, timeout: float = 10.0, what: str = "message"):
        def find():
            with self.lock:
                return next((m for m in reversed(self.msgs) if pred(m)), None)
        return wait_for(find, timeout, what=what)

    @property
    def last(self):
        with self.lock:
            return self.msgs[-1] if self.msgs else None

    def close(self) -> None:
        self.sub.unregister()


def texts(array) -> list[str]:
    return [m.text for m in array.markers if m.type == 9]


def ns_ids(array, ns: str) -> list[int]:
    return [m.id for m in array.markers if m.ns == ns and m.action == 0]


def vicon(x: float, y: float, z: float, yaw: float, subject: str):
    from geometry_msgs.msg import TransformStamped

    t = TransformStamped()
    t.header.frame_id, t.child_frame_id = "world", f"vicon/{subject}"
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = x, y, z
    t.transform.rotation.z, t.transform.rotation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return t


def status_msg(run_id: int, state: str, robot_id: int = 2002, **kw):
    from tms_msg_ts.msg import TaskStatus

    kw.setdefault("task_id", 8001)
    kw.setdefault("task_name", "get_object")
    kw.setdefault("total", 3)
    return TaskStatus(run_id=run_id, robot_id=robot_id, state=state, **kw)


def wait_connected(pub, what: str, timeout: float = 10.0) -> None:
    wait_for(lambda: pub.get_num_connections() > 0, timeout, what=what)


# ---------------------------------------------------------------------------- the node


class TestMarkersNode:
    """tms_markers on test topics of its own (the room, status, VICON and objects)."""

    @pytest.fixture(scope="class")
    def node(self, rospy_node, tmp_path_factory):
        from rosgraph_msgs.msg import Log
        from visualization_msgs.msg import MarkerArray

        rospy = rospy_node
        d = tmp_path_factory.mktemp("tms_markers")
        logs = Latest(rospy, "/rosout", Log)
        room = Latest(rospy, mk.ROOM_TOPIC, MarkerArray)
        status = Latest(rospy, mk.STATUS_TOPIC, MarkerArray)
        proc = rosrun("tms_bringup", "tms_markers", name="test_tms_markers",
                      log=d / "tms_markers.log",
                      params={"world_topic": "/test_rviz/world",
                              "status_topic": "/test_rviz/task_status",
                              "vicon_topic_format": "/test_rviz/vicon/{subject}",
                              "objects_topic": "/test_rviz/objects", "rate": 2.0})
        try:
            yield rospy, proc, room, status, logs, d / "tms_markers.log"
        finally:
            stop_process(proc)
            for s in (logs, room, status):
                s.close()

    def test_without_inputs_it_waits_and_publishes_an_empty_status(self, node):
        _, proc, room, status, _, log = node
        first = status.wait(lambda m: True, 20.0, what="a first status array")
        assert [m.action for m in first.markers] == [3]  # DELETEALL, nothing to show yet
        assert room.last is None, "no room array before a room description"
        assert proc.poll() is None, log.read_text()

    def test_room_and_status_from_the_inputs(self, node):
        from std_msgs.msg import String

        from tms_msg_sim.msg import ObjectState, ObjectStates
        from tms_msg_ts.msg import TaskStatus

        rospy, proc, room, status, _, _ = node
        world = rospy.Publisher("/test_rviz/world", String, queue_size=1, latch=True)
        stat = rospy.Publisher("/test_rviz/task_status", TaskStatus, queue_size=10)
        objs = rospy.Publisher("/test_rviz/objects", ObjectStates, queue_size=1)
        try:
            d = default_world()
            world.publish(String(data=json.dumps(d)))
            arr = room.wait(lambda m: len(ns_ids(m, "furniture")) == 18, what="the room array")
            assert arr.markers[0].action == 3 and arr.markers[0].header.frame_id == "world"
            assert all(m.header.frame_id == "world" for m in arr.markers)
            assert sorted(ns_ids(arr, "furniture")) == sorted(f["id"] for f in d["furniture"])
            assert "shelf (6010)" in texts(arr) and ns_ids(arr, "walls") == [0, 1, 2, 3]
            shelf = next(m for m in arr.markers if m.ns == "furniture" and m.id == 6010)
            assert (shelf.pose.position.x, shelf.pose.position.y) == (4.15, 1.95)
            assert (shelf.scale.x, shelf.scale.y, shelf.scale.z) == (0.9, 0.26, 0.7)
            idle = status.wait(lambda m: "kxp (2006)\nidle" in texts(m), what="idle texts")
            assert len(texts(idle)) == 2

            # VICON places the text and the person; the objects come from the cabinet's view
            pubs = {s: rospy.Publisher(f"/test_rviz/vicon/{s}", vicon(0, 0, 0, 0, s).__class__,
                                       queue_size=1) for s in ("smartpal5_1", "person_1")}
            for s, p in pubs.items():
                wait_connected(p, f"tms_markers on /test_rviz/vicon/{s}")
            pubs["smartpal5_1"].publish(vicon(5.0, 1.6, 0.0, 3.1, "smartpal5_1"))
            pubs["person_1"].publish(vicon(6.5, 1.0, 1.6, math.pi, "person_1"))
            wait_connected(objs, "tms_markers on /test_rviz/objects")
            can = ObjectState(id=7001, name="chipstar_red")
            can.pose.position.x, can.pose.position.y, can.pose.position.z = 6.7, 2.56, 0.57
            objs.publish(ObjectStates(objects=[can]))
            arr = room.wait(lambda m: ns_ids(m, "person") == [1001] and
                            ns_ids(m, "objects") == [7001], what="person and objects drawn")
            person = next(m for m in arr.markers if m.ns == "person")
            assert (person.pose.position.x, person.pose.position.y) == (6.5, 1.0)

            wait_connected(stat, "tms_markers on /test_rviz/task_status")
            stat.publish(status_msg(7, "running", active=["move"]))

            def placed(m):
                return next((t for t in m.markers if t.text.startswith("smartpal5_1 (2002)\n"
                                                                       "run 7 get_object: run")
                             and abs(t.pose.position.x - 5.0) < 1e-9), None)
            arr = status.wait(placed, what="the run's text at the VICON pose")
            t = placed(arr)
            assert t.text.splitlines()[2] == "> move" and t.header.frame_id == "world"
            assert t.pose.position.y == pytest.approx(1.6 + mk.STATUS_DY)
            assert (t.color.r, t.color.g, t.color.b) == pytest.approx(
                mk.STATE_RGBA["running"][:3])
            stat.publish(status_msg(7, "succeeded", done=3))
            status.wait(lambda m: any("run 7 get_object: succeeded 3/3" in x for x in texts(m)),
                        what="the final state")
            assert proc.poll() is None
        finally:
            for p in (world, stat, objs):
                p.unregister()

    def test_bad_json_is_a_warning_and_the_node_keeps_running(self, node):
        from std_msgs.msg import String

        from tms_msg_ts.msg import TaskStatus

        rospy, proc, room, status, logs, log = node
        world = rospy.Publisher("/test_rviz/world", String, queue_size=1, latch=True)
        stat = rospy.Publisher("/test_rviz/task_status", TaskStatus, queue_size=10)
        try:
            world.publish(String(data='{"room": {"size": [8.0, 4.5]}, "furniture": [}'))
            warn = logs.wait(lambda m: m.name == "/test_tms_markers" and
                             "ignored a room description" in m.msg, what="the warning")
            assert "not JSON" in warn.msg and "/test_rviz/world" in warn.msg
            assert warn.level == 4  # WARN
            assert proc.poll() is None, log.read_text()
            wait_connected(stat, "tms_markers on /test_rviz/task_status")
            stat.publish(status_msg(8, "queued", robot_id=2006))
            status.wait(lambda m: any("run 8 get_object: queued" in x for x in texts(m)),
                        what="status after the bad room")  # the old room still places it
            d = default_world()
            d["scenario"], d["furniture"] = "smaller", d["furniture"][:3]
            world.publish(String(data=json.dumps(d)))
            room.wait(lambda m: len(ns_ids(m, "furniture")) == 3, what="the new room")
            assert proc.poll() is None
        finally:
            for p in (world, stat):
                p.unregister()


# ---------------------------------------------------------------------------- config and launch


def load_launch(*args: str, files=(RVIZ_LAUNCH,)):
    import roslaunch.config

    return roslaunch.config.load_config_default([(str(f), list(args)) for f in files], None)


def test_rviz_config_references_what_the_system_publishes():
    cfg = rviz_config()
    vm = cfg["Visualization Manager"]
    robots = [r["name"] for r in default_world()["robots"]]
    assert sorted(robots) == ["kxp", "smartpal5_1"]
    assert vm["Global Options"]["Fixed Frame"] == mk.FRAME
    classes = sorted(d["Class"] for d in vm["Displays"])
    assert classes == sorted(["rviz/Grid", "rviz/TF", "rviz/MarkerArray", "rviz/MarkerArray",
                              "rviz/RobotModel", "rviz/RobotModel", "rviz/Path", "rviz/Path"])
    assert all(d["Enabled"] for d in vm["Displays"])
    assert sorted(d["Marker Topic"] for d in displays(cfg, "rviz/MarkerArray")) == sorted(
        [mk.ROOM_TOPIC, mk.STATUS_TOPIC])
    # robot planning's path of each robot (nav_msgs/Path in world)
    assert sorted(d["Topic"] for d in displays(cfg, "rviz/Path")) == sorted(
        f"/tms_rp/{r}/plan" for r in robots)
    params = load_launch("gui:=false").params
    models = {d["TF Prefix"]: d for d in displays(cfg, "rviz/RobotModel")}
    assert sorted(models) == sorted(robots)
    for r, d in models.items():
        # the sim's link frames are <robot>/<link>: the prefix is the robot's name
        assert d["Robot Description"] == f"/{r}/robot_description"
        assert d["Robot Description"] in params
        assert d["Visual Enabled"] and d["Alpha"] == 1
    tf = displays(cfg, "rviz/TF")[0]
    assert tf["Frames"]["All Enabled"] is True and tf["Show Names"] is True
    hidden = {k for k, v in tf["Frames"].items() if k != "All Enabled" and not v["Value"]}
    links = {f"{r}/{link}" for r in robots for link in urdf_links(r) if link != "base_link"}
    assert hidden == links  # VICON frames, odom and base_link stay visible
    view = vm["Views"]["Current"]
    assert view["Class"] == "rviz/TopDownOrtho" and view["Target Frame"] == "<Fixed Frame>"
    assert 0 < view["X"] < 8.0 and 0 < view["Y"] < 4.5 and view["Scale"] > 0
    assert [v["Class"] for v in vm["Views"]["Saved"]] == ["rviz/Orbit"]


def test_launch_sets_the_robot_descriptions_and_starts_rviz_only_with_a_display(monkeypatch):
    for args in (["gui:=true"], ["gui:=false"]):
        cfg = load_launch(*args)
        for r, path in URDF.items():
            assert cfg.params[f"/{r}/robot_description"].value == path.read_text()
        assert "/use_sim_time" not in cfg.params  # left as the system set it
        nodes = {n.name: n for n in cfg.nodes}
        assert nodes["tms_markers"].package == "tms_bringup"
        note = cfg.params.get("/tms_markers/startup_note")
        if args == ["gui:=true"]:
            rviz = nodes["tms_rviz"]
            assert (rviz.package, rviz.type) == ("rviz", "rviz")
            assert rviz.args == f"-d {RVIZ_CONFIG}" and RVIZ_CONFIG.is_file()
            assert note is None
        else:
            assert sorted(nodes) == ["tms_markers"]
            assert note.value.startswith("rviz not started: gui is false")
    monkeypatch.setenv("DISPLAY", ":57")
    assert "tms_rviz" in {n.name for n in load_launch().nodes}
    monkeypatch.delenv("DISPLAY")
    cfg = load_launch()
    assert [n.name for n in cfg.nodes] == ["tms_markers"]
    assert "DISPLAY=''" in cfg.params["/tms_markers/startup_note"].value
    assert load_launch("use_sim_time:=true").params["/use_sim_time"].value is True


def test_launch_takes_the_models_from_tms_sim_worlds(monkeypatch, tmp_path):
    (tmp_path / "robots").mkdir()
    for r, path in URDF.items():
        (tmp_path / "robots" / path.name).write_text(f"<robot name='{r}_copy'/>")
    monkeypatch.setenv("TMS_SIM_WORLDS", str(tmp_path))
    params = load_launch("gui:=false").params
    assert params["/kxp/robot_description"].value == "<robot name='kxp_copy'/>"
    monkeypatch.setenv("TMS_SIM_WORLDS", str(tmp_path / "nowhere"))
    import roslaunch.core

    with pytest.raises(roslaunch.core.RLException) as err:
        load_launch("gui:=false")
    assert f"{tmp_path}/nowhere/robots/smartpal5.urdf" in str(err.value)  # the one-line error


def test_launch_goes_with_the_simulated_system():
    # one roslaunch of both refuses duplicate node names; the params must not overlap either
    both = load_launch("gui:=true", files=(SIM_LAUNCH, RVIZ_LAUNCH))
    sim = load_launch(files=(SIM_LAUNCH,))
    ours = load_launch("gui:=true")
    assert len(both.nodes) == len(sim.nodes) + len(ours.nodes)
    shared = set(sim.params) & set(ours.params) - {"/rosdistro", "/rosversion"}
    assert shared == set()


# ---------------------------------------------------------------------------- with the simulator


def rviz_and_xvfb() -> bool:
    return bool(shutil.which("rviz") and shutil.which("Xvfb"))


class Xvfb:
    """A virtual X server on a display it picks itself (-displayfd: no race for a number)."""

    def __init__(self, log: Path) -> None:
        r, w = os.pipe()
        self.proc = subprocess.Popen(
            ["Xvfb", "-displayfd", str(w), "-screen", "0", "1280x960x24", "-nolisten", "tcp"],
            pass_fds=(w,), stdout=open(log, "ab"), stderr=subprocess.STDOUT,  # noqa: SIM115
            start_new_session=True)
        os.close(w)
        got = b""
        deadline = time.monotonic() + 20.0
        try:
            # Xvfb writes the number, then a newline: closing the pipe before the newline kills
            # it (a failed write is fatal there)
            while not got.endswith(b"\n") and time.monotonic() < deadline:
                ready, _, _ = select.select([r], [], [], max(0.0, deadline - time.monotonic()))
                chunk = os.read(r, 64) if ready else b""
                if not chunk:
                    break
                got += chunk
        finally:
            os.close(r)
        number = got.decode(errors="replace").strip()
        if not got.endswith(b"\n") or not number.isdigit():
            self.stop()
            raise RuntimeError(f"Xvfb gave no display within 20 s:\n{log.read_text()[-2000:]}")
        self.display = f":{number}"

    def stop(self) -> None:
        stop_process(self.proc)


def roslaunch_rviz(log: Path, env: dict, *args: str) -> subprocess.Popen:
    return subprocess.Popen(["roslaunch", "tms_bringup", "rviz.launch", *args], env=env,
                            stdout=open(log, "ab"), stderr=subprocess.STDOUT,  # noqa: SIM115
                            start_new_session=True)


def save_rviz_config(rospy, service: str, path: Path) -> dict:
    """rviz's own save_config (rviz/SendFilePath: std_msgs/String path -> bool success), with
    the request built here: rviz ships no Python messages for its services."""
    import genpy.dynamic
    from std_msgs.msg import String

    req = genpy.dynamic.generate_dynamic(
        "rviz/SendFilePathRequest",
        "std_msgs/String path\n" + "=" * 80 + "\nMSG: std_msgs/String\nstring data\n",
    )["rviz/SendFilePathRequest"]
    resp = genpy.dynamic.generate_dynamic("rviz/SendFilePathResponse", "bool success\n")[
        "rviz/SendFilePathResponse"]
    spec = type("SendFilePath", (), {"_type": "rviz/SendFilePath", "_md5sum": "*",
                                     "_request_class": req, "_response_class": resp})
    ok = rospy.ServiceProxy(service, spec)(req(path=String(data=str(path)))).success
    assert ok, f"{service} refused to save {path}"
    return yaml.safe_load(path.read_text())


class TestWithSimulator:
    """The simulator bridge (default scenario, real time) publishes the room, tf and VICON."""

    @pytest.fixture(scope="class")
    def sim(self, rospy_node, tmp_path_factory):
        from tms_msg_sim.msg import SimStatus

        d = tmp_path_factory.mktemp("rviz_sim")
        proc = rosrun("tms_sim", "tms_sim_bridge", name="tms_sim_bridge", log=d / "bridge.log",
                      params={"realtime": "true", "scenario": "default"})
        status = Latest(rospy_node, "/tms_sim/status", SimStatus)
        try:
            try:
                status.wait(lambda m: True, 40.0, what="/tms_sim/status from the bridge")
            except TimeoutError:
                raise AssertionError("bridge did not come up:\n" +
                                     (d / "bridge.log").read_text()[-3000:]) from None
            yield rospy_node, d
        finally:
            status.close()
            stop_process(proc)

    def test_the_config_matches_the_frames_the_simulator_publishes(self, sim):
        from tf2_msgs.msg import TFMessage

        rospy, _ = sim
        seen: set[str] = set()
        lock = threading.Lock()

        def on_tf(msg):
            with lock:
                seen.update(t.child_frame_id for t in msg.transforms)
        subs = [rospy.Subscriber(t, TFMessage, on_tf, queue_size=100)
                for t in ("/tf", "/tf_static")]
        try:
            cfg = rviz_config()
            want = {f"vicon/{s}" for s in default_world()["vicon_subjects"]}
            for d in displays(cfg, "rviz/RobotModel"):
                r = d["TF Prefix"]
                want |= {f"{r}/{link}" for link in urdf_links(r)} | {f"{r}/odom"}
            # link frames of robots at rest come once a second (sim)
            wait_for(lambda: want <= seen, 20.0, what=f"tf frames {sorted(want - seen)}")
        finally:
            for s in subs:
                s.unregister()

    def test_launch_without_a_display_runs_the_markers_and_says_why(self, sim):
        from visualization_msgs.msg import MarkerArray

        rospy, d = sim
        log = d / "launch_nodisplay.log"
        room = Latest(rospy, mk.ROOM_TOPIC, MarkerArray)
        env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
        proc = roslaunch_rviz(log, env)
        try:
            # from the launch's output: a node's first /rosout lines may precede any subscriber
            note = wait_for(lambda: next((line for line in log.read_text().splitlines()
                                          if "tms_markers: rviz not started" in line), None),
                            30.0, what="the note why rviz was not started")
            assert "[WARN]" in note and "DISPLAY=''" in note and "gui:=true" in note
            room.wait(lambda m: len(ns_ids(m, "furniture")) == 18, 20.0,
                      what="the room drawn from the simulator's description")
            for r, path in URDF.items():
                assert rospy.get_param(f"/{r}/robot_description") == path.read_text()
            assert "tms_rviz" not in log.read_text()
            assert proc.poll() is None
        finally:
            stop_process(proc)
            room.close()

    @pytest.mark.skipif(not rviz_and_xvfb(), reason="rviz or Xvfb is not installed "
                        "(apt-get install rviz xvfb)")
    def test_rviz_shows_the_system_under_xvfb(self, sim):
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Path as PathMsg

        from tms_msg_ts.msg import TaskStatus

        rospy, d = sim
        log = d / "launch_rviz.log"
        xvfb = Xvfb(d / "xvfb.log")
        status = rospy.Publisher("/tms_ts/task_status", TaskStatus, queue_size=10, latch=True)
        plan = rospy.Publisher("/tms_rp/smartpal5_1/plan", PathMsg, queue_size=1, latch=True)
        proc = None
        try:
            env = dict(os.environ, DISPLAY=xvfb.display)
            proc = roslaunch_rviz(log, env)
            status.publish(status_msg(3, "running", active=["move"]))
            path = PathMsg()
            path.header.frame_id = "world"
            for x in (5.5, 5.2, 4.9):
                p = PoseStamped()
                p.pose.position.x, p.pose.position.y, p.pose.orientation.w = x, 1.6, 1.0
                path.poses.append(p)
            plan.publish(path)
            try:
                rospy.wait_for_service("/tms_rviz/save_config", timeout=40.0)
            except rospy.ROSException:
                raise AssertionError(f"rviz did not come up:\n{log.read_text()[-3000:]}") \
                    from None
            saved_path = d / "saved.rviz"

            def shown():
                # rviz saves what it has: marker namespaces and tf frames once they arrived
                saved = save_rviz_config(rospy, "/tms_rviz/save_config", saved_path)
                shown = {x["Name"]: x for x in saved["Visualization Manager"]["Displays"]}
                ok = ("furniture" in (shown["Room"].get("Namespaces") or {}) and
                      "task_status" in (shown["Task status"].get("Namespaces") or {}) and
                      "vicon/smartpal5_1" in shown["TF"]["Frames"])
                return saved if ok else None
            saved = wait_for(shown, 30.0, interval=0.5, what="rviz showing markers and tf")
            time.sleep(3.0)  # it stays up with the data flowing
            assert proc.poll() is None and "has died" not in log.read_text(), log.read_text()

            # every display and setting of tms.rviz was understood (rviz saves what it loaded)
            ours = rviz_config()
            vm, svm = ours["Visualization Manager"], saved["Visualization Manager"]
            assert [(x["Class"], x["Name"]) for x in svm["Displays"]] == [
                (x["Class"], x["Name"]) for x in vm["Displays"]]
            for mine, theirs in zip(vm["Displays"], svm["Displays"], strict=True):
                for key in ("Marker Topic", "Topic", "Robot Description", "TF Prefix"):
                    assert mine.get(key) == theirs.get(key), (mine["Name"], key)
            assert svm["Global Options"]["Fixed Frame"] == "world"
            view = svm["Views"]["Current"]
            assert view["Class"] == "rviz/TopDownOrtho"
            assert view["Scale"] == pytest.approx(vm["Views"]["Current"]["Scale"])
            frames = svm["Displays"][2]["Frames"]
            assert frames["vicon/kxp"]["Value"] and frames["vicon/person_1"]["Value"]
            assert not frames["smartpal5_1/r_arm_link1"]["Value"]
            errors = [line for line in log.read_text(errors="replace").splitlines()
                      if ("ERROR" in line.upper() or "failed" in line.lower())
                      and line.strip() not in RVIZ_NOISE]
            assert errors == [], "\n".join(errors)
        finally:
            if proc is not None:
                stop_process(proc)
            status.unregister()
            plan.unregister()
            xvfb.stop()
