"""Python bringup of ROS-TMS, built on roslaunch's Python API.

``rosrun tms_bringup bringup [--sim] [--scenario X] [--db PATH] [--artifact-dir DIR]
[--bag-dir DIR | --no-record] [--launch FILE] [name:=value ...]`` starts what ``tms_ts.launch``
(or with ``--sim`` ``tms_sim.launch``) starts, waits until the services answer, prints
``tms_bringup: ready`` and runs until Ctrl-C or until a required node dies.

Every bringup records its run with Debian's ``rosbag record`` into ``<bag dir>/<start
time>_<scenario>.bag`` (default bag dir ``$TMS_BAGS_DIR``, else ``~/.ros/tms_bags``), and passes
``record:=false`` to the launch file (whose recorder node, :mod:`tms_bringup.recorder_node`, is
for ``roslaunch``; it would record the run twice). Order:
repair the ``.bag.active`` files a crash left in the bag dir; a master (if none runs); the
recorder, subscribed to the run's topics by explicit name; the nodes, with the simulator held
before its first step; once the recorder is connected to every publisher, the simulator starts.
A stop closes the nodes first, then the bag.

While the system runs the bringup watches the ROS master (its pid and ``/run_id``, a bounded
XML-RPC look every 0.5 s). rospy nodes do not register again with a master that restarted, so
when the master restarts (or, if the bringup started it, dies: then the bringup starts a new one)
the bringup says so and starts the system's nodes again on it (with a new recorder and bag); the
DB and the scheduler's journal carry the runs over (queued runs continue, running ones end
``aborted`` "scheduler restarted"), and it prints ``tms_bringup: ready`` again. A master that is
not the bringup's and stays away longer than ``--master-wait`` ends the bringup (exit 1) with a
message saying to start it again.
"""
from __future__ import annotations

import argparse
import http.client
import os
import sys
import time
import xmlrpc.client
from pathlib import Path

import rosgraph
import roslaunch
import roslaunch.parent
import roslaunch.rlutil

from tms_bringup.graph import bounded_proxy, forget_stale_nodes

READY_SERVICES = {
    "tms_ts.launch": ("/tms_db_reader", "/tms_ts_master"),
    "tms_sim.launch": ("/tms_db_reader", "/tms_ts_master", "/rp_cmd", "/tms_sim/render",
                       "/smartpal5_1/rc_robot_control", "/kxp/tms_rc_pmove"),
}
# (entity id, sensor) pairs the DB must hold before the simulated system is ready: the robots'
# VICON poses and the objects seen by the intelligent cabinet
READY_SENSED = {"tms_sim.launch": ((2002, 3001), (2006, 3001), (1001, 3001), (7001, 3002))}


def wait_for_sensed(pairs: tuple[tuple[int, int], ...], timeout: float) -> list[str]:
    """Wait (bounded) until the DB holds current data of each (id, sensor); return the rest."""
    import rospy

    from tms_msg_db.msg import Tmsdb
    from tms_msg_db.srv import TmsdbGetData

    reader = rospy.ServiceProxy("/tms_db_reader", TmsdbGetData)
    deadline = time.monotonic() + timeout
    missing = [f"{i} (sensor {s})" for i, s in pairs]
    while missing and time.monotonic() < deadline:
        missing = []
        for entity, sensor in pairs:
            try:
                rows = reader(Tmsdb(id=entity, sensor=sensor)).tmsdb
            except (rospy.ServiceException, OSError):
                rows = []
            if not rows:
                missing.append(f"{entity} (sensor {sensor})")
        if missing:
            time.sleep(0.1)
    return missing


def _wait_registered(names, lookup: str, timeout: float) -> list[str]:
    """Wait (bounded) until the master knows every name (``lookup``: its lookupService or
    lookupNode); return the missing ones."""
    master = rosgraph.Master("/tms_bringup")
    find = getattr(master, lookup)
    deadline = time.monotonic() + timeout
    missing = list(names)
    while missing and time.monotonic() < deadline:
        still = []
        for name in missing:
            try:
                find(name)
            except (rosgraph.MasterError, OSError):
                still.append(name)
        missing = still
        if missing:
            time.sleep(0.05)
    return missing


def wait_for_services(names: tuple[str, ...], timeout: float) -> list[str]:
    """Wait (bounded) until every service in ``names`` is registered; return the missing ones."""
    return _wait_registered(names, "lookupService", timeout)


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="bringup", description=__doc__.splitlines()[0])
    p.add_argument("--db", default="", help="SQLite file of the database")
    p.add_argument("--db-url", default="",
                   help="database URL instead (postgresql://user@host:port/db, sqlite:///path)")
    p.add_argument("--artifact-dir", default="", help="where each run's script is saved")
    p.add_argument("--launch", default="tms_ts.launch", help="launch file of tms_bringup")
    p.add_argument("--sim", action="store_true", help="the whole simulated system (tms_sim.launch)")
    p.add_argument("--scenario", default="", help="scenario of the simulated room (with --sim)")
    p.add_argument("--fast", action="store_true",
                   help="simulate as fast as the machine allows instead of in real time")
    p.add_argument("--bag-dir", default="",
                   help="folder of the run's bag (default $TMS_BAGS_DIR or ~/.ros/tms_bags)")
    p.add_argument("--no-record", action="store_true", help="do not record a bag")
    p.add_argument("--timeout", type=float, default=30.0,
                   help="seconds to wait for the services before giving up")
    p.add_argument("--master-wait", type=float, default=60.0,
                   help="seconds to wait for a master (not started by the bringup) that stopped "
                        "answering before giving up")
    p.add_argument("launch_args", nargs="*", help="extra launch arguments, name:=value")
    return p.parse_args(argv)


HOLD_PARAM = "/tms_bringup/hold_sim"


def default_bag_dir() -> Path:
    env = os.environ.get("TMS_BAGS_DIR")
    return Path(env) if env else Path(os.path.expanduser("~/.ros/tms_bags"))


def wait_for_nodes(names: list[str], timeout: float) -> list[str]:
    """Wait (bounded) until every node in ``names`` is registered; return the missing ones."""
    return _wait_registered(names, "lookupNode", timeout)


class BringupError(RuntimeError):
    """A step of bringing the system up failed; the message says which."""


MASTER_POLL = 0.5  # wall s between looks at the master
MASTER_CALL_TIMEOUT = 2.0  # wall s one look may take (a busy master is not a dead one)


class MasterWatch:
    """Who the master at ``uri`` is: its pid and ``/run_id``, so that a restart shows."""

    def __init__(self, uri: str, timeout: float = MASTER_CALL_TIMEOUT) -> None:
        self.uri, self.timeout = uri, timeout

    def identity(self) -> tuple[int, str] | None:
        """(pid, /run_id or '') of the master, or None if it does not answer within the bound."""
        proxy = bounded_proxy(self.uri, self.timeout)
        try:
            code, _, pid = proxy.getPid("/tms_bringup")
            if code != 1:
                return None
            code, _, run_id = proxy.getParam("/tms_bringup", "/run_id")
            return int(pid), str(run_id) if code == 1 else ""
        except (OSError, xmlrpc.client.Error, http.client.HTTPException, ValueError):
            return None


def describe_master(identity: tuple[int, str]) -> str:
    """run_id X (or pid N when the master has no /run_id, e.g. a bare ``rosmaster``)."""
    pid, run_id = identity
    return f"run_id {run_id}" if run_id else f"pid {pid}"


def start_core(uuid: str):
    """A master (roslaunch's core: rosmaster and rosout) started by the bringup."""
    core = roslaunch.parent.ROSLaunchParent(uuid, [], is_core=True)
    core.start()
    return core


def core_alive(core) -> bool:
    """Whether the bringup's own core still runs (its master is required: when it dies the
    core's process monitor ends)."""
    runner = getattr(core, "runner", None)
    return runner is not None and bool(runner.spin_once())


class System:
    """The nodes of one launch (and the recorder of their bag) on the current master.

    :meth:`start` brings them up and waits until they are ready; :meth:`stop` takes them down;
    after a master restart the bringup calls both again (rospy nodes do not register again).
    """

    def __init__(self, args: argparse.Namespace, launch_file: str, launch_args: list[str],
                 world: dict | None, bag_dir: Path | None) -> None:
        self.args, self.launch_file, self.world, self.bag_dir = args, launch_file, world, bag_dir
        self.sim = args.launch == "tms_sim.launch"
        self.launch_args = list(launch_args)
        if self.sim and bag_dir is not None:
            self.launch_args.append(f"hold_param:={HOLD_PARAM}")
        self.parent = None
        self.recorder = None

    def start(self, uuid: str) -> None:
        """Recorder, nodes, services and sensed data up, then ``tms_bringup: ready``;
        BringupError saying what did not come up."""
        from tms_bringup import recording

        args, timeout = self.args, self.args.timeout
        master = rosgraph.Master("/tms_bringup")
        stale = forget_stale_nodes(master)  # else a new node of that name can shut another down
        if stale:
            print(f"bringup: dropped the registrations of dead nodes: {', '.join(stale)}",
                  flush=True)
        if self.sim:
            from tms_sim.restart import CLOCK_PARAM

            # before the recorder starts: its bag then runs on sim time, like the nodes
            master.setParam("/use_sim_time", True)
            if master.hasParam(CLOCK_PARAM):  # a fresh system's clock starts at 0
                master.deleteParam(CLOCK_PARAM)
        if self.bag_dir is not None:
            label = self.world["scenario"] if self.world else Path(args.launch).stem
            try:
                self.recorder = recording.Recorder(
                    self.bag_dir / recording.bag_name(time.time(), label),
                    recording.record_topics(self.world))
                self.recorder.start()
            except (OSError, ValueError, RuntimeError) as exc:  # e.g. that bag exists already
                self.recorder = None
                raise BringupError(f"cannot record: {exc}") from None
            missing = self.recorder.wait_subscribed(timeout)
            if missing:
                raise BringupError(f"the recorder did not subscribe within {timeout:g} s to: "
                                   f"{', '.join(missing)}")
            if self.sim:
                master.setParam(HOLD_PARAM, True)
        self.parent = roslaunch.parent.ROSLaunchParent(
            uuid, [(self.launch_file, self.launch_args)])
        self.parent.start()
        missing = wait_for_services(READY_SERVICES.get(args.launch, ()), timeout)
        if missing:
            raise BringupError(f"services not up within {timeout:g} s: {', '.join(missing)}")
        if self.recorder is not None:
            self._start_recording(master)
        missing = wait_for_sensed(READY_SENSED.get(args.launch, ()), timeout)
        if missing:
            raise BringupError(f"the DB has no sensed data within {timeout:g} s for: "
                               f"{', '.join(missing)}")
        if self.recorder is not None:
            print(f"tms_bringup: recording {self.recorder.bag_path}", flush=True)
            # a recorder that dies mid-run: its bag repaired at once, recording on in <stem>_2.bag
            self.recorder.watch(lambda text: print(f"bringup: {text}", flush=True))
        print("tms_bringup: ready", flush=True)

    def _start_recording(self, master) -> None:
        """Wait until the recorder hears every node; then release the held simulator."""
        timeout, recorder = self.args.timeout, self.recorder
        nodes = [f"/{n.name}" if not n.namespace.strip("/") else
                 f"{n.namespace.rstrip('/')}/{n.name}" for n in self.parent.config.nodes]
        missing = wait_for_nodes(nodes, timeout)
        if missing:
            raise BringupError(f"nodes not registered within {timeout:g} s: "
                               f"{', '.join(missing)}")
        missing = recorder.unconnected(timeout)
        if missing:
            print("bringup: warning: the recorder is not connected to: "
                  f"{', '.join(missing)}; their first messages may be missing", file=sys.stderr)
        if self.sim:
            # the recorder opens its bag once the (held) simulator's clock is valid; its
            # subscriptions are spun from then on
            deadline = time.monotonic() + timeout
            while not recorder.active_path.exists() and time.monotonic() < deadline:
                time.sleep(0.02)
            if not recorder.active_path.exists():
                print(f"bringup: warning: the recorder did not open {recorder.bag_path} "
                      f"within {timeout:g} s", file=sys.stderr)
            time.sleep(0.2)
            master.setParam(HOLD_PARAM, False)

    def spin_once(self) -> bool:
        """One turn of roslaunch's main-thread work; False once its process monitor ended."""
        runner = getattr(self.parent, "runner", None)
        return runner is not None and bool(runner.spin_once())

    def stop(self) -> None:
        """Nodes first, then the bag (its report printed)."""
        if self.parent is not None:
            self.parent.shutdown()
            self.parent = None
        if self.recorder is not None:
            print(f"bringup: {self.recorder.stop().message}", flush=True)
            self.recorder = None


class _LaunchEnded(Exception):
    """roslaunch ended the system (a signal) while the supervisor was about to restart it."""


class Supervisor:
    """Runs the system until its launch ends, starting its nodes again when the master
    restarts (and the master too, if the bringup started it and it died)."""

    def __init__(self, system: System, core, master_wait: float,
                 period: float = MASTER_POLL, watch: MasterWatch | None = None,
                 new_uuid=None) -> None:
        """``watch`` and ``new_uuid()`` (the run id for a relaunch: the master's /run_id, else a
        new one) default to the real master's."""
        self.system, self.core = system, core
        self.master_wait, self.period = master_wait, period
        self.watch = watch or MasterWatch(rosgraph.get_master_uri())
        self.new_uuid = new_uuid or (lambda: roslaunch.rlutil.get_or_generate_uuid(None, False))
        self.restarts = 0

    def run(self) -> int:
        """Until the launch's process monitor ends (0) or the master stays away (1)."""
        try:
            return self._run()
        except _LaunchEnded:
            return 0

    def _run(self) -> int:
        known = self.watch.identity()
        down_since: float | None = None
        next_look = 0.0
        while self.system.spin_once():
            now = time.monotonic()
            if now >= next_look:
                next_look = now + self.period
                seen = self.watch.identity()
                if seen is None and self.core is not None and not core_alive(self.core):
                    self._restart(f"the ROS master the bringup started ({self.watch.uri}) "
                                  "died: starting a new one and the system's nodes again",
                                  new_core=True)
                    known, down_since = self.watch.identity(), None
                elif seen is None:
                    if down_since is None:
                        down_since = now
                        print(f"bringup: the ROS master at {self.watch.uri} does not answer; "
                              f"waiting up to {self.master_wait:g} s for it", flush=True)
                    elif now - down_since > self.master_wait:
                        print(f"bringup: the ROS master at {self.watch.uri} did not come back "
                              f"within {self.master_wait:g} s: the system must be restarted "
                              "(start the bringup again once a master runs)", file=sys.stderr,
                              flush=True)
                        return 1
                elif known is not None and seen != known:
                    self._restart(f"the ROS master restarted ({describe_master(known)} -> "
                                  f"{describe_master(seen)}): restarting the system's nodes",
                                  new_core=False)
                    known, down_since = self.watch.identity(), None
                else:
                    if down_since is not None:
                        print(f"bringup: the ROS master at {self.watch.uri} answers again",
                              flush=True)
                        down_since = None
                    known = known or seen
            time.sleep(0.05)
        return 0

    def _restart(self, why: str, new_core: bool) -> None:
        """Say ``why``; stop the nodes (and the dead core), start them again on the master
        there is now."""
        if not self.system.spin_once():
            raise _LaunchEnded  # e.g. SIGTERM: roslaunch shut everything down meanwhile
        print(f"bringup: {why}", flush=True)
        self.restarts += 1
        self.system.stop()
        if new_core:
            self.core.shutdown()
            self.core = None
            self.core = start_core(self.new_uuid())
        # the launch must carry the new master's /run_id (a bare rosmaster has none: a new one)
        self.system.start(self.new_uuid())


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    bad = [a for a in args.launch_args if ":=" not in a]
    if bad:
        print(f"bringup: launch arguments must be name:=value, got {bad[0]!r}", file=sys.stderr)
        return 2
    from tms_bringup import network

    try:
        print(f"bringup: {network.configure(os.environ)}", flush=True)
    except network.NetworkError as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        return 2
    # the launch files' own recorder would record the run a second time: the bringup records it
    # itself (its recorder is up before any node, and starts again after a master restart)
    launch_args = [*args.launch_args, "record:=false"]
    if args.sim or args.scenario or args.fast:
        args.launch = "tms_sim.launch"
    sim = args.launch == "tms_sim.launch"
    if args.scenario:
        launch_args.append(f"scenario:={args.scenario}")
    if args.fast:
        launch_args.append("realtime:=false")
    if args.db:
        launch_args.append(f"db_path:={args.db}")
    if args.db_url:
        launch_args.append(f"db_url:={args.db_url}")
    if args.artifact_dir:
        launch_args.append(f"artifact_dir:={args.artifact_dir}")
    try:
        launch_file = roslaunch.rlutil.resolve_launch_arguments(["tms_bringup", args.launch])[0]
    except roslaunch.RLException as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        return 2
    world = None
    if sim:
        from tms_sim.describe import describe_scenario
        from tms_sim.spec import SpecError

        try:
            world = describe_scenario(args.scenario or "default")
        except SpecError as exc:
            print(f"bringup: {exc}", file=sys.stderr)
            return 2
    from tms_bringup import recording

    bag_dir = None
    if not args.no_record:
        bag_dir = Path(args.bag_dir) if args.bag_dir else default_bag_dir()
        bag_dir.mkdir(parents=True, exist_ok=True)
        for rep in recording.repair_active(bag_dir):
            print(f"bringup: {rep.message}", flush=True)
    uuid = roslaunch.rlutil.get_or_generate_uuid(None, False)
    roslaunch.configure_logging(uuid)
    system = System(args, launch_file, launch_args, world, bag_dir)
    supervisor = None
    core = None
    try:
        if not rosgraph.is_master_online():
            core = start_core(uuid)
        system.start(uuid)
        supervisor = Supervisor(system, core, args.master_wait)
        return supervisor.run()
    except KeyboardInterrupt:
        pass
    except BringupError as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        return 1
    except roslaunch.RLException as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        return 1
    finally:
        system.stop()
        core = supervisor.core if supervisor is not None else core
        if core is not None:
            core.shutdown()
    return 0
