"""A fleet of robots for scale tests and benchmarks: a DB seed with many robots added.

Robots get ids 2101, 2102, ... (names ``base_01`` ...), every capability of the paper's robots and
a start pose on a grid, and the seed otherwise stays the package's own.
"""
from __future__ import annotations

from pathlib import Path

import yaml

FIRST_ID = 2101
CAPABILITIES = [9001, 9002, 9003, 9006, 9007]


def fleet_ids(n: int, first: int = FIRST_ID) -> list[int]:
    return list(range(first, first + n))


def write_fleet_seed(path: Path, n: int, first: int = FIRST_ID, spacing: float = 1.5,
                     per_row: int = 10, base_seed: Path | None = None,
                     keep_seed_robots: bool = True) -> Path:
    """Write the package seed plus ``n`` robots to ``path`` (without the seed's own robots
    unless ``keep_seed_robots``); returns it."""
    if base_seed is None:
        base_seed = Path(__file__).resolve().parents[1] / "src/tms_db/config/seed.yaml"
    seed = yaml.safe_load(base_seed.read_text())
    robots = seed.setdefault("robot", [])
    if not keep_seed_robots:
        robots.clear()
    for i, rid in enumerate(fleet_ids(n, first)):
        robots.append({"id": rid, "name": f"base_{i + 1:02d}",
                       "x": 1.0 + spacing * (i % per_row), "y": 1.0 + spacing * (i // per_row),
                       "ry": 0.0, "place": 5001, "capabilities": list(CAPABILITIES)})
    path.write_text(yaml.safe_dump(seed, allow_unicode=True, sort_keys=False))
    return path
