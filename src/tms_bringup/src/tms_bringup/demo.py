"""The paper's fetch experiments (§4.2) in simulation: ``rosrun tms_bringup demo``.

For each experiment: bring the whole simulated system up with the experiment's scenario (the
Python bringup, on a master of the demo's own), ask ``tms_ts_master`` for get_object (8001) with
the robot, the chipstar and the user, print each subtask's progress, and summarise outcome, how
long the run took in sim and wall time (the scheduler's figures from the run's final status, the
same as the status message, ``rosrun tms_ur history`` and the report), distance driven and where
the chipstar ended up. Each experiment's bringup
records a bag into the demo's folder; at the end the report of both bags is written (HTML and PNG
figures, tms_bringup.report) and its path printed. Exits 0 only when every experiment succeeded
and its bag and the report were written.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from tms_ts.clocks import WALL, seconds, span


@dataclass(frozen=True)
class Experiment:
    title: str
    scenario: str
    task_id: int
    robot_id: int
    robot: str
    object_id: int
    user_id: int


EXPERIMENTS = (
    Experiment("SmartPal V brings the chipstar from the shelf", "smartpal_fetch", 8001, 2002,
               "smartpal5_1", 7001, 1001),
    Experiment("KXP brings the chipstar from the table", "kxp_fetch", 8001, 2006, "kxp", 7001,
               1001),
)


@dataclass
class Result:
    experiment: Experiment
    outcome: str = "not run"
    message: str = ""
    # the run's duration from its final status: ROS time (sim time when sim) and wall clock
    sim_time: float = 0.0
    wall_time: float = 0.0
    sim: bool = True
    distance: float = 0.0
    path_length: float | None = None  # from the bag: the robot's VICON track during the run
    handed_over: str = ""
    bag: str = ""
    run_id: int = 0
    lines: list[str] = field(default_factory=list)


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Follow:
    """Follows /clock, the robot's odometry, the run's status and the objects during a run."""

    def __init__(self, rospy, robot: str) -> None:
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock

        from tms_msg_sim.msg import ObjectStates
        from tms_msg_ts.msg import SubtaskEvent, TaskStatus
        from tms_ur.cli import RunTracker

        self.tracker_cls = RunTracker
        self.tracker = None
        self.final = None  # the run's final TaskStatus: its duration on both clocks
        self.sim_now = 0.0
        self.distance = 0.0
        self._last_xy = None
        self.objects = None
        self.done = threading.Event()
        self.lock = threading.Lock()
        self.pending: list = []
        self.subs = [
            rospy.Subscriber("/clock", Clock, self._clock, queue_size=10),
            rospy.Subscriber(f"/{robot}/odom", Odometry, self._odom, queue_size=100),
            rospy.Subscriber("/tms_sim/objects", ObjectStates, self._objects, queue_size=2),
            rospy.Subscriber("/tms_ts/task_status", TaskStatus, self._status, queue_size=100),
            rospy.Subscriber("/tms_ts/subtask_event", SubtaskEvent, self._event, queue_size=100),
        ]

    def follow(self, run_id: int) -> None:
        with self.lock:
            self.tracker = self.tracker_cls(run_id, sim=True)  # the demo runs the simulator
            for kind, msg in self.pending:
                self._feed(kind, msg)
            self.pending.clear()

    def _feed(self, kind: str, msg) -> None:
        line = self.tracker.on_status(msg) if kind == "s" else self.tracker.on_event(msg)
        if line:
            print(f"    {line}", flush=True)
        if kind == "s" and line and self.tracker.outcome is not None:
            self.final = msg
        if self.tracker.outcome is not None:
            self.done.set()

    def _status(self, msg) -> None:
        self._queue_or_feed("s", msg)

    def _event(self, msg) -> None:
        self._queue_or_feed("e", msg)

    def _queue_or_feed(self, kind, msg) -> None:
        with self.lock:
            if self.tracker is None:
                self.pending.append((kind, msg))
            else:
                self._feed(kind, msg)

    def _clock(self, msg) -> None:
        self.sim_now = msg.clock.to_sec()

    def _odom(self, msg) -> None:
        p = msg.pose.pose.position
        if self._last_xy is not None:
            self.distance += math.hypot(p.x - self._last_xy[0], p.y - self._last_xy[1])
        self._last_xy = (p.x, p.y)

    def _objects(self, msg) -> None:
        self.objects = msg

    def close(self) -> None:
        for sub in self.subs:
            sub.unregister()


def run_experiment(rospy, exp: Experiment, run_dir: Path, fast: bool,
                   timeout: float) -> Result:
    from tms_msg_ts.srv import ts_req

    result = Result(exp)
    log = run_dir / f"{exp.scenario}_bringup.log"
    cmd = ["rosrun", "tms_bringup", "bringup", "--scenario", exp.scenario,
           "--db", str(run_dir / f"{exp.scenario}_db.sqlite"), "--artifact-dir", str(run_dir),
           "--bag-dir", str(run_dir), "--timeout", "60"]
    if fast:
        cmd.append("--fast")
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    follow = None
    try:
        deadline = time.monotonic() + 90
        while "tms_bringup: ready" not in log.read_text(errors="replace"):
            if proc.poll() is not None or time.monotonic() > deadline:
                result.outcome = "failed to start"
                result.message = log.read_text(errors="replace")[-1500:]
                return result
            time.sleep(0.1)
        follow = Follow(rospy, exp.robot)
        time.sleep(0.5)  # let the subscriptions connect before the run starts
        wall0, sim0 = time.monotonic(), follow.sim_now
        resp = rospy.ServiceProxy("/tms_ts_master", ts_req)(
            task_id=exp.task_id, robot_id=exp.robot_id, object_id=exp.object_id,
            user_id=exp.user_id)
        if resp.result != 1:
            result.outcome, result.message = "rejected", resp.message
            return result
        print(f"    {resp.message}", flush=True)
        follow.follow(resp.run_id)
        if not follow.done.wait(timeout):
            result.outcome, result.message = "timed out", f"no end within {timeout:g} s wall"
            return result
        result.outcome = follow.tracker.outcome
        result.message = follow.tracker.reason
        if follow.final is not None:  # the scheduler's figures, as history and the report give
            result.sim_time, result.wall_time = follow.final.duration, follow.final.wall_duration
            result.sim = bool(follow.final.sim_time)
        else:  # measured here (request to end): only if the final status did not say
            result.wall_time, result.sim_time = time.monotonic() - wall0, follow.sim_now - sim0
        result.distance = follow.distance
        result.run_id = resp.run_id
        result.handed_over = handed_over(follow.objects, exp)
        return result
    finally:
        if follow is not None:
            follow.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(45)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
        result.bag = recorded_bag(log)


def bag_path_length(bag: Path, run_id: int) -> float | None:
    """The run's path length as the report computes it (None if the bag cannot tell)."""
    from tms_bringup.bagdata import BagError, read_bag
    from tms_bringup.metrics import run_summaries

    try:
        run = read_bag(bag)
    except BagError:
        return None
    for s in run_summaries(run.statuses, run.events, run.vicon, run.world):
        if s.run_id == run_id:
            return s.path_length
    return None


def _metres(value: float | None) -> str:
    return "unknown" if value is None else f"{value:.2f} m"


def summary_line(r: Result) -> str:
    """A succeeded experiment in one line: its run's duration on both clocks, distance, object."""
    return (f"run {r.run_id} took {span(r.sim_time, r.wall_time, r.sim)}, driven "
            f"{_metres(r.path_length)} (VICON, from the bag; odometry {r.distance:.2f} m); "
            f"{r.handed_over}")


def recorded_bag(log: Path) -> str:
    """The bag a bringup recorded, from its log ("" if it recorded none)."""
    for line in log.read_text(errors="replace").splitlines():
        if line.startswith("tms_bringup: recording "):
            return line.split("tms_bringup: recording ", 1)[1].strip()
    return ""


def handed_over(objects, exp: Experiment) -> str:
    """Where the object is at the end, as the simulator sees it (ground truth)."""
    if objects is None:
        return "unknown"
    for obj in objects.objects:
        if obj.id == exp.object_id:
            p = obj.pose.position
            where = f"held by {obj.held_by}" if obj.held_by else (
                f"on furniture {obj.furniture_id}" if obj.furniture_id else "free")
            return f"{obj.name} at ({p.x:.2f}, {p.y:.2f}, {p.z:.2f}) m, {where}"
    return "not in the world"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="demo", description=__doc__.splitlines()[0])
    p.add_argument("--realtime", action="store_true", help="simulate in real time (default: fast)")
    p.add_argument("--only", choices=[e.scenario for e in EXPERIMENTS], action="append",
                   help="run only this experiment (repeatable)")
    p.add_argument("--out", default=os.environ.get("TMS_BAGS_DIR", "bags"),
                   help="folder for the run's artefacts")
    p.add_argument("--timeout", type=float, default=600.0, help="wall seconds per experiment")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)

    run_dir = Path(args.out) / (time.strftime("%Y%m%d-%H%M%S") + "_demo")
    run_dir.mkdir(parents=True, exist_ok=True)
    port = free_port()
    os.environ["ROS_MASTER_URI"] = f"http://127.0.0.1:{port}"
    from tms_bringup import network

    print(f"demo: {network.configure(os.environ)}", flush=True)  # the master is on loopback
    master = subprocess.Popen(["roscore", "-p", str(port)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    results: list[Result] = []
    try:
        import rosgraph

        deadline = time.monotonic() + 20
        while not rosgraph.is_master_online():
            if time.monotonic() > deadline:
                print("demo: roscore did not start", file=sys.stderr)
                return 1
            time.sleep(0.1)
        import rospy

        rospy.init_node("tms_demo", anonymous=True, disable_signals=True)
        print(f"demo: master {os.environ['ROS_MASTER_URI']}, artefacts in {run_dir}", flush=True)
        for exp in EXPERIMENTS:
            if args.only and exp.scenario not in args.only:
                continue
            print(f"\n== {exp.title} (scenario {exp.scenario}, robot {exp.robot_id}) ==",
                  flush=True)
            results.append(run_experiment(rospy, exp, run_dir, not args.realtime, args.timeout))
    finally:
        os.killpg(master.pid, signal.SIGINT)
        try:
            master.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(master.pid, signal.SIGKILL)
    for r in results:
        if r.bag and r.run_id:
            r.path_length = bag_path_length(Path(r.bag), r.run_id)
    print("\n== summary ==")
    for r in results:
        print(f"{r.experiment.title}: {r.outcome}"
              + (f" - {r.message}" if r.message and r.outcome != 'succeeded' else ""))
        if r.outcome == "succeeded":
            print(f"    {summary_line(r)}")
        print(f"    bag: {r.bag or 'none recorded'}")
    ok = bool(results) and all(r.outcome == "succeeded" for r in results)
    bags = [Path(r.bag) for r in results if r.bag and Path(r.bag).is_file()]
    report_ok = False
    if bags:
        from tms_bringup.bagdata import BagError
        from tms_bringup.report import build_report

        t0 = time.monotonic()
        try:
            index = build_report(bags, run_dir / "report")
            report_ok = True
            print(f"demo: report {index} (built in "
                  f"{seconds(time.monotonic() - t0, WALL)})")
        except (BagError, OSError) as exc:
            print(f"demo: no report: {exc}", file=sys.stderr)
    ok = ok and report_ok and len(bags) == len(results)
    print("demo: " + ("both experiments succeeded" if ok else "FAILED"))
    return 0 if ok else 1
