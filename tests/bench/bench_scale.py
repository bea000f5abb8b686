#!/usr/bin/env python3
"""Scheduler benchmarks at scale (``make bench``): throughput and latency versus the number of
robots, robot selection's cost, cancel, and memory after many runs.

Each fleet size gets a fresh DB (a seed with N robots, tests/fleet.py) and tms_ts_master, on this
process's master; robot planning is served from here: rp_cmd sleeps ``SUBTASK_S`` a subtask,
tms_rp/estimate answers a per-robot cost at once, tms_rp/stop answers at once. Requests come from
``CLIENTS`` threads as fast as they are answered, for ``RUNS_PER_SIZE`` runs, once with robot_id 0
(the system chooses among N) and once naming robots in turn (the baseline, same process).
No assertions: it prints a table of medians and p99s; the machine is shared and noisy.
"""
from __future__ import annotations

import os
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from fleet import fleet_ids, write_fleet_seed  # noqa: E402
from rosutil import Master  # noqa: E402
from tms_system import StatusLog, TmsSystem  # noqa: E402

SIZES = (1, 5, 20, 50)
SUBTASK_S = 0.02
CLIENTS = 4
RUNS_PER_SIZE = int(os.environ.get("TMS_BENCH_RUNS", "300"))
MEMORY_RUNS = int(os.environ.get("TMS_BENCH_MEMORY_RUNS", "10000"))


def pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))] if values else float("nan")


class Planning:
    """rp_cmd, tms_rp/estimate and tms_rp/stop served from this process."""

    def __init__(self, rospy, delay: float) -> None:
        from tms_msg_rp.srv import (
            rp_cmd,
            rp_cmdResponse,
            rp_estimate,
            rp_estimateResponse,
            rp_stop,
            rp_stopResponse,
        )

        self.delay = delay
        self.estimates = 0

        def cmd(req):
            if self.delay:
                time.sleep(self.delay)
            return rp_cmdResponse(result=1)

        def estimate(req):
            self.estimates += 1
            n = len(req.subtasks)
            secs = 1.0 + (req.robot_id % 7) * 0.1
            return rp_estimateResponse(result=1, path_length=secs, duration=secs,
                                       durations=[secs / n] * n)

        self.services = [rospy.Service("/rp_cmd", rp_cmd, cmd),
                         rospy.Service("/tms_rp/estimate", rp_estimate, estimate),
                         rospy.Service("/tms_rp/stop", rp_stop,
                                       lambda req: rp_stopResponse(result=1))]

    def close(self) -> None:
        for s in self.services:
            s.shutdown("bench done")


def drive(rospy, log: StatusLog, runs: int, robot_of) -> dict[str, float]:
    """``runs`` fetches from CLIENTS threads; request and end-to-end latencies, throughput."""
    from tms_msg_ts.srv import ts_req

    lock = threading.Lock()
    counter = iter(range(runs))
    sent: list[tuple[int, float, float]] = []  # (run id, t request, t answered)
    rejected: list[str] = []

    def client() -> None:
        proxy = rospy.ServiceProxy("/tms_ts_master", ts_req, persistent=True)
        while True:
            with lock:
                i = next(counter, None)
            if i is None:
                break
            t0 = time.perf_counter()
            resp = proxy(task_id=8001, robot_id=robot_of(i), object_id=7001, user_id=1001)
            t1 = time.perf_counter()
            with lock:
                if resp.result == 1:
                    sent.append((resp.run_id, t0, t1))
                else:
                    rejected.append(resp.message)
        proxy.close()

    t_start = time.perf_counter()
    threads = [threading.Thread(target=client) for _ in range(CLIENTS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    ends = []
    for run_id, t0, _ in sent:
        final = log.final(run_id, timeout=120)
        ends.append((log.end_time(run_id) or time.perf_counter()) - t0)
        assert final.state == "succeeded", final.message
    t_end = max((log.end_time(r) or 0.0) for r, _, _ in sent) if sent else time.perf_counter()
    return {"accepted": len(sent), "rejected": len(rejected),
            "req_p50": pct([b - a for _, a, b in sent], .5),
            "req_p99": pct([b - a for _, a, b in sent], .99),
            "e2e_p50": pct(ends, .5), "e2e_p99": pct(ends, .99),
            "throughput": len(sent) / max(1e-9, t_end - t_start)}


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def threads_of(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/task"))


def fds_of(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


def ts_pid() -> int:
    """The pid of this master's tms_ts_master, asked through its ROS slave API."""
    import xmlrpc.client

    import rosgraph

    uri = rosgraph.Master("/tms_bench_scale").lookupNode("/tms_ts_master")
    _, _, pid = xmlrpc.client.ServerProxy(uri).getPid("/tms_bench_scale")
    return int(pid)


def bench_memory(rospy, log: StatusLog, runs: int) -> list[tuple[int, float, int, int]]:
    """RSS, threads and open fds of tms_ts_master after 1 000 and ``runs`` instant runs."""
    from tms_msg_ts.srv import ts_req

    pid = ts_pid()
    proxy = rospy.ServiceProxy("/tms_ts_master", ts_req, persistent=True)
    marks = sorted({min(1000, runs), runs})
    out = [(0, rss_mb(pid), threads_of(pid), fds_of(pid))]
    last = 0
    for i in range(1, runs + 1):
        resp = proxy(task_id=8005, robot_id=fleet_ids(1)[0], object_id=7001)
        assert resp.result == 1, resp.message
        last = resp.run_id
        if i % 200 == 0 or i in marks:
            log.final(last, timeout=120)  # keep the queue short: memory, not backlog
            log.forget_before(last)
        if i in marks:
            time.sleep(0.5)
            out.append((i, rss_mb(pid), threads_of(pid), fds_of(pid)))
    proxy.close()
    return out


def main() -> int:
    master = Master().start()
    os.environ["ROS_MASTER_URI"] = master.uri
    os.environ["ROS_HOSTNAME"] = "127.0.0.1"
    tmp = Path(tempfile.mkdtemp(prefix="tms_bench_scale_"))
    import logging

    import rospy

    from tms_ts.smach_compat import route_smach_logs_to_logging

    rospy.init_node("tms_bench_scale", anonymous=True, disable_signals=True)
    route_smach_logs_to_logging(logging.getLogger("smach"))
    planning = Planning(rospy, SUBTASK_S)
    results = []
    memory = []
    try:
        for n in SIZES:
            seed = write_fleet_seed(tmp / f"seed_{n}.yaml", n, keep_seed_robots=False)
            system = TmsSystem(tmp / f"fleet_{n}", "--no-record", f"seed_file:={seed}")
            system.start()
            log = StatusLog(rospy)
            try:
                log.wait_connected()
                ids = fleet_ids(n)
                def in_turn(i: int, ids: list[int] = ids) -> int:
                    return ids[i % len(ids)]

                drive(rospy, log, 20, in_turn)  # warm-up
                named = drive(rospy, log, RUNS_PER_SIZE, in_turn)
                before = planning.estimates
                chosen = drive(rospy, log, RUNS_PER_SIZE, lambda i: 0)
                per_request = (planning.estimates - before) / max(1, chosen["accepted"])
                results.append((n, named, chosen, per_request))
                if n == SIZES[0]:
                    planning.delay = 0.0
                    memory = bench_memory(rospy, log, MEMORY_RUNS)
                    planning.delay = SUBTASK_S
            finally:
                log.close()
                system.stop()
    finally:
        planning.close()
        master.stop()

    ms = 1e3
    print(f"\nScheduler at scale: {RUNS_PER_SIZE} fetches (3 subtasks, {SUBTASK_S * ms:.0f} ms "
          f"each) per fleet size from {CLIENTS} clients as fast as answered")
    head = ("robots", "mode", "runs/s", "ts_req p50", "ts_req p99", "request->end p50",
            "request->end p99", "estimates/request")
    rows = [head]
    for n, named, chosen, per_request in results:
        for mode, r, est in (("named", named, "-"), ("robot_id 0", chosen, f"{per_request:.0f}")):
            rows.append((str(n), mode, f"{r['throughput']:.1f}", f"{r['req_p50'] * ms:.1f} ms",
                         f"{r['req_p99'] * ms:.1f} ms", f"{r['e2e_p50'] * ms:.0f} ms",
                         f"{r['e2e_p99'] * ms:.0f} ms", est))
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))
    for n, named, chosen, _ in results:
        print(f"robots {n}: choosing costs {chosen['req_p50'] / named['req_p50']:.1f}x the "
              f"named request's p50; throughput ratio chosen/named "
              f"{chosen['throughput'] / named['throughput']:.2f}")
    if memory:
        print("\ntms_ts_master after instant runs (RSS, threads, open fds):")
        for runs, rss, threads, fds in memory:
            print(f"  after {runs:6d} runs: {rss:7.1f} MB  {threads:3d} threads  {fds:4d} fds")
        print(f"  RSS growth 1 000 -> {memory[-1][0]}: "
              f"{memory[-1][1] - memory[1][1]:+.1f} MB" if len(memory) > 2 else "")
    return 0


if __name__ == "__main__":
    sys.exit(main())
