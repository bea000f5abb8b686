"""Closed-loop base motion on odometry (ROS-free).

The motions (:class:`GoTo`, :class:`GoRelative`, :class:`Turn`, :class:`Drive`) turn the latest
odometry pose into a desired twist in base_link; :class:`BaseController` runs one of them at a
time on the poses it is fed, limits speed and acceleration, and supervises it: completion within
tolerance, no progress (blocked), motion timeout (sim time), missing odometry (wall time, so a
frozen simulator gives an error instead of a hang), and stop/pause/resume from other threads.

Units m, rad, s. Poses are (x, y, th) in the robot's odom frame; twists (vx, vy, wz) in base_link.
"""
from __future__ import annotations

import functools
import math
import sys
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, replace

__all__ = [
    "BaseController", "BaseLimits", "Drive", "GoRelative", "GoTo", "Motion", "MotionError",
    "Outcome", "Pose2D", "ProgressMonitor", "Supervision", "Turn", "Twist2D", "ZERO",
    "compose", "limit_accel", "speed_profile", "wrap_angle",
]


class MotionError(ValueError):
    """A motion request that cannot be carried out as given (bad number, bad state)."""


@dataclass(frozen=True)
class Pose2D:
    x: float
    y: float
    th: float


@dataclass(frozen=True)
class Twist2D:
    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0


ZERO = Twist2D()


@dataclass(frozen=True)
class Outcome:
    """How a motion ended: ok, or not with a message saying why."""

    ok: bool
    message: str = ""


@dataclass(frozen=True)
class BaseLimits:
    """Speed/acceleration limits, gains and tolerances of base motions."""

    max_lin: float = 0.3  # m/s
    max_ang: float = 0.5  # rad/s
    acc_lin: float = 0.5  # m/s^2 (braking may use twice this)
    acc_ang: float = 1.0  # rad/s^2
    min_lin: float = 0.01  # m/s: creep speed near the goal, so the approach does not stall
    min_ang: float = 0.02  # rad/s
    kp_lin: float = 1.5  # 1/s
    kp_ang: float = 2.0  # 1/s
    pos_tol: float = 0.01  # m
    ang_tol: float = math.radians(1.0)  # rad

    def check(self) -> BaseLimits:
        """Self, or MotionError naming the first field that is not a positive finite number."""
        for name in self.__dataclass_fields__:
            check_positive(f"base limit {name}", getattr(self, name))
        return self


def check_positive(what: str, value: object) -> None:
    """MotionError naming ``what`` unless ``value`` is a positive finite number (not a bool)."""
    # a comparison, not math.isfinite (OverflowError for an int beyond float64)
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not 0 < value <= sys.float_info.max:
        raise MotionError(f"{what} = {value!r:.40}: must be a positive number")


@dataclass(frozen=True)
class Supervision:
    """Bounds on one motion. Times in sim seconds except ``clock_guard`` (wall seconds)."""

    motion_timeout: float = 60.0  # active (not paused) time of one motion
    pause_timeout: float = 60.0  # one pause longer than this cancels the motion
    stall_time: float = 2.0  # no progress for this long -> blocked
    # ... and over at least this many control cycles: a controller starved of CPU while the
    # simulator runs flat out sees sim time fly by between its commands; that is not a blockage
    stall_cycles: int = 50
    stall_lin: float = 0.002  # m: less improvement than this is no progress
    stall_ang: float = 0.005  # rad
    clock_guard: float = 5.0  # wall s without a new measurement -> the simulator is not running
    min_period: float = 0.018  # s sim: at most one command per period (odometry may be faster)


def _in_float_range(fn):
    """``fn`` raising MotionError, not OverflowError, for an int beyond float64 (a fuzzed
    pose, goal or limit), or limits that divide by zero."""
    @functools.wraps(fn)
    def checked(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (OverflowError, ZeroDivisionError) as exc:
            raise MotionError(f"{fn.__name__}: a number beyond float64's range, or a limit "
                              f"of 0 ({type(exc).__name__})") from exc
    return checked


@_in_float_range
def wrap_angle(a: float) -> float:
    """``a`` wrapped into [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@_in_float_range
def compose(p: Pose2D, dx: float, dy: float, dth: float) -> Pose2D:
    """The pose reached from ``p`` by moving (dx, dy) in p's frame and turning dth."""
    c, s = math.cos(p.th), math.sin(p.th)
    return Pose2D(p.x + c * dx - s * dy, p.y + s * dx + c * dy, wrap_angle(p.th + dth))


@_in_float_range
def speed_profile(err: float, vmax: float, acc: float, kp: float, vmin: float) -> float:
    """Speed magnitude for a remaining distance ``err`` >= 0: capped, braking in time, creeping."""
    if err <= 0.0:
        return 0.0
    v = min(vmax, kp * err, math.sqrt(2.0 * acc * err))
    return max(v, min(vmin, vmax))


@_in_float_range
def limit_accel(prev: Twist2D, want: Twist2D, dt: float, lim: BaseLimits) -> Twist2D:
    """``want`` with its change from ``prev`` bounded by the accelerations over ``dt``."""
    if dt <= 0.0:
        return prev
    dvx, dvy = want.vx - prev.vx, want.vy - prev.vy
    braking = math.hypot(want.vx, want.vy) < math.hypot(prev.vx, prev.vy)
    max_dv = lim.acc_lin * dt * (2.0 if braking else 1.0)
    norm = math.hypot(dvx, dvy)
    if norm > max_dv:
        dvx, dvy = dvx * max_dv / norm, dvy * max_dv / norm
    dw = want.wz - prev.wz
    max_dw = lim.acc_ang * dt * (2.0 if abs(want.wz) < abs(prev.wz) else 1.0)
    dw = max(-max_dw, min(max_dw, dw))
    return Twist2D(prev.vx + dvx, prev.vy + dvy, prev.wz + dw)


def _finite(name: str, *values: float) -> None:
    for v in values:
        # a comparison, not math.isfinite: that raises OverflowError for an int beyond float64
        if not (isinstance(v, int | float) and abs(v) <= sys.float_info.max):
            raise MotionError(f"{name}: {v!r} is not a finite number")


class _Settle:
    """Hysteresis on one error: settled below half the tolerance, unsettled above it."""

    def __init__(self, tol: float) -> None:
        self.tol = tol
        self.settled = False

    def update(self, err: float) -> bool:
        if err <= 0.5 * self.tol:
            self.settled = True
        elif err > self.tol:
            self.settled = False
        return self.settled


class Motion(ABC):
    """One base motion: desired twists from poses until it has arrived."""

    holonomic_only = False

    def begin(self, pose: Pose2D, lim: BaseLimits) -> None:
        """Called with the first pose of the motion (relative motions fix their goal here)."""
        self._lin = _Settle(lim.pos_tol)
        self._ang = _Settle(lim.ang_tol)

    def _begun(self) -> None:
        if not hasattr(self, "_lin"):
            raise MotionError(f"{self.describe()}: velocity() before begin()")

    @abstractmethod
    def velocity(self, pose: Pose2D, lim: BaseLimits) -> Twist2D | None:
        """Desired twist in base_link (before acceleration limits), None once arrived."""

    @abstractmethod
    def remaining(self, pose: Pose2D) -> tuple[float, float]:
        """(distance m, angle rad) still to go, both >= 0: the no-progress measure."""

    @abstractmethod
    def describe(self) -> str:
        """Short text for messages."""


class GoTo(Motion):
    """Holonomic move to an absolute odom pose: vx, vy and wz together (SmartPal V)."""

    holonomic_only = True

    def __init__(self, x: float, y: float, th: float) -> None:
        _finite("goal", x, y, th)
        self.goal = Pose2D(float(x), float(y), wrap_angle(float(th)))

    @_in_float_range
    def remaining(self, pose: Pose2D) -> tuple[float, float]:
        return (math.hypot(self.goal.x - pose.x, self.goal.y - pose.y),
                abs(wrap_angle(self.goal.th - pose.th)))

    @_in_float_range
    def velocity(self, pose: Pose2D, lim: BaseLimits) -> Twist2D | None:
        self._begun()
        ex, ey = self.goal.x - pose.x, self.goal.y - pose.y
        dist = math.hypot(ex, ey)
        eth = wrap_angle(self.goal.th - pose.th)
        lin_done = self._lin.update(dist)
        ang_done = self._ang.update(abs(eth))
        if lin_done and ang_done:
            return None
        vx = vy = wz = 0.0
        if not lin_done:
            v = speed_profile(dist, lim.max_lin, lim.acc_lin, lim.kp_lin, lim.min_lin)
            ox, oy = v * ex / dist, v * ey / dist  # odom frame
            c, s = math.cos(pose.th), math.sin(pose.th)
            vx, vy = c * ox + s * oy, -s * ox + c * oy
        if not ang_done:
            wz = math.copysign(
                speed_profile(abs(eth), lim.max_ang, lim.acc_ang, lim.kp_ang, lim.min_ang), eth)
        return Twist2D(vx, vy, wz)

    def describe(self) -> str:
        g = self.goal
        return f"move to ({g.x:.3f}, {g.y:.3f}, {g.th:.3f})"


class GoRelative(GoTo):
    """Holonomic move by (dx, dy, dth) in base_link at the start of the motion."""

    def __init__(self, dx: float, dy: float, dth: float) -> None:
        _finite("relative move", dx, dy, dth)
        self.delta = (float(dx), float(dy), float(dth))
        self.goal = Pose2D(0.0, 0.0, 0.0)

    def begin(self, pose: Pose2D, lim: BaseLimits) -> None:
        super().begin(pose, lim)
        self.goal = compose(pose, *self.delta)

    def describe(self) -> str:
        return "relative move ({:.3f}, {:.3f}, {:.3f})".format(*self.delta)


class Turn(Motion):
    """Turn in place by ``angle`` rad (positive = left); more than half a turn is allowed."""

    def __init__(self, angle: float) -> None:
        _finite("turn angle", angle)
        self.angle = float(angle)
        self._turned = 0.0
        self._last_th: float | None = None

    def begin(self, pose: Pose2D, lim: BaseLimits) -> None:
        super().begin(pose, lim)
        self._turned, self._last_th = 0.0, pose.th

    def _track(self, pose: Pose2D) -> float:
        if self._last_th is not None:
            self._turned += wrap_angle(pose.th - self._last_th)  # unwrapped: counts full turns
        self._last_th = pose.th
        return self.angle - self._turned

    def remaining(self, pose: Pose2D) -> tuple[float, float]:
        return 0.0, abs(self.angle - self._turned)

    @_in_float_range
    def velocity(self, pose: Pose2D, lim: BaseLimits) -> Twist2D | None:
        self._begun()
        rest = self._track(pose)
        if self._ang.update(abs(rest)):
            return None
        w = speed_profile(abs(rest), lim.max_ang, lim.acc_ang, lim.kp_ang, lim.min_ang)
        return Twist2D(0.0, 0.0, math.copysign(w, rest))

    def describe(self) -> str:
        return f"turn {self.angle:.3f} rad"


class Drive(Motion):
    """Drive ``distance`` m straight along the start heading (negative = backwards)."""

    K_HEADING = 2.0  # 1/s
    K_LATERAL = 4.0  # rad/s per m: steer back onto the line
    MAX_CORRECTION = 0.3  # rad/s

    def __init__(self, distance: float) -> None:
        _finite("drive distance", distance)
        self.distance = float(distance)
        self._start = Pose2D(0.0, 0.0, 0.0)

    def begin(self, pose: Pose2D, lim: BaseLimits) -> None:
        super().begin(pose, lim)
        self._start = pose

    def _errors(self, pose: Pose2D) -> tuple[float, float, float]:
        c, s = math.cos(self._start.th), math.sin(self._start.th)
        dx, dy = pose.x - self._start.x, pose.y - self._start.y
        along, lateral = c * dx + s * dy, -s * dx + c * dy
        return self.distance - along, lateral, wrap_angle(self._start.th - pose.th)

    @_in_float_range
    def remaining(self, pose: Pose2D) -> tuple[float, float]:
        rest, _, _ = self._errors(pose)
        return abs(rest), 0.0

    @_in_float_range
    def velocity(self, pose: Pose2D, lim: BaseLimits) -> Twist2D | None:
        self._begun()
        rest, lateral, eth = self._errors(pose)
        if self._lin.update(abs(rest)):
            return None
        v = math.copysign(
            speed_profile(abs(rest), lim.max_lin, lim.acc_lin, lim.kp_lin, lim.min_lin), rest)
        # heading hold plus a pull back onto the line; driving backwards the lateral pull flips
        w = self.K_HEADING * eth - self.K_LATERAL * lateral * math.copysign(1.0, v)
        w = max(-self.MAX_CORRECTION, min(self.MAX_CORRECTION, w))
        return Twist2D(v, 0.0, w)

    def describe(self) -> str:
        return f"drive {self.distance:.3f} m"


class ProgressMonitor:
    """Flags a motion whose remaining error has not improved for ``stall_time`` active seconds
    and ``stall_cycles`` control cycles (one call of :meth:`stalled` per cycle)."""

    def __init__(self, sup: Supervision) -> None:
        self.sup = sup
        self.best: tuple[float, float] | None = None
        self.since = 0.0
        self.cycles = 0

    def reset(self, now: float) -> None:
        """Restart the window (after a pause: standing still then is not a stall)."""
        self.since, self.cycles = now, 0

    def stalled(self, remaining: tuple[float, float], now: float) -> bool:
        """Feed the remaining (lin, ang) at active time ``now``; True when blocked."""
        lin, ang = remaining
        if self.best is None:
            self.best, self.since, self.cycles = (lin, ang), now, 0
            return False
        blin, bang = self.best
        if lin < blin - self.sup.stall_lin or ang < bang - self.sup.stall_ang:
            self.best, self.since, self.cycles = (min(lin, blin), min(ang, bang)), now, 0
            return False
        self.cycles += 1
        return now - self.since >= self.sup.stall_time and self.cycles >= self.sup.stall_cycles


class _Interrupted(Exception):
    pass


class BaseController:
    """Runs base motions of one robot on fed odometry; thread-safe.

    ``send(twist)`` publishes a velocity command (the simulator's cmd_vel). :meth:`feed` is called
    with each odometry pose and its (sim) time stamp; :meth:`run` blocks the calling thread until
    the motion ends. :meth:`stop`, :meth:`pause`, :meth:`resume` may be called from any thread
    at any time; after :meth:`stop` or :meth:`pause` return, no non-zero command is sent until a
    new motion or a resume.
    """

    def __init__(self, name: str, send: Callable[[Twist2D], None], holonomic: bool,
                 limits: BaseLimits | None = None, supervision: Supervision | None = None,
                 wall: Callable[[], float] = time.monotonic) -> None:
        self.name = name
        self.holonomic = holonomic
        self.limits = (limits or BaseLimits()).check()
        self.sup = supervision or Supervision()
        self._send = send
        self._wall = wall
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()  # taken before _cond when both are needed
        self._pose: Pose2D | None = None
        self._t = 0.0
        self._seq = 0
        self._epoch = 0
        self._stop_reason = ""
        self._paused = False
        self._running: str | None = None

    # -- inputs ---------------------------------------------------------------------------
    def feed(self, pose: Pose2D, t: float) -> None:
        """A new odometry pose at (sim) time ``t``."""
        with self._cond:
            self._pose, self._t = pose, float(t)
            self._seq += 1
            self._cond.notify_all()

    def latest(self) -> tuple[Pose2D, float] | None:
        """The last pose fed and its time, or None."""
        with self._cond:
            return None if self._pose is None else (self._pose, self._t)

    def wait_pose(self, timeout: float | None = None) -> Pose2D:
        """The latest pose, waiting (wall-bounded) for the first one; MotionError if none."""
        bound = self.sup.clock_guard if timeout is None else timeout
        deadline = self._wall() + bound
        with self._cond:
            while self._pose is None:
                left = deadline - self._wall()
                if left <= 0:
                    raise MotionError(f"{self.name}: no odometry received within {bound:g} s")
                self._cond.wait(left)
            return self._pose

    @property
    def busy(self) -> bool:
        with self._cond:
            return self._running is not None

    @property
    def paused(self) -> bool:
        with self._cond:
            return self._paused

    # -- commands from any thread -----------------------------------------------------------
    def stop(self, reason: str = "stopped by a stop command") -> None:
        """End the running motion (it returns not ok with ``reason``) and command zero velocity."""
        with self._send_lock:
            with self._cond:
                self._epoch += 1
                self._stop_reason = reason
                self._paused = False
                self._cond.notify_all()
            self._send(ZERO)

    def pause(self) -> None:
        """Hold the running motion at zero velocity until :meth:`resume` (bounded)."""
        with self._send_lock:
            with self._cond:
                self._paused = True
                self._cond.notify_all()
            self._send(ZERO)

    def resume(self) -> None:
        """Continue a paused motion from where the robot is."""
        with self._cond:
            self._paused = False
            self._cond.notify_all()

    # -- running a motion -------------------------------------------------------------------
    def run(self, motion: Motion, limits: BaseLimits | None = None) -> Outcome:
        """Carry out ``motion`` (blocking); the robot is commanded to stop when it ends."""
        if motion.holonomic_only and not self.holonomic:
            return Outcome(False, f"{self.name}: {motion.describe()} needs a holonomic base")
        try:
            lim = (limits or self.limits).check()
        except MotionError as exc:
            return Outcome(False, f"{self.name}: {exc}")
        with self._cond:
            if self._running is not None:
                return Outcome(False, f"{self.name}: busy with {self._running}; stop it first")
            self._running = motion.describe()
            epoch, seq = self._epoch, self._seq
        try:
            return self._loop(motion, lim, epoch, seq)
        except _Interrupted as exc:
            return Outcome(False, f"{self.name}: {motion.describe()}: {exc}")
        finally:
            with self._send_lock:
                self._send(ZERO)
            with self._cond:
                self._running = None
                self._paused = False  # pause applies to the running motion only

    def _next(self, seq: int, epoch: int) -> tuple[int, Pose2D, float, bool]:
        """Wait for a pose newer than ``seq``; raise _Interrupted on stop or no odometry."""
        deadline = self._wall() + self.sup.clock_guard
        with self._cond:
            while self._seq == seq and self._epoch == epoch:
                left = deadline - self._wall()
                if left <= 0:
                    raise _Interrupted(
                        f"no odometry for {self.sup.clock_guard:g} s (wall clock): "
                        "is the simulator running?")
                self._cond.wait(left)
            if self._epoch != epoch:
                raise _Interrupted(self._stop_reason)
            return self._seq, self._pose, self._t, self._paused

    def _loop(self, motion: Motion, lim: BaseLimits, epoch: int, seq: int) -> Outcome:
        sup = self.sup
        seq, pose, t, paused = self._next(seq, epoch)
        motion.begin(pose, lim)
        monitor = ProgressMonitor(sup)
        last_t = t_cmd = t
        active = paused_for = 0.0
        cmd = ZERO
        first = True
        while True:
            if not first:
                seq, pose, t, paused = self._next(seq, epoch)
            first = False
            dt = t - last_t
            if dt < 0.0:  # the clock went back (simulator restarted): start timing afresh
                dt = 0.0
            last_t = t
            if paused:
                paused_for += dt
                cmd = ZERO
                monitor.reset(active)
                if paused_for > sup.pause_timeout:
                    raise _Interrupted(f"paused for more than {sup.pause_timeout:g} s; cancelled")
                continue
            paused_for = 0.0
            active += dt
            if active > sup.motion_timeout:
                raise _Interrupted(
                    f"timed out after {sup.motion_timeout:g} s; remaining "
                    "{:.3f} m, {:.3f} rad".format(*motion.remaining(pose)))
            want = motion.velocity(pose, lim)
            if want is None:
                return Outcome(True)
            if not self.holonomic:
                want = replace(want, vy=0.0)
            if t - t_cmd < sup.min_period and cmd != ZERO:
                continue  # odometry faster than the control period: keep the last command
            if monitor.stalled(motion.remaining(pose), active):
                raise _Interrupted(
                    f"no progress for {sup.stall_time:g} s (blocked?) at "
                    f"({pose.x:.3f}, {pose.y:.3f}, {pose.th:.3f}); remaining "
                    "{:.3f} m, {:.3f} rad".format(*motion.remaining(pose)))
            # from standstill (start, after a pause) ramp as if one period had passed; a gap in
            # odometry must not allow a jump either
            dt_cmd = min(t - t_cmd, 3.0 * sup.min_period) if cmd != ZERO else sup.min_period
            cmd = limit_accel(cmd, want, dt_cmd, lim)
            t_cmd = t
            with self._send_lock:
                with self._cond:
                    if self._epoch != epoch:
                        raise _Interrupted(self._stop_reason)
                    if self._paused:
                        cmd = ZERO
                        continue
                self._send(cmd)
