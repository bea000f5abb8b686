"""The controllers' command schemes over the base and joint cores (ROS-free).

:class:`SmartPal5` serves the original's ``rc_robot_control`` unit/cmd scheme; :class:`Kxp`
serves ``tms_rc_pmove`` (base) and ``tms_rc_katana`` (arm, gripper); :class:`PmoveBase` serves
``tms_rc_pmove`` alone (a bare mobile base, the fleet's). They return plain tuples
that the nodes copy into the service responses; every failure is result 0 with a message.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

from tms_rc.joints import JointGroup
from tms_rc.motion import BaseController, Drive, GoRelative, GoTo, Outcome, Pose2D, Turn

__all__ = [
    "KATANA_ARM", "KATANA_GRIPPER", "Kxp", "PmoveBase", "SMARTPAL_UNITS", "SmartPal5",
    "UNIT_NAMES", "format_pose",
]

# rc_robot_control units and commands (tms_msg_rc/rc_robot_control.srv)
UNIT_ALL, UNIT_VEHICLE, UNIT_ARM_R, UNIT_ARM_L = range(4)
UNIT_GRIPPER_R, UNIT_GRIPPER_L, UNIT_LUMBA = range(4, 7)
UNIT_NAMES = {0: "all", 1: "vehicle", 2: "right arm", 3: "left arm", 4: "right gripper",
              5: "left gripper", 6: "waist"}
CMD_CLEAR_ALARM, CMD_POWER, CMD_SERVO, CMD_PAUSE, CMD_RESUME, CMD_ABORT, CMD_STOP = range(7)
CMD_GET_STATE, CMD_GET_POSE, CMD_MOVE_ABS, CMD_MOVE_REL = 7, 8, 15, 16

SMARTPAL_UNITS: dict[int, list[str]] = {
    UNIT_ARM_R: [f"r_arm_j{i}" for i in range(1, 8)],
    UNIT_ARM_L: [f"l_arm_j{i}" for i in range(1, 8)],
    UNIT_GRIPPER_R: ["r_gripper_joint"],
    UNIT_GRIPPER_L: ["l_gripper_joint"],
    UNIT_LUMBA: ["waist_yaw", "waist_pitch"],
}
KATANA_ARM = [f"katana_j{i}" for i in range(1, 6)]
KATANA_GRIPPER = ["katana_gripper_joint"]

Reply = tuple[int, list[float], str]


def format_pose(p: Pose2D) -> str:
    """The pose as the text pmove's get-pose puts in ``message``: "x y th"."""
    try:
        return f"{p.x:.6f} {p.y:.6f} {p.th:.6f}"
    except OverflowError:  # an int coordinate beyond float64 (':f' converts it)
        raise ValueError("format_pose: a coordinate beyond float64's range") from None


def _reply(outcome: Outcome, val: Sequence[float] = ()) -> Reply:
    return (1, list(val), "") if outcome.ok else (0, [], outcome.message)


def _fail(message: str) -> Reply:
    return 0, [], message


def _first_error(*messages: str) -> str:
    return "; ".join(m for m in messages if m)


class SmartPal5:
    """rc_robot_control for SmartPal V: vehicle (holonomic), arms, grippers, waist."""

    def __init__(self, base: BaseController, groups: dict[int, JointGroup]) -> None:
        missing = sorted(set(SMARTPAL_UNITS) - set(groups))
        if missing:
            raise ValueError(f"SmartPal5 needs joint groups for units {missing}")
        self.base = base
        self.groups = groups

    def handle(self, unit: int, cmd: int, arg: Sequence[float]) -> Reply:
        """One rc_robot_control request -> (result, val, message)."""
        if unit not in UNIT_NAMES:
            return _fail(f"unknown unit {unit} (0 all, 1 vehicle, 2 right arm, 3 left arm, "
                         "4 right gripper, 5 left gripper, 6 waist)")
        arg = [float(a) for a in arg]
        name = UNIT_NAMES[unit]
        if cmd in (CMD_CLEAR_ALARM, CMD_POWER, CMD_SERVO):
            return 1, [], ""  # the simulated robot has no alarms, power or servo switches
        if cmd in (CMD_PAUSE, CMD_RESUME, CMD_ABORT, CMD_STOP):
            return self._control(unit, cmd)
        if cmd == CMD_GET_STATE:
            return self._state(unit, arg)
        if cmd == CMD_GET_POSE:
            if unit != UNIT_VEHICLE:
                return _fail(f"unit {unit} ({name}) has no pose: use cmd 7 (get state)")
            return self._pose()
        if cmd in (CMD_MOVE_ABS, CMD_MOVE_REL):
            if unit == UNIT_ALL:
                return _fail("unit 0 (all) cannot move: command one unit")
            if unit == UNIT_VEHICLE:
                return self._vehicle_move(cmd, arg)
            return self._joint_move(unit, cmd, arg)
        return _fail(f"unknown cmd {cmd} for unit {unit} ({name})")

    def _units(self, unit: int) -> list[int]:
        return list(UNIT_NAMES)[1:] if unit == UNIT_ALL else [unit]

    def _control(self, unit: int, cmd: int) -> Reply:
        errors = []
        for u in self._units(unit):
            if u == UNIT_VEHICLE:
                if cmd == CMD_PAUSE:
                    self.base.pause()
                elif cmd == CMD_RESUME:
                    self.base.resume()
                else:
                    self.base.stop("aborted by an abort command" if cmd == CMD_ABORT
                                   else "stopped by a stop command")
                continue
            g = self.groups[u]
            if cmd == CMD_PAUSE:
                errors.append(g.pause())
            elif cmd == CMD_RESUME:
                errors.append(g.resume())
            else:
                errors.append(g.stop("aborted by an abort command" if cmd == CMD_ABORT
                                     else "stopped by a stop command"))
        err = _first_error(*errors)
        return _fail(err) if err else (1, [], "")

    def _pose(self) -> Reply:
        try:
            p = self.base.wait_pose()
        except ValueError as exc:
            return _fail(str(exc))
        return 1, [p.x, p.y, p.th], ""

    def _state(self, unit: int, arg: list[float]) -> Reply:
        if unit == UNIT_VEHICLE:
            if arg:
                return _fail("vehicle cmd 7: setting the odometry is not supported "
                             "(give no arguments to read the state)")
            return self._pose()
        val: list[float] = []
        for u in self._units(unit):
            if u == UNIT_VEHICLE:
                result, pose, message = self._pose()
                if not result:
                    return _fail(message)
                val += pose
                continue
            try:
                val += self.groups[u].wait_positions()
            except ValueError as exc:
                return _fail(str(exc))
        return 1, val, ""

    def _vehicle_move(self, cmd: int, arg: list[float]) -> Reply:
        if len(arg) != 3:
            what = "x, y, th (odom)" if cmd == CMD_MOVE_ABS else "dx, dy, dth (base_link)"
            return _fail(f"vehicle cmd {cmd}: expected 3 arguments {what}, got {len(arg)}")
        try:
            motion = GoTo(*arg) if cmd == CMD_MOVE_ABS else GoRelative(*arg)
        except ValueError as exc:
            return _fail(f"vehicle cmd {cmd}: {exc}")
        return _reply(self.base.run(motion))

    def _joint_move(self, unit: int, cmd: int, arg: list[float]) -> Reply:
        g = self.groups[unit]
        n = len(g.joints)
        if len(arg) not in (n, n + 1):
            return _fail(f"{g.name} cmd {cmd}: expected {n} joint value(s) "
                         f"({', '.join(g.joints)}) and an optional speed, got {len(arg)} "
                         "argument(s)")
        speed = arg[n] if len(arg) == n + 1 else None
        targets = arg[:n]
        is_gripper = unit in (UNIT_GRIPPER_R, UNIT_GRIPPER_L)
        current = None
        if cmd == CMD_MOVE_REL or is_gripper:
            try:
                current = g.wait_positions()
            except ValueError as exc:
                return _fail(str(exc))
        if cmd == CMD_MOVE_REL:
            targets = [c + d for c, d in zip(current, targets, strict=True)]
        # a closing gripper stops on the object it grips: that is success, not a blockage
        closing = is_gripper and targets[0] < current[0]
        return _reply(g.run(targets, speed, stall_ok=closing))


class PmoveBase:
    """tms_rc_pmove for a mobile base: drive straight, turn in place, stop, pause, resume, get
    pose. KXP's base and the fleet's generic bases."""

    def __init__(self, base: BaseController) -> None:
        self.base = base

    def pmove(self, command: int, pdist: float, pangle: float, w_x: float = 0.0,
              w_y: float = 0.0, w_th: float = 0.0) -> tuple[int, str]:
        """One tms_rc_pmove request -> (success, message)."""
        del w_y  # a differential base has no lateral speed
        if command in (1, 2):
            for label, w in (("w_x", w_x), ("w_th", w_th)):
                if not math.isfinite(w) or w < 0:
                    return 0, f"pmove {command}: {label} = {w!r} must be >= 0 (0 = default)"
            lim = self.base.limits
            # a requested limit may lower the default speed, never raise it
            lim = replace(lim, max_lin=min(w_x, lim.max_lin) if w_x > 0 else lim.max_lin,
                          max_ang=min(w_th, lim.max_ang) if w_th > 0 else lim.max_ang)
            try:
                motion = Drive(pdist) if command == 1 else Turn(pangle)
            except ValueError as exc:
                return 0, f"pmove {command}: {exc}"
            out = self.base.run(motion, lim)
            return (1, "") if out.ok else (0, out.message)
        if command == 3:
            self.base.stop()
            return 1, ""
        if command == 4:
            self.base.pause()
            return 1, ""
        if command == 5:
            self.base.resume()
            return 1, ""
        if command == 6:
            try:
                return 1, format_pose(self.base.wait_pose())
            except ValueError as exc:
                return 0, str(exc)
        return 0, (f"unknown pmove command {command} (1 drive, 2 turn, 3 stop, 4 pause, "
                   "5 resume, 6 get pose)")


class Kxp(PmoveBase):
    """tms_rc_pmove (differential base) and tms_rc_katana (5-DOF arm, gripper) for KXP."""

    def __init__(self, base: BaseController, arm: JointGroup, gripper: JointGroup,
                 gripper_open: float, gripper_closed: float) -> None:
        super().__init__(base)
        self.arm = arm
        self.gripper = gripper
        self.gripper_open = float(gripper_open)
        self.gripper_closed = float(gripper_closed)

    def katana(self, command: int, joints: Sequence[float], speed: float = 0.0) -> Reply:
        """One tms_rc_katana request -> (result, val, message)."""
        joints = [float(j) for j in joints]
        spd = None if speed == 0 else float(speed)
        if command == 1:
            return _reply(self.arm.run(joints, spd))
        if command in (2, 3):
            if joints:
                return _fail(f"katana command {command}: takes no joint values, got "
                             f"{len(joints)}")
            target = self.gripper_open if command == 2 else self.gripper_closed
            return _reply(self.gripper.run([target], spd, stall_ok=command == 3))
        if command == 4:
            try:
                return 1, self.arm.wait_positions() + self.gripper.wait_positions(), ""
            except ValueError as exc:
                return _fail(str(exc))
        if command in (5, 6, 7):
            op = {5: "stop", 6: "pause", 7: "resume"}[command]
            err = _first_error(getattr(self.arm, op)(), getattr(self.gripper, op)())
            return _fail(err) if err else (1, [], "")
        return _fail(f"unknown katana command {command} (1 move joints, 2 open gripper, "
                     "3 close gripper, 4 get joints, 5 stop, 6 pause, 7 resume)")
