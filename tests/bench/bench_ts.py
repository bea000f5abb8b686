#!/usr/bin/env python3
"""Task scheduler benchmarks (``make bench``): medians and ratios against baselines run here.

Brings up its own master, the DB and tms_ts_master (Python bringup), serves an instant rp_cmd from
this process and measures:
  1. request -> first rp_cmd call arriving at the server (p50; target <= 5 ms);
  2. per-subtask overhead in a series of 100 subtasks (p50 gap between calls; target <= 0.3 ms),
     beside an upstream-smach_ros-style ServiceState (wait_for_service + a new connection a call);
  3. parse + build of a 10 000-subtask string (us a subtask; target <= 50 us; linear: 1k vs 10k);
  4. the original's way: emit a script file and run it as a new Python process (ratio to 1);
  5. a bare built series of 100 rp_cmd states run in this process, smach's log lines routed to
     rospy as the node and emitted scripts do (``route_smach_logs_to_rospy()``), against the
     same with smach's logging off (target <= 0.3 ms a state; the ratio shows what logging costs).
No assertions: it prints a table, each figure beside its target and its baseline from the same
run. The machine is shared and noisy; read medians, not maxima (and note the load average).
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from rosutil import Master  # noqa: E402
from tms_system import StatusLog, TmsSystem, write_task  # noqa: E402


def pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


class InstantRp:
    """rp_cmd that answers at once and notes when each call arrived."""

    def __init__(self, rospy, name: str = "/rp_cmd") -> None:
        from tms_msg_rp.srv import rp_cmd, rp_cmdResponse

        self.arrivals: list[float] = []
        self._resp = rp_cmdResponse
        self.srv = rospy.Service(name, rp_cmd, self._handle)
        self.first = threading.Event()

    def _handle(self, req):
        self.arrivals.append(time.perf_counter())
        self.first.set()
        return self._resp(result=1, val=[], message="")


def series_rpn(n: int) -> str:
    tokens = [f"9001$-1${i % 8 * 0.5:g}$2.0$0.0" for i in range(n)]
    return " ".join([tokens[0]] + [f"{t} +" for t in tokens[1:]])


def bench_request_latency(rospy, rp: InstantRp, log: StatusLog, n: int) -> list[float]:
    from tms_msg_ts.srv import ts_req

    proxy = rospy.ServiceProxy("/tms_ts_master", ts_req, persistent=True)
    out = []
    for _ in range(n):
        rp.arrivals.clear()
        rp.first.clear()
        t0 = time.perf_counter()
        resp = proxy(task_id=8005, robot_id=2002, object_id=7001)
        assert resp.result == 1, resp.message
        assert rp.first.wait(10), "rp_cmd never called"
        out.append(rp.arrivals[0] - t0)
        log.final(resp.run_id)
    proxy.close()
    return out


def bench_series(rospy, rp: InstantRp, log: StatusLog, task_id: int, reps: int) -> list[float]:
    from tms_msg_ts.srv import ts_req

    proxy = rospy.ServiceProxy("/tms_ts_master", ts_req, persistent=True)
    gaps = []
    for _ in range(reps):
        rp.arrivals.clear()
        resp = proxy(task_id=task_id, robot_id=2002)
        assert resp.result == 1, resp.message
        final = log.final(resp.run_id, timeout=60)
        assert final.state == "succeeded", final.message
        a = list(rp.arrivals)
        gaps += [b - x for x, b in zip(a, a[1:], strict=False)]
    proxy.close()
    return gaps


def bench_upstream_style_series(rospy, rp: InstantRp, n: int, reps: int) -> list[float]:
    """The same series with a ServiceState that behaves like upstream smach_ros's."""
    from tms_msg_rp.srv import rp_cmd, rp_cmdRequest
    from tms_ts.smach_compat import smach

    class UpstreamStyleServiceState(smach.State):
        def __init__(self, request):
            super().__init__(outcomes=["succeeded", "aborted", "preempted"])
            self.request = request

        def execute(self, ud):
            rospy.wait_for_service("/rp_cmd", timeout=5)  # upstream waits on every execute
            proxy = rospy.ServiceProxy("/rp_cmd", rp_cmd)  # and connects anew for every call
            proxy(self.request)
            return "succeeded"

    gaps = []
    for _ in range(reps):
        sm = smach.StateMachine(outcomes=["succeeded", "aborted", "preempted"])
        with sm:
            for i in range(n):
                nxt = f"s{i + 1}" if i + 1 < n else "succeeded"
                smach.StateMachine.add(
                    f"s{i}", UpstreamStyleServiceState(rp_cmdRequest(9001, 2002, [-1, 0, 0, 0])),
                    transitions={"succeeded": nxt})
        rp.arrivals.clear()
        assert sm.execute() == "succeeded"
        a = list(rp.arrivals)
        gaps += [b - x for x, b in zip(a, a[1:], strict=False)]
    return gaps


def bench_bare_series(rp: InstantRp, n: int, reps: int, logs: str) -> list[float]:
    """Gaps between the calls of a built series of ``n`` ServiceStates (no observer: no
    events, journal or introspection), with smach's log lines routed to rospy as shipped
    (``logs="rospy"``) or dropped (``"off"``). Restores the bench's routing after."""
    from tms_ts import builder, rpn
    from tms_ts.smach_compat import route_smach_logs_to_rospy, smach

    saved = (smach.loginfo, smach.logwarn, smach.logdebug, smach.logerr)
    if logs == "rospy":
        route_smach_logs_to_rospy()
    else:
        def drop(_msg: str) -> None:
            pass

        smach.set_loggers(drop, drop, drop, drop)
    try:
        tree = rpn.parse(series_rpn(n))
        gaps = []
        for _ in range(reps):
            machine = builder.build(tree, 2002, {9001: "move"}, call_timeout=10.0)
            rp.arrivals.clear()
            assert machine.sm.execute() == "succeeded"
            a = list(rp.arrivals)
            gaps += [b - x for x, b in zip(a, a[1:], strict=False)]
        return gaps
    finally:
        smach.set_loggers(*saved)


def bench_parse_build(n: int, reps: int) -> float:
    """Median seconds a subtask to parse and build an n-subtask series."""
    from tms_ts import builder, rpn

    text = series_rpn(n)
    names = {9001: "move"}
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        tree = rpn.parse(text)
        builder.build(tree, 2002, names)
        times.append((time.perf_counter() - t0) / n)
    return statistics.median(times)


def bench_original_way(rp: InstantRp, reps: int, tmp: Path) -> list[float]:
    """Emit a script file and start it as a new Python process; time to the first rp_cmd call."""
    from tms_ts import emitter, rpn

    names = {9001: "move"}
    out = []
    for i in range(reps):
        rp.first.clear()
        rp.arrivals.clear()
        t0 = time.perf_counter()
        tree = rpn.bind(rpn.parse("9001$oid +"), {"oid": 7001.0})
        path = tmp / f"original_way_{i}.py"
        path.write_text(emitter.emit(tree, 2002, names, task_id=8005, task_name="simple_task"))
        proc = subprocess.Popen([sys.executable, str(path)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        assert rp.first.wait(60), "the emitted script never called rp_cmd"
        out.append(rp.arrivals[0] - t0)
        proc.wait(60)
    return out


def main() -> int:
    master = Master().start()
    os.environ["ROS_MASTER_URI"] = master.uri
    os.environ["ROS_HOSTNAME"] = "127.0.0.1"
    tmp = Path(tempfile.mkdtemp(prefix="tms_bench_"))
    system = TmsSystem(tmp)
    try:
        system.start()
        import logging

        import rospy

        from tms_ts.smach_compat import route_smach_logs_to_logging

        rospy.init_node("tms_bench", anonymous=True, disable_signals=True)
        route_smach_logs_to_logging(logging.getLogger("smach"))  # not on stdout
        rp = InstantRp(rospy)
        log = StatusLog(rospy)
        log.wait_connected()
        write_task(rospy, 8100, "series_100", series_rpn(100))

        bench_request_latency(rospy, rp, log, 10)  # warm-up: connections, imports
        latency = bench_request_latency(rospy, rp, log, 100)
        ours = bench_series(rospy, rp, log, 8100, 10)
        upstream = bench_upstream_style_series(rospy, rp, 100, 3)
        bare_off = bench_bare_series(rp, 100, 5, "off")
        bare_logged = bench_bare_series(rp, 100, 5, "rospy")
        pb_1k = bench_parse_build(1000, 5)
        pb_10k = bench_parse_build(10000, 3)
        original = bench_original_way(rp, 5, tmp)
    finally:
        system.stop()
        master.stop()

    ms, us = 1e3, 1e6
    rows = [
        ("request -> first rp_cmd call (p50)", f"{pct(latency, .5) * ms:.2f} ms", "<= 5 ms",
         f"original way {statistics.median(original) * ms:.0f} ms",
         f"{statistics.median(original) / pct(latency, .5):.0f}x faster"),
        ("request -> first rp_cmd call (p90)", f"{pct(latency, .9) * ms:.2f} ms", "", "", ""),
        ("per-subtask overhead, series of 100 (p50)", f"{pct(ours, .5) * ms:.3f} ms",
         "<= 0.3 ms, >= 10x", f"upstream-style {pct(upstream, .5) * ms:.3f} ms",
         f"{pct(upstream, .5) / pct(ours, .5):.1f}x faster"),
        ("per-subtask overhead, series of 100 (p90)", f"{pct(ours, .9) * ms:.3f} ms", "",
         f"upstream-style {pct(upstream, .9) * ms:.3f} ms", ""),
        ("bare series of 100, smach logs to rospy (p50)", f"{pct(bare_logged, .5) * ms:.3f} ms",
         "<= 0.3 ms", f"smach logging off {pct(bare_off, .5) * ms:.3f} ms",
         f"{pct(bare_logged, .5) / pct(bare_off, .5):.2f}x logging off"),
        ("parse + build, 10 000 subtasks", f"{pb_10k * us:.1f} us/subtask", "<= 50 us",
         f"1 000 subtasks {pb_1k * us:.1f} us/subtask",
         f"{pb_10k / pb_1k:.2f} (1.0 = linear)"),
    ]
    widths = [max(len(r[i]) for r in rows + [HEADER]) for i in range(5)]
    for row in [HEADER, tuple("-" * w for w in widths), *rows]:
        print(" | ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)))
    print(f"\n{len(latency)} requests, {len(ours)} series gaps, {len(original)} script processes; "
          f"{os.cpu_count()} cores; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


HEADER = ("measure", "ours", "target", "baseline (same run)", "ratio")

if __name__ == "__main__":
    sys.exit(main())
