"""Benchmarks of the simulator (not tests): core stepping speed, the bridge's real-time factor with
everything published, and VICON jitter in real-time mode.

    python -m tms_sim.bench core [seconds]          # ROS-free
    python -m tms_sim.bench bridge [seconds [all|system]]  # needs a running master
    python -m tms_sim.bench jitter [seconds]        # needs a running master
    python -m tms_sim.bench fleet [seconds [N [fast|realtime]]]  # N bases; needs a master

Each prints one JSON object per line and returns it from the function of the same name.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

PHASES = ("idle", "driving", "arms", "all")


def bench_core(seconds: float = 5.0, scenario: str = "default") -> dict:
    """Steps/s and real-time factor (per wall and per CPU second) of SimWorld with both robots,
    per phase of activity: idle (resting world), driving (both bases to and fro at 0.2 m/s,
    turning), arms (both arms moving between two poses), all (driving and arms together).
    `seconds` of wall time per phase."""
    from tms_sim.world import SimWorld

    out: dict = {"what": "tms_sim core", "scenario": scenario}
    w = SimWorld(scenario=scenario)
    try:
        w.step(int(3 * w.rate))  # let the objects come to rest
        poses = {"smartpal5_1": ({"r_arm_j1": -0.8, "r_arm_j4": -0.8, "waist_yaw": 0.3},
                                 {"r_arm_j1": 0.0, "r_arm_j4": 0.0, "waist_yaw": 0.0}),
                 "kxp": ({"katana_j2": 0.6, "katana_j4": 1.4}, {"katana_j2": 0.0,
                                                                "katana_j4": 0.0})}
        for phase in PHASES:
            drive = phase in ("driving", "all")
            arms = phase in ("arms", "all")
            n, flip, t0, cpu0 = 0, 0, time.perf_counter(), time.process_time()
            while time.perf_counter() - t0 < seconds:
                if n % 24 == 0:
                    sign = 1.0 if (n // int(w.rate)) % 2 == 0 else -1.0
                    for r in w.robot_names:
                        if drive:  # to and fro, turning: each robot stays near its start
                            w.set_cmd_vel(r, 0.2 * sign, 0.0, 0.3 * sign)
                        if arms and r in poses and not w.joints_moving(r):
                            target = poses[r][flip % 2]
                            w.set_joint_targets(r, list(target), list(target.values()))
                    if arms and all(not w.joints_moving(r) for r in poses if r in w.robots):
                        flip += 1
                w.step()
                n += 1
            wall = time.perf_counter() - t0
            cpu = time.process_time() - cpu0
            out[f"{phase}_steps_per_s"] = round(n / wall)
            out[f"{phase}_rtf"] = round(n / wall / w.rate, 2)
            # per CPU second: what one free core would give (less sensitive to a busy machine)
            out[f"{phase}_rtf_cpu"] = round(n / cpu / w.rate, 2) if cpu > 0 else 0.0
            for r in w.robot_names:
                w.set_cmd_vel(r, 0.0)
            w.step(int(3 * w.rate))
    finally:
        w.close()
    print(json.dumps(out))
    return out


def _start_bridge(params: dict, log_path: str | None) -> subprocess.Popen:
    cmd = ["rosrun", "tms_sim", "tms_sim_bridge", "__name:=tms_sim_bridge_bench"]
    cmd += [f"_{k}:={v}" for k, v in params.items()]
    out = open(log_path, "ab") if log_path else subprocess.DEVNULL  # noqa: SIM115
    return subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (Linux /proc), 0 if unknown."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return 0.0


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)


def _rospy():
    import rospy

    if not rospy.core.is_initialized():
        rospy.init_node("tms_sim_bench", anonymous=True, disable_signals=True)
    return rospy


def bench_bridge(seconds: float = 10.0, scenario: str = "default", topics: str = "all",
                 log_path: str | None = None, params: dict | None = None) -> dict:
    """RTF of the bridge in fast mode with its topics subscribed by raw subscribers in this
    process (which do not deserialize). topics "all": /clock, VICON, odometry, joint states, /tf,
    objects; "system": what the ROS-TMS nodes subscribe (no /tf). Both robots drive to and fro
    the whole time. Extra bridge parameters in `params`. Needs a running master."""
    from geometry_msgs.msg import Twist

    from tms_msg_sim.msg import SimStatus

    rospy = _rospy()
    counts: dict[str, int] = {}
    lock = threading.Lock()

    def counter(topic):
        def cb(_msg):
            with lock:
                counts[topic] = counts.get(topic, 0) + 1
        return cb

    if topics not in ("all", "system"):
        raise ValueError(f"topics must be 'all' or 'system', got {topics!r}")
    robots = ("smartpal5_1", "kxp")
    names = ["/clock", "/tms_sim/objects"] + (["/tf"] if topics == "all" else [])
    names += [f"/vicon/{s}/{s}" for s in (*robots, "wagon", "person_1")]
    names += [f"/{r}/{k}" for r in robots for k in ("odom", "joint_states")]
    subs = [rospy.Subscriber(t, rospy.AnyMsg, counter(t), queue_size=1000) for t in names]
    status: list = []
    subs.append(rospy.Subscriber("/tms_sim/status", SimStatus, status.append, queue_size=10))
    proc = _start_bridge({"realtime": "false", "scenario": scenario, "cmd_timeout": 5.0,
                          **(params or {})}, log_path)
    pubs = {r: rospy.Publisher(f"/{r}/cmd_vel", Twist, queue_size=1) for r in robots}
    try:
        deadline = time.monotonic() + 30
        while not status and time.monotonic() < deadline:
            time.sleep(0.05)
        if not status:
            raise RuntimeError("the bridge did not publish /tms_sim/status within 30 s")
        time.sleep(1.0)  # connections settle
        cmd = Twist()
        with lock:
            counts.clear()
        s0, t0, cpu0 = status[-1], time.monotonic(), _cpu_seconds(proc.pid)
        while time.monotonic() - t0 < seconds:
            sign = 1.0 if int(status[-1].sim_time) % 2 == 0 else -1.0  # to and fro, turning
            cmd.linear.x, cmd.angular.z = 0.2 * sign, 0.3 * sign
            for p in pubs.values():
                p.publish(cmd)
            time.sleep(0.05)
        s1, wall = status[-1], time.monotonic() - t0
        cpu = _cpu_seconds(proc.pid) - cpu0
        with lock:
            got = dict(counts)
    finally:
        for s in subs:
            s.unregister()
        for p in pubs.values():
            p.unregister()
        _stop(proc)
    sim = s1.sim_time - s0.sim_time
    out = {"what": f"tms_sim bridge, fast mode, {topics} topics subscribed", "scenario": scenario,
           "rtf": round(sim / (s1.wall_time - s0.wall_time), 2) if s1 is not s0 else 0.0,
           "steps_per_s": round((s1.steps - s0.steps) / (s1.wall_time - s0.wall_time))
           if s1 is not s0 else 0,
           # sim seconds per CPU second of the bridge: its RTF with a core to itself
           "rtf_per_cpu": round(sim / cpu, 2) if cpu > 0 else 0.0,
           "bridge_cpu_share": round(cpu / wall, 2),
           "msgs_per_s": round(sum(got.values()) / wall),
           "vicon_per_sim_s": round(got.get("/vicon/kxp/kxp", 0) / sim, 1) if sim > 0 else 0,
           "contact_events": s1.contact_events}
    print(json.dumps(out))
    return out


def bench_fleet(seconds: float = 10.0, n: int = 20, realtime: bool = False,
                max_rtf: float = 0.0, log_path: str | None = None,
                params: dict | None = None) -> dict:
    """RTF of the bridge carrying the scenario fleet_<n> (its own rates: physics 100 Hz, VICON
    and odometry 25 Hz), every base driving to and fro and turning, with what the fleet's
    nodes subscribe (each base's VICON and odometry, /clock) subscribed here, raw. Fast mode
    (capped at ``max_rtf``, 0 = flat out) or real time. Needs a running master."""
    from geometry_msgs.msg import Twist

    from tms_msg_sim.msg import SimStatus
    from tms_sim.spec import load_scenario

    rospy = _rospy()
    scenario = f"fleet_{n}"
    robots = list(load_scenario(scenario).robots)
    counts = {"vicon": 0, "odom": 0}
    lock = threading.Lock()

    def counter(kind):
        def cb(_msg):
            with lock:
                counts[kind] += 1
        return cb

    subs = [rospy.Subscriber(f"/vicon/{r}/{r}", rospy.AnyMsg, counter("vicon"), queue_size=100)
            for r in robots]
    subs += [rospy.Subscriber(f"/{r}/odom", rospy.AnyMsg, counter("odom"), queue_size=100)
             for r in robots]
    subs.append(rospy.Subscriber("/clock", rospy.AnyMsg, lambda _m: None, queue_size=10))
    status: list = []
    subs.append(rospy.Subscriber("/tms_sim/status", SimStatus, status.append, queue_size=10))
    proc = _start_bridge({"realtime": "true" if realtime else "false", "scenario": scenario,
                          "cmd_timeout": 5.0, "max_rtf": max_rtf, **(params or {})}, log_path)
    pubs = {r: rospy.Publisher(f"/{r}/cmd_vel", Twist, queue_size=1) for r in robots}
    try:
        deadline = time.monotonic() + 60
        while not status and time.monotonic() < deadline:
            time.sleep(0.05)
        if not status:
            raise RuntimeError("the bridge did not publish /tms_sim/status within 60 s")
        time.sleep(1.5)  # connections settle
        cmd = Twist()
        with lock:
            counts.update(vicon=0, odom=0)
        s0, t0, cpu0 = status[-1], time.monotonic(), _cpu_seconds(proc.pid)
        while time.monotonic() - t0 < seconds:
            sign = 1.0 if int(status[-1].sim_time / 2) % 2 == 0 else -1.0  # to and fro
            cmd.linear.x, cmd.angular.z = 0.3 * sign, 0.4 * sign
            for p in pubs.values():
                p.publish(cmd)
            time.sleep(0.05)
        s1, wall = status[-1], time.monotonic() - t0
        cpu = _cpu_seconds(proc.pid) - cpu0
        with lock:
            got = dict(counts)
    finally:
        for sub in subs:
            sub.unregister()
        for p in pubs.values():
            p.unregister()
        _stop(proc)
    sim = s1.sim_time - s0.sim_time
    swall = s1.wall_time - s0.wall_time
    out = {"what": f"tms_sim bridge, {n} bases, {'real time' if realtime else 'fast mode'}"
                   + (f" (max_rtf {max_rtf:g})" if max_rtf and not realtime else ""),
           "scenario": scenario, "rtf": round(sim / swall, 2) if swall > 0 else 0.0,
           "rtf_per_cpu": round(sim / cpu, 2) if cpu > 0 else 0.0,
           "bridge_cpu_share": round(cpu / wall, 2),
           "msgs_per_s": round(sum(got.values()) / wall),
           "vicon_per_sim_s": round(got["vicon"] / sim / n, 1) if sim > 0 else 0.0,
           "contact_events": s1.contact_events}
    print(json.dumps(out))
    return out


def _baseline_jitter(seconds: float, rate: float = 100.0) -> float:
    """p99 lateness [ms] of a bare sleep-until loop at `rate` in this process: what the machine
    itself allows (a busy shared machine wakes sleepers late by tens of ms)."""
    late = []
    t0 = time.monotonic()
    for k in range(1, int(seconds * rate) + 1):
        due = t0 + k / rate
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        late.append((time.monotonic() - due) * 1000)
    late.sort()
    return round(late[min(len(late) - 1, int(0.99 * len(late)))], 3)


def bench_jitter(seconds: float = 10.0, subject: str = "smartpal5_1", scenario: str = "default",
                 log_path: str | None = None, params: dict | None = None) -> dict:
    """Inter-arrival jitter of one VICON topic in real-time mode, measured in this subscriber
    (|interval - 1/vicon_rate|, wall clock), next to the machine's own wake-up lateness (a bare
    100 Hz sleep loop, `baseline_p99_ms`). Needs a running master; run on a quiet machine."""
    from geometry_msgs.msg import TransformStamped

    rospy = _rospy()
    baseline = _baseline_jitter(min(3.0, seconds))
    arrivals: list[float] = []
    stamps: list[float] = []

    def cb(msg):
        arrivals.append(time.monotonic())
        stamps.append(msg.header.stamp.to_sec())

    proc = _start_bridge({"realtime": "true", "scenario": scenario, **(params or {})}, log_path)
    sub = rospy.Subscriber(f"/vicon/{subject}/{subject}", TransformStamped, cb,
                           queue_size=1000, tcp_nodelay=True)
    try:
        deadline = time.monotonic() + 30
        while len(arrivals) < 10 and time.monotonic() < deadline:
            time.sleep(0.05)
        if len(arrivals) < 10:
            raise RuntimeError(f"no VICON frames on /vicon/{subject}/{subject} within 30 s")
        time.sleep(1.0)
        n0 = len(arrivals)
        time.sleep(seconds)
        a, s = arrivals[n0:], stamps[n0:]
    finally:
        sub.unregister()
        _stop(proc)
    gaps = sorted(b - c for b, c in zip(a[1:], a[:-1], strict=True))
    period = sorted(b - c for b, c in zip(s[1:], s[:-1], strict=True))[len(s) // 2]
    jit = sorted(abs(g - period) * 1000 for g in gaps)

    def pct(p):
        return round(jit[min(len(jit) - 1, int(math.ceil(p / 100 * len(jit))) - 1)], 3)

    out = {"what": f"VICON /vicon/{subject}/{subject}, real-time mode", "frames": len(a),
           "rate_hz": round((len(a) - 1) / (a[-1] - a[0]), 2) if len(a) > 1 else 0.0,
           "jitter_p50_ms": pct(50), "jitter_p99_ms": pct(99), "jitter_max_ms": pct(100),
           "baseline_p99_ms": baseline,
           "missing_frames": int(round((s[-1] - s[0]) / period)) + 1 - len(s) if s else 0}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "core"
    secs = float(sys.argv[2]) if len(sys.argv) > 2 else None
    fn = {"core": bench_core, "bridge": bench_bridge, "jitter": bench_jitter,
          "fleet": bench_fleet}.get(what)
    if fn is None:
        sys.exit("usage: python -m tms_sim.bench core|bridge|jitter [seconds] | "
                 f"fleet [seconds [N [fast|realtime]]] (got {what!r})")
    kw = {"seconds": secs} if secs else {}
    if what == "bridge" and len(sys.argv) > 3:
        kw["topics"] = sys.argv[3]
    if what == "fleet" and len(sys.argv) > 3:
        kw["n"] = int(sys.argv[3])
    if what == "fleet" and len(sys.argv) > 4:
        kw["realtime"] = sys.argv[4] == "realtime"
    fn(**kw)
