#!/usr/bin/env python3
"""Cancel latency (``make bench``): from a cancel to the robot standing still, in sim time.

The whole simulated system in real time (scenario smartpal_fetch). Each trial sends SmartPal V on
a move (task 8005 to a piece of furniture across the room), waits until it drives, and stops it:
  * through the task scheduler: ``/tms_ts/cancel`` of the run (SMACH preempt, then robot
    planning's stop), the path a user takes;
  * the baseline, same process: robot planning's ``/tms_rp/stop`` called directly.
Standstill = the first odometry from which on the twist is zero and the base does not move.
No assertions: it prints medians and maxima (target: <= 0.2 s sim).
"""
from __future__ import annotations

import math
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from rosutil import Master, wait_for  # noqa: E402
from simwatch import Rp, Watch, standstill_latency  # noqa: E402
from tms_system import StatusLog, TmsSystem, request, write_task  # noqa: E402

ROBOT = 2002
# two moves across the room and back (absolute goals: x, y, yaw)
TASKS = {8101: "9001$-1$2.0$3.0$1.5708 +", 8102: "9001$-1$5.5$2.0$-1.5708 +"}
GOALS = {8101: [-1.0, 2.0, 3.0, 1.5708], 8102: [-1.0, 5.5, 2.0, -1.5708]}
TRIALS = int(os.environ.get("TMS_BENCH_CANCEL_TRIALS", "5"))


def under_way(watch: Watch, start, worker: threading.Thread | None = None,
              box: dict | None = None) -> None:
    wait_for(lambda: math.dist(watch.pose(ROBOT)[:2], start[:2]) > 0.25 or (
        worker is not None and not worker.is_alive()), 60, what="smartpal5_1 under way")
    if worker is not None and not worker.is_alive():
        raise RuntimeError(f"the move ended before it was stopped: {box}")


def farther_goal(watch: Watch) -> int:
    """The move task whose goal is farther from the robot: every trial drives a long way."""
    here = watch.pose(ROBOT)[:2]
    return max(GOALS, key=lambda k: math.dist(here, GOALS[k][1:3]))


def trial_cancel(rospy, watch: Watch, log: StatusLog, target: int) -> tuple[float, float]:
    from tms_msg_ts.srv import ts_cancel

    start = watch.pose(ROBOT)
    resp = request(rospy, target, ROBOT)
    assert resp.result == 1, resp.message
    under_way(watch, start)
    t_call, w0 = watch.now(), time.perf_counter()
    out = rospy.ServiceProxy("/tms_ts/cancel", ts_cancel)(run_id=resp.run_id, robot_id=0)
    wall = time.perf_counter() - w0
    assert out.result == 1, out.message
    assert log.final(resp.run_id, timeout=30).state == "preempted"
    return standstill_latency(watch, ROBOT, t_call), wall


def trial_rp_stop(rp: Rp, watch: Watch, target: int) -> tuple[float, float]:
    start = watch.pose(ROBOT)
    box = {}
    t = threading.Thread(target=lambda: box.setdefault("r", rp.cmd(9001, ROBOT, GOALS[target])))
    t.start()
    under_way(watch, start, t, box)
    t_call, w0 = watch.now(), time.perf_counter()
    out = rp.stop(ROBOT, "bench")
    wall = time.perf_counter() - w0
    t.join(60)
    assert out.result == 1, out.message
    return standstill_latency(watch, ROBOT, t_call), wall


def main() -> int:
    master = Master().start()
    os.environ["ROS_MASTER_URI"] = master.uri
    os.environ["ROS_HOSTNAME"] = "127.0.0.1"
    tmp = Path(tempfile.mkdtemp(prefix="tms_bench_cancel_"))
    import logging

    import rospy

    from tms_ts.smach_compat import route_smach_logs_to_logging

    rospy.init_node("tms_bench_cancel", anonymous=True, disable_signals=True)
    route_smach_logs_to_logging(logging.getLogger("smach"))
    system = TmsSystem(tmp, "--sim", "--scenario", "smartpal_fetch", "--no-record")
    ours, base = [], []
    try:
        system.start(timeout=120)
        watch = Watch(rospy)
        log = StatusLog(rospy)
        log.wait_connected()
        wait_for(lambda: watch.now() > 0 and ROBOT in watch.vicon, 30, what="sim clock, VICON")
        rp = Rp(rospy)
        for task_id, text in TASKS.items():
            write_task(rospy, task_id, f"bench_move_{task_id}", text)
        for _ in range(TRIALS):
            ours.append(trial_cancel(rospy, watch, log, farther_goal(watch)))
            base.append(trial_rp_stop(rp, watch, farther_goal(watch)))
        watch.close()
        log.close()
    finally:
        system.stop()
        master.stop()
    ms = 1e3
    med = statistics.median
    print(f"\nCancel latency, SmartPal V driving, real time, {TRIALS} trials each")
    rows = [("path", "standstill p50 (sim)", "max (sim)", "call p50 (wall)", "target"),
            ("/tms_ts/cancel (SMACH preempt + tms_rp/stop)",
             f"{med(s for s, _ in ours) * ms:.0f} ms", f"{max(s for s, _ in ours) * ms:.0f} ms",
             f"{med(w for _, w in ours) * ms:.1f} ms", "<= 200 ms"),
            ("baseline: /tms_rp/stop directly", f"{med(s for s, _ in base) * ms:.0f} ms",
             f"{max(s for s, _ in base) * ms:.0f} ms", f"{med(w for _, w in base) * ms:.1f} ms",
             "")]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))
    print(f"ratio cancel/baseline (standstill p50): "
          f"{med(s for s, _ in ours) / max(1e-9, med(s for s, _ in base)):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
