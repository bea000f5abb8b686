"""Sensor error models of the simulator: wheel odometry drift, VICON noise and dropout (no ROS)."""
from __future__ import annotations

import math
import reprlib

import numpy as np

from tms_sim.spec import finite_float


def _finite(where: str, value: object) -> float:
    """``value`` as a float; ValueError naming ``where`` if it is no finite number."""
    out = finite_float(value)
    if out is None:
        raise ValueError(f"{where} must be a finite number, got {reprlib.repr(value)}")
    return out


def wrap(angle: float) -> float:
    """An angle in (-pi, pi]; ValueError for one that is no finite number."""
    a = math.fmod(_finite("wrap: angle", angle) + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


class OdometryModel:
    """Dead reckoning from the base's true per-step displacements, with systematic drift.

    A real wheel odometry mis-estimates distance and rotation by a few percent and its heading
    creeps while driving. Here, with ``drift_per_m`` = d and ``drift_per_rad`` = r (fractions):
    distances come out scaled by (1 +- d), rotations by (1 +- r), and the heading drifts by +-d rad
    per metre driven; the signs are drawn once from ``rng``, so a seed gives a repeatable run.
    With both 0 the odometry equals the true motion since the start pose.
    """

    def __init__(self, drift_per_m: float = 0.0, drift_per_rad: float = 0.0,
                 rng: np.random.Generator | None = None) -> None:
        d, r = finite_float(drift_per_m), finite_float(drift_per_rad)
        if d is None or r is None or d < 0 or r < 0:
            raise ValueError(f"odometry drift must be finite and >= 0, got "
                             f"{reprlib.repr(drift_per_m)}, {reprlib.repr(drift_per_rad)}")
        rng = rng if rng is not None else np.random.default_rng(0)
        signs = rng.choice((-1.0, 1.0), size=3)
        self.k_trans = d * float(signs[0])
        self.k_rot = r * float(signs[1])
        self.k_heading = d * float(signs[2])  # rad per metre
        self.x = self.y = self.yaw = 0.0
        self.distance = 0.0  # true distance driven [m]

    def update(self, dx: float, dy: float, dyaw: float) -> None:
        """Integrate one true displacement given in the base frame at the start of the step.
        ValueError (and no change) for a displacement that is no finite number or would make
        the pose one."""
        dx, dy = _finite("odometry dx", dx), _finite("odometry dy", dy)
        dyaw = _finite("odometry dyaw", dyaw)
        ds = math.hypot(dx, dy)
        sx, sy = dx * (1.0 + self.k_trans), dy * (1.0 + self.k_trans)
        dth = dyaw * (1.0 + self.k_rot) + self.k_heading * ds
        mid = self.yaw + 0.5 * dth
        c, s = math.cos(mid), math.sin(mid)
        x, y = self.x + (c * sx - s * sy), self.y + (s * sx + c * sy)  # as +=
        if not math.isfinite(x + y + dth + ds):  # 1e308 m in: overflowed on the way
            raise ValueError(f"odometry displacement ({dx}, {dy}, {dyaw}) is out of range")
        self.x, self.y, self.yaw = x, y, wrap(self.yaw + dth)
        self.distance += ds


class ViconModel:
    """Position (and optional yaw) noise and message dropout of a motion-capture system."""

    def __init__(self, noise: float = 0.0, dropout: float = 0.0, rot_noise: float = 0.0,
                 rng: np.random.Generator | None = None) -> None:
        for name, v in (("noise", noise), ("rot_noise", rot_noise)):
            if _finite(f"vicon {name}", v) < 0:
                raise ValueError(f"vicon {name} must be finite and >= 0, got {v}")
        if not 0.0 <= _finite("vicon dropout", dropout) <= 1.0:
            raise ValueError(f"vicon dropout must be a probability in [0, 1], got {dropout}")
        self.noise, self.dropout, self.rot_noise = noise, dropout, rot_noise
        self.rng = rng if rng is not None else np.random.default_rng(0)

    def measure(self, position: tuple[float, float, float], yaw_quat: tuple[float, ...]
                ) -> tuple[tuple[float, float, float], tuple[float, ...]] | None:
        """The measured pose, or None when this frame is dropped."""
        if self.dropout > 0.0 and self.rng.random() < self.dropout:
            return None
        if self.noise > 0.0:
            n = self.rng.normal(0.0, self.noise, 3)
            position = (position[0] + n[0], position[1] + n[1], position[2] + n[2])
        if self.rot_noise > 0.0:
            a = 0.5 * float(self.rng.normal(0.0, self.rot_noise))
            qx, qy, qz, qw = yaw_quat
            c, s = math.cos(a), math.sin(a)  # rotate about world z: (0, 0, s, c) * q
            yaw_quat = (c * qx - s * qy, c * qy + s * qx, c * qz + s * qw, c * qw - s * qz)
        return position, yaw_quat
