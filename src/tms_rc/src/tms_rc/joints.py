"""Joint moves with completion checks, no-progress detection and timeouts (ROS-free).

A :class:`JointGroup` is one independently commanded set of joints (an arm, the waist, a gripper).
It sends position targets through a callable (the simulator's set_joint_targets), then watches the
fed joint states until every joint is within ``tolerance``, or stops moving short of it: done if
within ``settle_tolerance`` (the servo's holding error under load) or for a gripper closing on an
object, else blocked. The move also ends when it times out (sim time) or no joint state arrives
for ``clock_guard`` wall seconds. Stop, pause and resume work from any thread.
"""
from __future__ import annotations

import math
import threading
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from tms_rc.motion import MotionError, Outcome, Supervision, check_positive

__all__ = ["JointCommandError", "JointGroup", "JointLimit", "parse_urdf_limits"]


class JointCommandError(RuntimeError):
    """The joint command could not be delivered (the simulator refused it or is unreachable)."""


@dataclass(frozen=True)
class JointLimit:
    lower: float
    upper: float
    velocity: float = 0.0  # rad/s (m/s); 0 = not given


def parse_urdf_limits(text: str) -> dict[str, JointLimit]:
    """Position/velocity limits of the movable joints of a URDF document."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise MotionError(f"URDF is not valid XML: {exc}") from None
    limits: dict[str, JointLimit] = {}
    for joint in root.iter("joint"):
        kind, name = joint.get("type", ""), joint.get("name", "")
        if kind not in ("revolute", "prismatic", "continuous") or not name:
            continue
        lim = joint.find("limit")
        vel = float(lim.get("velocity", 0.0)) if lim is not None else 0.0
        if kind == "continuous" or lim is None:
            limits[name] = JointLimit(-math.inf, math.inf, vel)
        else:
            limits[name] = JointLimit(float(lim.get("lower", 0.0)), float(lim.get("upper", 0.0)),
                                      vel)
    return limits


class _Interrupted(Exception):
    pass


class JointGroup:
    """One commanded group of joints; thread-safe.

    ``send(names, positions, max_velocity)`` delivers targets (no positions: hold the joints
    where they are) and raises JointCommandError when it cannot. :meth:`feed` is called with
    each joint-state message as a name -> position mapping (joints of other groups are ignored)
    and its (sim) time stamp.
    """

    STALL_EPS = 0.002  # rad: less improvement than this over stall_time is no progress
    LIMIT_SLACK = 1e-3  # rad: a target this little beyond a limit (arithmetic) is clamped

    def __init__(self, name: str, joints: Sequence[str],
                 send: Callable[[list[str], list[float], float], None],
                 supervision: Supervision | None = None, tolerance: float = 0.01,
                 limits: Mapping[str, JointLimit] | None = None, speed: float = 0.5,
                 settle_tolerance: float = 0.03,
                 wall: Callable[[], float] = time.monotonic) -> None:
        if not joints:
            raise MotionError(f"{name}: a joint group needs at least one joint")
        for what, value in (("tolerance", tolerance), ("settle_tolerance", settle_tolerance),
                            ("speed", speed)):
            check_positive(f"{name}: {what}", value)
        self.name = name
        self.joints = list(joints)
        self.sup = supervision or Supervision()
        self.tolerance = float(tolerance)
        # a joint that stops this close to its target is done: the servo's holding error under
        # load (another joint swinging, gravity), not a blockage
        self.settle_tolerance = max(float(settle_tolerance), self.tolerance)
        self.limits = dict(limits or {})
        self.speed = float(speed)
        self._send = send
        self._wall = wall
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()  # taken before _cond when both are needed
        self._q: list[float] | None = None
        self._t = 0.0
        self._seq = 0
        self._epoch = 0
        self._stop_reason = ""
        self._paused = False
        self._running: tuple[list[float], float] | None = None  # targets, speed

    # -- inputs ---------------------------------------------------------------------------
    def feed(self, positions: Mapping[str, float], t: float) -> None:
        """A joint-state sample; used once it has every joint of the group."""
        try:
            q = [float(positions[j]) for j in self.joints]
        except KeyError:
            return
        with self._cond:
            self._q, self._t = q, float(t)
            self._seq += 1
            self._cond.notify_all()

    def positions(self) -> list[float] | None:
        """The latest positions (group order) or None if none were fed yet."""
        with self._cond:
            return None if self._q is None else list(self._q)

    def wait_positions(self, timeout: float | None = None) -> list[float]:
        """The latest positions, waiting (wall-bounded) for the first; MotionError if none."""
        bound = self.sup.clock_guard if timeout is None else timeout
        deadline = self._wall() + bound
        with self._cond:
            while self._q is None:
                left = deadline - self._wall()
                if left <= 0:
                    raise MotionError(
                        f"{self.name}: no joint states for {', '.join(self.joints)} within "
                        f"{bound:g} s")
                self._cond.wait(left)
            return list(self._q)

    @property
    def busy(self) -> bool:
        with self._cond:
            return self._running is not None

    # -- validation -----------------------------------------------------------------------
    def validate(self, targets: Sequence[float], speed: float | None = None) -> tuple[list[float],
                                                                                     float]:
        """(targets, speed) checked against count, finiteness and joint limits; MotionError."""
        if len(targets) != len(self.joints):
            raise MotionError(
                f"{self.name}: expected {len(self.joints)} joint value(s) "
                f"({', '.join(self.joints)}), got {len(targets)}")
        out = []
        for i, (joint, value) in enumerate(zip(self.joints, targets, strict=True)):
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise MotionError(f"{self.name}: value {i} ({joint}) = {value!r} is not finite")
            lim = self.limits.get(joint)
            if lim is not None:
                if not lim.lower - self.LIMIT_SLACK <= value <= lim.upper + self.LIMIT_SLACK:
                    raise MotionError(
                        f"{self.name}: {joint} = {value:.4f} outside its limits "
                        f"[{lim.lower:.4f}, {lim.upper:.4f}]")
                value = min(max(value, lim.lower), lim.upper)  # rounding at a limit: clamp
            out.append(float(value))
        v = self.speed if speed is None or speed == 0 else speed
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise MotionError(f"{self.name}: speed {v!r} must be a positive number (rad/s)")
        return out, float(v)

    # -- commands from any thread -----------------------------------------------------------
    def _hold(self) -> str:
        """Have the joints held where they are (caller holds _send_lock); error text or ''.

        Sent as no positions, which the receiver reads as "where they are now": the last fed
        positions may be old (after the process was stopped and resumed, or under a lagging
        feed), and commanding those would drive the joints back to them.
        """
        with self._cond:
            running = self._running
        if running is None:
            return ""
        try:
            self._send(self.joints, [], running[1])
        except JointCommandError as exc:
            return f"{self.name}: could not hold position: {exc}"
        return ""

    def stop(self, reason: str = "stopped by a stop command") -> str:
        """End the running move (it returns not ok) holding where the joints are; error or ''."""
        with self._send_lock:
            with self._cond:
                self._epoch += 1
                self._stop_reason = reason
                self._paused = False
                self._cond.notify_all()
            return self._hold()

    def pause(self) -> str:
        """Hold the running move where it is until :meth:`resume` (bounded); error or ''."""
        with self._send_lock:
            with self._cond:
                self._paused = True
                self._cond.notify_all()
            return self._hold()

    def resume(self) -> str:
        """Continue a paused move toward its targets; error or ''."""
        with self._send_lock:
            with self._cond:
                was_paused, running = self._paused, self._running
                self._paused = False
                self._cond.notify_all()
            if not was_paused or running is None:
                return ""
            try:
                self._send(self.joints, running[0], running[1])
            except JointCommandError as exc:
                with self._cond:
                    self._epoch += 1
                    self._stop_reason = f"resume failed: {exc}"
                    self._cond.notify_all()
                return f"{self.name}: resume failed: {exc}"
        return ""

    # -- running a move ---------------------------------------------------------------------
    def run(self, targets: Sequence[float], speed: float | None = None,
            stall_ok: bool = False) -> Outcome:
        """Move to ``targets`` (blocking). ``stall_ok``: stopping short is success (gripping)."""
        try:
            goal, v = self.validate(targets, speed)
        except MotionError as exc:
            return Outcome(False, str(exc))
        with self._cond:
            if self._running is not None:
                return Outcome(False, f"{self.name}: busy with a joint move; stop it first")
            self._running = (goal, v)
            epoch, seq = self._epoch, self._seq
        try:
            with self._send_lock:
                with self._cond:
                    if self._epoch != epoch:
                        raise _Interrupted(self._stop_reason)
                    paused = self._paused
                if not paused:
                    self._send(self.joints, goal, v)
            return self._loop(goal, stall_ok, epoch, seq)
        except JointCommandError as exc:
            return Outcome(False, f"{self.name}: {exc}")
        except _Interrupted as exc:
            return Outcome(False, f"{self.name}: {exc}")
        finally:
            with self._cond:
                self._running = None
                self._paused = False  # pause applies to the running move only

    def _next(self, seq: int, epoch: int) -> tuple[int, list[float], float, bool]:
        deadline = self._wall() + self.sup.clock_guard
        with self._cond:
            while self._seq == seq and self._epoch == epoch:
                left = deadline - self._wall()
                if left <= 0:
                    raise _Interrupted(
                        f"no joint states for {self.sup.clock_guard:g} s (wall clock): "
                        "is the simulator running?")
                self._cond.wait(left)
            if self._epoch != epoch:
                raise _Interrupted(self._stop_reason)
            return self._seq, self._q, self._t, self._paused

    def _loop(self, goal: list[float], stall_ok: bool, epoch: int, seq: int) -> Outcome:
        sup = self.sup
        best: float | None = None
        since = active = paused_for = 0.0
        cycles = 0  # joint-state samples without progress (see Supervision.stall_cycles)
        last_t: float | None = None
        while True:
            seq, q, t, paused = self._next(seq, epoch)
            dt = 0.0 if last_t is None else max(0.0, t - last_t)
            last_t = t
            errors = [abs(a - b) for a, b in zip(q, goal, strict=True)]
            worst = max(range(len(errors)), key=errors.__getitem__)
            if paused:
                paused_for += dt
                since, cycles = active, 0
                if paused_for > sup.pause_timeout:
                    raise _Interrupted(f"paused for more than {sup.pause_timeout:g} s; cancelled")
                continue
            paused_for = 0.0
            active += dt
            if errors[worst] <= self.tolerance:
                return Outcome(True)
            if active > sup.motion_timeout:
                raise _Interrupted(
                    f"timed out after {sup.motion_timeout:g} s; {self.joints[worst]} at "
                    f"{q[worst]:.4f}, target {goal[worst]:.4f}")
            if best is None or errors[worst] < best - self.STALL_EPS:
                best, since, cycles = errors[worst], active, 0
                continue
            cycles += 1
            if active - since >= sup.stall_time and cycles >= sup.stall_cycles:
                if stall_ok or errors[worst] <= self.settle_tolerance:
                    return Outcome(True)
                raise _Interrupted(
                    f"no progress for {sup.stall_time:g} s (blocked?): {self.joints[worst]} at "
                    f"{q[worst]:.4f}, {errors[worst]:.4f} from target {goal[worst]:.4f}")
