"""Python bringup of ROS-TMS, built on roslaunch's Python API.

``rosrun tms_bringup bringup [--db PATH] [--artifact-dir DIR] [--launch FILE] [name:=value ...]``
starts what ``tms_ts.launch`` starts (a master too, if none is running), waits until the
services answer, prints ``tms_bringup: ready`` and runs until Ctrl-C or until a required node
dies.
"""
from __future__ import annotations

import argparse
import sys
import time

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


def wait_for_services(names: tuple[str, ...], timeout: float) -> list[str]:
    """Wait (bounded) until every service in ``names`` is registered; return the missing ones."""
    master = rosgraph.Master("/tms_bringup")
    deadline = time.monotonic() + timeout
    missing = list(names)
    while missing and time.monotonic() < deadline:
        still = []
        for name in missing:
            try:
                master.lookupService(name)
            except (rosgraph.MasterError, OSError):
                still.append(name)
        missing = still
        if missing:
            time.sleep(0.05)
    return missing


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="bringup", description=__doc__.splitlines()[0])
    p.add_argument("--db", default="", help="SQLite file of the database")
    p.add_argument("--artifact-dir", default="", help="where each run's script is saved")
    p.add_argument("--launch", default="tms_ts.launch", help="launch file of tms_bringup")
    p.add_argument("--sim", action="store_true", help="the whole simulated system (tms_sim.launch)")
    p.add_argument("--scenario", default="", help="scenario of the simulated room (with --sim)")
    p.add_argument("--fast", action="store_true",
                   help="simulate as fast as the machine allows instead of in real time")
    p.add_argument("--timeout", type=float, default=30.0,
                   help="seconds to wait for the services before giving up")
    p.add_argument("launch_args", nargs="*", help="extra launch arguments, name:=value")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    bad = [a for a in args.launch_args if ":=" not in a]
    if bad:
        print(f"bringup: launch arguments must be name:=value, got {bad[0]!r}", file=sys.stderr)
        return 2
    launch_args = list(args.launch_args)
    if args.sim or args.scenario or args.fast:
        args.launch = "tms_sim.launch"
    if args.scenario:
        launch_args.append(f"scenario:={args.scenario}")
    if args.fast:
        launch_args.append("realtime:=false")
    if args.db:
        launch_args.append(f"db_path:={args.db}")
    if args.artifact_dir:
        launch_args.append(f"artifact_dir:={args.artifact_dir}")
    try:
        launch_file = roslaunch.rlutil.resolve_launch_arguments(["tms_bringup", args.launch])[0]
    except roslaunch.RLException as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        return 2
    uuid = roslaunch.rlutil.get_or_generate_uuid(None, False)
    roslaunch.configure_logging(uuid)
    parent = roslaunch.parent.ROSLaunchParent(uuid, [(launch_file, launch_args)])
    try:
        parent.start()
        missing = wait_for_services(READY_SERVICES.get(args.launch, ()), args.timeout)
        if missing:
            print(f"bringup: services not up within {args.timeout:g} s: {', '.join(missing)}",
                  file=sys.stderr)
            return 1
        missing = wait_for_sensed(READY_SENSED.get(args.launch, ()), args.timeout)
        if missing:
            print(f"bringup: the DB has no sensed data within {args.timeout:g} s for: "
                  f"{', '.join(missing)}", file=sys.stderr)
            return 1
        print("tms_bringup: ready", flush=True)
        parent.spin()
    except KeyboardInterrupt:
        pass
    except roslaunch.RLException as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        return 1
    finally:
        parent.shutdown()
    return 0
