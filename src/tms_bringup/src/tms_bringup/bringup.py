"""Python bringup of ROS-TMS, built on roslaunch's Python API.

``rosrun tms_bringup bringup [--sim] [--scenario X] [--db PATH] [--artifact-dir DIR]
[--bag-dir DIR | --no-record] [--launch FILE] [name:=value ...]`` starts what ``tms_ts.launch``
(or with ``--sim`` ``tms_sim.launch``) starts, waits until the services answer, prints
``tms_bringup: ready`` and runs until Ctrl-C or until a required node dies.

Every bringup records its run with Debian's ``rosbag record`` into ``<bag dir>/<start
time>_<scenario>.bag`` (default bag dir ``$TMS_BAGS_DIR``, else ``~/.ros/tms_bags``). Order:
repair the ``.bag.active`` files a crash left in the bag dir; a master (if none runs); the
recorder, subscribed to the run's topics by explicit name; the nodes, with the simulator held
before its first step; once the recorder is connected to every publisher, the simulator starts.
A stop closes the nodes first, then the bag.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import rosgraph
import roslaunch
import roslaunch.parent
import roslaunch.rlutil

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
    p.add_argument("launch_args", nargs="*", help="extra launch arguments, name:=value")
    return p.parse_args(argv)


HOLD_PARAM = "/tms_bringup/hold_sim"


def default_bag_dir() -> Path:
    env = os.environ.get("TMS_BAGS_DIR")
    return Path(env) if env else Path(os.path.expanduser("~/.ros/tms_bags"))


def wait_for_nodes(names: list[str], timeout: float) -> list[str]:
    """Wait (bounded) until every node in ``names`` is registered; return the missing ones."""
    return _wait_registered(names, "lookupNode", timeout)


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
    launch_args = list(args.launch_args)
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

    bag_dir = Path(args.bag_dir) if args.bag_dir else default_bag_dir()
    if not args.no_record:
        bag_dir.mkdir(parents=True, exist_ok=True)
        for rep in recording.repair_active(bag_dir):
            print(f"bringup: {rep.message}", flush=True)
    uuid = roslaunch.rlutil.get_or_generate_uuid(None, False)
    roslaunch.configure_logging(uuid)
    core = None
    recorder = None
    parent = None
    try:
        if not rosgraph.is_master_online():
            core = roslaunch.parent.ROSLaunchParent(uuid, [], is_core=True)
            core.start()
        master = rosgraph.Master("/tms_bringup")
        if sim:
            # before the recorder starts: its bag then runs on sim time, like the nodes
            master.setParam("/use_sim_time", True)
        if not args.no_record:
            label = world["scenario"] if world else Path(args.launch).stem
            try:
                recorder = recording.Recorder(bag_dir / recording.bag_name(time.time(), label),
                                              recording.record_topics(world))
                recorder.start()
            except (OSError, ValueError, RuntimeError) as exc:  # e.g. that bag exists already
                print(f"bringup: cannot record: {exc}", file=sys.stderr)
                recorder = None
                return 1
            missing = recorder.wait_subscribed(args.timeout)
            if missing:
                print(f"bringup: the recorder did not subscribe within {args.timeout:g} s to: "
                      f"{', '.join(missing)}", file=sys.stderr)
                return 1
            if sim:
                master.setParam(HOLD_PARAM, True)
                launch_args.append(f"hold_param:={HOLD_PARAM}")
        parent = roslaunch.parent.ROSLaunchParent(uuid, [(launch_file, launch_args)])
        parent.start()
        missing = wait_for_services(READY_SERVICES.get(args.launch, ()), args.timeout)
        if missing:
            print(f"bringup: services not up within {args.timeout:g} s: {', '.join(missing)}",
                  file=sys.stderr)
            return 1
        if recorder is not None:
            nodes = [f"/{n.name}" if not n.namespace.strip("/") else
                     f"{n.namespace.rstrip('/')}/{n.name}" for n in parent.config.nodes]
            missing = wait_for_nodes(nodes, args.timeout)
            if missing:
                print(f"bringup: nodes not registered within {args.timeout:g} s: "
                      f"{', '.join(missing)}", file=sys.stderr)
                return 1
            missing = recorder.unconnected(args.timeout)
            if missing:
                print("bringup: warning: the recorder is not connected to: "
                      f"{', '.join(missing)}; their first messages may be missing",
                      file=sys.stderr)
            if sim:
                # the recorder opens its bag once the (held) simulator's clock is valid; its
                # subscriptions are spun from then on
                deadline = time.monotonic() + args.timeout
                while not recorder.active_path.exists() and time.monotonic() < deadline:
                    time.sleep(0.02)
                if not recorder.active_path.exists():
                    print(f"bringup: warning: the recorder did not open {recorder.bag_path} "
                          f"within {args.timeout:g} s", file=sys.stderr)
                time.sleep(0.2)
                master.setParam(HOLD_PARAM, False)
        missing = wait_for_sensed(READY_SENSED.get(args.launch, ()), args.timeout)
        if missing:
            print(f"bringup: the DB has no sensed data within {args.timeout:g} s for: "
                  f"{', '.join(missing)}", file=sys.stderr)
            return 1
        if recorder is not None:
            print(f"tms_bringup: recording {recorder.bag_path}", flush=True)
        print("tms_bringup: ready", flush=True)
        parent.spin()
    except KeyboardInterrupt:
        pass
    except roslaunch.RLException as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        return 1
    finally:
        if parent is not None:
            parent.shutdown()
        if recorder is not None:
            print(f"bringup: {recorder.stop().message}", flush=True)
        if core is not None:
            core.shutdown()
    return 0
