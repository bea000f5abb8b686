#!/usr/bin/env python3
"""Recording benchmarks (``make bench``): completeness of the bag, report time, bag size.

  1. VICON completeness: the simulator bridge (held until the recorder is connected, as the
     bringup does) publishing VICON for all tracked subjects at 100 Hz, and at 1000 Hz as a
     stress figure, in real time and as fast as possible; Debian's ``rosbag record`` records it.
     For each subject: the count the bridge says it published (its last /tms_sim/status, itself in
     the bag) against the messages in the bag stamped up to that status. Baseline in the same run:
     the same recorder started *after* the bridge (as ``rosbag record`` started by hand would be).
  2. A crash: the recorder SIGKILLed after a few seconds of a real-time run; the sim seconds lost
     after the repair (``tms_bringup.recording.repair_active``) against a plain ``rosbag reindex``
     of the same file.
  3. The demo (``rosrun tms_bringup demo``): bag size per minute of run (sim and wall), and the
     time ``tms_bringup report`` takes for the demo's bags (median of 3).
No assertions: it prints a table.
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from rosutil import Master, rosrun, stop_process, wait_for  # noqa: E402

HOLD = "/bench_bag/hold"


def vicon_completeness(tmp: Path, rate: float, realtime: bool, seconds: float,
                       held: bool = True, nice: int = 0, max_rtf: float = 0.0) -> dict:
    """Record a bridge run; per subject (published, in bag)."""
    import rosgraph
    from rosbags.highlevel import AnyReader

    from tms_bringup.recording import Recorder, record_topics
    from tms_sim.describe import describe_scenario

    world = describe_scenario("default")
    master = rosgraph.Master("/bench_bag")
    bag = tmp / (f"vicon_{int(rate)}_{'rt' if realtime else 'fast'}_{int(held)}_{nice}_"
                 f"{int(max_rtf)}.bag")
    rec = Recorder(bag, record_topics(world))
    params = {"scenario": "default", "realtime": realtime, "vicon_rate": rate,
              "status_rate": 5.0, "nice": nice, "max_rtf": max_rtf}

    def start_bridge():
        return rosrun("tms_sim", "tms_sim_bridge", name="tms_sim_bridge", params=params,
                      log=tmp / f"bridge_{bag.stem}.log")

    if held:
        master.setParam(HOLD, True)
        params["hold_param"] = HOLD
        rec.start()
        rec.wait_subscribed(20)
        bridge = start_bridge()
        wait_for(lambda: _registered(master, "/tms_sim_bridge"), 30, what="bridge up")
        missing = rec.unconnected(20)
        wait_for(rec.active_path.exists, 20, what="recording")
        time.sleep(0.2)
        master.setParam(HOLD, False)
    else:
        bridge = start_bridge()
        wait_for(lambda: _registered(master, "/tms_sim_bridge"), 30, what="bridge up")
        rec.start()
        missing = rec.unconnected(20)
    time.sleep(seconds)
    stop_process(bridge, timeout=20)
    time.sleep(0.5)
    rep = rec.stop()
    published: dict[str, int] = {}
    status_t = 0.0
    stamps: dict[str, list[float]] = {s: [] for s in world["vicon_subjects"]}
    with AnyReader([bag]) as reader:
        for conn, _t, raw in reader.messages(
                connections=[c for c in reader.connections if c.topic == "/tms_sim/status"]):
            m = reader.deserialize(raw, conn.msgtype)
            if m.sim_time >= status_t:
                status_t = m.sim_time
                published = dict(zip(m.vicon_subjects, m.vicon_published, strict=True))
        vic = [c for c in reader.connections if c.topic.startswith("/vicon/")]
        for conn, _t, raw in reader.messages(connections=vic):
            m = reader.deserialize(raw, conn.msgtype)
            s = conn.topic.split("/")[2]
            stamps[s].append(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)
    from tms_bringup.metrics import vicon_until

    counts = vicon_until({s: [(t,) for t in ts] for s, ts in stamps.items()}, status_t)
    return {"published": published, "in_bag": counts, "sim_s": status_t, "missing": missing,
            "bag_bytes": bag.stat().st_size, "clean": rep.clean}


def _registered(master, node: str) -> bool:
    """The bridge is up once its last service is registered (its publishers come before)."""
    try:
        master.lookupService("/tms_sim/render")
        return True
    except Exception:  # not yet
        return False


def crash_loss(tmp: Path, seconds: float = 4.0) -> dict:
    """SIGKILL a recorder mid-run; sim seconds lost after repair and after plain reindex."""
    import shutil
    import signal

    import rosgraph
    from rosbags.highlevel import AnyReader

    from tms_bringup.recording import Recorder, record_topics, repair_active
    from tms_sim.describe import describe_scenario

    master = rosgraph.Master("/bench_bag")
    folder = tmp / "crash"
    folder.mkdir()
    rec = Recorder(folder / "crash.bag", record_topics(describe_scenario("default")))
    master.setParam("/use_sim_time", True)  # bag time = sim time, as in the bringup
    master.setParam(HOLD, True)
    rec.start()
    rec.wait_subscribed(20)
    bridge = rosrun("tms_sim", "tms_sim_bridge", name="tms_sim_bridge",
                    params={"realtime": True, "hold_param": HOLD},
                    log=tmp / "bridge_crash.log")
    wait_for(lambda: _registered(master, "/tms_sim_bridge"), 30, what="bridge up")
    rec.unconnected(20)
    wait_for(rec.active_path.exists, 20, what="recording")
    time.sleep(0.2)
    master.setParam(HOLD, False)
    time.sleep(seconds)
    os.killpg(rec.pid, signal.SIGKILL)
    # the simulation runs on: its clock read just after the kill bounds the kill's sim time
    out = subprocess.run(["rostopic", "echo", "-n", "1", "/clock/clock"], capture_output=True,
                         text=True, timeout=30)
    f = dict(line.split(":") for line in out.stdout.splitlines() if ":" in line)
    at_kill = int(f["secs"]) + int(f["nsecs"]) * 1e-9
    stop_process(bridge, timeout=20)
    plain, plain_in = tmp / "crash_plain", tmp / "crash_plain_in"
    plain.mkdir()
    plain_in.mkdir()
    shutil.copy(rec.active_path, plain_in / "crash.bag.active")
    subprocess.run(["rosbag", "reindex", "--output-dir", str(plain),
                    str(plain_in / "crash.bag.active")], capture_output=True, timeout=120)
    (rep,) = repair_active(folder)
    master.deleteParam("/use_sim_time")

    def last(path: Path) -> float:
        try:
            with AnyReader([path]) as r:
                return max((t for _, t, _ in r.messages()), default=0) * 1e-9
        except Exception:  # nothing readable
            return 0.0

    plain_bag = next(plain.glob("*.active"), None)
    return {"at_kill": at_kill, "repaired": at_kill - last(rep.repaired),
            "reindex": at_kill - last(plain_bag) if plain_bag else float("nan")}


def demo_figures(tmp: Path) -> dict:
    out = tmp / "demo"
    t0 = time.monotonic()
    proc = subprocess.run(["rosrun", "tms_bringup", "demo", "--out", str(out)],
                          capture_output=True, text=True, timeout=1500)
    wall = time.monotonic() - t0
    bags = sorted(out.glob("*/*.bag"))
    from tms_bringup.bagdata import read_bag
    from tms_bringup.metrics import vicon_until
    from tms_bringup.report import build_report

    sizes = []
    for b in bags:
        run = read_bag(b)
        got = vicon_until(run.vicon, run.sim_status.sim_time)
        pub = run.sim_status.vicon_published
        sizes.append((b.name, b.stat().st_size, run.duration, sum(got.values()),
                      sum(pub.values())))
    times = []
    for k in range(3):
        t = time.monotonic()
        build_report(bags, tmp / f"report_{k}")
        times.append(time.monotonic() - t)
    return {"rc": proc.returncode, "wall": wall, "sizes": sizes, "report_s": times,
            "tail": proc.stdout[-600:] + proc.stderr[-600:]}


def main() -> int:
    master = Master().start()
    os.environ["ROS_MASTER_URI"] = master.uri
    os.environ["ROS_HOSTNAME"] = "127.0.0.1"
    rows = []
    try:
        with tempfile.TemporaryDirectory(prefix="bench_bag_") as td:
            tmp = Path(td)
            for k, (rate, realtime, secs, held, cap) in enumerate((
                    (100, True, 10, True, 0), (100, False, 6, True, 10),
                    (100, False, 6, True, 0), (1000, True, 10, True, 0),
                    (1000, False, 6, True, 10), (100, False, 6, False, 10))):
                (tmp / str(k)).mkdir()
                r = vicon_completeness(tmp / str(k), rate, realtime, secs, held, max_rtf=cap)
                pub = sum(r["published"].values())
                got = sum(r["in_bag"].values())
                mode = "real time" if realtime else (
                    f"fast (cap {cap}x, as tms_sim.launch)" if cap else "fast, no cap")
                how = "bringup order (held)" if held else "baseline: recorder after bridge"
                rows.append((f"VICON {rate} Hz x {len(r['published'])} subjects, {mode}, {how}",
                             f"{got}/{pub} in bag ({100.0 * got / pub if pub else 0:.2f} %), "
                             f"{r['sim_s']:.1f} s sim ({r['sim_s'] / secs:.0f}x), "
                             f"{r['bag_bytes'] / 1e6:.1f} MB"
                             + ("" if r["clean"] else ", NOT closed cleanly")))
            c = crash_loss(tmp)
            rows.append((f"recorder SIGKILLed at ~{c['at_kill']:.1f} s sim (real time), "
                         "data lost (upper bound)",
                         f"{c['repaired']:.3f} s after repair; baseline plain rosbag reindex: "
                         f"{c['reindex']:.3f} s"))
            d = demo_figures(tmp)
            rows.append(("demo (both experiments), wall", f"{d['wall']:.1f} s, rc {d['rc']}"))
            for name, size, dur, got, pub in d["sizes"]:
                rows.append((f"bag {name}", f"{size / 1e6:.1f} MB for {dur:.1f} s sim: "
                             f"{size / 1e6 / (dur / 60):.1f} MB per sim minute; VICON "
                             f"{got}/{pub} in bag"))
            rows.append(("report of the demo's bags (median of 3)",
                         f"{statistics.median(d['report_s']):.2f} s "
                         f"(runs {', '.join(f'{t:.2f}' for t in d['report_s'])})"))
            if d["rc"] != 0:
                print(d["tail"], file=sys.stderr)
    finally:
        master.stop()
    w = max(len(a) for a, _ in rows)
    print(f"\n{'recording benchmark':<{w}}  result")
    print("-" * (w + 60))
    for a, b in rows:
        print(f"{a:<{w}}  {b}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
