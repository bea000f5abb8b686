"""Tiny kinematic robot models for controller tests (no physics, no ROS).

``KinematicBase`` integrates a base_link twist into a world pose (holonomic or differential) and
refuses steps into blocked space; ``Joints`` moves joints toward targets at a velocity limit and
lets a joint be stopped by an "obstacle" value (a gripper closing on an object, a blocked arm).
``Stepper`` runs models in a background thread at a fixed sim step, faster than real time, and
calls the given callbacks with the new state and sim time after each step.
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable


class KinematicBase:
    """A base moved by the last commanded twist (vx, vy, wz in base_link)."""

    def __init__(self, x: float = 0.0, y: float = 0.0, th: float = 0.0, holonomic: bool = True,
                 blocked: Callable[[float, float], bool] | None = None) -> None:
        self.x, self.y, self.th = x, y, th
        self.holonomic = holonomic
        self.blocked = blocked or (lambda x, y: False)
        self.cmd = (0.0, 0.0, 0.0)
        self.blocked_steps = 0
        self.lock = threading.Lock()

    def set_cmd(self, vx: float, vy: float, wz: float) -> None:
        with self.lock:
            self.cmd = (vx, 0.0 if not self.holonomic else vy, wz)

    def step(self, dt: float) -> tuple[float, float, float]:
        with self.lock:
            vx, vy, wz = self.cmd
            mid = self.th + 0.5 * wz * dt
            c, s = math.cos(mid), math.sin(mid)
            nx = self.x + (c * vx - s * vy) * dt
            ny = self.y + (s * vx + c * vy) * dt
            if self.blocked(nx, ny):
                self.blocked_steps += 1
            else:
                self.x, self.y = nx, ny
                self.th = math.atan2(math.sin(self.th + wz * dt), math.cos(self.th + wz * dt))
            return self.x, self.y, self.th


class Joints:
    """Position-controlled joints with a velocity limit; ``reach[j] = (lo, hi)`` confines joint j
    (a gripper closing on an object cannot go below lo; a blocked arm cannot pass hi)."""

    def __init__(self, positions: dict[str, float], default_velocity: float = 1.0) -> None:
        self.q = dict(positions)
        self.target = dict(positions)
        self.vel = dict.fromkeys(positions, default_velocity)
        self.reach: dict[str, tuple[float, float]] = {}
        self.commands: list[tuple[list[str], list[float], float]] = []
        self.lock = threading.Lock()

    def set_targets(self, names: list[str], positions: list[float], max_velocity: float) -> str:
        """'' if accepted, else why not (unknown joint, non-finite). No positions: hold the
        joints where they are (recorded in ``commands`` as those positions)."""
        with self.lock:
            if not positions and all(n in self.q for n in names):
                positions = [self.q[n] for n in names]
            if len(names) != len(positions):
                return f"{len(names)} names but {len(positions)} positions"
            for n, p in zip(names, positions, strict=True):
                if n not in self.q:
                    return f"unknown joint {n}"
                if not math.isfinite(p):
                    return f"{n}: target {p!r} is not finite"
            self.commands.append((list(names), list(positions), max_velocity))
            for n, p in zip(names, positions, strict=True):
                self.target[n] = p
                if max_velocity > 0:
                    self.vel[n] = max_velocity
            return ""

    def step(self, dt: float) -> dict[str, float]:
        with self.lock:
            for n, q in self.q.items():
                err = self.target[n] - q
                new = q + max(-self.vel[n] * dt, min(self.vel[n] * dt, err))
                lo, hi = self.reach.get(n, (-math.inf, math.inf))
                self.q[n] = max(lo, min(hi, new))
            return dict(self.q)


class Stepper:
    """Steps ``models`` every ``dt`` sim seconds in a thread, ``wall_dt`` wall seconds apart."""

    def __init__(self, dt: float = 0.02, wall_dt: float = 0.0005) -> None:
        self.dt = dt
        self.wall_dt = wall_dt
        self.t = 0.0
        self.hooks: list[Callable[[float], None]] = []
        self.frozen = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> Stepper:
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self.frozen.is_set():
                self.t += self.dt
                for hook in self.hooks:
                    hook(self.t)
            time.sleep(self.wall_dt)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
