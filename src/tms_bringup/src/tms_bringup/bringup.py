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

READY_SERVICES = ("/tms_db_reader", "/tms_ts_master")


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
        missing = wait_for_services(READY_SERVICES, args.timeout)
        if missing:
            print(f"bringup: services not up within {args.timeout:g} s: {', '.join(missing)}",
                  file=sys.stderr)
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
