"""Per-robot profiles: the only place in RP that branches on the robot id (besides RC adapters).

A profile says how a robot is built (footprint, holonomic or not, which joints the IK may move,
its hand link), how it is driven (which RC interface, how fast: :class:`DriveModel`), what it
can do (subtask ids) and how long its fixed parts take (for estimates without moving it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from tms_rp.grid_map import raises

# subtask ids (SPEC §2)
MOVE, GRASP, GIVE, OPEN, CLOSE, RANDOM_MOVE, SENSING = 9001, 9002, 9003, 9004, 9005, 9006, 9007
SUBTASK_NAMES: dict[int, str] = {
    MOVE: "move", GRASP: "grasp", GIVE: "give", OPEN: "open", CLOSE: "close",
    RANDOM_MOVE: "random_move", SENSING: "sensing",
}


class UnknownRobot(ValueError):
    """A robot id without a profile."""


def _law_time(err: float, vmax: float, acc: float, kp: float, vmin: float, tol: float) -> float:
    """Seconds the RC's closed loop takes to cover ``err`` with its speed law
    ``max(min(vmax, kp e, sqrt(2 acc e)), vmin)`` of the remaining error e, until e <= tol / 2
    (tms_rc.motion: speed_profile and the settle hysteresis), plus the ramp from standstill."""
    end = tol / 2.0
    if err <= end:
        return 0.0
    # midpoint rule on a geometric grid of e: the law is smooth between its few kinks
    n = 48
    ratio = (err / end) ** (1.0 / n)
    total, lo = 0.0, end
    for _ in range(n):
        hi = lo * ratio
        mid = 0.5 * (lo + hi)
        v = max(min(vmax, kp * mid, math.sqrt(2.0 * acc * mid)), vmin)
        total += (hi - lo) / v
        lo = hi
    v0 = max(min(vmax, kp * err, math.sqrt(2.0 * acc * err)), vmin)
    return total + v0 / (2.0 * acc)  # accelerating from standstill costs about v0 / 2a more


@dataclass(frozen=True)
class DriveModel:
    """How the robot's controller drives its base (tms_rc's limits, gains and tolerances) and
    the fixed times robot planning adds, for estimates. m, rad, s (sim time)."""

    max_lin: float = 0.3
    max_ang: float = 0.5
    acc_lin: float = 0.5
    acc_ang: float = 1.0
    kp_lin: float = 1.5
    kp_ang: float = 2.0
    min_lin: float = 0.01
    min_ang: float = 0.02
    pos_tol: float = 0.01
    ang_tol: float = math.radians(1.0)
    step_overhead: float = 0.5  # per route step: RP waits for the DB pose to settle, RC call
    arrive_overhead: float = 1.0  # the final approach: about one correction near the goal

    @raises(ValueError)
    def translate_time(self, distance: float) -> float:
        """Seconds to drive ``distance`` [m] straight (one RC motion)."""
        return _law_time(abs(distance), self.max_lin, self.acc_lin, self.kp_lin, self.min_lin,
                         self.pos_tol)

    @raises(ValueError)
    def turn_time(self, angle: float) -> float:
        """Seconds to turn in place by ``angle`` [rad] (one RC motion)."""
        return _law_time(abs(angle), self.max_ang, self.acc_ang, self.kp_ang, self.min_ang,
                         self.ang_tol)


@dataclass(frozen=True)
class RobotProfile:
    """How RP sees one robot. Lengths in m, angles in rad."""

    id: int
    name: str  # DB / simulator name (also the key in furniture approach poses)
    model: str  # human-readable model name
    urdf: str  # file name of the robot's own model under sim_worlds/robots
    rc: str  # RC interface: "smartpal" (rc_robot_control) or "kxp" (pmove + katana)
    holonomic: bool
    length: float  # footprint along base_link x
    width: float  # footprint along base_link y
    capabilities: frozenset[int]
    ik_joints: tuple[str, ...]  # joints the IK may move, in chain order
    hand_link: str  # grasp point at its origin
    arm_home: dict[str, float] = field(default_factory=dict)  # fallback travel pose of ik_joints
    # where the hand is held while driving (base frame): inside the footprint, clear of the body
    carry_point: tuple[float, float, float] = (0.2, 0.0, 0.8)
    handover_height: float = 1.0  # preferred hand-over height [m]
    # the hand approaches an object horizontally toward it, tilted down by this much [rad]
    grasp_pitch: float = 0.0
    # which way up the hand holds an object: its finger axis y along +-(z x approach); the
    # fixed finger is on the +y side, so the object is held this far toward the moving one [m]
    hand_y_sign: int = 1
    finger_offset: float = 0.012
    # joints held still during the short steps of straight hand motions (the waist: tiny waist
    # moves are slow to settle, and the arm alone follows a line well)
    line_locked: tuple[str, ...] = ()
    margin: float = 0.03  # clearance kept from obstacles when planning [m]
    drive: DriveModel = field(default_factory=DriveModel)
    # fixed times of the arm subtasks [s, sim], measured in the simulated room (tms_rc's
    # default joint speeds): the grasp's arm motions, the give's arm motions after its move
    grasp_time: float = 20.0
    give_time: float = 15.0
    sensing_time: float = 0.1  # 9007 only reads the DB
    random_move_distance: float = 0.45  # 9006: the middle of its 0.3..0.6 m range

    @property
    def radius(self) -> float:
        """Radius of the circle circumscribing the footprint (what turning in place sweeps)."""
        return math.hypot(self.length / 2.0, self.width / 2.0)

    def can(self, command: int) -> bool:
        """Whether this robot supports subtask ``command``."""
        return command in self.capabilities


_SMARTPAL_ARM = tuple(f"r_arm_j{i}" for i in range(1, 8))
SMARTPAL5 = RobotProfile(
    id=2002, name="smartpal5_1", model="SmartPal V", urdf="smartpal5.urdf", rc="smartpal",
    holonomic=True, length=0.555, width=0.613,
    capabilities=frozenset({MOVE, GRASP, GIVE, RANDOM_MOVE, SENSING}),
    ik_joints=("waist_yaw", "waist_pitch", *_SMARTPAL_ARM), hand_link="r_hand_link",
    carry_point=(0.22, -0.20, 0.90), handover_height=1.0,
    line_locked=("waist_yaw", "waist_pitch"),
    drive=DriveModel(max_lin=0.3, max_ang=0.5),  # smartpal5_controller's defaults
    grasp_time=22.5, give_time=13.5,
)

KXP = RobotProfile(
    id=2006, name="kxp", model="KXP (Katana on Pioneer 3-AT)", urdf="kxp.urdf", rc="kxp",
    holonomic=False, length=0.500, width=0.600,
    capabilities=frozenset({MOVE, GRASP, GIVE, RANDOM_MOVE, SENSING}),
    ik_joints=tuple(f"katana_j{i}" for i in range(1, 6)), hand_link="katana_hand_link",
    carry_point=(0.15, 0.0, 0.90), grasp_pitch=0.45,  # a 5-DOF arm reaching down to a table
    hand_y_sign=-1,  # the Katana's natural wrist roll
    handover_height=0.8,  # the Katana sits at ~0.4 m: 1.0 m is at the edge of its reach
    drive=DriveModel(max_lin=0.3, max_ang=0.6),  # kxp_controller's defaults
    grasp_time=46.0, give_time=10.0,  # the Katana's longer, slower lines
)

PROFILES: dict[int, RobotProfile] = {p.id: p for p in (SMARTPAL5, KXP)}

# The fleet's generic mobile bases (sim_worlds/robots/base.urdf): ids 2101.., names base_01..
FLEET_IDS = range(2101, 2200)


def fleet_name(robot_id: int) -> str:
    """``base_01`` for 2101, ..."""
    return f"base_{robot_id - FLEET_IDS.start + 1:02d}"


@raises(UnknownRobot)
def base_profile(robot_id: int, name: str = "", holonomic: bool = False) -> RobotProfile:
    """The profile of a generic mobile base of the fleet: 0.45 m square, no arm (move,
    random_move, sensing), driven through tms_rc_pmove by the fleet's base_controller (its
    default speeds 0.5 m/s, 1.0 rad/s); ``name`` defaults to the fleet's name for the id."""
    rid = int(robot_id)
    return RobotProfile(
        id=rid, name=name or fleet_name(rid), model="generic mobile base", urdf="base.urdf",
        rc="base", holonomic=holonomic, length=0.45, width=0.45,
        capabilities=frozenset({MOVE, RANDOM_MOVE, SENSING}), ik_joints=(), hand_link="",
        drive=DriveModel(max_lin=0.5, max_ang=1.0),  # base_controller's defaults
        grasp_time=0.0, give_time=0.0)


def profile(robot_id: int) -> RobotProfile:
    """The profile of ``robot_id`` (a fleet id: a generic base); UnknownRobot naming the known
    ids otherwise."""
    try:
        rid = int(robot_id)
    except (TypeError, ValueError, OverflowError):  # OverflowError: int(inf)
        rid = None
    if rid in PROFILES:
        return PROFILES[rid]
    if rid in FLEET_IDS:
        return base_profile(rid)
    known = ", ".join(f"{p.id} {p.name}" for p in PROFILES.values())
    raise UnknownRobot(f"unknown robot id {robot_id} (known robots: {known}, and the fleet's "
                       f"bases {FLEET_IDS.start}..{FLEET_IDS.stop - 1})")


def by_name(name: str) -> RobotProfile | None:
    """The profile whose DB name is ``name`` (a fleet base's too), or None."""
    if not isinstance(name, str):
        raise TypeError(f"a robot name is a string, got {type(name).__name__}")
    for p in PROFILES.values():
        if p.name == name:
            return p
    if name.startswith("base_") and name[5:].isdigit():
        rid = FLEET_IDS.start + int(name[5:]) - 1
        if rid in FLEET_IDS:
            return base_profile(rid)
    return None
