#!/usr/bin/env python3
"""Simulation benchmarks (``make bench``): medians over repeats, baselines from the same run.

  1. real-time factor of the bridge in fast mode, both robots driving, VICON 100 Hz, odometry,
     joint states and tf published and subscribed (target >= 10x); baseline: the bare PyBullet
     world (tms_sim core) stepping the same two robots in this process;
  2. VICON in real-time mode: rate and inter-message jitter p99 (target <= 2 ms); baseline: a
     bare 100 Hz sleep loop in this process (what the machine's scheduler allows);
  3. ``rosrun tms_bringup demo`` wall time in fast mode and each experiment's sim time.
No assertions: it prints a table.
"""
from __future__ import annotations

import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from rosutil import Master  # noqa: E402


def median_of(fn, key: str, reps: int, **kw) -> tuple[float, list[dict]]:
    runs = [fn(**kw) for _ in range(reps)]
    return statistics.median(r[key] for r in runs), runs


def run_demo(out: Path) -> tuple[float, list[tuple[str, str, float, float]], int]:
    """Wall time of the demo, and (title, outcome, sim s, wall s) per experiment."""
    t0 = time.monotonic()
    proc = subprocess.run(["rosrun", "tms_bringup", "demo", "--out", str(out)],
                          capture_output=True, text=True, timeout=1500)
    wall = time.monotonic() - t0
    rows, title = [], None
    for line in proc.stdout.splitlines():
        m = re.match(r"^(.+?): (succeeded|aborted|preempted|rejected|timed out|failed.*)$", line)
        if m and not line.startswith(("demo:", "    ")):
            title = (m.group(1), m.group(2))
            rows.append((*title, 0.0, 0.0))
        m = re.match(r"^\s+sim ([\d.]+) s, wall ([\d.]+) s", line)
        if m and rows:
            rows[-1] = (rows[-1][0], rows[-1][1], float(m.group(1)), float(m.group(2)))
    return wall, rows, proc.returncode


def main() -> int:
    from tms_sim import bench

    master = Master().start()
    os.environ["ROS_MASTER_URI"] = master.uri
    os.environ["ROS_HOSTNAME"] = "127.0.0.1"
    try:
        core_rtf, _ = median_of(bench.bench_core, "driving_rtf", 3, seconds=3.0)
        bridge_rtf, bridge_runs = median_of(bench.bench_bridge, "rtf", 3, seconds=8.0)
        jitter, jitter_runs = median_of(bench.bench_jitter, "jitter_p99_ms", 3, seconds=8.0)
    finally:
        master.stop()
    os.environ.pop("ROS_MASTER_URI", None)
    demo_wall, demo_rows, demo_rc = run_demo(Path(tempfile.mkdtemp(prefix="tms_bench_demo_")))

    rate = statistics.median(r["rate_hz"] for r in jitter_runs)
    base_jit = statistics.median(r["baseline_p99_ms"] for r in jitter_runs)
    msgs = statistics.median(r["msgs_per_s"] for r in bridge_runs)
    rows = [
        ("sim RTF, fast mode, both robots, all topics", f"{bridge_rtf:.1f}x", ">= 10x",
         f"bare PyBullet world {core_rtf:.1f}x", f"{bridge_rtf / core_rtf:.2f} of bare"),
        ("bridge messages per wall second", f"{msgs:.0f}", "", "", ""),
        ("VICON rate, real-time mode", f"{rate:.1f} Hz", "100 Hz", "", ""),
        ("VICON inter-message jitter p99", f"{jitter:.2f} ms", "<= 2 ms",
         f"bare 100 Hz sleep loop {base_jit:.2f} ms",
         f"{jitter / base_jit:.2f} of bare" if base_jit else ""),
        ("make demo wall time (fast mode)", f"{demo_wall:.1f} s", "", "",
         "exit 0" if demo_rc == 0 else f"exit {demo_rc}"),
    ]
    rows += [(f"  {title}", f"{sim:.1f} s sim", "", f"{wall:.1f} s wall", outcome)
             for title, outcome, sim, wall in demo_rows]
    header = ("measure", "ours", "target", "baseline (same run)", "ratio / note")
    widths = [max(len(r[i]) for r in [*rows, header]) for i in range(5)]
    for row in [header, tuple("-" * w for w in widths), *rows]:
        print(" | ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)))
    print(f"\nmedians of 3 runs each; {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
