"""tms_rp without ROS: the room grid, A*, goals from the DB (SPEC §4), IK on the robots' own
URDFs, hand-over geometry, and the move/grasp/give logic over fakes (DB = the real SQLite store
seeded like the system, a kinematic fake robot per id, a fake simulator and clock)."""
from __future__ import annotations

import math
import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tms_db.store import Store
from tms_rp.commands import RobotPlanning, RpConfig
from tms_rp.estimate import route_duration
from tms_rp.goals import GoalError, facing_goal, resolve_move
from tms_rp.grid_map import Disc, GridMap, MapError, Rect, load_room, room_from_data
from tms_rp.handover import (
    HANDOVER_OFFSET,
    MAX_FROM_PERSON,
    WAY_CLEAR,
    WAY_NONE,
    WAY_WAIT,
    choose_spot,
    facing_candidates,
    facing_pose,
    footprint_gap,
    handover_candidates,
    person_takes,
)
from tms_rp.ik import ArmIk, IkError, to_base, to_world
from tms_rp.interfaces import IC, VICON, RcError, SimError
from tms_rp.planner import Footprint, PlanError, Waypoint, astar, path_length, plan_route, wrap
from tms_rp.robots import KXP, PROFILES, SMARTPAL5, UnknownRobot, profile
from tms_rp.traffic import find_blocker, route_clearance
from tms_sim.spec import load_scenario, load_world

WS = Path(__file__).resolve().parents[1]
WORLD = WS / "sim_worlds" / "worlds" / "tms_room.yaml"
ROBOTS = WS / "sim_worlds" / "robots"
PI = math.pi


@pytest.fixture(scope="module")
def room():
    return load_room(str(WORLD))


@pytest.fixture(scope="module")
def base(room):
    return room.grid(0.0, skip=room.movable)


def robot_grid(base, prof, extra=()):
    return Footprint(prof.length, prof.width, prof.margin).grid(base.with_shapes(extra))


def footprint_hits(shapes, x, y, yaw, length, width, step=0.01):
    """Independent check (point sampling, not the planner's polygons): does the rectangle
    touch a shape?"""
    u, v = np.meshgrid(np.arange(-length / 2, length / 2 + 1e-9, step),
                       np.arange(-width / 2, width / 2 + 1e-9, step))
    c, s = math.cos(yaw), math.sin(yaw)
    xs = x + c * u.ravel() - s * v.ravel()
    ys = y + s * u.ravel() + c * v.ravel()
    reach = math.hypot(length, width) / 2
    return [sh.name or sh.id for sh in shapes
            if math.hypot(sh.cx - x, sh.cy - y) <= reach + sh.extent()
            and (sh.distance(xs, ys) <= 0.0).any()]


def route_hits(shapes, route, prof, step=0.02):
    """Every pose along a route (translations sampled, turns sampled) touching a shape."""
    hits = []
    for a, b in zip(route, route[1:], strict=False):
        if b.kind == "turn":
            d = wrap(b.yaw - a.yaw)
            poses = [(a.x, a.y, a.yaw + d * k / 20) for k in range(21)]
        else:
            n = max(2, int(math.dist((a.x, a.y), (b.x, b.y)) / step) + 1)
            poses = [(a.x + (b.x - a.x) * t, a.y + (b.y - a.y) * t, b.yaw)
                     for t in np.linspace(0, 1, n)]
        for p in poses:
            h = footprint_hits(shapes, *p, prof.length, prof.width)
            if h:
                hits.append((p, h))
    return hits


# ===================================================================== grid from the world


def test_room_from_world_file(room, base):
    assert (room.width, room.height) == (8.0, 4.5)
    assert len(room.furniture) == 18 and room.movable == {6019}
    shelf = room.furniture_by_id(6010)
    assert (shelf.cx, shelf.cy, shelf.sx, shelf.sy) == (4.15, 1.95, 0.90, 0.26)
    assert shelf.yaw == pytest.approx(PI / 2)
    assert room.person_radius == 0.2 and room.person_hand == (0.30, 0.0, 1.0)
    assert (base.nx, base.ny, base.resolution) == (400, 225, 0.02)
    # the wagon is left out of the static grid (its DB pose is used instead)
    assert base.clearance(2.0, 2.0) > 0.2
    assert base.clearance(4.15, 1.95) == 0.0  # inside the shelf
    assert base.clearance(4.28 + 0.5, 1.95) == pytest.approx(0.5)  # in front of its open side


def test_grid_inflation_is_exact_clearance():
    g = GridMap([Rect(1.0, 1.0, 0.0, 0.4, 0.2)], 2.0, 2.0, inflation=0.3)
    r, c = g.cell(1.0 + 0.2 + 0.29, 1.0)  # 0.29 m right of the box: inside the inflation
    assert g.occ[r, c]
    r, c = g.cell(1.0 + 0.2 + 0.33, 1.0)
    assert not g.occ[r, c]
    # corners inflate round: a cell 0.3 m diagonally off the corner is (just) free
    x, y = 1.2 + 0.3 * math.cos(PI / 4) + 0.02, 1.1 + 0.3 * math.sin(PI / 4) + 0.02
    assert g.free(x, y) and not g.free(1.2 + 0.2, 1.1 + 0.2)
    assert not g.free(-0.1, 1.0) and not g.free(1.0, 5.0)  # off the grid


def test_world_errors_name_the_field(tmp_path):
    with pytest.raises(MapError, match="furniture shelf: missing 'size'"):
        room_from_data({"furniture": [{"id": 6010, "name": "shelf", "x": 1, "y": 1}]}, "w")
    with pytest.raises(MapError, match="furniture 6010: size"):
        room_from_data({"furniture": [{"id": 6010, "x": 1, "y": 1, "size": [0, 1, 1]}]}, "w")
    with pytest.raises(MapError, match="yaw: expected a number"):
        room_from_data({"furniture": [{"id": 1, "x": 1, "y": 1, "size": [1, 1, 1],
                                       "yaw": "sideways"}]}, "w")
    with pytest.raises(MapError, match="no_such.yaml"):
        load_room(str(tmp_path / "no_such.yaml"))


# ===================================================================== A* and routes


def test_astar_is_optimal_in_free_space():
    g = GridMap([], 2.0, 2.0, inflation=0.0, band=0.0)
    path = astar(g, (0.11, 0.11), (1.51, 0.71))
    length = sum(math.dist(a, b) for a, b in zip(path, path[1:], strict=False))
    dc, dr = 70, 30  # cells
    octile = (dc + dr + (math.sqrt(2) - 2) * min(dc, dr)) * 0.02
    assert length == pytest.approx(octile, abs=1e-6)


@pytest.mark.parametrize("prof", [SMARTPAL5, KXP], ids=lambda p: p.name)
def test_routes_avoid_furniture_with_the_footprint(room, base, prof):
    grid = robot_grid(base, prof, [Rect(2.0, 2.0, 0.0, 0.5, 0.4, 6019, "wagon")])
    shapes = [*room.shapes(skip=room.movable), Rect(2.0, 2.0, 0.0, 0.5, 0.4, 6019, "wagon")]
    legs = [((5.5, 1.5, PI), (4.90, 1.65, PI)),      # to the shelf
            ((4.90, 1.65, PI), (1.90, 3.40, PI / 2)),  # around the partitions to the big shelf
            ((4.70, 0.80, 0.0), (6.70, 1.90, PI / 2)),  # to the small table
            ((6.70, 1.90, PI / 2), (1.70, 2.80, -PI / 4))]  # across the room
    for start, goal in legs:
        route = plan_route(grid, start, goal, Footprint(prof.length, prof.width, prof.margin),
                           prof.holonomic)
        assert route[0].pose == start and route[-1].pose == pytest.approx(goal)
        assert route_hits(shapes, route, prof) == [], (start, goal)
        # a straight line would cross furniture for the long legs: the route bends
        if math.dist(start[:2], goal[:2]) > 3:
            assert len(route) > 2
        for a, b in zip(route, route[1:], strict=False):
            if b.kind == "move" and not prof.holonomic:  # KXP faces (or backs) along a move
                h = math.atan2(b.y - a.y, b.x - a.x)
                assert min(abs(wrap(h - b.yaw)), abs(wrap(h - b.yaw + PI))) < 1e-6
            if b.kind == "turn":
                assert (a.x, a.y) == (b.x, b.y)


def test_plan_errors_name_start_goal_or_path(room, base):
    prof = SMARTPAL5
    grid = robot_grid(base, prof)
    fp = Footprint(prof.length, prof.width, prof.margin)
    with pytest.raises(PlanError, match=r"goal \(4\.150, 1\.950.*in collision"):
        plan_route(grid, (5.5, 1.5, PI), (4.15, 1.95, 0.0), fp, True)
    with pytest.raises(PlanError, match=r"start \(6\.800, 3\.000.*in collision"):
        plan_route(grid, (6.8, 3.0, 0.0), (5.5, 1.5, PI), fp, True)
    # a wall across the room: no way from one side to the other
    walled = robot_grid(base.with_shapes([Rect(5.6, 2.25, 0.0, 0.1, 4.5, 0, "wall")]), prof)
    with pytest.raises(PlanError, match="no path"):
        plan_route(walled, (5.0, 1.0, 0.0), (7.0, 1.5, 0.0), fp, True)
    with pytest.raises(PlanError, match="finite"):
        plan_route(grid, (5.0, math.nan, 0.0), (7.0, 1.5, 0.0), fp, True)


def test_goal_in_a_tight_spot_is_approached_straight(base):
    # a box right in front of a goal: the centre is inside the inflated map but the footprint
    # fits; the route ends with a straight move along the goal's heading
    prof = KXP
    goal = (6.0, 1.2, 0.0)
    box = Rect(goal[0] + 0.25 + 0.06 + 0.2, goal[1], 0.0, 0.4, 1.2, 0, "box")
    grid = robot_grid(base, prof, [box])
    assert not grid.free(*goal[:2])
    route = plan_route(grid, (5.0, 0.6, 0.0), goal, Footprint(prof.length, prof.width,
                                                               prof.margin), False)
    last, before = route[-1], route[-2]
    assert last.kind == "move" and last.yaw == pytest.approx(0.0)
    assert abs(before.y - goal[1]) < 1e-6 and before.x < goal[0]  # straight in along +x
    assert route_hits([*base.shapes, box], route, prof) == []


# ===================================================================== DB-backed fakes


class FakeDb:
    """The Db interface over the real store (seeded like the system)."""

    def __init__(self) -> None:
        self.store = Store(":memory:")
        self.writes: list[dict] = []
        self.lock = threading.Lock()

    def definition(self, id):
        with self.lock:
            return self.store.definition(int(id))

    def current(self, id, sensor=0):
        with self.lock:
            rows = self.store.current(int(id), int(sensor))
        return rows[0] if rows else None

    def by_type(self, type):
        with self.lock:
            return self.store.by_type(type)

    def write(self, records):
        recs = [dict(r) for r in records]
        with self.lock:
            self.store.write(recs)
        self.writes += recs

    def put(self, id, sensor, **fields):
        self.write([{"id": id, "sensor": sensor, **fields}])


def scenario_db(name: str) -> FakeDb:
    """The DB as the sensing nodes would fill it for a scenario: VICON poses of the robots and
    the person, the intelligent cabinet's object positions (centres) on their furniture."""
    world = load_world(str(WORLD))
    sc = load_scenario(name, world)
    db = FakeDb()
    for rname, (x, y, th) in sc.robots.items():
        db.put(world.robot_named(rname).id, VICON, x=x, y=y, ry=th, place=5001)
    px, py, pth = sc.person
    db.put(1001, VICON, x=px, y=py, z=1.6, ry=pth, place=5001)
    for obj in world.objects:
        place = sc.objects.get(obj.name, obj.place)
        f = world.furniture_named(place.furniture)
        u, v = place.at
        x = f.x + math.cos(f.yaw) * u - math.sin(f.yaw) * v
        y = f.y + math.sin(f.yaw) * u + math.cos(f.yaw) * v
        db.put(obj.id, IC, x=x, y=y, z=f.surface + obj.half_height, place=f.id, state=1)
    return db


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self):
        return self.t

    def sleep(self, dt):
        self.t += dt


class FakeRobot:
    """A kinematic robot: commanded motions update its VICON pose in the DB (slightly off, so
    the planner must correct), every pose along a motion is checked against the room."""

    def __init__(self, prof, db, shapes, scale=(1.015, 0.985), fail=None, stuck=False):
        self.prof, self.db, self.shapes = prof, db, shapes
        self.scale = scale  # (translation, rotation) error factors
        self.fail = dict(fail or {})
        self.stuck = stuck  # the base never moves (e.g. a dead VICON / RC)
        self.calls: list[tuple] = []
        self.stops = 0
        self.collisions: list = []
        self.arm_joints: dict[str, float] = {}
        self.gripper_open = False

    def _pose(self):
        rec = self.db.current(self.prof.id, VICON)
        return rec["x"], rec["y"], rec["ry"]

    def _check(self, name):
        if name in self.fail:
            raise RcError(self.fail[name])

    def _go(self, x, y, th, straight_from=None):
        x0, y0, th0 = self._pose()
        for t in np.linspace(0, 1, 25):
            p = (x0 + (x - x0) * t, y0 + (y - y0) * t, th0 + wrap(th - th0) * t)
            hits = footprint_hits(self.shapes, *p, self.prof.length, self.prof.width, 0.02)
            if hits:
                self.collisions.append((p, hits))
        if not self.stuck:
            self.db.put(self.prof.id, VICON, x=x, y=y, ry=wrap(th), place=5001)

    def move_relative(self, dx, dy, dth):
        self.calls.append(("move_relative", dx, dy, dth))
        if not self.prof.holonomic:
            raise RcError("kxp has no holonomic base")
        self._check("move_relative")
        x, y, th = self._pose()
        k, kr = self.scale
        c, s = math.cos(th), math.sin(th)
        self._go(x + k * (c * dx - s * dy), y + k * (s * dx + c * dy), th + kr * dth)

    def turn(self, angle):
        self.calls.append(("turn", angle))
        if self.prof.holonomic:
            raise RcError("smartpal has no pmove")
        self._check("turn")
        x, y, th = self._pose()
        self._go(x, y, th + self.scale[1] * angle)

    def drive(self, distance):
        self.calls.append(("drive", distance))
        if self.prof.holonomic:
            raise RcError("smartpal has no pmove")
        self._check("drive")
        x, y, th = self._pose()
        d = self.scale[0] * distance
        self._go(x + d * math.cos(th), y + d * math.sin(th), th)

    def arm(self, joints):
        self.calls.append(("arm", dict(joints)))
        self._check("arm")
        assert set(joints) <= set(self.prof.ik_joints)
        self.arm_joints.update(joints)

    def gripper(self, open):
        self.calls.append(("gripper", open))
        self._check("gripper")
        self.gripper_open = open

    def stop(self):
        self.calls.append(("stop",))
        self.stops += 1


class FakeSim:
    def __init__(self, fail=None):
        self.fail = dict(fail or {})
        self.calls: list[tuple] = []

    def attach(self, robot, link, obj, max_distance):
        self.calls.append(("attach", robot, link, obj, max_distance))
        if "attach" in self.fail:
            raise SimError(self.fail["attach"])

    def detach(self, obj, to_body=""):
        self.calls.append(("detach", obj, to_body))
        if "detach" in self.fail:
            raise SimError(self.fail["detach"])


_IK: dict[int, ArmIk] = {}


@pytest.fixture(scope="module", autouse=True)
def _close_ik():
    yield
    for ik in _IK.values():
        ik.close()
    _IK.clear()


def shared_ik(prof):
    """One IK per robot model for the whole module (loading is cheap, but there is no need)."""
    if prof.id not in _IK:
        _IK[prof.id] = ArmIk(str(ROBOTS / prof.urdf), prof.ik_joints, prof.hand_link)
    return _IK[prof.id]


def make_rp(room, scenario="shelf_fetch", fail=None, sim_fail=None, stuck=(), **cfg):
    db = scenario_db(scenario)
    shapes = room.shapes()  # including the wagon where the world file has it
    robots = {rid: FakeRobot(p, db, shapes, fail=(fail or {}).get(rid), stuck=rid in stuck)
              for rid, p in PROFILES.items()}
    sim = FakeSim(sim_fail)
    rp = RobotPlanning(room, db, robots, sim, FakeClock(), shared_ik, RpConfig(**cfg))
    return rp, db, robots, sim


def dist_to_goal(db, rid, goal):
    rec = db.current(rid, VICON)
    return math.dist((rec["x"], rec["y"]), goal[:2]), abs(wrap(rec["ry"] - goal[2]))


# ===================================================================== goals (SPEC §4)


@pytest.fixture(scope="module")
def db():
    return scenario_db("shelf_fetch")


@pytest.mark.parametrize("prof,expected", [(SMARTPAL5, (4.90, 1.65, PI)),
                                           (KXP, (5.16, 1.883, PI))], ids=["smartpal", "kxp"])
def test_goal_shelf_and_object_on_it(db, prof, expected):
    assert resolve_move([6010], prof, db).pose == pytest.approx(expected, abs=1e-4)
    goal = resolve_move([7001], prof, db)  # chipstar on the shelf -> the shelf's approach
    assert goal.pose == pytest.approx(expected, abs=1e-4) and "6010 (shelf)" in goal.what


def test_goal_explicit_small_table_and_own_id(db):
    assert resolve_move([-1, 5.5, 2.0, -1.5708], SMARTPAL5, db).pose == (5.5, 2.0, -1.5708)
    assert resolve_move([6003], KXP, db).pose == pytest.approx((6.70, 1.90, PI / 2), abs=1e-4)
    assert resolve_move([7003], KXP, db).pose == pytest.approx((6.70, 1.90, PI / 2), abs=1e-4)
    assert resolve_move([2002], SMARTPAL5, db).pose == pytest.approx((5.5, 1.5, PI))


def test_goal_person_facing_them(db):
    goal = resolve_move([1001], SMARTPAL5, db)  # person at (6.5, 1.0) looking along -x
    assert goal.pose == pytest.approx((5.7, 1.0, 0.0), abs=1e-9)
    # the ideal pose taken: the nearest free one around it, still facing the person
    goal = resolve_move([1001], SMARTPAL5, db, lambda p: p[1] > 1.05)
    d = math.dist(goal.pose[:2], (6.5, 1.0))
    assert 0.7 <= d <= 1.2 and goal.y > 1.05
    assert wrap(math.atan2(1.0 - goal.y, 6.5 - goal.x) - goal.yaw) == pytest.approx(0, abs=1e-9)
    with pytest.raises(GoalError, match="no free pose in front of person 1001"):
        resolve_move([1001], SMARTPAL5, db, lambda p: False)


@pytest.mark.parametrize("args,prof,match", [
    ([], SMARTPAL5, "no argument"),
    ([-1, 1.0, 2.0], SMARTPAL5, "-1 followed by x, y, th; got 2"),
    ([-1, 1.0, math.inf, 0.0], SMARTPAL5, "y = inf is not finite"),
    ([6010.5], SMARTPAL5, "argument 0 = 6010.5 is not an entity id"),
    ([6099], SMARTPAL5, "unknown id 6099"),
    ([7099], SMARTPAL5, "unknown object id 7099"),
    ([6001], SMARTPAL5, "6001 \\(big_sofa\\) has no approach pose for robot smartpal5_1"),
    ([6002], KXP, "no approach pose for robot kxp"),
    ([6019], KXP, "6019 \\(wagon\\) has no approach pose for robot kxp"),
    ([5001], KXP, "cannot move to space 5001"),
    ([6010, 1], KXP, "expected one entity id"),
])
def test_goal_errors(db, args, prof, match):
    with pytest.raises(GoalError, match=match):
        resolve_move(args, prof, db)


def test_goal_object_not_placed_or_held():
    db = scenario_db("shelf_fetch")
    db.put(7004, 0, x=1.0, y=1.0, z=0.0, place=0, state=1)
    with pytest.raises(GoalError, match="object 7004 \\(greentea_bottle\\) is not placed"):
        resolve_move([7004], SMARTPAL5, db)
    db.put(7001, 0, x=5.5, y=1.5, z=1.0, place=2002, state=2)
    with pytest.raises(GoalError, match="held by 2002 \\(smartpal5_1\\)"):
        resolve_move([7001], KXP, db)


def test_profiles():
    assert profile(2002) is SMARTPAL5 and profile(2006) is KXP
    assert SMARTPAL5.holonomic and not KXP.holonomic
    assert SMARTPAL5.ik_joints[:2] == ("waist_yaw", "waist_pitch") and len(SMARTPAL5.ik_joints) == 9
    assert KXP.ik_joints == tuple(f"katana_j{i}" for i in range(1, 6))
    assert {9001, 9002, 9003} <= SMARTPAL5.capabilities and not KXP.can(9004)
    with pytest.raises(UnknownRobot, match="unknown robot id 2003 .*2002 smartpal5_1, 2006 kxp"):
        profile(2003)


# ===================================================================== IK and hand-over


def test_ik_smartpal_reaches_the_chipstar_on_the_shelf(db):
    ik = shared_ik(SMARTPAL5)
    can = db.current(7001)
    target = to_base((4.90, 1.65, PI), (can["x"], can["y"], can["z"]))
    assert target[0] == pytest.approx(0.69, abs=0.01)  # 0.69 m ahead, at the can's centre
    sol = ik.solve(target, approach=(1.0, 0.0, 0.0), level=True)
    assert sol.ok and sol.error < 0.005
    assert ik.forward(sol.joints) == pytest.approx(target, abs=0.005)
    for name, value in sol.joints.items():
        lo, hi = ik.limits[name]
        assert lo - 1e-9 <= value <= hi + 1e-9, name
    assert sol.extra["orientation_error"] < 0.05  # hand level, pointing at the can


def test_ik_kxp_reaches_the_chipstar_on_the_small_table():
    db = scenario_db("kxp_fetch")
    can = db.current(7001)
    assert can["place"] == 6003
    target = to_base((6.70, 1.90, PI / 2), (can["x"], can["y"], can["z"]))
    sol = shared_ik(KXP).solve(target)
    assert sol.ok and sol.error < 0.02
    for name, value in sol.joints.items():
        lo, hi = shared_ik(KXP).limits[name]
        assert lo - 1e-9 <= value <= hi + 1e-9, name


@pytest.mark.parametrize("prof", [SMARTPAL5, KXP], ids=lambda p: p.name)
def test_ik_far_point_is_unreachable(prof):
    sol = shared_ik(prof).solve((1.8, 0.0, 0.8))
    assert not sol.ok and sol.error > 0.5
    with pytest.raises(IkError, match="3 finite numbers"):
        shared_ik(prof).solve((1.0, math.nan, 0.5))


def test_ik_bad_model_names():
    with pytest.raises(IkError, match="no joint\\(s\\) r_arm_j9"):
        ArmIk(str(ROBOTS / "smartpal5.urdf"), ("r_arm_j9",), "r_hand_link")
    with pytest.raises(IkError, match="no link 'hand'"):
        ArmIk(str(ROBOTS / "kxp.urdf"), ("katana_j1",), "hand")


def test_handover_geometry():
    person = (6.5, 1.0, PI)
    stand = facing_pose(person)
    assert stand == pytest.approx((5.7, 1.0, 0.0), abs=1e-9)
    points = list(handover_candidates(stand, person[:2], 1.0))
    # in front of them (beyond their hand at 0.3 m, so the arm stays off their body), 1 m high
    assert points[0] == pytest.approx((6.5 - HANDOVER_OFFSET, 1.0, 1.0))
    assert 0.3 < HANDOVER_OFFSET < MAX_FROM_PERSON < 0.6
    assert all(math.dist(p[:2], person[:2]) <= MAX_FROM_PERSON + 0.02 for p in points)
    assert all(p[2] > 0.5 for p in points)


# ===================================================================== commands with fakes


def test_fetch_smartpal_move_grasp_give(room):
    rp, db, robots, sim = make_rp(room, "shelf_fetch")
    bot = robots[2002]
    out = rp.execute(9001, 2002, [7001])
    assert out.result == 1, out.message
    d, e = dist_to_goal(db, 2002, (4.90, 1.65, PI))
    assert d <= 0.02 and e <= math.radians(3)
    assert {c[0] for c in bot.calls} == {"move_relative"}  # holonomic moves only
    at = db.current(2002, VICON)
    grasp_base = (at["x"], at["y"], at["ry"])
    out = rp.execute(9002, 2002, [7001])
    assert out.result == 1, out.message
    rec = db.current(7001)
    assert (rec["state"], rec["place"]) == (2, 2002)
    assert sim.calls[0][:4] == ("attach", "smartpal5_1", "r_hand_link", "chipstar_red")
    arm_calls = [c for c in bot.calls if c[0] in ("arm", "gripper")]
    assert arm_calls[0] == ("gripper", True)
    close = arm_calls.index(("gripper", False))
    # between opening and closing the hand: to the ready pose, then straight lines to the
    # pre-grasp point and on to the can, ending at the can (beside its axis by finger_offset)
    hand = [to_world(grasp_base, shared_ik(SMARTPAL5).forward(c[1])) for c in arm_calls[1:close]]
    assert len(hand) >= 4
    can = (4.21, 1.65, 0.70 + 0.235 / 2)
    assert math.dist(hand[-1], can) == pytest.approx(SMARTPAL5.finger_offset, abs=0.01)
    approach = hand[-4:]  # the last steps run along the approach axis: level, toward -x
    assert all(abs(p[2] - can[2]) < 0.01 and abs(p[1] - hand[-1][1]) < 0.01 for p in approach)
    assert [p[0] for p in approach] == sorted((p[0] for p in approach), reverse=True)
    out = rp.execute(9003, 2002, [1001])
    assert out.result == 1, out.message
    rec = db.current(7001)
    assert (rec["state"], rec["place"]) == (1, 1001)
    assert math.dist((rec["x"], rec["y"]), (6.5, 1.0)) < 0.6 and rec["z"] > 0.5
    assert sim.calls[-1] == ("detach", "chipstar_red", "person_1")
    d, e = dist_to_goal(db, 2002, (5.7, 1.0, 0.0))
    assert d <= 0.02 and e <= math.radians(3)
    assert bot.collisions == [] and bot.stops == 0


def test_fetch_kxp_move_grasp_give(room):
    rp, db, robots, sim = make_rp(room, "kxp_fetch")
    bot = robots[2006]
    for cmd, arg in ((9001, 7001), (9002, 7001), (9003, 1001)):
        out = rp.execute(cmd, 2006, [arg])
        assert out.result == 1, (cmd, out.message)
        if cmd == 9001:
            d, e = dist_to_goal(db, 2006, (6.70, 1.90, PI / 2))
            assert d <= 0.02 and e <= math.radians(3)
    assert {c[0] for c in bot.calls} >= {"turn", "drive", "arm", "gripper"}
    assert "move_relative" not in {c[0] for c in bot.calls}  # turns in place and drives
    rec = db.current(7001)
    assert (rec["state"], rec["place"]) == (1, 1001)
    assert math.dist((rec["x"], rec["y"]), (1.25, 3.0)) < 0.6 and rec["z"] > 0.3
    assert sim.calls[0][:3] == ("attach", "kxp", "katana_hand_link")
    assert bot.collisions == [] and bot.stops == 0


def test_random_move_and_sensing(room):
    rp, db, robots, _ = make_rp(room, "shelf_fetch", seed=3)
    start = db.current(2002, VICON)
    out = rp.execute(9006, 2002, [7001])
    assert out.result == 1, out.message
    end = db.current(2002, VICON)
    moved = math.dist((start["x"], start["y"]), (end["x"], end["y"]))
    assert 0.25 <= moved <= 0.65 and robots[2002].collisions == []
    out = rp.execute(9007, 2002, [7001])
    assert out.result == 1 and out.val[:2] == pytest.approx([4.21, 1.65])
    out = rp.execute(9007, 2006, [])
    assert out.result == 1 and out.val[:2] == pytest.approx([4.70, 0.80])
    # the same seed picks the same pose
    rp2, db2, _, _ = make_rp(room, "shelf_fetch", seed=3)
    rp2.execute(9006, 2002, [7001])
    end2 = db2.current(2002, VICON)
    assert (end2["x"], end2["y"]) == pytest.approx((end["x"], end["y"]))


@pytest.mark.parametrize("command,robot,args,match", [
    (9100, 2002, [7001], "unknown command 9100"),
    (9004, 2002, [6010], "open \\(9004\\) is not supported by robot smartpal5_1"),
    (9005, 2006, [6010], "close \\(9005\\) is not supported by robot kxp"),
    (9001, 2002, [6099], "unknown id 6099"),
    (9001, 2002, [-1, 4.15, 1.95, 0.0], "goal \\(4.150, 1.950, 0.000\\) is in collision"),
    (9001, 2006, [6019], "no approach pose for robot kxp"),
    (9002, 2002, [7099], "unknown object id 7099"),
    (9002, 2002, [6010], "9002 grasp: 6010 is not an object id"),
    (9002, 2002, [7002], "7002 \\(chipstar_orange\\) at .* is \\d+.\\d+ m away"),
    (9003, 2002, [1001], "smartpal5_1 holds no object to give"),
    (9003, 2002, [6010], "9003 give: 6010 is not a person id"),
    (9007, 2002, [6099], "unknown id 6099"),
])
def test_failures_give_result_0_and_a_stopped_robot(room, command, robot, args, match):
    rp, db, robots, _ = make_rp(room, "shelf_fetch")
    out = rp.execute(command, robot, args)
    assert out.result == 0 and out.val == []
    assert re.search(match, out.message), out.message
    if command != 9007:  # sensing only reads the DB: nothing to stop
        assert robots[robot].stops >= 1, out.message


def test_unknown_robot(room):
    rp, *_ = make_rp(room)
    out = rp.execute(9001, 2003, [6010])
    assert out.result == 0 and "unknown robot id 2003" in out.message


def test_rc_error_stops_the_robot(room):
    rp, db, robots, _ = make_rp(room, "kxp_fetch", fail={2006: {"drive": "blocked: no progress"}})
    out = rp.execute(9001, 2006, [6003])
    assert out.result == 0 and "blocked: no progress" in out.message
    assert robots[2006].stops == 1


def test_sim_attach_error_and_unreachable_grasp(room):
    rp, db, robots, sim = make_rp(room, "shelf_fetch", sim_fail={"attach": "object too far"})
    assert rp.execute(9001, 2002, [7001]).result == 1
    out = rp.execute(9002, 2002, [7001])
    assert out.result == 0 and "object too far" in out.message and robots[2002].stops == 1
    assert db.current(7001)["state"] == 1  # not recorded as grasped
    # the DB says the can stands at the back of a high shelf: out of reach
    db.put(7001, IC, x=3.90, y=1.65, z=1.30, place=6010, state=1)
    out = rp.execute(9002, 2002, [7001])
    assert out.result == 0 and "unreachable" in out.message and robots[2002].stops == 2


def test_final_approach_gives_up_when_the_pose_does_not_follow(room):
    rp, db, robots, _ = make_rp(room, "shelf_fetch", stuck={2002}, max_corrections=3)
    out = rp.execute(9001, 2002, [7001])
    assert out.result == 0 and "did not arrive" in out.message and "3 corrections" in out.message
    assert robots[2002].stops == 1


def test_no_vicon_pose(room):
    rp, db, robots, _ = make_rp(room, "shelf_fetch")
    db.store.close()
    db.store = Store(":memory:")  # seeded definitions, but no VICON data
    out = rp.execute(9001, 2006, [6010])
    assert out.result == 0 and "no VICON pose (sensor 3001) of robot 2006" in out.message


def test_busy_robot_is_refused_and_robots_run_in_parallel(room):
    rp, db, robots, _ = make_rp(room, "shelf_fetch")
    gate, entered = threading.Event(), threading.Event()
    bot = robots[2002]
    original = bot.move_relative

    def slow(*a):
        entered.set()
        assert gate.wait(10)
        original(*a)

    bot.move_relative = slow
    results = {}
    t = threading.Thread(target=lambda: results.setdefault(
        "sp", rp.execute(9001, 2002, [6010])))
    t.start()
    assert entered.wait(10)
    busy = rp.execute(9006, 2002, [7001])
    assert busy.result == 0 and "robot busy: smartpal5_1 (2002) is executing 9001 move" in \
        busy.message
    assert bot.stops == 0  # a busy robot is not stopped by a refused request
    assert rp.execute(9007, 2002, [7001]).result == 1  # sensing runs alongside
    # another robot is served while smartpal5_1 is busy (out of its way)
    other = rp.execute(9001, 2006, [-1, 4.70, 0.55, 0.0])
    assert other.result == 1, other.message
    gate.set()
    t.join(10)
    assert results["sp"].result == 1, results["sp"].message


# ===================================================================== in the simulated room


class SimRoom:
    """tms_sim's ROS-free world with the DB kept as the sensing nodes would keep it, and
    simple closed-loop controllers standing in for RC (a test double, not tms_rc)."""

    def __init__(self, scenario: str) -> None:
        from tms_sim.world import SimWorld, quat_yaw

        self.w = SimWorld(str(WORLD), scenario)
        self.quat_yaw = quat_yaw
        self.db = FakeDb()
        self.touches: list = []  # (sim time, contacts) whenever a robot touches the room
        self.start_can = self.w.object_pose("chipstar_red")[0]
        self.can_at_attach = self.can_at_close = None
        self.sync()

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.w.step()
            if self.w.contacts:
                self.touches.append((round(self.w.time, 3), sorted(self.w.contacts)))

    def sync(self) -> None:
        for name in self.w.robot_names:
            x, y, th = self.w.base_pose(name)
            self.db.put(self.w.world.robot_named(name).id, VICON, x=x, y=y, ry=th, place=5001)
        pos, orn = self.w.true_pose("person_1")
        self.db.put(1001, VICON, x=pos[0], y=pos[1], z=pos[2], ry=self.quat_yaw(orn),
                    place=5001)
        for o in self.w.objects():
            if not o.held_by and o.furniture_id:
                self.db.put(o.id, IC, x=o.position[0], y=o.position[1], z=o.position[2],
                            place=o.furniture_id, state=1)

    # the Sim interface
    def attach(self, robot, link, obj, max_distance):
        self.can_at_attach = self.w.object_pose(obj)[0]
        try:
            self.w.attach(robot, link, obj, max_distance)
        except Exception as exc:
            raise SimError(str(exc)) from None

    def detach(self, obj, to_body=""):
        try:
            self.w.detach(obj, to_body)
        except Exception as exc:
            raise SimError(str(exc)) from None


class SimRc:
    """Drives one simulated robot: base to a pose by cmd_vel (P control), joints by targets."""

    def __init__(self, room: SimRoom, prof) -> None:
        self.room, self.prof, self.name = room, prof, prof.name
        self.stops = 0

    def _goto(self, tx, ty, tth):
        w = self.room.w
        end = w.time + 60.0
        while w.time < end:
            x, y, th = w.base_pose(self.name)
            ex, ey, eth = tx - x, ty - y, wrap(tth - th)
            if math.hypot(ex, ey) < 0.004 and abs(eth) < math.radians(0.4):
                break
            c, s = math.cos(th), math.sin(th)
            vx, vy = 1.5 * (c * ex + s * ey), 1.5 * (-s * ex + c * ey)
            sp = math.hypot(vx, vy)
            if sp > 0.3:
                vx, vy = vx * 0.3 / sp, vy * 0.3 / sp
            elif 0 < sp < 0.03:
                vx, vy = vx * 0.03 / sp, vy * 0.03 / sp
            w.set_cmd_vel(self.name, vx, vy if self.prof.holonomic else 0.0,
                          max(-0.5, min(0.5, 2.0 * eth)))
            self.room.step(4)
        else:
            raise RcError(f"{self.name}: base did not arrive")
        w.set_cmd_vel(self.name, 0.0, 0.0, 0.0)
        self.room.step()
        self.room.sync()

    def move_relative(self, dx, dy, dth):
        x, y, th = self.room.w.base_pose(self.name)
        c, s = math.cos(th), math.sin(th)
        self._goto(x + c * dx - s * dy, y + s * dx + c * dy, th + dth)

    def turn(self, angle):
        x, y, th = self.room.w.base_pose(self.name)
        self._goto(x, y, th + angle)

    def drive(self, distance):
        x, y, th = self.room.w.base_pose(self.name)
        self._goto(x + distance * math.cos(th), y + distance * math.sin(th), th)

    def _joints(self, names, values):
        w = self.room.w
        w.set_joint_targets(self.name, list(names), list(values), 0.5)
        for _ in range(240 * 30):
            self.room.step()
            if not w.joints_moving(self.name):
                break
        self.room.step(24)  # let the motors settle
        self.room.sync()

    def arm(self, joints):
        self._joints(joints.keys(), joints.values())

    def gripper(self, open):
        if not open and self.room.can_at_close is None:
            self.room.can_at_close = self.room.w.object_pose("chipstar_red")[0]
        joint = "r_gripper_joint" if self.prof.holonomic else "katana_gripper_joint"
        self._joints([joint], [0.8 if open else 0.0])

    def stop(self):
        self.stops += 1


@pytest.mark.parametrize("scenario,prof,person", [("shelf_fetch", SMARTPAL5, (6.5, 1.0)),
                                                  ("kxp_fetch", KXP, (1.25, 3.0))],
                         ids=["smartpal", "kxp"])
def test_fetch_in_the_simulated_room(room, scenario, prof, person):
    """The whole fetch against the simulator's physics: the hand reaches the can without
    pushing it, nothing of the robot touches the room, the can ends with the person."""
    sim = SimRoom(scenario)
    try:
        rcs = {p.id: SimRc(sim, p) for p in PROFILES.values()}
        rp = RobotPlanning(room, sim.db, rcs, sim, FakeClock(), shared_ik, RpConfig())
        for cmd, arg in ((9001, 7001), (9002, 7001), (9003, 1001)):
            out = rp.execute(cmd, prof.id, [arg])
            assert out.result == 1, (cmd, out.message)
        # the hand got there without pushing the can; closing moves it by the finger offset
        assert math.dist(sim.can_at_close, sim.start_can) < 0.005
        assert math.dist(sim.can_at_attach, sim.start_can) < prof.finger_offset + 0.005
        assert sim.touches == []
        assert sim.w.blocked_steps(prof.name) == 0
        assert sim.w.holder("chipstar_red") == "person_1"
        p = sim.w.object_pose("chipstar_red")[0]
        assert math.dist(p[:2], person) < 0.6 and p[2] > 0.5
        assert rcs[prof.id].stops == 0
    finally:
        sim.w.close()


class SplitRc(SimRc):
    """SmartPal's arm and waist as the real controller has them: two units, two commands, the
    waist's arriving ``skew`` s of sim time after the arm's (two service calls under load)."""

    def __init__(self, room: SimRoom, prof, skew: float) -> None:
        super().__init__(room, prof)
        self.skew = skew

    def arm(self, joints):
        w = self.room.w
        waist = {j: v for j, v in joints.items() if j.startswith("waist_")}
        arm = {j: v for j, v in joints.items() if j not in waist}
        w.set_joint_targets(self.name, list(arm), list(arm.values()), 0.5)
        self.room.step(int(self.skew * w.rate))
        self._joints(waist.keys(), waist.values())


@pytest.mark.parametrize("skew", [0.3, 1.0])
def test_smartpal_grasp_does_not_depend_on_its_waist_and_arm_starting_together(room, skew):
    """The paper's fetch (experiment 1) with the waist's command late: near the shelf only the
    arm moves, so the hand stays on its line and the chipstar is not pushed."""
    sim = SimRoom("smartpal_fetch")
    try:
        rcs = {p.id: SimRc(sim, p) for p in PROFILES.values()}
        rcs[SMARTPAL5.id] = SplitRc(sim, SMARTPAL5, skew)
        rp = RobotPlanning(room, sim.db, rcs, sim, FakeClock(), shared_ik, RpConfig())
        for cmd, arg in ((9001, 7001), (9002, 7001)):
            out = rp.execute(cmd, SMARTPAL5.id, [arg])
            assert out.result == 1, (cmd, out.message)
        assert math.dist(sim.can_at_close, sim.start_can) < 0.005
        assert sim.touches == []
    finally:
        sim.w.close()


# ===================================================================== estimate (no motion)


def test_drive_model_follows_the_controllers_speed_law():
    drive = SMARTPAL5.drive
    assert drive.translate_time(0.0) == 0.0 and drive.turn_time(0.0) == 0.0
    times = [drive.translate_time(d) for d in (0.05, 0.2, 0.5, 1.0, 3.0)]
    assert times == sorted(times)
    # far from the ends the base cruises at max_lin; the approach adds a fixed tail
    assert drive.translate_time(4.0) - drive.translate_time(2.0) == pytest.approx(
        2.0 / drive.max_lin, rel=1e-3)
    assert 2.0 < drive.translate_time(1.0) - 1.0 / drive.max_lin < 4.0
    assert KXP.drive.turn_time(PI) < SMARTPAL5.drive.turn_time(PI)  # KXP turns faster


def independent_route(room, db, prof, start, goal, gap=0.10):
    """The route the planner makes with the other robots (grown by the gap), the person and
    the wagon where the DB has them, built here from the DB records directly."""
    shapes = []
    for other in PROFILES.values():
        rec = db.current(other.id, VICON)
        if other.id != prof.id and rec is not None:
            shapes.append(Rect(rec["x"], rec["y"], rec["ry"], other.length + 2 * gap,
                               other.width + 2 * gap, other.id, other.name))
    p = db.current(1001, VICON)
    shapes.append(Disc(p["x"], p["y"], room.person_radius, 1001))
    wagon = room.furniture_by_id(6019)
    shapes.append(wagon)
    grid = robot_grid(room.grid(0.0, skip=room.movable), prof, shapes)
    return plan_route(grid, start, goal, Footprint(prof.length, prof.width, prof.margin),
                      prof.holonomic)


def test_estimate_is_the_planners_route_without_moving(room):
    rp, db, robots, sim = make_rp(room, "default")
    writes = len(db.writes)
    est = rp.estimate(2002, [(9001, [7001]), (9002, [7001]), (9003, [1001])])
    assert est.result == 1, est.message
    approach = resolve_move([7001], SMARTPAL5, db).pose  # the small table's approach pose
    route = independent_route(room, db, SMARTPAL5, (5.5, 1.5, PI), approach)
    move_len = path_length(route)
    assert est.durations[0] == pytest.approx(route_duration(route, SMARTPAL5))
    assert est.durations[1] == SMARTPAL5.grasp_time  # already at the approach pose
    assert est.durations[2] > SMARTPAL5.give_time  # a move in front of the person, then the arm
    assert est.duration == pytest.approx(sum(est.durations))
    assert est.path_length > move_len > 0.5
    # nothing moved, nothing written, nobody commanded
    assert len(db.writes) == writes and db.current(2002, VICON)["x"] == 5.5
    assert all(r.calls == [] for r in robots.values()) and sim.calls == []
    # grasp without a move first: the approach is part of the grasp
    alone = rp.estimate(2002, [(9002, [7001])])
    assert alone.result == 1 and alone.path_length == pytest.approx(move_len)
    assert alone.duration == pytest.approx(est.durations[0] + SMARTPAL5.grasp_time)


def test_estimate_the_nearer_robot_costs_less(room):
    rp, db, _, _ = make_rp(room, "shelf_fetch")
    sp = rp.estimate(2002, [(9001, [7001])])
    kxp = rp.estimate(2006, [(9001, [7001])])
    assert sp.result == 1 and kxp.result == 1, (sp.message, kxp.message)
    assert sp.path_length < kxp.path_length and sp.duration < kxp.duration
    # KXP's approach pose of the shelf is where SmartPal V stands: estimated through it
    assert "through where smartpal5_1 stands now" in kxp.message and sp.message == ""
    fetch = rp.estimate(2002, [(9001, [7001]), (9002, [7001]), (9003, [1001]),
                               (9006, [0]), (9007, [7001])])
    assert fetch.result == 1 and len(fetch.durations) == 5
    assert fetch.durations[4] == SMARTPAL5.sensing_time and fetch.durations[3] > 1.0


@pytest.mark.parametrize("robot,subtasks,match", [
    (2003, [(9001, [6010])], "unknown robot id 2003"),
    (2002, [], "no subtasks"),
    (2002, [(9001, [7001]), (9004, [6010])],
     "subtask 1 \\(9004 open 6010\\): open \\(9004\\) is not supported by robot smartpal5_1"),
    (2002, [(9100, [1])], "subtask 0 \\(9100 unknown 1\\): unknown command 9100"),
    (2002, [(9001, [6099])], "subtask 0 \\(9001 move 6099\\): unknown id 6099"),
    (2002, [(9001, [-1, 4.15, 1.95, 0.0])],
     "subtask 0 \\(9001 move -1 4.15 1.95 0\\): cannot reach .* in collision"),
    (2006, [(9001, [6019])], "no approach pose for robot kxp"),
    (2002, [(9003, [1001])], "subtask 0 \\(9003 give 1001\\): smartpal5_1 would hold no "
                             "object to give"),
    (2002, [(9002, [7001]), (9002, [7002])], "subtask 1 .*would already hold object 7001"),
    (2002, [(9002, [7001]), (9003, [1001]), (9003, [1001])], "subtask 2 .*hold no object"),
    (2002, [(9002, [6010])], "9002 grasp: 6010 is not an object id"),
    (2002, [(9007, [6099])], "subtask 0 \\(9007 sensing 6099\\): unknown id 6099"),
    (2002, [(9001, [-1, 7.7, 0.5, 0.0])], "subtask 0 .*cannot reach .*boxed in"),  # a corner
])
def test_estimate_infeasible_names_the_subtask(room, robot, subtasks, match):
    rp, db, robots, _ = make_rp(room, "shelf_fetch")
    est = rp.estimate(robot, subtasks)
    assert est.result == 0 and est.durations == [] and re.search(match, est.message), \
        est.message
    assert all(r.calls == [] for r in robots.values())  # an estimate never commands


def test_estimate_without_a_vicon_pose(room):
    rp, db, _, _ = make_rp(room, "shelf_fetch")
    db.store.close()
    db.store = Store(":memory:")
    est = rp.estimate(2006, [(9001, [6010])])
    assert est.result == 0 and "kxp (2006)" in est.message and "no VICON pose" in est.message


def test_estimate_is_cached_and_follows_the_scene(room):
    rp, db, _, _ = make_rp(room, "shelf_fetch")
    first = rp.estimate(2006, [(9001, [6003])])
    assert rp.estimate(2006, [(9001, [6003])]) == first
    # SmartPal V moves into KXP's way: a new scene, a new (longer) route
    db.put(2002, VICON, x=5.6, y=1.3, ry=0.0, place=5001)
    second = rp.estimate(2006, [(9001, [6003])])
    assert second.result == 1 and second.path_length != first.path_length


# ===================================================================== stop


class BlockingRobot(FakeRobot):
    """A FakeRobot whose base motions last until stop() (like RC: the motion then fails)."""

    def __init__(self, *a, late=None, **kw) -> None:
        super().__init__(*a, **kw)
        self.moving = threading.Event()
        self.halt = threading.Event()
        self.late = late  # an Event: the motion really starts only after it (a late start)

    def move_relative(self, dx, dy, dth):
        self.calls.append(("move_relative", dx, dy, dth))
        self.moving.set()
        if self.late is not None:
            assert self.late.wait(10)
            self.halt.clear()  # like RC: a stop before the motion began does not end it
        if not self.halt.wait(10):
            raise AssertionError("never stopped")
        raise RcError("smartpal5_1 base: relative move: stopped by a stop command")

    def stop(self):
        super().stop()
        self.halt.set()


def test_stop_interrupts_a_running_move_at_once(room):
    rp, db, robots, _ = make_rp(room, "shelf_fetch")
    shapes = room.shapes()
    bot = robots[2002] = BlockingRobot(SMARTPAL5, db, shapes)
    rp._robots[2002].controller = bot
    box = {}
    t = threading.Thread(target=lambda: box.setdefault("out", rp.execute(9001, 2002, [6010])))
    t.start()
    assert bot.moving.wait(10)
    out = rp.stop(2002, "cancelled by the user")
    assert (out.result, out.interrupted) == (1, 1) and "9001 move" in out.message
    t.join(10)
    assert box["out"].result == 0 and box["out"].message == "stopped: cancelled by the user"
    kinds = [c[0] for c in bot.calls]
    assert kinds[:2] == ["move_relative", "stop"] and set(kinds[2:]) <= {"stop"}  # no motion
    # the robot takes the next command (the stop applied to the interrupted one only)
    robots[2002] = FakeRobot(SMARTPAL5, db, shapes)
    rp._robots[2002].controller = robots[2002]
    again = rp.execute(9001, 2002, [6010])
    assert again.result == 1, again.message


def test_stop_just_before_an_rc_motion_starts_still_ends_it(room):
    """The stop reaches RC before the motion it should end has begun there: RP repeats the stop
    while the command runs, so that motion ends too."""
    rp, db, robots, _ = make_rp(room, "shelf_fetch")
    late = threading.Event()
    bot = BlockingRobot(SMARTPAL5, db, room.shapes(), late=late)
    rp._robots[2002].controller = bot
    t, box = run_in_thread(rp.execute, 9001, 2002, [6010])
    assert bot.moving.wait(10)
    out = rp.stop(2002, "cancelled")
    late.set()
    t.join(10)
    assert out.interrupted == 1 and box["out"].message == "stopped: cancelled"
    assert bot.stops >= 2


def test_stop_idle_unknown_and_failing(room):
    rp, db, robots, _ = make_rp(room, "shelf_fetch")
    out = rp.stop(2006, "")
    assert (out.result, out.interrupted) == (1, 0) and "idle" in out.message
    assert robots[2006].stops == 1  # an idle robot is still told to stand still
    assert rp.execute(9001, 2006, [-1, 4.70, 0.55, 0.0]).result == 1  # a stop does not linger
    bad = rp.stop(2003, "x")
    assert bad.result == 0 and "unknown robot id 2003" in bad.message
    robots[2006].stop = lambda: (_ for _ in ()).throw(RcError("/kxp/tms_rc_pmove: no answer"))
    failed = rp.stop(2006, "x")
    assert failed.result == 0 and "/kxp/tms_rc_pmove: no answer" in failed.message


@pytest.mark.parametrize("where", ["settle", "arm"])
def test_stop_between_motions_ends_the_command(room, where):
    """A stop that comes while no RC call runs (RP waits for the pose to settle, or between two
    arm motions) ends the command at the next check: no RC motion after it."""
    rp, db, robots, _ = make_rp(room, "shelf_fetch")
    bot = robots[2002]
    assert rp.execute(9001, 2002, [7001]).result == 1
    calls = {}
    if where == "settle":
        clock = rp.clock
        real_sleep = clock.sleep

        def sleep(dt):
            if "at" not in calls and bot.calls:
                calls["at"] = len(bot.calls)
                calls["out"] = rp.stop(2002, "deadline passed")
            real_sleep(dt)

        bot.calls.clear()
        clock.sleep = sleep
        out = rp.execute(9001, 2002, [-1, 5.3, 1.4, PI])
    else:
        real_arm = bot.arm

        def arm(joints):
            real_arm(joints)
            if "at" not in calls and len([c for c in bot.calls if c[0] == "arm"]) == 3:
                calls["at"] = len(bot.calls)
                calls["out"] = rp.stop(2002, "cancelled")

        bot.arm = arm
        out = rp.execute(9002, 2002, [7001])
    assert calls["out"].interrupted == 1
    assert out.result == 0 and out.message.startswith("stopped: "), out.message
    after = [c for c in bot.calls[calls["at"]:] if c[0] != "stop"]
    assert after == []
    if where == "arm":
        assert db.current(7001)["state"] == 1  # not recorded as grasped


# ===================================================================== other robots in the way


class WallClock:
    def now(self):
        return time.monotonic()

    def sleep(self, dt):
        time.sleep(max(dt, 0.0))


class Fleet:
    """Robots whose DB poses move in wall time, and the smallest gap ever seen between their
    footprints (an independent check: the sampled rectangles' distance)."""

    def __init__(self, db) -> None:
        self.db = db
        self.robots: dict[int, TimedRobot] = {}
        self.lock = threading.Lock()
        self.min_gap = math.inf

    def moved(self) -> None:
        with self.lock:
            bots = list(self.robots.values())
            for i, a in enumerate(bots):
                for b in bots[i + 1:]:
                    gap = Rect(*a.p, a.prof.length, a.prof.width).distance_to_polygon(
                        Rect(*b.p, b.prof.length, b.prof.width).polygon())
                    self.min_gap = min(self.min_gap, gap)


class TimedRobot:
    """A base that moves at a fixed speed in wall time, its pose written to the DB as VICON
    every few ms; stop() ends the motion at once with an RcError (as RC's motions end)."""

    def __init__(self, prof, fleet: Fleet, pose, lin=1.0, ang=6.0, dt=0.004) -> None:
        self.prof, self.fleet, self.lin, self.ang, self.dt = prof, fleet, lin, ang, dt
        self.p = tuple(pose)
        self.halt = threading.Event()
        self.stops = 0
        self.calls: list = []
        fleet.robots[prof.id] = self
        self._write()

    def _write(self) -> None:
        self.fleet.db.put(self.prof.id, VICON, x=self.p[0], y=self.p[1], ry=self.p[2],
                          place=5001)
        self.fleet.moved()

    def go(self, x, y, th, wait=True) -> None:
        self.halt.clear()
        x0, y0, th0 = self.p
        d, a = math.dist((x0, y0), (x, y)), wrap(th - th0)
        n = max(1, int(math.ceil(max(d / self.lin, abs(a) / self.ang) / self.dt)))
        for k in range(1, n + 1):
            if self.halt.wait(self.dt):
                raise RcError(f"{self.prof.name} base: stopped by a stop command")
            f = k / n
            self.p = (x0 + (x - x0) * f, y0 + (y - y0) * f, wrap(th0 + a * f))
            self._write()

    def move_relative(self, dx, dy, dth):
        self.calls.append("move_relative")
        x, y, th = self.p
        c, s = math.cos(th), math.sin(th)
        self.go(x + c * dx - s * dy, y + s * dx + c * dy, th + dth)

    def turn(self, angle):
        self.calls.append("turn")
        self.go(self.p[0], self.p[1], self.p[2] + angle)

    def drive(self, distance):
        self.calls.append("drive")
        x, y, th = self.p
        self.go(x + distance * math.cos(th), y + distance * math.sin(th), th)

    def arm(self, joints):
        pass

    def gripper(self, open):
        pass

    def stop(self):
        self.stops += 1
        self.halt.set()


def traffic_rp(room, poses, speeds=None, **cfg):
    """A RobotPlanning on wall time over TimedRobots placed at ``poses`` (id -> pose; speeds:
    id -> m/s); the person out of the way."""
    db = scenario_db("shelf_fetch")
    db.put(1001, VICON, x=1.0, y=4.0, z=1.6, ry=0.0, place=5001)
    fleet = Fleet(db)
    bots = {rid: TimedRobot(PROFILES[rid], fleet, pose, lin=(speeds or {}).get(rid, 1.0))
            for rid, pose in poses.items()}
    logs: list[str] = []
    plans: list = []
    config = dict(settle=0.02, settle_step=0.01, watch_period=0.01, yield_wait=3.0,
                  replan_every=0.05, block_timeout=6.0)
    config.update(cfg)
    rp = RobotPlanning(room, db, bots, FakeSim(), WallClock(), shared_ik, RpConfig(**config),
                       log=logs.append, on_plan=lambda prof, route: plans.append(
                           (prof.id, list(route))))
    return rp, db, fleet, bots, logs, plans


def run_in_thread(fn, *args):
    box = {}
    t = threading.Thread(target=lambda: box.setdefault("out", fn(*args)))
    t.start()
    return t, box


def wait_moving(bot, timeout=10.0):
    p0 = bot.p
    end = time.monotonic() + timeout
    while math.dist(bot.p[:2], p0[:2]) < 0.05:
        assert time.monotonic() < end, f"{bot.prof.name} did not start moving"
        time.sleep(0.002)


def test_a_robot_crossing_the_way_makes_it_wait(room):
    """SmartPal V (the lower id: it waits for the way to clear) drives along y = 1.2 while
    another robot, not driven by RP, crosses its way ahead: SmartPal V stops before it, waits,
    and arrives; their footprints never touch."""
    rp, db, fleet, bots, logs, plans = traffic_rp(
        room, {2002: (4.9, 1.2, 0.0), 2006: (5.95, 2.3, -PI / 2)}, {2002: 0.5})
    t, box = run_in_thread(rp.execute, 9001, 2002, [-1, 6.1, 1.2, 0.0])
    wait_moving(bots[2002])
    bots[2006].go(5.95, 0.35, -PI / 2)  # across the way ahead at 1 m/s, parked clear of it
    t.join(20)
    assert box["out"].result == 1, box["out"].message
    assert math.dist(bots[2002].p[:2], (6.1, 1.2)) < 0.02
    assert fleet.min_gap > 0.0, fleet.min_gap
    assert any("kxp in the way" in m for m in logs), logs
    assert bots[2002].stops >= 1  # the watch stopped the step under way
    assert plans and plans[0][0] == 2002 and len(plans) >= 2  # planned, then planned again


def test_the_higher_id_replans_around_a_robot_in_its_way(room):
    """KXP (the higher id) finds SmartPal V parked across its route after it planned: it
    replans around it at once and arrives."""
    rp, db, fleet, bots, logs, plans = traffic_rp(
        room, {2006: (4.8, 1.2, 0.0), 2002: (6.0, 2.9, 0.0)}, {2002: 4.0}, yield_wait=30.0)
    t, box = run_in_thread(rp.execute, 9001, 2006, [-1, 7.0, 1.2, 0.0])
    wait_moving(bots[2006])
    bots[2002].go(6.0, 1.25, PI / 2)  # parks on KXP's straight way
    t.join(30)
    assert box["out"].result == 1, box["out"].message
    assert math.dist(bots[2006].p[:2], (7.0, 1.2)) < 0.02
    assert fleet.min_gap > 0.0, fleet.min_gap
    assert any("smartpal5_1 in the way" in m for m in logs), logs
    assert any("replanned" in m for m in logs)
    # the last plan goes around SmartPal V's footprint
    last = plans[-1][1]
    sp = Rect(*bots[2002].p, SMARTPAL5.length, SMARTPAL5.width)
    assert route_clearance(last, Footprint(KXP.length, KXP.width), False, sp) > 0.0


def test_blocked_for_too_long_gives_up(room):
    rp, db, fleet, bots, logs, _ = traffic_rp(
        room, {2006: (4.8, 1.2, 0.0), 2002: (6.3, 2.9, 0.0)}, {2002: 4.0}, block_timeout=1.0)
    t, box = run_in_thread(rp.execute, 9001, 2006, [-1, 6.2, 1.2, 0.0])
    wait_moving(bots[2006])
    bots[2002].go(6.2, 1.25, 0.0)  # parks on KXP's goal
    t.join(20)
    out = box["out"]
    assert out.result == 0 and re.search(r"blocked by smartpal5_1 for \d+ s", out.message), \
        out.message
    assert fleet.min_gap > 0.0
    p = bots[2006].p
    time.sleep(0.1)
    assert bots[2006].p == p  # stopped


def test_two_robots_in_each_others_way_do_not_deadlock(room):
    """Both driven by RP on crossing diagonals, reaching the crossing together: both stop, KXP
    (the higher id) replans around SmartPal V, which waits; both arrive, never touching."""
    rp, db, fleet, bots, logs, _ = traffic_rp(
        room, {2002: (4.9, 0.9, 0.0), 2006: (6.1, 0.9, PI)}, block_timeout=15.0)
    t1, b1 = run_in_thread(rp.execute, 9001, 2002, [-1, 6.1, 2.5, 0.0])
    t2, b2 = run_in_thread(rp.execute, 9001, 2006, [-1, 4.9, 2.5, PI])
    t1.join(30)
    t2.join(30)
    assert b1["out"].result == 1, b1["out"].message
    assert b2["out"].result == 1, b2["out"].message
    assert math.dist(bots[2002].p[:2], (6.1, 2.5)) < 0.02
    assert math.dist(bots[2006].p[:2], (4.9, 2.5)) < 0.02
    assert fleet.min_gap > 0.0, fleet.min_gap
    print(f"\nmin gap {fleet.min_gap:.3f} m; " + "; ".join(m for m in logs if "way" in m))


def test_find_blocker_rules():
    fp = Footprint(SMARTPAL5.length, SMARTPAL5.width, SMARTPAL5.margin)
    route = [Waypoint(5.0, 1.2, 0.0), Waypoint(6.5, 1.2, 0.0)]
    across = Rect(6.0, 1.2, PI / 2, 0.5, 0.6, 2006, "kxp")
    b = find_blocker((5.0, 1.2, 0.0), route, 1, fp, True, [across], 0.05, 1.5)
    assert b is not None and b.name == "kxp" and 0.3 < b.along < 0.6
    # beyond the lookahead: not yet
    assert find_blocker((5.0, 1.2, 0.0), route, 1, fp, True, [across], 0.05, 0.3) is None
    # beside the way, 10 cm off: clear; moving away from a robot right next to it: clear
    beside = Rect(5.6, 1.2 + 0.3065 + 0.3 + 0.10, 0.0, 0.5, 0.6, 2006, "kxp")
    assert find_blocker((5.0, 1.2, 0.0), route, 1, fp, True, [beside], 0.05, 1.5) is None
    behind = Rect(5.0 - 0.2775 - 0.25 - 0.005, 1.2, 0.0, 0.5, 0.6, 2006, "kxp")
    assert find_blocker((5.0, 1.2, 0.0), route, 1, fp, True, [behind], 0.05, 1.5) is None
    # planned 4 cm past a robot standing still: tolerated while it stays (half the clearance)
    tight = Rect(5.6, 1.2 + 0.3065 + 0.3 + 0.04, 0.0, 0.5, 0.6, 2006, "kxp")
    planned = {2006: route_clearance(route, fp, True, tight)}
    assert planned[2006] == pytest.approx(0.04, abs=1e-6)
    assert find_blocker((5.0, 1.2, 0.0), route, 1, fp, True, [tight], 0.05, 1.5) is not None
    assert find_blocker((5.0, 1.2, 0.0), route, 1, fp, True, [tight], 0.05, 1.5,
                        planned) is None


# ===================================================================== hand-over beside others


def test_spot_with_nobody_near_is_the_old_choice():
    """With no other robot, choose_spot takes what the person goal of 9001 takes (the first
    free pose in front of the person), whatever the map blocks."""
    person = (6.5, 1.0, PI)
    blocks = [[], [(5.7, 1.0, 0.3)], [(5.7, 1.0, 0.3), (5.9, 0.6, 0.3), (5.9, 1.4, 0.2)],
              [(6.0, 1.5, 0.5)], [(5.5, 0.8, 0.6)]]
    for discs in blocks:
        def free(p, discs=discs):
            return all(math.dist(p[:2], d[:2]) > d[2] for d in discs)
        spot = choose_spot(person, SMARTPAL5.length, SMARTPAL5.width, free,
                           arm_reaches=lambda p: True, way=lambda p: WAY_CLEAR)
        assert spot is not None and not spot.shifted and spot.way == WAY_CLEAR
        assert spot.pose == facing_goal(person, free), discs
    ideal = choose_spot(person, SMARTPAL5.length, SMARTPAL5.width, lambda p: True)
    assert ideal.index == 0 and ideal.pose == pytest.approx(facing_pose(person))
    assert choose_spot(person, 0.5, 0.6, lambda p: False) is None


def test_spot_keeps_off_other_robots_and_their_goals():
    person = (6.5, 1.0, PI)
    ideal = facing_pose(person)
    parked = Rect(*ideal, SMARTPAL5.length, SMARTPAL5.width, 2002, "smartpal5_1")
    spot = choose_spot(person, KXP.length, KXP.width, lambda p: True, keep_off=[parked],
                       gap=0.15)
    assert spot.index > 0 and spot.near == ("smartpal5_1",)
    assert footprint_gap(spot.pose, KXP.length, KXP.width, parked) >= 0.15
    # beside the first robot: the nearest bearing that leaves the gap, facing the person
    d = math.dist(spot.pose[:2], person[:2])
    assert d == pytest.approx(0.8) and 30 <= abs(math.degrees(wrap(
        math.atan2(spot.pose[1] - 1.0, spot.pose[0] - 6.5) - PI))) <= 90
    assert wrap(math.atan2(1.0 - spot.pose[1], 6.5 - spot.pose[0]) - spot.pose[2]) == \
        pytest.approx(0.0, abs=1e-9)
    # the arm's reach and the way there decide among the free ones
    far = choose_spot(person, KXP.length, KXP.width, lambda p: True,
                      arm_reaches=lambda p: math.dist(p[:2], person[:2]) > 1.05)
    assert math.dist(far.pose[:2], person[:2]) > 1.05
    ways = {0: WAY_WAIT, 1: WAY_NONE}
    order = list(facing_candidates(person))
    spot = choose_spot(person, KXP.length, KXP.width, lambda p: True,
                       way=lambda p: ways.get(order.index(p), WAY_CLEAR))
    assert spot.index == 2 and spot.way == WAY_CLEAR  # a clear way beats waiting
    spot = choose_spot(person, KXP.length, KXP.width, lambda p: True,
                       way=lambda p: WAY_NONE if order.index(p) < 3 else WAY_WAIT)
    assert spot.index == 3 and spot.way == WAY_WAIT  # waiting beats no way
    spot = choose_spot(person, KXP.length, KXP.width, lambda p: True, way=lambda p: WAY_NONE)
    assert spot.index == 0 and spot.way == WAY_NONE  # the planner cannot tell: the first
    with pytest.raises(ValueError, match="answered 'maybe'"):
        choose_spot(person, KXP.length, KXP.width, lambda p: True, way=lambda p: "maybe")


def test_handover_points_the_person_can_take():
    person = (6.5, 1.0, PI)
    front = facing_pose(person)
    for height in (1.0, 0.8):  # in front of them the same points (the lowest last ones go)
        plain = list(handover_candidates(front, person[:2], height))
        kept = list(handover_candidates(front, person[:2], height, taker=person))
        assert kept[:72] == plain[:72] and set(kept) <= set(plain)  # dz 0 .. -0.2: all
    side = facing_pose(person, 0.8, math.radians(90))
    kept = list(handover_candidates(side, person[:2], 0.8, taker=person))
    assert kept and len(kept) < len(list(handover_candidates(side, person[:2], 0.8)))
    assert all(person_takes(p, person) for p in kept)
    assert not person_takes((6.5, 1.55, 0.7), person)  # beside them, low: out of their reach


def give_rp(room, poses, speeds=None, **cfg):
    """traffic_rp with the user at (6.5, 1.0, pi) (scenario both_fetch) and each robot holding
    an object (SmartPal V the chipstar 7001, KXP the green one 7003)."""
    rp, db, fleet, bots, logs, plans = traffic_rp(room, poses, speeds, **cfg)
    db.put(1001, VICON, x=6.5, y=1.0, z=1.6, ry=PI, place=5001)
    for rid, oid, name in ((2002, 7001, "chipstar_red"), (2006, 7003, "chipstar_green")):
        if rid in poses:
            db.write([{"id": oid, "x": poses[rid][0], "y": poses[rid][1], "z": 0.9,
                       "place": rid, "state": 2, "name": name}])
    return rp, db, fleet, bots, logs, plans


def assert_handed_over(db, bots, rid, oid):
    rec = db.current(oid)
    assert (rec["place"], rec["state"]) == (1001, 1)
    assert person_takes((rec["x"], rec["y"], rec["z"]), (6.5, 1.0, PI))
    x, y, th = bots[rid].p
    assert 0.65 <= math.dist((x, y), (6.5, 1.0)) <= 1.25
    assert abs(wrap(math.atan2(1.0 - y, 6.5 - x) - th)) <= math.radians(4)  # facing them


def test_two_robots_give_at_once_each_at_a_spot_of_its_own(room):
    """Both robots hand over to the one person at the same time (SmartPal V from the shelf,
    KXP from the small table): SmartPal V, choosing first, takes the spot in front of the
    person; KXP, choosing while SmartPal V drives there, the one beside it, keeping the
    hand-over gap; neither waits for the other.

    KXP starts once SmartPal V moves (it claims its spot before it drives): two threads
    started together may reach the choice in either order on a loaded machine, and with KXP
    first SmartPal V's arm reaches no spot beside KXP's, a case issue 16's fleet work owns."""
    rp, db, fleet, bots, logs, _ = give_rp(
        room, {2002: (4.9, 1.65, PI), 2006: (6.7, 1.9, PI / 2)}, block_timeout=10.0)
    t1, b1 = run_in_thread(rp.execute, 9003, 2002, [1001])
    wait_moving(bots[2002])
    t2, b2 = run_in_thread(rp.execute, 9003, 2006, [1001])
    t1.join(60)
    t2.join(60)
    assert b1["out"].result == 1, b1["out"].message
    assert b2["out"].result == 1, b2["out"].message
    assert_handed_over(db, bots, 2002, 7001)
    assert_handed_over(db, bots, 2006, 7003)
    sp, kxp = bots[2002].p, bots[2006].p
    ideal = (5.7, 1.0)
    assert min(math.dist(sp[:2], ideal), math.dist(kxp[:2], ideal)) < 0.03
    gap = footprint_gap(sp, SMARTPAL5.length, SMARTPAL5.width,
                        Rect(*kxp, KXP.length, KXP.width))
    assert gap >= 0.15 - 0.03, gap  # the spot's gap, less the final approach's tolerance
    assert fleet.min_gap > 0.0, fleet.min_gap
    assert not any("in the way" in m or "blocked" in m for m in logs), logs
    assert sum("hand-over spot" in m for m in logs) == 1, logs  # the second one moved aside


def test_give_beside_a_robot_parked_in_front_of_the_person(room):
    rp, db, fleet, bots, logs, _ = give_rp(room, {2002: (5.7, 1.0, 0.0),
                                                 2006: (6.7, 1.9, PI / 2)})
    out = rp.execute(9003, 2006, [1001])
    assert out.result == 1, out.message
    assert_handed_over(db, bots, 2006, 7003)
    parked = Rect(5.7, 1.0, 0.0, SMARTPAL5.length, SMARTPAL5.width)
    assert footprint_gap(bots[2006].p, KXP.length, KXP.width, parked) >= 0.12
    assert any("nearer ones too close to smartpal5_1" in m for m in logs), logs
    assert fleet.min_gap > 0.0 and bots[2006].stops == 0


def test_give_keeps_off_where_another_robot_is_heading(room):
    """KXP drives to the pose in front of the person while SmartPal V starts a give: with
    only the robots' current poses, SmartPal V would head there too; it hands over beside."""
    goal = (5.75, 1.0, 0.0)
    rp, db, fleet, bots, logs, _ = give_rp(
        room, {2006: (4.8, 0.55, 0.0), 2002: (4.9, 1.65, PI)}, {2006: 0.25, 2002: 1.0},
        block_timeout=10.0)
    t1, b1 = run_in_thread(rp.execute, 9001, 2006, [-1, *goal])
    wait_moving(bots[2006])
    assert math.dist(bots[2006].p[:2], goal[:2]) > 0.5  # far from its goal yet
    out = rp.execute(9003, 2002, [1001])
    t1.join(60)
    assert b1["out"].result == 1, b1["out"].message
    assert out.result == 1, out.message
    assert_handed_over(db, bots, 2002, 7001)
    assert math.dist(bots[2006].p[:2], goal[:2]) < 0.03
    heading = Rect(*goal, KXP.length, KXP.width)
    assert footprint_gap(bots[2002].p, SMARTPAL5.length, SMARTPAL5.width, heading) >= 0.12
    assert fleet.min_gap > 0.0, fleet.min_gap
    assert any("too close to kxp" in m for m in logs), logs


def test_kxp_gives_beside_smartpal_in_the_simulated_room(room):
    """Scenario both_fetch against the simulator's physics: SmartPal V stands in front of the
    person; KXP fetches the green chipstar and hands it over beside SmartPal V: no part of KXP
    touches the person, the other robot or the room on the way, and the arm keeps one IK
    branch next to the person (no joint turns more than 1 rad between two hand-line poses)."""
    sim = SimRoom("both_fetch")
    try:
        rcs = {p.id: SimRc(sim, p) for p in PROFILES.values()}
        rcs[2002]._goto(5.7, 1.0, 0.0)  # parked where a hand-over to the person starts
        arm_calls: list[dict] = []
        real_arm = rcs[2006].arm
        rcs[2006].arm = lambda joints: (arm_calls.append(dict(joints)), real_arm(joints))
        rp = RobotPlanning(room, sim.db, rcs, sim, FakeClock(), shared_ik, RpConfig())
        for cmd, arg in ((9001, 7003), (9002, 7003)):
            out = rp.execute(cmd, 2006, [arg])
            assert out.result == 1, (cmd, out.message)
        before = len(arm_calls)
        out = rp.execute(9003, 2006, [1001])
        assert out.result == 1, out.message
        assert sim.touches == []
        assert sim.w.blocked_steps("kxp") == 0
        assert sim.w.holder("chipstar_green") == "person_1"
        x, y, _ = sim.w.base_pose("kxp")
        assert math.dist((x, y), (5.7, 1.0)) > 0.5  # not in front: beside SmartPal V
        give = arm_calls[before:]
        steps = [max(abs(b[j] - a[j]) for j in a) for a, b in zip(give[1:], give[2:],
                                                                     strict=False)]
        assert steps and max(steps) < 1.0, steps
    finally:
        sim.w.close()
