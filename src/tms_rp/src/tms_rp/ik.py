"""Inverse kinematics on a robot's own URDF with PyBullet, in a private DIRECT client (ROS-free).

The robot's base is fixed at the origin of the private world, so targets are given in the
robot's base_link frame. Only the named joints move (SmartPal V: waist + right arm; KXP: the
Katana), always within their URDF limits. PyBullet's own IK gives the first guess; a damped
least-squares refinement on PyBullet's Jacobian over the named joints (clamped to the limits)
and a few seeded restarts make it converge. A target is reachable when the solved hand position
is within ``tolerance`` (2 cm) of it.
"""
from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from tms_rp.grid_map import raises

TOLERANCE = 0.02  # m
LIMIT_MARGIN = 0.03  # rad kept from each joint limit
SEED_WEIGHT = 0.02  # per rad of joint motion from the seed, against orientation error [rad]


class IkError(ValueError):
    """Bad IK setup (URDF, joint or link names) or an unreachable target."""


@dataclass(frozen=True)
class IkSolution:
    """The result of one IK query: joint positions by name and how close the hand got."""

    ok: bool
    joints: dict[str, float]
    error: float  # distance from the solved hand position to the target [m]
    position: tuple[float, float, float]  # solved hand position, base frame
    target: tuple[float, float, float]
    extra: dict = field(default_factory=dict)


class ArmIk:
    """IK for one arm chain of one robot model."""

    @raises(IkError)
    def __init__(self, urdf_path: str, joints: Sequence[str], tip_link: str,
                 tolerance: float = TOLERANCE, seed: int = 0) -> None:
        import pybullet
        from pybullet_utils.bullet_client import BulletClient

        self.urdf_path = str(urdf_path)
        self.tolerance = float(tolerance)
        self._lock = threading.Lock()
        self._rng = np.random.default_rng(seed)
        self._p = BulletClient(connection_mode=pybullet.DIRECT)
        try:
            self._body = self._p.loadURDF(self.urdf_path, useFixedBase=True)
        except Exception as exc:  # pybullet raises a bare error without the reason
            self.close()
            raise IkError(f"cannot load robot model {self.urdf_path}: {exc}") from None
        by_name: dict[str, int] = {}
        links: dict[str, int] = {}
        self._dof: list[int] = []  # joint indices of the movable joints, in PyBullet's DOF order
        self._limits: dict[str, tuple[float, float]] = {}
        for j in range(self._p.getNumJoints(self._body)):
            info = self._p.getJointInfo(self._body, j)
            name, jtype = info[1].decode(), info[2]
            links[info[12].decode()] = j
            by_name[name] = j
            if jtype != pybullet.JOINT_FIXED:
                self._dof.append(j)
                lo, hi = float(info[8]), float(info[9])
                if lo > hi:  # continuous joint
                    lo, hi = -math.pi, math.pi
                self._limits[name] = (lo, hi)
        missing = [n for n in joints if n not in by_name]
        if missing:
            self.close()
            raise IkError(f"robot model {self.urdf_path} has no joint(s) {', '.join(missing)}")
        fixed = [n for n in joints if n not in self._limits]
        if fixed:
            self.close()
            raise IkError(f"robot model {self.urdf_path}: joint(s) {', '.join(fixed)} are fixed")
        if tip_link not in links:
            self.close()
            raise IkError(f"robot model {self.urdf_path} has no link {tip_link!r}")
        self.joints = tuple(joints)
        self.tip_link = tip_link
        self._tip = links[tip_link]
        self._jidx = [by_name[n] for n in self.joints]
        self._col = [self._dof.index(j) for j in self._jidx]  # columns in the Jacobian
        # solutions keep a little off the hard limits: a motor pushing a joint into its stop
        # saturates and drags its neighbours
        m = np.array([min(LIMIT_MARGIN, (self._limits[n][1] - self._limits[n][0]) / 4)
                      for n in self.joints])
        self._lo = np.array([self._limits[n][0] for n in self.joints]) + m
        self._hi = np.array([self._limits[n][1] for n in self.joints]) - m
        self._q = np.clip(np.zeros(len(self.joints)), self._lo, self._hi)
        self._set(self._q)

    @property
    def limits(self) -> dict[str, tuple[float, float]]:
        """(lower, upper) [rad] of each IK joint."""
        return {n: self._limits[n] for n in self.joints}

    def close(self) -> None:
        """Disconnect the private client."""
        try:
            self._p.disconnect()
        except Exception:  # already gone
            pass

    # ----------------------------------------------------------------- kinematics

    def _set(self, q: np.ndarray) -> None:
        for j, v in zip(self._jidx, q, strict=True):
            self._p.resetJointState(self._body, j, float(v))

    def _tip_pos(self) -> np.ndarray:
        state = self._p.getLinkState(self._body, self._tip, computeForwardKinematics=True)
        return np.array(state[4])  # URDF link frame origin (the grasp point), not the COM

    def forward(self, joints: Mapping[str, float]) -> tuple[float, float, float]:
        """Hand position (base frame) for joint positions by name (others as last set)."""
        q = self._vector(joints, self._q)
        with self._lock:
            self._set(q)
            return tuple(float(v) for v in self._tip_pos())  # type: ignore[return-value]

    def _vector(self, joints: Mapping[str, float] | None, default: np.ndarray) -> np.ndarray:
        q = default.copy()
        for name, v in (joints or {}).items():
            if name not in self.joints:
                raise IkError(f"joint {name!r} is not one of the IK joints {self.joints}")
            q[self.joints.index(name)] = float(v)
        return np.clip(q, self._lo, self._hi)

    def _tip_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """Hand position and rotation matrix (columns: the hand's x, y, z axes), base frame."""
        state = self._p.getLinkState(self._body, self._tip, computeForwardKinematics=True)
        rot = np.array(self._p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        return np.array(state[4]), rot

    def _refine(self, q: np.ndarray, target: np.ndarray, approach: np.ndarray | None,
                level: bool | int, iters: int = 150) -> tuple[np.ndarray, float, float]:
        """Damped least squares on the IK joints, clamped to the limits.

        With ``approach`` the hand's x axis is also pulled onto that direction (and, if
        ``level``, the finger axis y kept horizontal: along z x approach for +1, against it for
        -1, either for True) in the null space of the position task. Stops when converged or
        when 15 iterations bring no progress."""
        damping2, w_rot = 0.05 ** 2, 1.0
        eye3 = np.eye(3) * damping2
        eye_n = np.eye(len(self._col))
        zeros = [0.0] * len(self._dof)
        all_q = [self._p.getJointState(self._body, j)[0] for j in self._dof]
        y_des = None
        if approach is not None and level:
            y = _cross((0.0, 0.0, 1.0), approach)
            n = math.sqrt(y[0] ** 2 + y[1] ** 2)
            if n > 1e-6:
                y_des = np.array(y) / n * (1.0 if level is True else float(level))
        tol = self.tolerance * 0.25  # orientation may not cost more than this in position
        best_q, best_e, best_r = q.copy(), math.inf, math.inf
        stall, last_best = 0, (math.inf, math.inf)
        for _ in range(iters):
            self._set(q)
            pos, rot = self._tip_axes()
            err = target - pos
            e = float(np.sqrt(err @ err))
            r_err = None
            r = 0.0
            if approach is not None:
                x_cur, y_cur = rot[:, 0], rot[:, 1]
                r_err = np.array(_cross(x_cur, approach))
                r = float(np.linalg.norm(x_cur - approach))  # chord: 2 when pointing backwards
                if y_des is not None:
                    yd = -y_des if level is True and float(y_cur @ y_des) < 0 else y_des
                    r_err = 0.5 * (r_err + np.array(_cross(y_cur, yd)))
                    r = max(r, float(np.linalg.norm(y_cur - yd)))
            if approach is None:
                better = e < best_e
            else:  # within tolerance the orientation decides, else the position
                better = ((e <= tol and (best_e > tol or r < best_r))
                          or (e > tol and best_e > tol and e < best_e))
            if better:
                best_q, best_e, best_r = q.copy(), e, r
            if e < 1e-4 and r < 1e-3:
                break
            # no progress for a while: a joint limit or an unreachable orientation
            if best_e < last_best[0] - 1e-5 or best_r < last_best[1] - 1e-4:
                stall, last_best = 0, (best_e, best_r)
            else:
                stall += 1
                if stall >= 15:
                    break
            for c, v in zip(self._col, q, strict=True):
                all_q[c] = float(v)
            lin, ang = self._p.calculateJacobian(self._body, self._tip, [0.0, 0.0, 0.0], all_q,
                                                 zeros, zeros)
            jp = np.array(lin)[:, self._col]
            jp_pinv = jp.T @ np.linalg.inv(jp @ jp.T + eye3)
            step = jp_pinv @ err
            if r_err is not None:
                # orientation in the null space of the position task: position has priority
                ja = np.array(ang)[:, self._col]
                jr = ja @ (eye_n - jp_pinv @ jp)
                jr_pinv = jr.T @ np.linalg.inv(jr @ jr.T + eye3)
                step = step + jr_pinv @ (w_rot * r_err - ja @ step)
            norm = float(np.sqrt(step @ step))
            if norm > 0.3:  # keep the linearisation valid
                step *= 0.3 / norm
            q = np.clip(q + step, self._lo, self._hi)
        return best_q, best_e, best_r

    @property
    def last(self) -> dict[str, float]:
        """The joint positions of the last solution (the seed of the next one)."""
        return {n: float(v) for n, v in zip(self.joints, self._q, strict=True)}

    def solve(self, target: Sequence[float], seed: Mapping[str, float] | None = None,
              approach: Sequence[float] | None = None, level: bool | int = False,
              restarts: int = 6, fixed: Mapping[str, float] | None = None) -> IkSolution:
        """Joint positions putting the hand at ``target`` (x, y, z in base_link).

        ``approach`` (a direction, base frame) asks for the hand's x axis along it, ``level``
        for its finger axis horizontal; both are preferences: if they cannot be met together
        with the position, the position wins (``extra["orientation_error"]`` says how far off,
        rad). ``fixed`` holds some IK joints where they are given (within their limits) for this
        query. ``ok`` is False (with the best attempt) when the hand gets no closer than
        ``tolerance``.
        """
        t = np.array([float(v) for v in target], dtype=float)
        if t.shape != (3,) or not np.isfinite(t).all():
            raise IkError(f"IK target {tuple(target)!r} must be 3 finite numbers x, y, z")
        axis = None
        if approach is not None:
            axis = np.array([float(v) for v in approach], dtype=float)
            n = float(np.linalg.norm(axis))
            if axis.shape != (3,) or not np.isfinite(axis).all() or n < 1e-9:
                raise IkError(f"IK approach {tuple(approach)!r} must be a non-zero 3-vector")
            axis /= n
        with self._lock:
            lo_all, hi_all = self._lo, self._hi
            if fixed:
                q_fixed = self._vector(fixed, self._q)
                self._lo, self._hi = self._lo.copy(), self._hi.copy()
                for name in fixed:
                    k = self.joints.index(name)
                    self._lo[k] = self._hi[k] = q_fixed[k]
            try:
                return self._solve_locked(t, seed, axis, level, restarts)
            finally:
                self._lo, self._hi = lo_all, hi_all

    def _solve_locked(self, t: np.ndarray, seed: Mapping[str, float] | None,
                      axis: np.ndarray | None, level: bool | int, restarts: int) -> IkSolution:
        """solve() with the limits as set (the lock held)."""
        q0 = self._vector(seed, self._q)
        starts = [q0]
        # PyBullet's own IK (null space within the limits) as a second guess
        self._set(q0)
        lo = [self._limits_of(j)[0] for j in self._dof]
        hi = [self._limits_of(j)[1] for j in self._dof]
        rest = [self._p.getJointState(self._body, j)[0] for j in self._dof]
        try:
            sol = self._p.calculateInverseKinematics(
                self._body, self._tip, t.tolist(), lowerLimits=lo, upperLimits=hi,
                jointRanges=[h - lw for lw, h in zip(lo, hi, strict=True)], restPoses=rest,
                maxNumIterations=200, residualThreshold=1e-4)
            starts.append(np.clip(np.array([sol[c] for c in self._col]), self._lo, self._hi))
        except Exception:  # pybullet's IK failing is not fatal: refinement still runs
            pass
        if restarts > 0:
            starts.append(np.clip(np.zeros(len(self.joints)), self._lo, self._hi))
        for _ in range(restarts):
            starts.append(self._rng.uniform(self._lo, self._hi))
        best_q, best_e, best_r = q0, math.inf, math.inf

        def key(q: np.ndarray, e: float, r: float) -> tuple[bool, float]:
            # a solution within tolerance beats any other; among those the better
            # orientation, and the one nearer the seed (no needless swing of the arm)
            if e > self.tolerance:
                return (True, e)
            return (False, (r if axis is not None else 0.0) +
                    SEED_WEIGHT * float(np.abs(q - q0).sum()))

        best_key = (True, math.inf)
        for q in starts:
            q, e, _ = self._refine(q, t, None, False)  # position first
            self._set(q)
            r = self._axis_error(axis, level) if axis is not None else 0.0
            if axis is not None and e <= self.tolerance:
                # then turn the hand in the position task's null space
                q2, e2, _ = self._refine(q, t, axis, level)
                self._set(q2)
                r2 = self._axis_error(axis, level)
                if e2 <= max(self.tolerance * 0.25, e) and r2 < r:
                    q, e, r = q2, e2, r2
            k = key(q, e, r)
            if k < best_key:
                best_q, best_e, best_r, best_key = q, e, r, k
            if best_e < self.tolerance * 0.25 and best_r < 0.05:
                break
        self._set(best_q)
        pos = self._tip_pos()
        self._q = best_q
        joints = {n: float(v) for n, v in zip(self.joints, best_q, strict=True)}
        extra = {"orientation_error": best_r} if axis is not None else {}
        return IkSolution(bool(best_e <= self.tolerance), joints, best_e,
                          tuple(float(v) for v in pos), tuple(float(v) for v in t), extra)

    def _axis_error(self, axis: np.ndarray, level: bool | int = False) -> float:
        """Angle-like distance of the hand (as last set) from pointing along ``axis`` (and, with
        ``level``, from holding its finger axis horizontal)."""
        _, rot = self._tip_axes()
        # chord lengths (not cross products: those are 0 for opposite directions too)
        err = float(np.linalg.norm(rot[:, 0] - axis))
        if level:
            y = _cross((0.0, 0.0, 1.0), axis)
            n = math.sqrt(y[0] ** 2 + y[1] ** 2)
            if n > 1e-6:
                y_des = np.array(y) / n
                if level is not True:
                    y_des *= float(level)
                elif float(rot[:, 1] @ y_des) < 0:
                    y_des = -y_des
                err = max(err, float(np.linalg.norm(rot[:, 1] - y_des)))
        return err

    def _limits_of(self, j: int) -> tuple[float, float]:
        name = self._p.getJointInfo(self._body, j)[1].decode()
        return self._limits[name]


def _cross(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    """a x b for 3-vectors (numpy's cross is slow on tiny arrays)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@raises(IkError)
def to_base(robot: Sequence[float], point: Sequence[float]) -> tuple[float, float, float]:
    """A world point in the frame of a base at (x, y, yaw) on the floor."""
    x, y, yaw = robot[0], robot[1], robot[2]
    dx, dy = point[0] - x, point[1] - y
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * dx + s * dy, -s * dx + c * dy, float(point[2]))


@raises(IkError)
def to_world(robot: Sequence[float], point: Sequence[float]) -> tuple[float, float, float]:
    """A base-frame point in the world."""
    x, y, yaw = robot[0], robot[1], robot[2]
    c, s = math.cos(yaw), math.sin(yaw)
    return (x + c * point[0] - s * point[1], y + s * point[0] + c * point[1], float(point[2]))
