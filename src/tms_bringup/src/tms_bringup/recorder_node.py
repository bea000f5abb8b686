"""``rosrun tms_bringup recorder``: the bag of a run started with roslaunch.

``tms_ts.launch``, ``tms_sim.launch`` and ``tms_fleet.launch`` start it (arg ``record``, default
true; ``bag_dir``, default ``$TMS_BAGS_DIR``, else ``~/.ros/tms_bags``). It is the Python
bringup's recording (:mod:`tms_bringup.recording`) as a node of the launch:

- the ``.bag.active`` files a crash left in the bag dir are repaired first;
- ``rosbag record`` of the run's topics by explicit name (``record_topics`` of the scenario's
  world: ``-a`` finds topics by polling and misses their first messages), 128 KB chunks, into
  ``<bag dir>/<start time>_<scenario>.bag``;
- with ``--hold-param`` (the simulator waits before its first step while that parameter is true;
  the launch file sets it) the recorder waits until every node roslaunch started beside it is
  registered and connected to it, then releases the simulator: the bag holds every message from
  the first;
- a ``rosbag record`` that dies is noticed within 0.5 s, its bag repaired and recording goes on
  in ``<stem>_2.bag`` (``Recorder.watch``);
- SIGINT or SIGTERM (roslaunch's Ctrl-C: SIGINT to each node's process group, SIGTERM after 15 s,
  SIGKILL 2 s later) stops ``rosbag record`` with SIGINT, so the bag is closed (indexed, no
  ``.bag.active``). ``rosbag record`` runs in a session of its own, so the stop reaches it only
  through this node, in that order: SIGINT, ``--stop-timeout`` (8 s) to close the bag, then
  SIGTERM and SIGKILL 3 s apart, then a repair. That fits in roslaunch's 15 s.

The node itself is not a rospy node: it talks to the master over XML-RPC like the bringup's
recorder; ``rosnode list`` shows the recorder as ``/tms_recorder`` (the ``rosbag record``). The
Python bringup passes ``record:=false`` to the launch files: it records the run itself (before
it starts any node, and again after a master restart).
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from tms_bringup import recording
from tms_db.links import bounded_proxy

CALLER = "/tms_recorder_launch"
_POLL = 0.05  # s between looks at the master while waiting


def default_bag_dir() -> Path:
    """``$TMS_BAGS_DIR``, else ``~/.ros/tms_bags`` (the bringup's default too)."""
    env = os.environ.get("TMS_BAGS_DIR")
    return Path(env) if env else Path(os.path.expanduser("~/.ros/tms_bags"))


def bag_label(scenario: str) -> str:
    """The bag name's label: the scenario's name (a scenario file's stem), else ``tms_ts``."""
    if not scenario:
        return "tms_ts"
    return Path(scenario).stem if ("/" in scenario or scenario.endswith(".yaml")) else scenario


def ros_args_removed(argv: Sequence[str]) -> list[str]:
    """``argv`` without the ROS remapping arguments roslaunch and rosrun append (``__name:=``,
    ``__log:=``, ``a:=b``): this node takes options only."""
    return [a for a in argv if ":=" not in a]


# ---------------------------------------------------------------- the nodes launched beside us


def node_name(cmdline: Sequence[str], environ: dict[str, str]) -> str | None:
    """The ROS node name a process runs as, from its command line (``__name:=``, ``__ns:=``) and
    environment (``ROS_NAMESPACE``, which roslaunch sets for a namespaced node); None when it
    names none."""
    name = ns = None
    for arg in cmdline:
        if arg.startswith("__name:="):
            name = arg[len("__name:="):]
        elif arg.startswith("__ns:="):
            ns = arg[len("__ns:="):]
    if not name:
        return None
    if name.startswith("/"):
        return name
    ns = (ns if ns is not None else environ.get("ROS_NAMESPACE", "")).strip("/")
    return f"/{ns}/{name}" if ns else f"/{name}"


def _proc_fields(pid: str) -> tuple[int, str] | None:
    """(parent pid, state) of a process, None if it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rfind(")") + 2:].split()  # comm may hold spaces and parentheses
    return (int(fields[1]), fields[0]) if len(fields) > 1 else None


def sibling_nodes(parent: int, me: int) -> list[str]:
    """Node names of the live processes ``parent`` (roslaunch) started besides ``me``, sorted."""
    names = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == me:
            continue
        info = _proc_fields(entry.name)
        if info is None or info[0] != parent or info[1] in ("Z", "X"):
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().decode(errors="replace").split("\0")
            raw = (entry / "environ").read_bytes().decode(errors="replace").split("\0")
        except OSError:
            continue
        environ = dict(kv.split("=", 1) for kv in raw if "=" in kv)
        name = node_name(cmdline, environ)
        if name:
            names.add(name)
    return sorted(names)


# ---------------------------------------------------------------- holding the simulator


def _master(master_uri: str):
    import rosgraph  # Debian's; late so that the helpers above need no ROS

    master = rosgraph.Master(CALLER, master_uri=master_uri)
    master.handle = bounded_proxy(master_uri, 2.0)  # rosgraph's own has no timeout
    return master


def _held(master, param: str) -> bool:
    try:
        return master.getParam(param) is True
    except Exception:  # noqa: BLE001 - not set (a KeyError-like MasterError) or no master
        return False


def release(master_uri: str, param: str) -> None:
    """Let the simulator held on ``param`` run (best effort: no master, nothing to release)."""
    try:
        _master(master_uri).setParam(param, False)
    except Exception:  # noqa: BLE001 - the master is gone: the held simulator is gone too
        pass


def release_when_recording(rec: recording.Recorder, param: str, nodes: Callable[[], list[str]],
                           timeout: float, stopping: threading.Event,
                           say: Callable[[str], None]) -> bool:
    """Wait (at most ``timeout`` s) until every node ``nodes()`` names is registered, the
    recorder is connected to every publisher of a recorded topic and its bag is open; then set
    ``param`` false (the held simulator starts). Returns whether it held anything: a respawned
    recorder finds the parameter already false. Ends early when ``stopping`` is set."""
    master_uri = rec.env["ROS_MASTER_URI"]
    master = _master(master_uri)
    if not _held(master, param):
        return False
    deadline = time.monotonic() + timeout
    seen: list[str] | None = None
    missing: list[str] = []
    while not stopping.is_set() and time.monotonic() < deadline:
        names = nodes()
        missing = []
        for name in names:
            try:
                master.lookupNode(name)
            except Exception:  # noqa: BLE001 - not registered yet (or the master is busy)
                missing.append(name)
        # the same set twice: roslaunch has started every node of the launch by now
        if not missing and names == seen:
            break
        seen = names
        time.sleep(_POLL)
    if missing:
        say(f"warning: not registered within {timeout:g} s: {', '.join(missing)}; their first "
            "messages may be missing from the bag")
    left = max(0.1, deadline - time.monotonic())
    unconnected = rec.unconnected(left) if not stopping.is_set() else []
    if unconnected:
        say(f"warning: not connected to {', '.join(unconnected)}; their first messages may be "
            "missing from the bag")
    # on sim time rosbag record opens its bag once the (held) simulator's clock is valid, and
    # spins its subscriptions from then on
    while not rec.active_path.exists() and not stopping.is_set() \
            and time.monotonic() < deadline:
        time.sleep(0.02)
    if not rec.active_path.exists() and not stopping.is_set():
        say(f"warning: rosbag record did not open {rec.bag_path} within {timeout:g} s")
    time.sleep(0.2)
    release(master_uri, param)
    return True


# ---------------------------------------------------------------- the node


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="rosrun tms_bringup recorder",
                                description=__doc__.splitlines()[0].split(": ", 1)[-1])
    p.add_argument("--bag-dir", default="",
                   help="folder of the bag (default $TMS_BAGS_DIR, else ~/.ros/tms_bags)")
    p.add_argument("--scenario", default="",
                   help="the simulated scenario whose topics to record (name or file); empty: "
                        "the task scheduler's topics only")
    p.add_argument("--label", default="",
                   help="label in the bag's name (default: the scenario, else tms_ts)")
    p.add_argument("--hold-param", default="",
                   help="ROS parameter the simulator waits on while it is true; released once "
                        "the recorder hears every node")
    p.add_argument("--timeout", type=float, default=30.0,
                   help="wall seconds each wait at the start may take")
    p.add_argument("--stop-timeout", type=float, default=8.0,
                   help="wall seconds rosbag record gets to close the bag after SIGINT")
    p.add_argument("--chunksize", type=int, default=recording.DEFAULT_CHUNKSIZE_KB,
                   help="rosbag record's chunk size, KB (the data a crash can lose)")
    args = p.parse_args(list(argv))
    for name in ("timeout", "stop_timeout"):
        value = getattr(args, name)
        if not 0 < value < 1e6:
            p.error(f"--{name.replace('_', '-')} must be > 0 s, got {value!r}")
    return args


def _say(text: str) -> None:
    print(f"recorder: {text}", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Record until SIGINT / SIGTERM; 0 when the bag was closed (or repaired), 1 when recording
    could not start or ended for good, 2 for bad arguments."""
    args = parse_args(ros_args_removed(sys.argv[1:] if argv is None else argv))
    stopping = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stopping.set()  # the main thread stops the recorder; a second signal changes nothing

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    master_uri = os.environ.get("ROS_MASTER_URI", "")
    if not master_uri:
        _say("ROS_MASTER_URI is not set")
        return 2

    def give_up(text: str, code: int) -> int:
        _say(text)
        if args.hold_param:
            release(master_uri, args.hold_param)  # the simulator must not wait for nothing
        return code

    world = None
    if args.scenario:
        from tms_sim.describe import describe_scenario
        from tms_sim.spec import SpecError

        try:
            world = describe_scenario(args.scenario)
        except SpecError as exc:
            return give_up(f"cannot name the topics to record: {exc}", 2)
    bag_dir = Path(args.bag_dir) if args.bag_dir else default_bag_dir()
    try:
        bag_dir.mkdir(parents=True, exist_ok=True)
        for rep in recording.repair_active(bag_dir):
            _say(rep.message)
        rec = recording.Recorder(
            bag_dir / recording.bag_name(time.time(), args.label or bag_label(args.scenario)),
            recording.record_topics(world), chunksize_kb=args.chunksize)
        rec.start()
    except (OSError, ValueError, RuntimeError) as exc:
        return give_up(f"cannot record: {exc}", 1)
    _say(f"recording {rec.bag_path}")

    def prepare() -> None:
        missing = rec.wait_subscribed(args.timeout)
        if missing and not stopping.is_set():
            _say(f"warning: not subscribed within {args.timeout:g} s to: {', '.join(missing)}")
        if args.hold_param:
            parent, me = os.getppid(), os.getpid()
            if release_when_recording(rec, args.hold_param, lambda: sibling_nodes(parent, me),
                                      args.timeout, stopping, _say):
                _say("connected to every node; the simulator starts")
        if not stopping.is_set():
            rec.watch(_say)  # a dead rosbag record: its bag repaired, recording on in _2.bag

    worker = threading.Thread(target=prepare, name="recorder start", daemon=True)
    worker.start()
    ended = False
    while not stopping.wait(0.5):
        if not worker.is_alive() and not rec.watching and not rec.alive():
            ended = True  # the watch gave up restarting it
            break
    asked = time.monotonic()
    report = rec.stop(args.stop_timeout)
    took = time.monotonic() - asked
    worker.join(2.0)
    if args.hold_param:
        release(master_uri, args.hold_param)
    _say(f"{report.message} (stopped {took:.1f} s wall after the signal)" if not ended
         else report.message)
    if ended:
        _say("rosbag record ended for good; exiting (roslaunch starts the recorder again)")
        return 1
    return 0 if report.clean or report.repaired else 1


if __name__ == "__main__":
    sys.exit(main())
