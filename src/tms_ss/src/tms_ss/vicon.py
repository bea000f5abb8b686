"""VICON/odometry poses to database records, and the batching policy (ROS-free).

A record is a dict of Tmsdb field names, as written on ``tms_db_data``. ``type`` and ``name`` are
left empty: the database fills them from its ID table.
"""
from __future__ import annotations

import math
import re
import reprlib
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Any

__all__ = [
    "Batcher", "ConfigError", "DEFAULT_ODOM_SUBJECTS", "DEFAULT_SUBJECTS", "PLACE_ROOM",
    "SENSOR_IC", "SENSOR_ODOM", "SENSOR_VICON", "compose_planar", "parse_subjects",
    "pose_record", "quaternion_to_rpy", "yaw_of",
]

SENSOR_VICON, SENSOR_IC, SENSOR_ODOM = 3001, 3002, 3003
PLACE_ROOM = 5001
DEFAULT_SUBJECTS = {"smartpal5_1": 2002, "kxp": 2006, "wagon": 6019, "person_1": 1001}
DEFAULT_ODOM_SUBJECTS = {"smartpal5_1": 2002, "kxp": 2006}
# entities a motion-capture marker can sit on: persons, robots, furniture, objects
TRACKABLE = {1: "person", 2: "robot", 6: "furniture", 7: "object"}
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
POSE_FIELDS = ("x", "y", "z", "rr", "rp", "ry")


class ConfigError(ValueError):
    """A parameter value the node cannot use (names the parameter and the entry)."""


def _real(name: str, value: object) -> float:
    """``value`` as a float: TypeError unless a real number (not a bool), ValueError for an int
    beyond float64's range (float() of it would raise OverflowError). NaN and inf pass."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise TypeError(f"{name} must be a number, got {reprlib.repr(value)}")
    try:
        return float(value)
    except OverflowError:
        raise ValueError(f"{name} {reprlib.repr(value)} is beyond float64's range") from None


def _integer(name: str, value: object) -> int:
    """``value`` as an int: TypeError unless an integer (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise TypeError(f"{name} must be an integer, got {reprlib.repr(value)}")
    return int(value)


def parse_subjects(value: Any, param: str = "~subjects") -> dict[str, int]:
    """A subject -> DB id map, checked: ROS names; ids of persons, robots, furniture, objects."""
    if not isinstance(value, Mapping) or not value:
        raise ConfigError(f"{param} must be a non-empty map subject: id, got "
                          f"{reprlib.repr(value)}")
    out: dict[str, int] = {}
    seen: dict[int, str] = {}
    for subject, ident in value.items():
        if not isinstance(subject, str) or not _NAME.match(subject):
            raise ConfigError(f"{param}: subject {reprlib.repr(subject)} is not a valid ROS "
                              "name")
        if isinstance(ident, bool) or not isinstance(ident, int):
            raise ConfigError(f"{param}: {subject}: id {reprlib.repr(ident)} is not an "
                              "integer")
        if not 1000 <= ident <= 9999 or ident // 1000 not in TRACKABLE:
            raise ConfigError(
                f"{param}: {subject}: id {ident} is not a person (1xxx), robot (2xxx), "
                "furniture (6xxx) or object (7xxx) id")
        if ident in seen:
            raise ConfigError(f"{param}: {subject}: id {ident} already used by {seen[ident]}")
        seen[ident] = subject
        out[subject] = ident
    return out


def quaternion_to_rpy(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """Roll, pitch, yaw (fixed axes x, y, z; REP 103) of a quaternion (need not be unit).
    TypeError for a component that is no number, ValueError for one without an orientation."""
    given = (x, y, z, w)  # as given, for the message
    x, y, z, w = (_real(f"quaternion {k}", v) for k, v in zip("xyzw", given, strict=True))
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"quaternion ({', '.join(map(str, given))}) has no orientation")
    x, y, z, w = x / n, y / n, z / n, w / n
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def yaw_of(x: float, y: float, z: float, w: float) -> float:
    """Yaw of a quaternion."""
    return quaternion_to_rpy(x, y, z, w)[2]


def compose_planar(base: tuple[float, float, float], pose: tuple[float, float, float]
                   ) -> tuple[float, float, float]:
    """(x, y, yaw) of ``pose`` given in a frame whose planar pose is ``base``."""
    try:
        (bx, by, bth), (x, y, th) = base, pose
    except (TypeError, ValueError):
        raise TypeError("compose_planar: base and pose must each be (x, y, yaw)") from None
    bx, by, bth, x, y, th = (_real(f"compose_planar {k}", v) for k, v in
                             zip(("base x", "base y", "base yaw", "x", "y", "yaw"),
                                 (bx, by, bth, x, y, th), strict=True))
    c, s = math.cos(bth), math.sin(bth)
    yaw = math.atan2(math.sin(bth + th), math.cos(bth + th))
    return bx + c * x - s * y, by + s * x + c * y, yaw


def pose_record(entity_id: int, sensor: int, x: float, y: float, z: float, rr: float,
                rp: float, ry: float, place: int = PLACE_ROOM, state: int = 1) -> dict[str, Any]:
    """A current-data record of a pose in the room (type/name left to the database). Ids are
    integers, pose values numbers (a non-finite one is kept: :meth:`Batcher.offer` drops it)."""
    rec: dict[str, Any] = {k: _integer(k, v) for k, v in
                           (("id", entity_id), ("sensor", sensor))}
    rec.update((k, _real(k, v)) for k, v in zip(POSE_FIELDS, (x, y, z, rr, rp, ry), strict=True))
    rec.update(place=_integer("place", place), state=_integer("state", state))
    return rec


@dataclass
class _Entry:
    pending: dict[str, Any] | None = None  # newest record not written yet
    written: dict[str, Any] | None = None
    written_at: float = -math.inf


class Batcher:
    """Latest record per key, written in batches at most every ``period`` (sim) seconds.

    At a flush a key's newest record is written if it is the key's first, if it moved (more
    than ``min_move`` m or ``min_turn`` rad) or changed another field (place, state) since the
    last write, or if the last write is ``max_age`` s old. Only keys with a new measurement since
    their last write are considered: a subject that stopped reporting is not rewritten as if seen.
    """

    def __init__(self, period: float = 0.1, max_age: float = 1.0, min_move: float = 0.001,
                 min_turn: float = 0.001) -> None:
        for name, v in (("period", period), ("max_age", max_age)):
            if not (math.isfinite(_real(f"batching {name}", v)) and v > 0):
                raise ConfigError(f"batching {name} {v!r} must be a positive number")
        for name, v in (("min_move", min_move), ("min_turn", min_turn)):
            if not (math.isfinite(_real(f"batching {name}", v)) and v >= 0):
                raise ConfigError(f"batching {name} {v!r} must be >= 0")
        self.period, self.max_age = period, max_age
        self.min_move, self.min_turn = min_move, min_turn
        self._entries: dict[Any, _Entry] = {}
        self._last_flush = self._next_due = -math.inf

    def offer(self, key: Any, record: dict[str, Any]) -> bool:
        """Keep ``record`` (a :func:`pose_record`) as ``key``'s newest; False (ignored) if a
        number in it is not finite. TypeError for a record that is no map, ValueError for one
        without the pose fields or with one that is no number (a flush compares them)."""
        if not isinstance(record, Mapping):
            raise TypeError(f"Batcher.offer: record must be a map, got {type(record).__name__}")
        missing = [f for f in POSE_FIELDS if f not in record]
        if missing:
            raise ValueError(f"Batcher.offer: record has no {', '.join(missing)}")
        for f in POSE_FIELDS:
            v = record[f]
            if isinstance(v, bool) or not isinstance(v, Real):
                raise ValueError(f"Batcher.offer: record {f} {reprlib.repr(v)} is not a number")
            if isinstance(v, int) and abs(v) > sys.float_info.max:  # beyond float64
                return False
        if any(isinstance(v, float) and not math.isfinite(v) for v in record.values()):
            return False
        self._entries.setdefault(key, _Entry()).pending = record
        return True

    JUMP_BACK = 1.0  # s: stamps of different topics interleave a little; a restart goes back far

    def due(self, t: float) -> bool:
        """Is a flush due at (sim) time ``t``? A clock that went back restarts the schedule."""
        if t < self._last_flush - self.JUMP_BACK:
            self.reset()
        return t >= self._next_due - 1e-9  # stamps are sums of steps: allow rounding

    def reset(self) -> None:
        """Forget what was written (after the clock jumped back: a restarted simulation)."""
        for e in self._entries.values():
            e.written, e.written_at = None, -math.inf
        self._last_flush = self._next_due = -math.inf

    def _changed(self, old: dict[str, Any], new: dict[str, Any]) -> bool:
        if math.dist((old["x"], old["y"], old["z"]), (new["x"], new["y"], new["z"])) \
                > self.min_move:
            return True
        for f in ("rr", "rp", "ry"):
            d = (new[f] - old[f] + math.pi) % (2 * math.pi) - math.pi
            if abs(d) > self.min_turn:
                return True
        return any(old.get(k) != v for k, v in new.items() if k not in POSE_FIELDS)

    def flush(self, t: float) -> list[dict[str, Any]]:
        """The records to write now (possibly none); marks them written at ``t`` (a finite
        number: a NaN or infinite one would stop the schedule for good)."""
        if not math.isfinite(_real("Batcher.flush: t", t)):
            raise ValueError(f"Batcher.flush: t {t!r} is not finite")
        self._last_flush = t
        # keep to the rate on average: the next flush is one period after the one due now,
        # unless the input paused for longer than a period
        nxt = self._next_due + self.period
        self._next_due = nxt if nxt > t else t + self.period
        out = []
        for e in self._entries.values():
            rec = e.pending
            if rec is None:
                continue
            if e.written is None or t - e.written_at >= self.max_age \
                    or self._changed(e.written, rec):
                out.append(rec)
                e.written, e.written_at = rec, t
            e.pending = None
        return out
