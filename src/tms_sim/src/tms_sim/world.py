"""The simulated room in PyBullet (DIRECT mode, headless), without ROS.

``SimWorld`` builds the room from a world file and a scenario, steps it at a fixed rate and offers
what a robot driver and a motion-capture system would: kinematic base motion from a commanded
twist (a step that would bring a robot into contact with the environment is not taken), joint
position control with velocity limits, holding objects (a fixed constraint stands in for friction
grasping), wheel odometry with drift, VICON-like poses with noise and dropout, contacts between
robots and the environment, and camera images. Each SimWorld owns its own physics client, so
several can coexist in one process.

Poses are position (x, y, z) and quaternion (x, y, z, w) in the world frame unless said otherwise.
"""
from __future__ import annotations

import math
import reprlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as pb
from pybullet_utils.bullet_client import BulletClient

from tms_sim.sensors import OdometryModel, ViconModel, wrap
from tms_sim.spec import (
    CameraSpec,
    FurnitureSpec,
    ObjectSpec,
    Placement,
    RobotSpec,
    ScenarioSpec,
    SpecError,
    WorldSpec,
    finite_float,
    load_scenario,
    load_world,
)

__all__ = ["SimWorld", "SimError", "ObjectInfo", "OdomState", "SpecError", "load_world",
           "load_scenario"]

CLEARANCE = 0.01  # a base step that would come closer than this to the environment is refused
DEFAULT_GRASP_DISTANCE = 0.05  # Attach max_distance when the caller gives none
REENABLE_EVERY = 24  # steps between checks whether a released object has left its holder
NEAR_MARGIN = 0.5  # extra radius of a robot's cached list of nearby static bodies [m]
EXTENT_EVERY = 6  # steps between extent refreshes while joints move
EXTENT_PAD = 0.05  # how far any part can swing in those steps (2 rad/s x 1 m x 6/240 s) [m]
# "follow/<robot>": a camera over the robot's shoulder that moves with it (render). Placed in the
# robot's frame: BACK m behind, SIDE m to one side, HEIGHT m up, looking at a point AHEAD m in
# front of the base at TARGET_Z m; steep enough to look over the 1 m walls and most furniture.
FOLLOW_PREFIX = "follow/"
FOLLOW_BACK, FOLLOW_SIDE, FOLLOW_HEIGHT = 1.3, 0.9, 2.7
FOLLOW_AHEAD, FOLLOW_TARGET_Z, FOLLOW_FOV = 0.4, 0.5, 55.0
FOLLOW_MARGIN = 0.15  # the eye stays this far inside the room's walls [m]
_ZERO3 = (0.0, 0.0, 0.0)
# most physics steps one step() call takes: 69 sim minutes at 240 steps/s, over a minute of wall
# time; a count beyond it (2**31) is a mistake that would block the caller for days
MAX_STEPS = 10**6
MAX_SOLVER_ITERATIONS = 1000


class _Client(BulletClient):
    """A BulletClient that binds each function to its physics client once (BulletClient builds a
    new partial on every attribute access, a few microseconds per call in the step loop)."""

    def __getattr__(self, name: str):
        attr = super().__getattr__(name)
        if name != "disconnect":
            self.__dict__[name] = attr
        return attr


class SimError(ValueError):
    """Bad input to the simulator (unknown robot, joint, object, camera; non-finite numbers...)."""


def _box_dist(box: tuple[float, float, float, float], x: float, y: float) -> float:
    """Distance from (x, y) to a 2-D box (xmin, ymin, xmax, ymax), 0 inside."""
    dx = max(box[0] - x, x - box[2], 0.0)
    dy = max(box[1] - y, y - box[3], 0.0)
    return math.hypot(dx, dy)


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of a rotation by ``yaw`` about z; SimError for a yaw that is
    no finite number."""
    _finite("yaw_quat: yaw", yaw)
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def quat_yaw(q: tuple[float, ...]) -> float:
    """The yaw (rotation about z) of a quaternion (x, y, z, w); SimError for anything else."""
    try:
        x, y, z, w = q
    except (TypeError, ValueError):
        raise SimError(f"quat_yaw: {reprlib.repr(q)} is not a quaternion (x, y, z, w)") from None
    _finite("quat_yaw", x, y, z, w)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _finite(where: str, *values: float) -> None:
    """SimError naming ``where`` unless every value is a finite number (spec.finite_float)."""
    for v in values:
        if finite_float(v) is None:
            raise SimError(f"{where}: {reprlib.repr(v)} is not a finite number")


def _count(where: str, value: object, lo: int, hi: int) -> int:
    """``value`` if it is an int (not a bool) in lo..hi; SimError naming ``where`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise SimError(f"{where} {reprlib.repr(value)} must be an integer in {lo}..{hi}")
    return value


@dataclass
class OdomState:
    """Odometry of one robot: pose in its odom frame (the start pose) and body-frame twist."""

    x: float
    y: float
    yaw: float
    vx: float
    vy: float
    wz: float


@dataclass
class ObjectInfo:
    """What the intelligent cabinet would report about one object."""

    id: int
    name: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    furniture_id: int  # the furniture it stands on, 0 if none
    on_furniture: tuple[float, float, float]  # position in that furniture's frame
    held_by: str  # a robot or person name, or ""


@dataclass
class _Held:
    holder: str
    body: int
    link: int
    constraint: int


@dataclass
class _Robot:
    spec: RobotSpec
    body: int
    inertial: tuple  # (position, orientation) of the base's inertial frame in base_link
    joint_names: list[str]
    joint_idx: list[int]
    lower: np.ndarray
    upper: np.ndarray
    vmax: np.ndarray
    effort: list[float]
    link_names: list[str]  # every link but base_link, in index order
    link_idx: list[int]
    link_index: dict[str, int]  # link name -> PyBullet link index (base_link -> -1)
    joint_pos: dict[str, int]  # joint name -> position in the joint arrays
    start: tuple[float, float, float]
    x: float
    y: float
    yaw: float
    odom: OdometryModel
    reach: float = 1.0  # bound on the horizontal distance of any part from the base axis
    extent: float = -1.0  # current such distance (<0: recompute; joints moved)
    extent_age: int = 0  # steps since the extent was measured while joints move (0: exact)
    joints_moved: bool = False
    near_cache: tuple = (math.inf, math.inf, 0.0, [])
    # body -> distance (< CLEARANCE) at the current pose, for static bodies; None: unknown
    clear_cache: dict | None = None
    cmd: tuple[float, float, float] = _ZERO3
    cmd_time: float = -1e9
    twist: tuple[float, float, float] = _ZERO3
    blocked_steps: int = 0
    awake: bool = True  # sleeping is disabled (moving, ramping joints or holding something)
    setpoint: np.ndarray = field(default_factory=lambda: np.zeros(0))
    target: np.ndarray = field(default_factory=lambda: np.zeros(0))
    vlimit: np.ndarray = field(default_factory=lambda: np.zeros(0))
    active: bool = False


class SimWorld:
    """A headless PyBullet room with robots, furniture, objects and a person.

    world: a WorldSpec, a world file path, or None for the scenario's world.
    scenario: a ScenarioSpec, a scenario name (sim_worlds/scenarios/<name>.yaml) or a path.
    rate: physics steps per second of sim time. seed: seeds odometry drift and VICON noise.
    odom_drift / odom_drift_rot: fractions (see OdometryModel; rot defaults to odom_drift).
    vicon_noise [m std], vicon_rot_noise [rad std], vicon_dropout [probability per frame].
    cmd_timeout: a commanded twist older than this (sim s) is replaced by zero.
    Raises SpecError for unusable files and SimError for bad arguments.
    """

    def __init__(self, world: WorldSpec | str | Path | None = None,
                 scenario: ScenarioSpec | str | Path = "default", *, rate: float = 240.0,
                 seed: int = 0, odom_drift: float = 0.0, odom_drift_rot: float | None = None,
                 vicon_noise: float = 0.0, vicon_rot_noise: float = 0.0,
                 vicon_dropout: float = 0.0, cmd_timeout: float = 0.5,
                 gravity: float = -9.81, solver_iterations: int = 30) -> None:
        _finite("rate", rate)
        if not 10.0 <= rate <= 10000.0:
            raise SimError(f"rate {rate} must lie in 10..10000 steps/s")
        _finite("cmd_timeout", cmd_timeout)
        _finite("gravity", gravity)
        # the seed goes to numpy's SeedSequence (any int >= 0); iterations to PyBullet (a C int)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise SimError(f"seed {reprlib.repr(seed)} must be an integer >= 0")
        _count("solver_iterations", solver_iterations, 1, MAX_SOLVER_ITERATIONS)
        if isinstance(world, str | Path):
            world = load_world(world)
        if not isinstance(scenario, ScenarioSpec):
            scenario = load_scenario(scenario, world)
        if world is None or Path(world.path).resolve() != Path(scenario.world).resolve():
            world = load_world(scenario.world)
        self.world: WorldSpec = world
        self.scenario: ScenarioSpec = scenario
        self.rate = float(rate)
        self.dt = 1.0 / self.rate
        self.cmd_timeout = float(cmd_timeout)
        seeds = np.random.SeedSequence(int(seed)).spawn(2)
        self._odom_rng = np.random.default_rng(seeds[0])
        drift_rot = odom_drift if odom_drift_rot is None else odom_drift_rot
        try:
            OdometryModel(odom_drift, drift_rot)  # validates
            self._vicon = ViconModel(vicon_noise, vicon_dropout, vicon_rot_noise,
                                     np.random.default_rng(seeds[1]))
        except ValueError as exc:
            raise SimError(str(exc)) from None
        self._odom_drift = (float(odom_drift), float(drift_rot))
        self._steps = 0
        self._c = _Client(connection_mode=pb.DIRECT)
        c = self._c
        c.setTimeStep(self.dt)
        c.setGravity(0.0, 0.0, gravity)
        # 30 solver iterations instead of 50: joints still hold within 1 mrad, ~20 % faster
        c.setPhysicsEngineParameter(deterministicOverlappingPairs=1,
                                    numSolverIterations=int(solver_iterations))
        self._names: dict[int, str] = {}  # body uid -> name
        self._env: set[int] = set()  # bodies a robot must not touch
        self._env_static: list[int] = []
        self._furniture: dict[int, tuple[FurnitureSpec, int]] = {}  # id -> (spec, uid)
        self._objects: dict[str, tuple[ObjectSpec, int]] = {}
        self._held: dict[int, _Held] = {}  # object uid -> holder
        self._release_pending: dict[int, int] = {}  # object uid -> former holder body
        self._contacts: frozenset[tuple[str, str]] = frozenset()
        self._contact_events = 0
        self.robots: dict[str, _Robot] = {}
        self._person_uid = -1
        self._person_pose: tuple[float, float, float] | None = None
        self._build()

    # ------------------------------------------------------------------ building

    def _box(self, size: tuple[float, float, float], rgba: tuple[float, ...], pos: tuple,
             yaw: float, mass: float = 0.0) -> int:
        c = self._c
        half = [s / 2.0 for s in size]
        col = c.createCollisionShape(pb.GEOM_BOX, halfExtents=half)
        vis = c.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=list(rgba))
        return c.createMultiBody(mass, col, vis, list(pos), list(yaw_quat(yaw)))

    def _build(self) -> None:
        c, w = self._c, self.world
        room = w.room
        t = room.wall_thickness
        floor = self._box((room.size[0] + 2 * t, room.size[1] + 2 * t, 0.1), room.floor_rgba,
                          (room.size[0] / 2, room.size[1] / 2, -0.05), 0.0)
        self._names[floor] = "floor"
        for wall in w.walls:
            uid = self._box(wall.size, room.wall_rgba, (wall.x, wall.y, wall.size[2] / 2),
                            wall.yaw)
            self._add_env(uid, wall.name, static=True)
        for f in w.furniture:
            x, y, yaw = self.scenario.furniture.get(f.name, (f.x, f.y, f.yaw))
            if f.static and (x, y, yaw) != (f.x, f.y, f.yaw):
                raise SpecError(f"{self.scenario.path}: furniture.{f.name}: only movable furniture"
                                " (static: false) may be placed by a scenario; robot planning "
                                "maps the static pieces from the world file")
            uid = self._box(f.size, f.rgba, (x, y, f.size[2] / 2), yaw, f.mass)
            self._furniture[f.id] = (f, uid)
            self._add_env(uid, f.name, static=f.static)
            if not f.static:
                c.changeDynamics(uid, -1, lateralFriction=0.6,
                                 activationState=pb.ACTIVATION_STATE_ENABLE_SLEEPING)
        if w.person is not None and self.scenario.person is not None:
            self._build_person()
        for o in w.objects:
            place = self.scenario.objects.get(o.name, o.place)
            if place is not None:
                self._build_object(o, place)
        for name, pose in self.scenario.robots.items():
            spec = w.robot_named(name)
            assert spec is not None  # load_scenario checked the names
            self._build_robot(spec, pose)
        self._static_boxes = [self._aabb2d(u) for u in self._env_static]
        self._env_static_set = set(self._env_static)
        self._static_aabb = {u: self._c.getAABB(u, -1) for u in self._env_static
                             if self._c.getNumJoints(u) == 0}
        self._robot_bodies = {r.body for r in self.robots.values()}
        self._movable = [uid for f, uid in self._furniture.values() if not f.static]
        self._robot_by_body = {r.body: r for r in self.robots.values()}

    def _add_env(self, uid: int, name: str, static: bool) -> None:
        self._names[uid] = name
        self._env.add(uid)
        if static:
            self._env_static.append(uid)

    def _aabb2d(self, uid: int) -> tuple[float, float, float, float]:
        lo, hi = self._c.getAABB(uid, -1)
        for i in range(self._c.getNumJoints(uid)):
            a, b = self._c.getAABB(uid, i)
            lo = np.minimum(lo, a)
            hi = np.maximum(hi, b)
        return (lo[0], lo[1], hi[0], hi[1])

    def _build_person(self) -> None:
        c, p = self._c, self.world.person
        assert p is not None and self.scenario.person is not None
        x, y, yaw = self.scenario.person
        self._person_pose = (x, y, yaw)
        mid = p.height / 2.0
        col = c.createCollisionShape(pb.GEOM_CAPSULE, radius=p.radius,
                                     height=p.height - 2 * p.radius)
        vis = c.createVisualShape(pb.GEOM_CAPSULE, radius=p.radius,
                                  length=p.height - 2 * p.radius, rgbaColor=list(p.rgba))
        marker = c.createVisualShape(pb.GEOM_SPHERE, radius=0.03, rgbaColor=[0.1, 0.1, 0.1, 1])
        hand = c.createVisualShape(pb.GEOM_SPHERE, radius=0.04, rgbaColor=list(p.rgba))
        uid = c.createMultiBody(
            0.0, col, vis, [x, y, mid], list(yaw_quat(yaw)),
            linkMasses=[0.0, 0.0], linkCollisionShapeIndices=[-1, -1],
            linkVisualShapeIndices=[marker, hand],
            linkPositions=[[0.0, 0.0, p.marker_height - mid],
                           [p.hand[0], p.hand[1], p.hand[2] - mid]],
            linkOrientations=[[0, 0, 0, 1]] * 2, linkInertialFramePositions=[[0, 0, 0]] * 2,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2, linkParentIndices=[0, 0],
            linkJointTypes=[pb.JOINT_FIXED] * 2, linkJointAxis=[[0, 0, 1]] * 2)
        self._person_uid = uid
        self._add_env(uid, p.name, static=True)

    def _furniture_pose(self, fid: int) -> tuple[float, float, float]:
        """x, y, yaw of a furniture frame (on the floor at the centre of its box)."""
        f, uid = self._furniture[fid]
        if f.static:
            return (f.x, f.y, f.yaw)  # a scenario cannot move static pieces
        pos, orn = self._c.getBasePositionAndOrientation(uid)
        return (pos[0], pos[1], quat_yaw(orn))

    def _build_object(self, o: ObjectSpec, place: Placement) -> None:
        c = self._c
        if place.furniture == "floor":
            x, y, yaw, z0 = place.at[0], place.at[1], place.yaw, 0.0
        else:
            f = self.world.furniture_named(place.furniture)
            assert f is not None  # checked when loading
            fx, fy, fyaw = self._furniture_pose(f.id)
            ca, sa = math.cos(fyaw), math.sin(fyaw)
            x = fx + ca * place.at[0] - sa * place.at[1]
            y = fy + sa * place.at[0] + ca * place.at[1]
            yaw, z0 = fyaw + place.yaw, f.surface
        if o.shape == "cylinder":
            col = c.createCollisionShape(pb.GEOM_CYLINDER, radius=o.radius, height=o.height)
            vis = c.createVisualShape(pb.GEOM_CYLINDER, radius=o.radius, length=o.height,
                                      rgbaColor=list(o.rgba))
        else:
            half = [s / 2 for s in o.size]
            col = c.createCollisionShape(pb.GEOM_BOX, halfExtents=half)
            vis = c.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=list(o.rgba))
        uid = c.createMultiBody(o.mass, col, vis, [x, y, z0 + o.half_height + 0.001],
                                list(yaw_quat(yaw)))
        # resting bodies may sleep: most of the time nothing moves but the robots, and waking
        # only what moves makes stepping several times faster
        c.changeDynamics(uid, -1, lateralFriction=0.8, rollingFriction=0.001,
                         spinningFriction=0.001,
                         activationState=pb.ACTIVATION_STATE_ENABLE_SLEEPING)
        self._names[uid] = o.name
        self._objects[o.name] = (o, uid)

    def _build_robot(self, spec: RobotSpec, pose: tuple[float, float, float]) -> None:
        c = self._c
        try:
            uid = c.loadURDF(spec.urdf, useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE)
        except pb.error as exc:
            raise SpecError(f"robot {spec.name}: cannot load {spec.urdf}: {exc}") from None
        dyn = c.getDynamicsInfo(uid, -1)
        inertial = (tuple(dyn[3]), tuple(dyn[4]))
        joint_names, joint_idx, lower, upper, vmax, effort = [], [], [], [], [], []
        link_names, link_idx, link_index = [], [], {"base_link": -1}
        parents: dict[int, int] = {}
        movable_joint: dict[int, bool] = {}
        for i in range(c.getNumJoints(uid)):
            info = c.getJointInfo(uid, i)
            lname = info[12].decode()
            link_names.append(lname)
            link_idx.append(i)
            link_index[lname] = i
            parents[i] = info[16]
            movable_joint[i] = info[2] != pb.JOINT_FIXED
            if info[2] == pb.JOINT_FIXED:
                continue
            if info[2] not in (pb.JOINT_REVOLUTE, pb.JOINT_PRISMATIC):
                raise SpecError(f"robot {spec.name}: joint {info[1].decode()} has an "
                                "unsupported type (only revolute, prismatic and fixed)")
            joint_names.append(info[1].decode())
            joint_idx.append(i)
            lo, hi = info[8], info[9]
            if not lo < hi:
                raise SpecError(f"robot {spec.name}: joint {info[1].decode()} needs limits")
            lower.append(lo)
            upper.append(hi)
            vmax.append(info[11] if info[11] > 0 else 1.0)
            effort.append(info[10] if info[10] > 0 else 100.0)
        odom = OdometryModel(*self._odom_drift, rng=self._odom_rng)
        r = _Robot(spec=spec, body=uid, inertial=inertial, joint_names=joint_names,
                   joint_idx=joint_idx, lower=np.array(lower), upper=np.array(upper),
                   vmax=np.array(vmax), effort=effort, link_names=link_names,
                   link_idx=link_idx, link_index=link_index,
                   joint_pos={n: k for k, n in enumerate(joint_names)}, start=pose,
                   x=pose[0], y=pose[1], yaw=wrap(pose[2]), odom=odom)
        home = np.zeros(len(joint_names))
        for jn, v in spec.home.items():
            if jn not in r.joint_pos:
                raise SpecError(f"robot {spec.name}: home names unknown joint {jn!r}")
            home[r.joint_pos[jn]] = min(max(v, r.lower[r.joint_pos[jn]]),
                                        r.upper[r.joint_pos[jn]])
        for k, j in enumerate(joint_idx):
            c.resetJointState(uid, j, float(home[k]))
        r.setpoint, r.target, r.vlimit = home.copy(), home.copy(), r.vmax.copy()
        c.setJointMotorControlArray(uid, joint_idx, pb.POSITION_CONTROL,
                                    targetPositions=home.tolist(), forces=effort)
        self._set_base(r, 0.0, 0.0, 0.0)
        r.reach = self._reach_bound(r, parents, movable_joint)
        self._set_base(r, r.x, r.y, r.yaw)
        self.robots[spec.name] = r
        self._add_env(uid, spec.name, static=False)
        self._set_awake(r, False)

    def _reach_bound(self, r: _Robot, parents: dict[int, int], movable: dict[int, bool]
                     ) -> float:
        """Bound on how far (horizontally) any part of the robot can get from its base axis.

        The distance between a link frame and its parent's is fixed for revolute joints, so a link
        in a movable chain stays within (chain length from the first movable joint + its own
        geometry radius) of that joint. Computed at the origin in the zero/home pose.
        """
        c = self._c
        frames = {-1: np.zeros(3)}
        for i in r.link_idx:
            frames[i] = np.array(c.getLinkState(r.body, i, computeForwardKinematics=1)[4])
        lo, hi = c.getAABB(r.body, -1)
        bound = max(math.hypot(lo[0], lo[1]), math.hypot(hi[0], hi[1]),
                    math.hypot(lo[0], hi[1]), math.hypot(hi[0], lo[1]))
        for i in r.link_idx:
            lo, hi = (np.array(v) for v in c.getAABB(r.body, i))
            corners = np.array([[a, b, cc] for a in (lo[0], hi[0]) for b in (lo[1], hi[1])
                                for cc in (lo[2], hi[2])])
            geom = float(np.max(np.linalg.norm(corners - frames[i], axis=1)))
            chain, k, anchor = 0.0, i, None
            while k != -1:
                if movable[k]:
                    anchor = k
                k = parents[k]
            if anchor is None:
                b = float(np.max(np.hypot(corners[:, 0], corners[:, 1])))
            else:
                k = i
                while k != anchor:
                    chain += float(np.linalg.norm(frames[k] - frames[parents[k]]))
                    k = parents[k]
                b = math.hypot(frames[anchor][0], frames[anchor][1]) + chain + geom
            bound = max(bound, b)
        return bound

    # ------------------------------------------------------------------ helpers

    def _robot(self, name: str) -> _Robot:
        r = self.robots.get(name)
        if r is None:
            raise SimError(f"unknown robot {name!r} (known: {', '.join(self.robots) or 'none'})")
        return r

    def _object(self, name: str) -> tuple[ObjectSpec, int]:
        o = self._objects.get(name)
        if o is None:
            raise SimError(f"unknown object {name!r} (known: {', '.join(self._objects)})")
        return o

    def _set_base(self, r: _Robot, x: float, y: float, yaw: float) -> None:
        """Put base_link at (x, y, yaw); PyBullet places a base by its inertial frame."""
        (ix, iy, iz), (qx, qy, qz, qw) = r.inertial
        c, s = math.cos(yaw), math.sin(yaw)
        h, k = math.sin(yaw / 2.0), math.cos(yaw / 2.0)  # (0, 0, h, k) * q
        self._c.resetBasePositionAndOrientation(
            r.body, (x + c * ix - s * iy, y + s * ix + c * iy, iz),
            (k * qx - h * qy, k * qy + h * qx, k * qz + h * qw, k * qw - h * qz))

    def _min_dist(self, a: int, b: int, reach: float) -> float | None:
        pts = self._c.getClosestPoints(a, b, reach)
        return min(p[8] for p in pts) if pts else None

    def _nearby(self, r: _Robot, x: float, y: float, reach: float) -> list[int]:
        """Environment bodies whose footprint may lie within ``reach`` of (x, y)."""
        out: list[int] = []
        # static boxes: a short list gathered within a wider radius, refreshed after the robot
        # has moved half that margin
        cx, cy, creach, cached = r.near_cache
        if math.hypot(x - cx, y - cy) > NEAR_MARGIN / 2 or reach > creach:
            wide = reach + NEAR_MARGIN
            cached = [(u, b) for u, b in zip(self._env_static, self._static_boxes, strict=True)
                      if _box_dist(b, x, y) < wide + CLEARANCE]
            r.near_cache = (x, y, reach, cached)
        lim = reach + CLEARANCE
        out.extend(u for u, b in cached if _box_dist(b, x, y) < lim)
        for uid in self._movable:
            lo, hi = self._c.getAABB(uid, -1)
            if _box_dist((lo[0], lo[1], hi[0], hi[1]), x, y) < lim:
                out.append(uid)
        # other robots: a cheap bound first (a robot's parts stay within its reach bound, its
        # measured extent within that plus the pad), the measured extent only when near; with
        # many robots this loop runs for every pair at every step
        held_any = bool(self._held)
        far = lim + EXTENT_PAD
        hypot = math.hypot
        for other in self.robots.values():
            if other is r:
                continue
            d = hypot(other.x - x, other.y - y)
            if not held_any and d >= far + other.reach:
                continue
            held = self._held_by(other.body) if held_any else []
            if d < lim + self._extent(other, held):
                out.append(other.body)
        return out

    def _extent(self, r: _Robot, held: list[int]) -> float:
        """Bound on the horizontal distance from the base axis to any point of the robot (and
        what it holds), from its bounding boxes. While joints move it is refreshed every
        EXTENT_EVERY steps and padded by how far an arm can swing meanwhile."""
        if r.extent_age and not r.joints_moved:
            r.extent_age = 0  # nothing moved since the last measurement: it is exact
        if r.extent < 0 or held or r.extent_age >= EXTENT_EVERY:
            c, far = self._c, 0.0
            for uid, link in [(r.body, i) for i in (-1, *r.link_idx)] + [(o, -1) for o in held]:
                lo, hi = c.getAABB(uid, link)
                dx = max(abs(lo[0] - r.x), abs(hi[0] - r.x))
                dy = max(abs(lo[1] - r.y), abs(hi[1] - r.y))
                far = max(far, dx * dx + dy * dy)
            r.extent = math.sqrt(far)
            r.extent_age = 1 if r.joints_moved else 0  # 1: joints still moving, pad it
            r.joints_moved = False
        return r.extent + EXTENT_PAD if r.extent_age else r.extent

    def _other_box(self, other: _Robot) -> tuple:
        """The bounding box of another robot's links now (and what it holds)."""
        c = self._c
        x0 = y0 = z0 = math.inf
        x1 = y1 = z1 = -math.inf
        parts = [(other.body, i) for i in (-1, *other.link_idx)]
        parts += [(o, -1) for o in self._held_by(other.body)]
        for uid, link in parts:
            (ax, ay, az), (bx, by, bz) = c.getAABB(uid, link)
            x0, y0, z0 = min(x0, ax), min(y0, ay), min(z0, az)
            x1, y1, z1 = max(x1, bx), max(y1, by), max(z1, bz)
        return (x0, y0, z0), (x1, y1, z1)

    def _invalidate(self, body: int) -> None:
        for r in self.robots.values():
            if r.body == body:
                r.extent, r.clear_cache = -1.0, None

    def _held_by(self, body: int) -> list[int]:
        return [o for o, h in self._held.items() if h.body == body]

    def _clearances(self, r: _Robot, bodies: list[int], held: list[int], reach: float
                    ) -> dict[int, float]:
        """Closest distance (< reach) between the robot (with what it holds) and each body."""
        out = {}
        c = self._c
        for b in bodies:
            # narrow-phase only the links whose bounding boxes come within reach of the body
            if b in self._robot_bodies:
                lo, hi = self._other_box(self._robot_by_body[b])
            else:
                lo, hi = self._static_aabb.get(b) or c.getAABB(b, -1)
            hits = c.getOverlappingObjects([lo[0] - reach, lo[1] - reach, lo[2] - reach],
                                           [hi[0] + reach, hi[1] + reach, hi[2] + reach])
            ds = []
            for uid, link in hits or ():
                if uid == r.body or uid in held:
                    ds.extend(p[8] for p in c.getClosestPoints(uid, b, reach, linkIndexA=link))
            if ds:
                out[b] = min(ds)
        return out

    def _move_base(self, r: _Robot) -> None:
        """One kinematic base step from the commanded twist, refused if it would bring the robot
        closer than CLEARANCE to any environment body it is not already that close to, or closer
        still to one it is (so a robot can always back away)."""
        vx, vy, wz = r.cmd
        dt = self.dt
        dyaw = wz * dt
        mid = r.yaw + 0.5 * dyaw
        cm, sm = math.cos(mid), math.sin(mid)
        nx = r.x + (cm * vx - sm * vy) * dt
        ny = r.y + (sm * vx + cm * vy) * dt
        nyaw = wrap(r.yaw + dyaw)
        held = self._held_by(r.body)
        step_len = math.hypot(nx - r.x, ny - r.y) + abs(dyaw) * r.reach
        cands = self._nearby(r, nx, ny, self._extent(r, held) + step_len)
        self._set_base(r, nx, ny, nyaw)
        close = self._clearances(r, cands, held, CLEARANCE) if cands else {}
        if close:
            # distances now: from the cache of the last committed step when nothing else moved
            # (static bodies only), else measured back at the current pose
            cache = r.clear_cache
            old: dict[int, float] = {}
            measure = []
            for b in close:
                if cache is not None and not held and b in self._env_static_set:
                    old[b] = cache.get(b, math.inf)
                else:
                    measure.append(b)
            if measure:
                self._set_base(r, r.x, r.y, r.yaw)
                got = self._clearances(r, measure, held, CLEARANCE + 0.05)
                old.update({b: got.get(b, math.inf) for b in measure})
            if any(d < old[b] - 1e-4 for b, d in close.items()):
                if not measure:
                    self._set_base(r, r.x, r.y, r.yaw)
                r.blocked_steps += 1
                r.twist = _ZERO3
                return
            if measure:
                self._set_base(r, nx, ny, nyaw)
        r.clear_cache = {b: d for b, d in close.items() if b in self._env_static_set}
        c0, s0 = math.cos(r.yaw), math.sin(r.yaw)
        dxw, dyw = nx - r.x, ny - r.y
        r.odom.update(c0 * dxw + s0 * dyw, -s0 * dxw + c0 * dyw, dyaw)
        r.x, r.y, r.yaw = nx, ny, nyaw
        r.twist = (vx, vy, wz)

    def _drive_joints(self, r: _Robot) -> None:
        """Move the setpoints of ramping joints one step towards their targets; the motors track
        them with the velocity capped at the commanded limit."""
        step = np.clip(r.target - r.setpoint, -r.vlimit * self.dt, r.vlimit * self.dt)
        moving = np.nonzero(step)[0]
        r.setpoint = r.setpoint + step
        r.joints_moved = True
        if r.extent_age:
            r.extent_age += 1
        else:
            r.extent = -1.0  # measure afresh when next needed
        r.clear_cache = None
        motor, c = self._c.setJointMotorControl2, pb.POSITION_CONTROL
        for k in (moving if len(moving) else range(len(r.joint_idx))):
            motor(r.body, r.joint_idx[k], c, targetPosition=float(r.setpoint[k]),
                  targetVelocity=float(step[k] * self.rate), force=r.effort[k],
                  maxVelocity=float(r.vlimit[k]))
        r.active = len(moving) > 0

    def _set_awake(self, r: _Robot, awake: bool) -> None:
        """Keep a robot's multibody awake while it moves or holds something; let it sleep when
        idle (its joint motors then cost nothing)."""
        if awake:
            self._c.changeDynamics(r.body, -1, activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING)
            self._c.changeDynamics(r.body, -1, activationState=pb.ACTIVATION_STATE_WAKE_UP)
        else:
            self._c.changeDynamics(r.body, -1, activationState=pb.ACTIVATION_STATE_ENABLE_SLEEPING)
        r.awake = awake

    def _update_contacts(self) -> None:
        now = set()
        for r in self.robots.values():
            for p in self._c.getContactPoints(bodyA=r.body):
                other = p[2] if p[1] == r.body else p[1]
                if other in self._env and other != r.body:
                    now.add((r.spec.name, self._names[other]))
        if now != self._contacts:
            self._contact_events += len(now - self._contacts)
            self._contacts = frozenset(now)

    def _reenable_released(self) -> None:
        for obj, holder in list(self._release_pending.items()):
            if self._min_dist(obj, holder, 0.01) is None:
                self._set_collisions(obj, holder, True)
                del self._release_pending[obj]

    def _set_collisions(self, obj: int, body: int, enable: bool) -> None:
        for link in range(-1, self._c.getNumJoints(body)):
            self._c.setCollisionFilterPair(obj, body, -1, link, 1 if enable else 0)

    # ------------------------------------------------------------------ stepping

    @property
    def time(self) -> float:
        """Sim time [s] since the start."""
        return self._steps * self.dt

    @property
    def steps(self) -> int:
        """Physics steps taken."""
        return self._steps

    def step(self, n: int = 1) -> None:
        """Advance the world by ``n`` (0..MAX_STEPS) physics steps."""
        _count("step: n", n, 0, MAX_STEPS)
        c = self._c
        for _ in range(n):
            t = self._steps * self.dt
            for r in self.robots.values():
                if r.cmd is not _ZERO3 and t - r.cmd_time > self.cmd_timeout:
                    r.cmd = _ZERO3
                if r.cmd is not _ZERO3:
                    self._move_base(r)
                else:
                    r.twist = _ZERO3
                if r.active:
                    self._drive_joints(r)
                # a base on the move may sleep: it is teleported, and its arm holds its pose
                busy = r.active or bool(self._held_by(r.body))
                if busy != r.awake:
                    self._set_awake(r, busy)
            c.stepSimulation()
            self._steps += 1
            self._update_contacts()
            if self._release_pending and self._steps % REENABLE_EVERY == 0:
                self._reenable_released()

    # ------------------------------------------------------------------ commands

    def set_cmd_vel(self, robot: str, vx: float, vy: float = 0.0, wz: float = 0.0) -> None:
        """Command a base twist (base_link frame); clamped to the robot's limits; a differential
        base ignores vy. Held until replaced or for cmd_timeout sim seconds."""
        r = self._robot(robot)
        _finite(f"cmd_vel of {robot}", vx, vy, wz)
        s = r.spec
        if s.drive == "differential":
            vy = 0.0
        speed = math.hypot(vx, vy)
        if speed > s.max_linear:
            vx, vy = vx * s.max_linear / speed, vy * s.max_linear / speed
        wz = max(-s.max_angular, min(s.max_angular, wz))
        r.cmd = (float(vx), float(vy), float(wz)) if (vx or vy or wz) else _ZERO3
        r.cmd_time = self.time

    def set_joint_targets(self, robot: str, names: list[str], positions: list[float],
                          max_velocity: float = 0.0) -> None:
        """Drive joints to positions, each at most at min(max_velocity, URDF limit) (0 = the
        URDF limit). Targets beyond a joint's limits by more than 1 mrad are refused. No
        positions: hold the named joints where they are now (a stop)."""
        r = self._robot(robot)
        names, positions = list(names), list(positions)
        if not names:
            raise SimError(f"set_joint_targets for {robot}: no joint names given")
        if positions and len(names) != len(positions):
            raise SimError(f"set_joint_targets for {robot}: {len(names)} names but "
                           f"{len(positions)} positions")
        _finite(f"max_velocity for {robot}", max_velocity)
        if max_velocity < 0:
            raise SimError(f"max_velocity {max_velocity} for {robot} must be >= 0")
        ks = []
        for i, n in enumerate(names):
            if n not in r.joint_pos:
                raise SimError(f"robot {robot} has no joint {n!r} (position {i}; joints: "
                               f"{', '.join(r.joint_names)})")
            if n in names[:i]:
                raise SimError(f"joint {n!r} of {robot} given twice")
            ks.append(r.joint_pos[n])
        states = self._c.getJointStates(r.body, [r.joint_idx[k] for k in ks])
        if not positions:  # hold: target and ramp where each joint is
            for k, st in zip(ks, states, strict=True):
                r.target[k] = r.setpoint[k] = min(max(st[0], r.lower[k]), r.upper[k])
            r.active = True
            return
        for i, (k, v) in enumerate(zip(ks, positions, strict=True)):
            _finite(f"target of {robot} joint {names[i]}", v)
            if not r.lower[k] - 1e-3 <= v <= r.upper[k] + 1e-3:
                raise SimError(f"target {v:.4f} of {robot} joint {names[i]} is outside its "
                               f"limits [{r.lower[k]:.4f}, {r.upper[k]:.4f}]")
        for k, v, st in zip(ks, positions, states, strict=True):
            r.target[k] = min(max(v, r.lower[k]), r.upper[k])
            r.setpoint[k] = st[0]  # ramp from where the joint is (it may have been blocked)
            r.vlimit[k] = min(max_velocity, r.vmax[k]) if max_velocity > 0 else r.vmax[k]
        r.active = True

    def attach(self, robot: str, link: str, obj: str, max_distance: float = 0.0) -> float:
        """Hold ``obj`` fixed to ``link`` of a robot (or the person's ``hand``) if the link's origin
        is within ``max_distance`` (0: 0.05 m) of the object; returns that distance."""
        _finite("max_distance", max_distance)
        body, idx = self._holder_link(robot, link)
        spec, uid = self._object(obj)
        if uid in self._held:
            raise SimError(f"object {obj} is already held by {self._held[uid].holder}")
        limit = max_distance if max_distance > 0 else DEFAULT_GRASP_DISTANCE
        d = self._distance_to_object(body, idx, spec, uid)
        if d > limit:
            raise SimError(f"object {obj} is {d:.3f} m from {robot}/{link}, farther than "
                           f"max_distance {limit:.3f} m")
        self._fix(uid, robot, body, idx)
        return d

    def detach(self, obj: str, to_body: str = "") -> str:
        """Release a held object: dropped (to_body empty) or handed to a person's hand / a robot's
        first hand link within reach. Returns the new holder ("" when dropped)."""
        spec, uid = self._object(obj)
        held = self._held.get(uid)
        if held is None:
            raise SimError(f"object {obj} is not held by anyone")
        target = None
        if to_body:
            if to_body == held.holder:
                raise SimError(f"object {obj} is already held by {to_body}")
            p = self.world.person
            if p is not None and to_body == p.name and self._person_uid >= 0:
                body, idx, reach = self._person_uid, 1, p.reach
            elif to_body in self.robots and self.robots[to_body].spec.hands:
                r = self.robots[to_body]
                body, idx, reach = r.body, r.link_index[r.spec.hands[0]], DEFAULT_GRASP_DISTANCE
            else:
                takers = [n for n in ([p.name] if p is not None and self._person_uid >= 0 else [])
                          + [n for n, r in self.robots.items() if r.spec.hands]]
                raise SimError(f"cannot hand {obj} to {to_body!r} (known: {', '.join(takers)})")
            d = self._distance_to_object(body, idx, spec, uid)
            if d > reach:
                raise SimError(f"object {obj} is {d:.3f} m from {to_body}'s hand, farther than "
                               f"its reach {reach:.2f} m")
            target = (to_body, body, idx)
        self._c.removeConstraint(held.constraint)
        del self._held[uid]
        self._invalidate(held.body)
        self._release_pending[uid] = held.body
        self._c.changeDynamics(uid, -1, activationState=pb.ACTIVATION_STATE_ENABLE_SLEEPING)
        self._c.changeDynamics(uid, -1, activationState=pb.ACTIVATION_STATE_WAKE_UP)
        if target is not None:
            self._fix(uid, *target)
            return target[0]
        return ""

    def _holder_link(self, holder: str, link: str) -> tuple[int, int]:
        p = self.world.person
        if p is not None and holder == p.name and self._person_uid >= 0:
            if link not in ("hand", ""):
                raise SimError(f"{holder} has no link {link!r} (only 'hand')")
            return self._person_uid, 1
        r = self.robots.get(holder)
        if r is None:
            raise SimError(f"unknown robot {holder!r} (known: {', '.join(self.robots)})")
        if link not in r.link_index:
            hint = ", ".join(r.spec.hands) if r.spec.hands else ", ".join(r.link_names)
            raise SimError(f"robot {holder} has no link {link!r} (hands: {hint})")
        return r.body, r.link_index[link]

    def _link_frame(self, body: int, idx: int) -> tuple[tuple, tuple]:
        if idx < 0:
            return self._c.getBasePositionAndOrientation(body)
        s = self._c.getLinkState(body, idx, computeForwardKinematics=1)
        return s[4], s[5]

    def _distance_to_object(self, body: int, idx: int, spec: ObjectSpec, uid: int) -> float:
        """Distance from a link frame's origin to the object's volume (0 inside it)."""
        point, _ = self._link_frame(body, idx)
        opos, oorn = self._c.getBasePositionAndOrientation(uid)
        ipos, iorn = self._c.invertTransform(opos, oorn)
        local, _ = self._c.multiplyTransforms(ipos, iorn, point, (0, 0, 0, 1))
        if spec.shape == "cylinder":
            radial = max(0.0, math.hypot(local[0], local[1]) - spec.radius)
            axial = max(0.0, abs(local[2]) - spec.height / 2)
            return math.hypot(radial, axial)
        out = [max(0.0, abs(v) - s / 2) for v, s in zip(local, spec.size, strict=True)]
        return math.sqrt(sum(v * v for v in out))

    def _fix(self, uid: int, holder: str, body: int, idx: int) -> None:
        c = self._c
        if idx < 0:
            com = c.getBasePositionAndOrientation(body)
        else:
            s = c.getLinkState(body, idx, computeForwardKinematics=1)
            com = (s[0], s[1])  # constraint frames are relative to the centre of mass
        opos, oorn = c.getBasePositionAndOrientation(uid)
        ipos, iorn = c.invertTransform(*com)
        rpos, rorn = c.multiplyTransforms(ipos, iorn, opos, oorn)
        cid = c.createConstraint(body, idx, uid, -1, pb.JOINT_FIXED, [0, 0, 0], rpos,
                                 [0, 0, 0], parentFrameOrientation=rorn)
        c.changeConstraint(cid, maxForce=500.0)
        c.changeDynamics(uid, -1, activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING)
        c.changeDynamics(uid, -1, activationState=pb.ACTIVATION_STATE_WAKE_UP)
        self._release_pending.pop(uid, None)
        self._set_collisions(uid, body, False)
        self._held[uid] = _Held(holder, body, idx, cid)
        self._invalidate(body)

    # ------------------------------------------------------------------ state

    @property
    def robot_names(self) -> list[str]:
        """Names of the robots in the world."""
        return list(self.robots)

    def joint_names(self, robot: str) -> list[str]:
        """Movable joints of a robot, in URDF order."""
        return list(self._robot(robot).joint_names)

    def joint_limits(self, robot: str) -> dict[str, tuple[float, float, float]]:
        """joint -> (lower, upper, velocity limit)."""
        r = self._robot(robot)
        return {n: (float(r.lower[k]), float(r.upper[k]), float(r.vmax[k]))
                for n, k in r.joint_pos.items()}

    def joint_state(self, robot: str) -> tuple[list[str], list[float], list[float], list[float]]:
        """names, positions, velocities, applied efforts of a robot's movable joints."""
        r = self._robot(robot)
        if not r.joint_idx:  # a bare base (PyBullet answers None for no joints)
            return (r.joint_names, [], [], [])
        st = self._c.getJointStates(r.body, r.joint_idx)
        return (r.joint_names, [s[0] for s in st], [s[1] for s in st], [s[3] for s in st])

    def joints_moving(self, robot: str) -> bool:
        """Whether a commanded joint motion is still ramping towards its target."""
        return self._robot(robot).active

    def base_pose(self, robot: str) -> tuple[float, float, float]:
        """True x, y, yaw of a robot's base_link in the world."""
        r = self._robot(robot)
        return (r.x, r.y, r.yaw)

    def start_pose(self, robot: str) -> tuple[float, float, float]:
        """The start pose (x, y, yaw) = the robot's odom frame in the world."""
        return self._robot(robot).start

    def base_twist(self, robot: str) -> tuple[float, float, float]:
        """vx, vy, wz actually taken in the last step (0 when blocked)."""
        return self._robot(robot).twist

    def odometry(self, robot: str) -> OdomState:
        """Wheel odometry: pose in the robot's odom frame and the body-frame twist."""
        r = self._robot(robot)
        return OdomState(r.odom.x, r.odom.y, r.odom.yaw, *r.twist)

    def blocked_steps(self, robot: str) -> int:
        """Base steps refused because they would have touched the environment."""
        return self._robot(robot).blocked_steps

    def link_names(self, robot: str) -> list[str]:
        """Every link but base_link, in the order of ``link_transforms``."""
        return list(self._robot(robot).link_names)

    def link_transforms(self, robot: str) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N, 3) and quaternions (N, 4) of every link frame relative to base_link."""
        r = self._robot(robot)
        states = self._c.getLinkStates(r.body, r.link_idx, computeForwardKinematics=1)
        pos = np.array([s[4] for s in states], dtype=float)
        q = np.array([s[5] for s in states], dtype=float)
        c, s = math.cos(r.yaw), math.sin(r.yaw)
        dx, dy = pos[:, 0] - r.x, pos[:, 1] - r.y
        rel = np.column_stack((c * dx + s * dy, -s * dx + c * dy, pos[:, 2]))
        ch, sh = math.cos(-r.yaw / 2), math.sin(-r.yaw / 2)  # (0, 0, sh, ch) * q
        qx, qy, qz, qw = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        rq = np.column_stack((ch * qx - sh * qy, ch * qy + sh * qx, ch * qz + sh * qw,
                              ch * qw - sh * qz))
        return rel, rq

    def link_pose(self, robot: str, link: str) -> tuple[tuple, tuple]:
        """World pose of a robot link frame (base_link included)."""
        body, idx = self._holder_link(robot, link)
        if idx < 0:
            r = self._robot(robot)
            return (r.x, r.y, 0.0), yaw_quat(r.yaw)
        return self._link_frame(body, idx)

    def robot_aabb(self, robot: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """World axis-aligned bounding box (min, max corners) of a robot's collision geometry."""
        r = self._robot(robot)
        lo, hi = (np.array(v) for v in self._c.getAABB(r.body, -1))
        for i in r.link_idx:
            a, b = self._c.getAABB(r.body, i)
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
        return tuple(lo.tolist()), tuple(hi.tolist())

    def furniture_pose(self, key: str | int) -> tuple[float, float, float]:
        """x, y, yaw of a furniture frame (floor level, box centre) by name or id, as simulated."""
        f = self.world.furniture_named(key)
        if f is None:
            raise SimError(f"unknown furniture {key!r}")
        return self._furniture_pose(f.id)

    def object_names(self) -> list[str]:
        """Objects in the world."""
        return list(self._objects)

    def object_pose(self, obj: str) -> tuple[tuple, tuple]:
        """World pose of an object's centre."""
        return self._c.getBasePositionAndOrientation(self._object(obj)[1])

    def set_object_pose(self, obj: str, position: tuple[float, float, float],
                        orientation: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)) -> None:
        """Teleport a free object (for tests and resets); a held object is refused."""
        spec, uid = self._object(obj)
        _finite(f"pose of {obj}", *position, *orientation)
        if uid in self._held:
            raise SimError(f"object {obj} is held by {self._held[uid].holder}: detach it first")
        self._c.resetBasePositionAndOrientation(uid, list(position), list(orientation))
        self._c.resetBaseVelocity(uid, [0, 0, 0], [0, 0, 0])
        self._c.changeDynamics(uid, -1, activationState=pb.ACTIVATION_STATE_WAKE_UP)

    def holder(self, obj: str) -> str:
        """Who holds the object ("" if nobody)."""
        h = self._held.get(self._object(obj)[1])
        return h.holder if h else ""

    def objects(self) -> list[ObjectInfo]:
        """Every object: pose, the furniture it stands on (and where on it), who holds it."""
        c = self._c
        out = []
        for name, (spec, uid) in self._objects.items():
            pos, orn = c.getBasePositionAndOrientation(uid)
            held = self._held.get(uid)
            fid, rel = 0, _ZERO3
            if held is None:
                zmin = c.getAABB(uid, -1)[0][2]
                for f_id, (f, _) in self._furniture.items():
                    fx, fy, fyaw = self._furniture_pose(f_id)
                    ca, sa = math.cos(fyaw), math.sin(fyaw)
                    dx, dy = pos[0] - fx, pos[1] - fy
                    lx, ly = ca * dx + sa * dy, -sa * dx + ca * dy
                    if abs(lx) <= f.size[0] / 2 + 0.01 and abs(ly) <= f.size[1] / 2 + 0.01 \
                            and abs(zmin - f.surface) < 0.03:
                        fid, rel = f_id, (lx, ly, pos[2])
                        break
            out.append(ObjectInfo(spec.id, name, tuple(pos), tuple(orn), fid, rel,
                                  held.holder if held else ""))
        return out

    @property
    def vicon_subjects(self) -> list[str]:
        """Tracked subjects: the robots, the movable furniture and the person."""
        subs = list(self.robots)
        subs += [f.name for f, _ in self._furniture.values() if not f.static]
        if self._person_uid >= 0 and self.world.person is not None:
            subs.append(self.world.person.name)
        return subs

    def true_pose(self, subject: str) -> tuple[tuple, tuple]:
        """Ground-truth pose of a VICON subject: a robot's base_link, a movable piece's floor
        frame, the person's head marker."""
        r = self.robots.get(subject)
        if r is not None:
            return (r.x, r.y, 0.0), yaw_quat(r.yaw)
        p = self.world.person
        if p is not None and subject == p.name and self._person_uid >= 0:
            pos = self._c.getLinkState(self._person_uid, 0)[4]
            return tuple(pos), yaw_quat(self._person_pose[2])  # type: ignore[index]
        for f, uid in self._furniture.values():
            if f.name == subject and not f.static:
                pos, orn = self._c.getBasePositionAndOrientation(uid)
                foot, _ = self._c.multiplyTransforms(pos, orn, (0, 0, -f.size[2] / 2),
                                                     (0, 0, 0, 1))
                return tuple(foot), tuple(orn)
        raise SimError(f"unknown VICON subject {subject!r} (known: "
                       f"{', '.join(self.vicon_subjects)})")

    def vicon_pose(self, subject: str) -> tuple[tuple, tuple] | None:
        """A VICON measurement of a subject (noise applied), or None if this frame drops out."""
        pos, orn = self.true_pose(subject)
        return self._vicon.measure(pos, orn)

    @property
    def contacts(self) -> frozenset[tuple[str, str]]:
        """(robot, body) pairs in contact after the last step (environment bodies only)."""
        return self._contacts

    @property
    def contact_events(self) -> int:
        """How many robot-environment contacts began since the start."""
        return self._contact_events

    @property
    def body_names(self) -> list[str]:
        """Names of every body (floor, walls, furniture, person, objects, robots)."""
        return list(self._names.values())

    def min_distance(self, robot: str, body: str, max_range: float = 3.0) -> float:
        """Closest distance between a robot and a named body (inf beyond max_range)."""
        r = self._robot(robot)
        uid = next((u for u, n in self._names.items() if n == body), None)
        if uid is None:
            raise SimError(f"unknown body {body!r}")
        d = self._min_dist(r.body, uid, max_range)
        return math.inf if d is None else d

    # ------------------------------------------------------------------ rendering

    def camera_names(self) -> list[str]:
        """Named cameras (overview is always available, and follow/<robot> for each robot)."""
        return sorted(set(self.world.cameras) | {"overview"}
                      | {FOLLOW_PREFIX + n for n in self.robots})

    def follow_camera(self, robot: str) -> CameraSpec:
        """The camera ``follow/<robot>``: over the robot's shoulder, where it is now, so that the
        robot fills much of the frame and what it reaches for is in front of it. Of the two
        shoulders, the one whose eye lies inside the room (or needs the smaller shift into it)
        is used, the right one when both do."""
        r = self._robot(robot)
        c, s = math.cos(r.yaw), math.sin(r.yaw)
        w, d = self.world.room.size
        lo, hi_x, hi_y = FOLLOW_MARGIN, w - FOLLOW_MARGIN, d - FOLLOW_MARGIN
        best = None
        for side in (-FOLLOW_SIDE, FOLLOW_SIDE):  # robot frame: -y is its right
            ex = r.x - c * FOLLOW_BACK - s * side
            ey = r.y - s * FOLLOW_BACK + c * side
            inside = (min(max(ex, lo), hi_x), min(max(ey, lo), hi_y))
            shift = math.hypot(inside[0] - ex, inside[1] - ey)
            if best is None or shift < best[0] - 1e-9:
                best = (shift, inside)
        eye = (*best[1], FOLLOW_HEIGHT)
        target = (r.x + c * FOLLOW_AHEAD, r.y + s * FOLLOW_AHEAD, FOLLOW_TARGET_Z)
        return CameraSpec(FOLLOW_PREFIX + robot, eye, target, fov=FOLLOW_FOV, width=480,
                          height=360)

    def render(self, camera: str = "", width: int = 0, height: int = 0) -> np.ndarray:
        """An (H, W, 3) uint8 RGB image from a named camera (default 'overview'), rendered with
        PyBullet's software renderer. width/height 0 = the camera's own size.
        ``follow/<robot>`` is :meth:`follow_camera` of that robot."""
        if not isinstance(camera, str):
            raise SimError(f"render camera {reprlib.repr(camera)} must be a camera name")
        name = camera or "overview"
        cam = self.world.cameras.get(name)
        if cam is None and name.startswith(FOLLOW_PREFIX) \
                and name[len(FOLLOW_PREFIX):] in self.robots:
            cam = self.follow_camera(name[len(FOLLOW_PREFIX):])
        if cam is None:
            if name != "overview":
                raise SimError(f"unknown camera {name!r} (known: {', '.join(self.camera_names())})")
            w, d = self.world.room.size
            cam = CameraSpec("overview", (w / 2, -0.8 * d, 1.2 * w / 1.5), (w / 2, d / 2, 0.0))
        for key, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, int) or (v != 0 and not 8 <= v <= 2048):
                raise SimError(f"render {key} {v!r} must be 0 (camera default) or 8..2048")
        w, h = width or cam.width, height or cam.height
        c = self._c
        view = c.computeViewMatrix(cam.eye, cam.target, cam.up)
        proj = c.computeProjectionMatrixFOV(cam.fov, w / h, 0.05, 40.0)
        _, _, rgba, _, _ = c.getCameraImage(w, h, view, proj, renderer=pb.ER_TINY_RENDERER,
                                            shadow=0, lightDirection=[0.4, -0.6, 1.0])
        return np.reshape(np.asarray(rgba, dtype=np.uint8), (h, w, 4))[:, :, :3].copy()

    def close(self) -> None:
        """Disconnect the physics client."""
        try:
            self._c.disconnect()
        except pb.error:
            pass

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
