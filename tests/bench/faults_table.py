"""Print the figures the fault, fuzz and load suites recorded (``make faults``).

Usage: ``python tests/bench/faults_table.py FIGURES.jsonl``. Each line is one figure written by
``tests/figures.py``; the newest row of each case wins when a case was run more than once.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path


def _rows(path: Path) -> list[dict]:
    latest: dict[tuple[str, str], dict] = {}
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            print(f"{path}:{n}: not a figure ({e.msg}); skipped", file=sys.stderr)
            continue
        latest[(row.get("kind", "?"), row.get("name", "?"))] = row
    return list(latest.values())


def _table(title: str, header: list[str], rows: list[list[str]]) -> None:
    if not rows:
        return
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print(f"\n{title}")
    print("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.3f}" if abs(value) < 100 else f"{value:.0f}"
    return str(value)


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[2], file=sys.stderr)
        return 2
    path = Path(argv[1])
    if not path.is_file():
        print(f"faults_table: {path}: no figures were recorded", file=sys.stderr)
        return 1
    rows = _rows(path)
    faults = [r for r in rows if r.get("kind") == "fault"]
    _table("Faults (detection: from the fault to the run's defined outcome; wall seconds)",
           ["fault", "detection s", "outcome", "reason", "next task", "journal"],
           [[r["name"], _fmt(r.get("detection_s", "-")), _fmt(r.get("outcome", "-")),
             _fmt(r.get("reason", ""))[:60], _fmt(r.get("next", "-")),
             _fmt(r.get("journal", "-"))] for r in faults])
    fuzz = [r for r in rows if r.get("kind") == "fuzz"]
    _table("Fuzz", ["suite", "inputs", "valid", "rejected", "crashes", "hangs"],
           [[r["name"], _fmt(r.get("inputs", "-")), _fmt(r.get("valid", "-")),
             _fmt(r.get("rejected", "-")), _fmt(r.get("crashes", "-")),
             _fmt(r.get("hangs", "-"))] for r in fuzz])
    load = [r for r in rows if r.get("kind") == "load"]
    skip = {"kind", "name", "time"}
    _table("Load", ["case", "figures"],
           [[r["name"], ", ".join(f"{k} {_fmt(v)}" for k, v in r.items() if k not in skip)]
            for r in load])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
