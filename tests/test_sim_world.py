"""The ROS-free simulator core (tms_sim): world and scenario files, robots, base motion with
collision prevention, joints, holding objects, odometry, VICON, contacts, rendering."""
from __future__ import annotations

import colorsys
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from tms_sim.imaging import decode_png, encode_png
from tms_sim.spec import SpecError, load_scenario, load_world, number, scenario_names
from tms_sim.world import SimError, SimWorld

PI = math.pi

# SPEC §4: furniture id -> (x, y, yaw) of the paper-era DB
SPEC_FURNITURE = {
    6001: (6.80, 4.10, 0.0), 6002: (7.70, 3.00, 0.0), 6003: (6.80, 3.00, 0.0),
    6004: (6.80, 0.20, PI), 6006: (4.45, 3.008, 0.0), 6007: (4.00, 2.65, -PI / 2),
    6008: (4.00, 1.85, -PI / 2), 6009: (0.50, 1.10, PI / 2), 6010: (4.15, 1.95, PI / 2),
    6011: (1.90, 4.23, 0.0), 6012: (0.72, 4.193, 0.0), 6013: (0.72, 3.90, 0.0),
    6014: (3.50, 2.20, 0.0), 6015: (3.50, 2.70, PI), 6016: (3.50, 1.70, 0.0),
    6019: (2.00, 2.00, 0.0), 6020: (1.30, 0.30, 0.0), 6021: (0.40, 2.50, 0.0),
}

ROBOTS = {  # name -> (movable joints, base DOF, total DOF, size x y z, mass)
    "smartpal5_1": (18, 3, 21, (0.555, 0.613, 1.325), 119.0),
    "kxp": (6, 2, 8, (0.500, 0.600, 0.960), 17.0),
}


@pytest.fixture(scope="module")
def world():
    """The default scenario, shared by tests that only read it."""
    w = SimWorld(scenario="shelf_fetch")
    w.step(24)
    yield w
    w.close()


def angle_diff(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2 * PI))


def drive(w: SimWorld, robot: str, vx: float, vy: float, wz: float, seconds: float) -> None:
    """Command a twist for `seconds` of sim time, refreshed like a controller at 10 Hz."""
    steps = int(round(seconds * w.rate))
    for k in range(steps):
        if k % int(w.rate / 10) == 0:
            w.set_cmd_vel(robot, vx, vy, wz)
        w.step()
    w.set_cmd_vel(robot, 0.0, 0.0, 0.0)


def settle_joints(w: SimWorld, robot: str, limit_s: float = 10.0) -> None:
    for _ in range(int(limit_s * w.rate)):
        if not w.joints_moving(robot):
            break
        w.step()
    w.step(int(0.5 * w.rate))


# ---------------------------------------------------------------- robots and world


def test_both_robots_have_the_issue_dof_names_sizes_and_masses(world):
    for name, (movable, base, total, size, mass) in ROBOTS.items():
        spec = world.world.robot_named(name)
        joints = world.joint_names(name)
        assert len(joints) == movable and spec.base_dof == base
        assert len(joints) + spec.base_dof == total
        urdf_mass = sum(float(m.get("value")) for m in ET.parse(spec.urdf).iter("mass"))
        assert urdf_mass == pytest.approx(mass, abs=0.01), name
        # the zero pose, floor at z = 0 (Bullet AABBs include a collision margin of a few mm)
        x, y, yaw = world.base_pose(name)
        lo, hi = world.robot_aabb(name)
        ext = np.array(hi) - np.array(lo)
        if angle_diff(yaw, PI / 2) < 1e-6 or angle_diff(yaw, -PI / 2) < 1e-6:
            ext[[0, 1]] = ext[[1, 0]]
        assert ext[:2] == pytest.approx(size[:2], abs=0.008), name
        assert hi[2] == pytest.approx(size[2], abs=0.008), name
        for jn, (lo_j, hi_j, vel) in world.joint_limits(name).items():
            assert lo_j < hi_j and 0 < vel <= 2.0, jn
            assert hi_j - lo_j <= 2 * PI, jn
        for hand in spec.hands:
            assert hand in world.link_names(name)
    sp = world.joint_names("smartpal5_1")
    assert {"waist_yaw", "waist_pitch", "r_gripper_joint", "l_gripper_joint"} <= set(sp)
    assert {f"{s}_arm_j{i}" for s in "rl" for i in range(1, 8)} <= set(sp)
    assert world.joint_names("kxp") == [*(f"katana_j{i}" for i in range(1, 6)),
                                        "katana_gripper_joint"]


def test_robot_reach_is_plausible():
    """SmartPal V's hand reaches ~0.6 m from a 1.1 m shoulder; the Katana ~0.6 m from 0.6 m."""
    w = SimWorld(scenario="shelf_fetch")
    try:
        for robot, link, shoulder_link, up in (
                ("smartpal5_1", "r_hand_link", "r_arm_link1", {}),
                ("kxp", "katana_hand_link", "katana_link2",
                 {"katana_j4": PI / 2})):
            sh = np.array(w.link_pose(robot, shoulder_link)[0])
            if robot == "smartpal5_1":
                assert sh[2] == pytest.approx(1.10, abs=0.05)
            else:
                assert sh[2] == pytest.approx(0.60, abs=0.05)
            if up:
                w.set_joint_targets(robot, list(up), list(up.values()))
                settle_joints(w, robot)
            hand = np.array(w.link_pose(robot, link)[0])
            reach = float(np.linalg.norm(hand - sh))
            assert 0.5 <= reach <= 0.75, (robot, reach)
    finally:
        w.close()


def test_every_spec_furniture_piece_is_at_its_position(world):
    w, d = world.world.room.size
    assert (w, d) == (8.0, 4.5)
    for fid, (x, y, yaw) in SPEC_FURNITURE.items():
        f = world.world.furniture_named(fid)
        assert f is not None, fid
        assert (f.x, f.y) == pytest.approx((x, y), abs=1e-9), f.name
        assert angle_diff(f.yaw, yaw) < 1e-9, f.name
        sx, sy, sz = world.furniture_pose(fid)
        assert (sx, sy) == pytest.approx((x, y), abs=1e-3), f.name
        assert angle_diff(sz, yaw) < 1e-3, f.name
        # its footprint lies inside the room
        c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
        hx, hy = (c * f.size[0] + s * f.size[1]) / 2, (s * f.size[0] + c * f.size[1]) / 2
        assert hx - 1e-9 <= x <= w - hx + 1e-9 and hy - 1e-9 <= y <= d - hy + 1e-9, f.name
    names = {f.id: f.name for f in world.world.furniture}
    assert names[6010] == "shelf" and names[6003] == "small_table" and names[6019] == "wagon"
    for fid in (6010, 6012):  # the shelf and the desk are brown
        r, g, b, _ = world.world.furniture_named(fid).rgba
        h, s, v = colorsys.rgb_to_hsv(r, g, b)
        assert 15 / 360 <= h <= 40 / 360 and s > 0.5 and 0.3 < v < 0.8, fid
    assert not world.world.furniture_named("wagon").static


def test_objects_person_and_scenarios():
    assert {"default", "shelf_fetch", "smartpal_fetch", "kxp_fetch"} <= set(scenario_names())
    expect = {"default": (6003, (5.50, 1.50, PI), (4.70, 0.80, 0.0), (6.50, 1.00, PI)),
              "shelf_fetch": (6010, (5.50, 1.50, PI), (4.70, 0.80, 0.0), (6.50, 1.00, PI)),
              "smartpal_fetch": (6010, (5.50, 1.50, PI), None, (6.50, 1.00, PI)),
              "kxp_fetch": (6003, None, (4.70, 0.80, 0.0), (1.25, 3.00, -PI / 4))}
    for name, (fid, sp, kxp, person) in expect.items():
        w = SimWorld(scenario=name)
        try:
            w.step(48)
            for robot, pose in (("smartpal5_1", sp), ("kxp", kxp)):
                if pose is not None:
                    assert w.base_pose(robot)[:2] == pytest.approx(pose[:2])
                    assert angle_diff(w.base_pose(robot)[2], pose[2]) < 1e-9
            chip = next(o for o in w.objects() if o.name == "chipstar_red")
            assert chip.id == 7001 and chip.furniture_id == fid and chip.held_by == ""
            spec = w.world.object_named(7001)
            assert (spec.radius, spec.height, spec.mass) == (0.0375, 0.235, 0.1)
            surface = w.world.furniture_named(fid).surface
            assert chip.position[2] == pytest.approx(surface + 0.235 / 2, abs=0.005)
            marker, _ = w.true_pose("person_1")
            assert marker == pytest.approx((person[0], person[1], 1.60), abs=1e-3)
            # every start pose is free: nothing touches the robots
            for robot in w.robot_names:
                for body in w.body_names:
                    if body not in (robot, "floor") and body not in w.object_names():
                        assert w.min_distance(robot, body, 0.05) > 0.02, (name, robot, body)
            assert not w.contacts
        finally:
            w.close()


def test_bad_world_and_scenario_files_name_the_problem(tmp_path):
    with pytest.raises(SpecError, match="unknown scenario 'nope'.*default"):
        load_scenario("nope")
    world = load_world()
    bad = tmp_path / "bad.yaml"
    bad.write_text("world: tms_room\nrobots:\n  r2d2: [1, 1, 0]\n")
    with pytest.raises(SpecError, match="unknown robot 'r2d2'"):
        load_scenario(str(bad), world)
    bad.write_text("world: tms_room\nfurniture:\n  shelf: [1, 1, 0]\n")
    with pytest.raises(SpecError, match="furniture.shelf: only movable furniture"):
        SimWorld(scenario=str(bad))
    bad.write_text("objects:\n  chipstar_red: {place: fridge}\n")
    with pytest.raises(SpecError, match="place: no furniture 'fridge'"):
        load_scenario(str(bad), world)
    bad.write_text("robots:\n  kxp: [1, pi/x, 0]\n")
    with pytest.raises(SpecError, match=r"robots.kxp\[1\]: 'pi/x' is not a number"):
        load_scenario(str(bad), world)
    src = open(world.path, encoding="utf-8").read()
    wbad = tmp_path / "w.yaml"
    wbad.write_text(src.replace("size: [0.90, 0.26, 0.70]", "size: [0.90, -0.26, 0.70]"))
    with pytest.raises(SpecError, match=r"furniture\[8\] \(6010\).size: every value must be"):
        load_world(wbad)
    assert number("-pi/4", "x") == pytest.approx(-PI / 4)
    assert number("2*pi", "x") == pytest.approx(2 * PI)


def test_a_scenario_file_added_by_a_user_is_used(tmp_path):
    sc = tmp_path / "mine.yaml"
    sc.write_text("world: tms_room\nrobots:\n  kxp: [2.0, 1.0, pi/2]\n"
                  "objects:\n  chipstar_red: {place: floor, at: [3.0, 1.0]}\n")
    w = SimWorld(scenario=str(sc))
    try:
        assert w.robot_names == ["kxp"] and "person_1" not in w.vicon_subjects
        w.step(120)
        chip = next(o for o in w.objects() if o.name == "chipstar_red")
        assert chip.furniture_id == 0 and chip.position[:2] == pytest.approx((3.0, 1.0), abs=0.01)
    finally:
        w.close()


# ---------------------------------------------------------------- base motion


def test_a_base_driven_into_the_shelf_stops_before_touching_it():
    w = SimWorld(scenario="shelf_fetch")
    try:
        # SmartPal faces -x, straight at the shelf (front face at x = 4.28)
        drive(w, "smartpal5_1", 0.3, 0.0, 0.0, 6.0)
        x, y, yaw = w.base_pose("smartpal5_1")
        gap = w.min_distance("smartpal5_1", "shelf")
        assert 0.0 < gap <= 0.02
        assert x == pytest.approx(4.28 + 0.555 / 2 + 0.01, abs=0.01) and y == pytest.approx(1.5)
        assert w.blocked_steps("smartpal5_1") > 0
        assert w.contact_events == 0 and not w.contacts  # a refused step is not a contact
        assert w.base_twist("smartpal5_1") == (0.0, 0.0, 0.0)
        # backing away is allowed
        drive(w, "smartpal5_1", -0.2, 0.0, 0.0, 1.0)
        assert w.base_pose("smartpal5_1")[0] == pytest.approx(x + 0.2, abs=0.01)
    finally:
        w.close()


def test_kxp_turns_in_place_ignores_vy_and_stops_at_a_partition():
    w = SimWorld(scenario="shelf_fetch")
    try:
        drive(w, "kxp", 0.0, 0.3, 0.0, 1.0)  # differential: no sideways motion
        assert w.base_pose("kxp") == pytest.approx((4.70, 0.80, 0.0))
        drive(w, "kxp", 0.0, 0.0, 0.5, PI)  # a quarter turn at 0.5 rad/s
        x, y, yaw = w.base_pose("kxp")
        assert (x, y) == pytest.approx((4.70, 0.80)) and yaw == pytest.approx(PI / 2, abs=1e-3)
        drive(w, "kxp", 0.4, 0.0, 0.0, 7.0)  # towards partition1 (y 2.988 .. 3.028)
        assert 0.0 < w.min_distance("kxp", "partition1") <= 0.02
        assert w.base_pose("kxp")[1] == pytest.approx(2.988 - 0.25 - 0.01, abs=0.01)
        assert w.contact_events == 0
    finally:
        w.close()


def test_twist_is_clamped_and_dropped_after_the_watchdog_timeout():
    w = SimWorld(scenario="shelf_fetch", cmd_timeout=0.5)
    try:
        w.set_cmd_vel("kxp", 5.0, 0.0, 0.0)  # limited to 0.7 m/s, then 0.5 s of motion
        w.step(int(2 * w.rate))
        assert w.base_pose("kxp")[0] == pytest.approx(4.70 + 0.7 * 0.5, abs=0.01)
        with pytest.raises(SimError, match="cmd_vel of kxp.*nan"):
            w.set_cmd_vel("kxp", float("nan"))
        with pytest.raises(SimError, match="unknown robot 'r2d2'"):
            w.set_cmd_vel("r2d2", 0.1)
    finally:
        w.close()


# ---------------------------------------------------------------- joints


def test_joint_targets_are_reached_within_limits_and_velocity_limits():
    w = SimWorld(scenario="shelf_fetch")
    try:
        targets = {"waist_yaw": 0.3, "waist_pitch": 0.4, "r_arm_j1": -1.2, "r_arm_j2": -0.3,
                   "r_arm_j4": -1.0, "r_arm_j6": 0.5, "r_gripper_joint": 0.8}
        limits = w.joint_limits("smartpal5_1")
        w.set_joint_targets("smartpal5_1", list(targets), list(targets.values()),
                            max_velocity=0.5)
        names = w.joint_names("smartpal5_1")
        prev = np.array(w.joint_state("smartpal5_1")[1])
        fastest = 0.0
        for _ in range(int(8 * w.rate)):
            w.step()
            q = np.array(w.joint_state("smartpal5_1")[1])
            fastest = max(fastest, float(np.max(np.abs(q - prev))) * w.rate)
            prev = q
            for n, v in zip(names, q, strict=True):
                lo, hi, _ = limits[n]
                assert lo - 0.01 <= v <= hi + 0.01, n
        # the ramp keeps to max_velocity; the elbow briefly exceeds it as the waist swings it
        assert fastest <= 0.5 * 1.25
        assert not w.joints_moving("smartpal5_1")
        q = dict(zip(names, w.joint_state("smartpal5_1")[1], strict=True))
        for n, v in targets.items():
            assert q[n] == pytest.approx(v, abs=0.01), n
        assert q["l_arm_j1"] == pytest.approx(0.0, abs=0.01)  # untouched joints stay put
        w.set_joint_targets("kxp", ["katana_j2", "katana_j4"], [1.0, 1.5])
        settle_joints(w, "kxp")
        q = dict(zip(w.joint_names("kxp"), w.joint_state("kxp")[1], strict=True))
        assert (q["katana_j2"], q["katana_j4"]) == pytest.approx((1.0, 1.5), abs=0.01)
    finally:
        w.close()


def test_joint_targets_without_positions_hold_the_joints_where_they_are(world):
    names = world.joint_names("kxp")
    world.set_joint_targets("kxp", ["katana_j2"], [1.2], max_velocity=0.5)
    for _ in range(int(0.6 * world.rate)):
        world.step()
    mid = dict(zip(names, world.joint_state("kxp")[1], strict=True))["katana_j2"]
    assert 0.1 < mid < 1.0  # on its way
    world.set_joint_targets("kxp", ["katana_j2"], [])
    for _ in range(int(1.0 * world.rate)):
        world.step()
    held = dict(zip(names, world.joint_state("kxp")[1], strict=True))["katana_j2"]
    assert held == pytest.approx(mid, abs=0.01)  # stopped there, not driven on or back
    with pytest.raises(SimError, match="robot kxp has no joint 'r_arm_j1' \\(position 0"):
        world.set_joint_targets("kxp", ["r_arm_j1"], [])


def test_bad_joint_targets_name_the_problem(world):
    with pytest.raises(SimError, match="target 0.5000 of smartpal5_1 joint r_arm_j4 is outside"):
        world.set_joint_targets("smartpal5_1", ["r_arm_j4"], [0.5])
    with pytest.raises(SimError, match="robot kxp has no joint 'r_arm_j1' \\(position 1"):
        world.set_joint_targets("kxp", ["katana_j1", "r_arm_j1"], [0.0, 0.0])
    with pytest.raises(SimError, match="2 names but 1 positions"):
        world.set_joint_targets("kxp", ["katana_j1", "katana_j2"], [0.0])
    with pytest.raises(SimError, match="katana_j1: nan is not a finite"):
        world.set_joint_targets("kxp", ["katana_j1"], [float("nan")])
    with pytest.raises(SimError, match="given twice"):
        world.set_joint_targets("kxp", ["katana_j1", "katana_j1"], [0.0, 0.1])
    with pytest.raises(SimError, match="max_velocity -1"):
        world.set_joint_targets("kxp", ["katana_j1"], [0.0], max_velocity=-1)


def test_link_transforms_are_relative_to_base_link(world):
    names = world.link_names("smartpal5_1")
    pos, quat = world.link_transforms("smartpal5_1")
    assert pos.shape == (len(names), 3) and quat.shape == (len(names), 4)
    hand = names.index("r_hand_link")
    # zero pose: the right hand hangs beside the torso (x forward, right = -y)
    assert pos[hand] == pytest.approx((0.05, -0.25, 0.44), abs=0.005)
    assert np.allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-6)
    head = names.index("head_link")
    assert pos[head][2] == pytest.approx(1.13, abs=0.01)


# ---------------------------------------------------------------- holding objects


def test_an_attached_object_follows_the_hand_and_can_be_released():
    w = SimWorld(scenario="shelf_fetch")
    try:
        with pytest.raises(SimError, match="chipstar_red is .* farther than max_distance"):
            w.attach("smartpal5_1", "r_hand_link", "chipstar_red", 0.05)
        with pytest.raises(SimError, match="has no link 'paw' \\(hands: r_hand_link"):
            w.attach("smartpal5_1", "paw", "chipstar_red", 0.05)
        with pytest.raises(SimError, match="unknown object 'pringles'"):
            w.attach("smartpal5_1", "r_hand_link", "pringles", 0.05)
        # the greentea bottle stands on the shelf ~1.3 m away: hold it from afar for this test
        d = w.attach("smartpal5_1", "r_hand_link", "greentea_bottle", 2.0)
        assert 0.5 < d < 2.0
        with pytest.raises(SimError, match="already held by smartpal5_1"):
            w.attach("kxp", "katana_hand_link", "greentea_bottle", 2.0)

        def rel() -> np.ndarray:
            hp, hq = w.link_pose("smartpal5_1", "r_hand_link")
            op, _ = w.object_pose("greentea_bottle")
            m = np.array(w._c.getMatrixFromQuaternion(hq)).reshape(3, 3)
            return m.T @ (np.array(op) - np.array(hp))

        r0 = rel()
        z0 = w.object_pose("greentea_bottle")[0][2]
        w.set_joint_targets("smartpal5_1", ["waist_pitch", "r_arm_j1"], [-0.1, -0.3])
        settle_joints(w, "smartpal5_1")
        drive(w, "smartpal5_1", -0.2, 0.1, 0.2, 1.5)
        w.step(120)
        assert rel() == pytest.approx(r0, abs=0.01)
        assert w.object_pose("greentea_bottle")[0][2] > z0 + 0.05  # lifted off the shelf
        info = next(o for o in w.objects() if o.name == "greentea_bottle")
        assert info.held_by == "smartpal5_1" and info.furniture_id == 0
        assert w.holder("greentea_bottle") == "smartpal5_1"
        with pytest.raises(SimError, match="farther than its reach 0.60"):
            w.detach("greentea_bottle", "person_1")
        with pytest.raises(SimError, match="cannot hand greentea_bottle to 'ghost'"):
            w.detach("greentea_bottle", "ghost")
        assert w.detach("greentea_bottle") == ""
        with pytest.raises(SimError, match="not held"):
            w.detach("greentea_bottle")
        w.step(int(2 * w.rate))
        assert w.object_pose("greentea_bottle")[0][2] < 0.15  # dropped on the floor
        assert w.holder("greentea_bottle") == ""
    finally:
        w.close()


def test_handing_an_object_to_the_person_keeps_it_at_their_hand(tmp_path):
    # KXP's folded hand is at (2.42, 1.0, 0.93); the person's hand 0.3 m in front of them at
    # 1.0 m, here (2.68, 1.0, 1.0): within their reach
    sc = tmp_path / "handover.yaml"
    sc.write_text("world: tms_room\nrobots:\n  kxp: [2.5, 1.0, 0.0]\nperson: [2.98, 1.0, pi]\n"
                  "objects:\n  chipstar_red: {place: floor, at: [1.0, 1.0]}\n")
    w = SimWorld(scenario=str(sc))
    try:
        w.step(24)
        hand, _ = w.link_pose("kxp", "katana_hand_link")
        w.set_object_pose("chipstar_red", hand)  # into the gripper
        assert w.attach("kxp", "katana_hand_link", "chipstar_red") == pytest.approx(0.0)
        w.step(120)
        assert w.object_pose("chipstar_red")[0] == pytest.approx(hand, abs=0.01)
        with pytest.raises(SimError, match="chipstar_red is already held by kxp"):
            w.detach("chipstar_red", "kxp")
        assert w.detach("chipstar_red", "person_1") == "person_1"
        pos0 = w.object_pose("chipstar_red")[0]
        w.set_joint_targets("kxp", ["katana_j2"], [0.0])
        settle_joints(w, "kxp")
        drive(w, "kxp", -0.3, 0.0, 0.0, 1.0)
        w.step(240)
        assert w.object_pose("chipstar_red")[0] == pytest.approx(pos0, abs=0.01)
        info = next(o for o in w.objects() if o.name == "chipstar_red")
        assert info.held_by == "person_1"
        hand, _ = w.link_pose("person_1", "hand")
        assert hand == pytest.approx((2.68, 1.0, 1.0), abs=1e-3)
    finally:
        w.close()


# ---------------------------------------------------------------- sensors


def test_odometry_drifts_only_when_configured():
    out = {}
    for drift in (0.0, 0.05):
        w = SimWorld(scenario="shelf_fetch", odom_drift=drift, seed=1)
        try:
            drive(w, "kxp", 0.5, 0.0, 0.0, 2.0)
            drive(w, "kxp", 0.0, 0.0, 0.5, 2.0)
            drive(w, "kxp", 0.3, 0.0, 0.0, 1.0)
            x, y, yaw = w.base_pose("kxp")
            x0, y0, yaw0 = w.start_pose("kxp")
            c, s = math.cos(yaw0), math.sin(yaw0)
            truth = (c * (x - x0) + s * (y - y0), -s * (x - x0) + c * (y - y0), yaw - yaw0)
            o = w.odometry("kxp")
            out[drift] = (truth, (o.x, o.y, o.yaw))
        finally:
            w.close()
    truth, odom = out[0.0]
    assert odom == pytest.approx(truth, abs=1e-9)
    truth, odom = out[0.05]
    err = math.hypot(odom[0] - truth[0], odom[1] - truth[1])
    assert 0.02 < err < 0.3 and angle_diff(odom[2], truth[2]) > 0.01


def test_vicon_noise_dropout_and_subjects():
    w = SimWorld(scenario="shelf_fetch")
    try:
        assert w.vicon_subjects == ["smartpal5_1", "kxp", "wagon", "person_1"]
        pos, q = w.vicon_pose("kxp")
        assert pos == pytest.approx((4.70, 0.80, 0.0)) and q == pytest.approx((0, 0, 0, 1))
        pos, _ = w.vicon_pose("wagon")
        assert pos == pytest.approx((2.0, 2.0, 0.0), abs=0.002)
        with pytest.raises(SimError, match="unknown VICON subject 'chipstar_red'"):
            w.vicon_pose("chipstar_red")
    finally:
        w.close()
    w = SimWorld(scenario="shelf_fetch", vicon_noise=0.01, vicon_dropout=0.3, seed=5)
    try:
        got = [w.vicon_pose("kxp") for _ in range(2000)]
        kept = [g[0] for g in got if g is not None]
        assert 0.6 < len(kept) / len(got) < 0.8
        std = np.std(np.array(kept), axis=0)
        assert std == pytest.approx((0.01, 0.01, 0.01), rel=0.15)
    finally:
        w.close()


def test_same_seed_same_run_other_seed_other_noise():
    def run(seed: int) -> tuple:
        w = SimWorld(scenario="shelf_fetch", seed=seed, odom_drift=0.02, vicon_noise=0.005,
                     vicon_dropout=0.2)
        try:
            vic = []
            w.set_joint_targets("smartpal5_1", ["r_arm_j1", "r_arm_j4"], [-0.8, -0.6])
            for k in range(480):
                if k % 24 == 0:
                    w.set_cmd_vel("kxp", 0.3, 0.0, 0.4)
                    w.set_cmd_vel("smartpal5_1", 0.0, 0.2, 0.0)
                w.step()
                if k % 4 == 0:
                    vic.append(w.vicon_pose("kxp"))
            objs = [o.position for o in w.objects()]
            return vic, w.odometry("kxp"), w.joint_state("smartpal5_1")[1], objs
        finally:
            w.close()

    a, b, c = run(7), run(7), run(8)
    assert a == b
    assert a[0] != c[0]


def test_contact_between_an_arm_and_furniture_is_detected():
    w = SimWorld(scenario="shelf_fetch")
    try:
        drive(w, "smartpal5_1", 0.3, 0.0, 0.0, 4.0)  # up to the shelf, stopped by prevention
        assert w.contact_events == 0
        # swing the hanging right arm forward: the hand (at 0.44 m) meets the shelf's front face
        # (x = 4.28) and cannot pass through it
        w.set_joint_targets("smartpal5_1", ["r_arm_j1"], [-1.0])
        settle_joints(w, "smartpal5_1", 6.0)
        assert ("smartpal5_1", "shelf") in w.contacts
        assert w.contact_events >= 1
        assert w.link_pose("smartpal5_1", "r_hand_link")[0][0] > 4.28 - 0.01
        q = dict(zip(w.joint_names("smartpal5_1"), w.joint_state("smartpal5_1")[1], strict=True))
        assert q["r_arm_j1"] > -0.8  # held back far short of its target
    finally:
        w.close()


# ---------------------------------------------------------------- rendering


def brown_fraction(img: np.ndarray) -> float:
    hsv = np.array([colorsys.rgb_to_hsv(*(p / 255.0)) for p in img.reshape(-1, 3)])
    brown = ((hsv[:, 0] >= 15 / 360) & (hsv[:, 0] <= 40 / 360) & (hsv[:, 1] > 0.5)
             & (hsv[:, 2] > 0.2) & (hsv[:, 2] < 0.8))
    return float(brown.mean())


def test_render_shows_the_brown_shelf_and_desk(world):
    img = world.render("shelf", 96, 72)
    assert img.shape == (72, 96, 3) and img.dtype == np.uint8
    assert img.std() > 10  # not a blank image
    assert brown_fraction(img) > 0.03
    desk = world.render("small_table", 96, 72)  # the brown desk of the KXP experiment
    assert brown_fraction(desk) > 0.03 and not np.array_equal(desk, img)
    over = world.render("", 64, 48)
    assert over.shape == (48, 64, 3)
    png = encode_png(img)
    assert png.startswith(b"\x89PNG") and np.array_equal(decode_png(png), img)
    with pytest.raises(SimError, match="unknown camera 'ceiling'.*overview"):
        world.render("ceiling")
    with pytest.raises(SimError, match="width 5000"):
        world.render("", 5000, 10)


def test_follow_camera_frames_the_robot_and_moves_with_it():
    """follow/<robot>: the eye stays inside the room, close enough that the robot fills a good
    part of the frame, and the view changes when the robot drives and turns."""
    w = SimWorld(scenario="shelf_fetch")
    try:
        w.step(24)
        assert {"follow/smartpal5_1", "follow/kxp"} <= set(w.camera_names())
        frames = []
        for _ in range(3):
            cam = w.follow_camera("smartpal5_1")
            x, y, _ = w.base_pose("smartpal5_1")
            room_w, room_d = w.world.room.size
            assert 0 < cam.eye[0] < room_w and 0 < cam.eye[1] < room_d
            dist = math.dist(cam.eye, (x, y, 0.65))  # to the middle of the 1.325 m robot
            # its height takes at least a third of the vertical field of view
            assert math.degrees(2 * math.atan(0.66 / dist)) > cam.fov / 3
            assert math.hypot(cam.target[0] - x, cam.target[1] - y) < 0.5
            frames.append(w.render("follow/smartpal5_1", 160, 120).astype(float))
            drive(w, "smartpal5_1", 0.0, 0.0, 0.8, 1.0)  # a turn of 0.8 rad in place
        # the camera turns with the robot: the room behind it moves through the frame
        assert all(np.abs(a - b).mean() > 10 for a, b in zip(frames, frames[1:], strict=False))
        with pytest.raises(SimError, match="unknown camera 'follow/nobody'"):
            w.render("follow/nobody")
    finally:
        w.close()
