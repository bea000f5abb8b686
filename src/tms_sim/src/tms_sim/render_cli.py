"""``rosrun tms_sim render``: one camera frame of the simulated room into a PNG file.

  rosrun tms_sim render [--camera overview] [--width W] [--height H] [-o frame.png] [--timeout S]

``rosservice call /tms_sim/render`` prints the whole response, rgb8 pixels and all (about 1 MB
of numbers for a 640 x 400 frame); this writes the PNG the bridge encodes in ``compressed`` and
says where it went. Exit status: 0 written; 1 the simulator is not there, refused (an unknown
camera: its message lists the known ones) or the file cannot be written; 2 bad arguments.
The argument checks and the file writing are ROS-free; :func:`main` is the rospy side.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

SERVICE = "/tms_sim/render"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SIZE_LIMITS = (8, 2048)  # the bridge's (tms_sim.world.SimWorld.render)


class RenderError(Exception):
    """Ends the command with a message and exit status 1."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rosrun tms_sim render",
        description="Write one frame of the simulated room (service /tms_sim/render) as a PNG.")
    p.add_argument("--camera", default="overview",
                   help="camera name: overview (default), one of the world file's, or "
                        "follow/<robot> (a view that follows the robot); an unknown name is "
                        "refused with the list of known ones")
    p.add_argument("--width", type=int, default=0, help="pixels (0: the camera's own size)")
    p.add_argument("--height", type=int, default=0, help="pixels (0: the camera's own size)")
    p.add_argument("-o", "--output", default="",
                   help="PNG file to write ('-': standard output; default <camera>.png here)")
    p.add_argument("--timeout", type=float, default=10.0,
                   help="wall seconds to wait for the simulator and its answer (default 10)")
    return p


_TYPES = {"camera": str, "width": int, "height": int, "output": str, "timeout": float}


def _option(args: argparse.Namespace, name: str) -> Any:
    """``args.<name>`` of the type the parser gives it; TypeError naming it otherwise."""
    if not isinstance(args, argparse.Namespace):
        raise TypeError(f"args: the parsed arguments (argparse.Namespace), not "
                        f"{type(args).__name__}")
    value = getattr(args, name, None)
    kind = _TYPES[name]
    ok = isinstance(value, int | float) if kind is float else isinstance(value, kind)
    if not ok or isinstance(value, bool):
        raise TypeError(f"--{name}: {kind.__name__} expected, not {type(value).__name__}")
    return value


def check_args(args: argparse.Namespace) -> None:
    """What argparse cannot check; ValueError naming the option and the value."""
    lo, hi = SIZE_LIMITS
    for name in ("width", "height"):
        value = _option(args, name)
        if value != 0 and not lo <= value <= hi:
            raise ValueError(f"--{name} {value}: give 0 (the camera's size) or {lo}..{hi} "
                             f"pixels")
    if not _option(args, "camera").strip():
        raise ValueError("--camera: empty name")
    _option(args, "output")
    timeout = _option(args, "timeout")
    if not 0 < timeout <= 3600:  # NaN fails this too
        raise ValueError(f"--timeout {timeout:g}: give wall seconds in (0, 3600]")


def output_path(args: argparse.Namespace) -> str:
    """``--output``, or ``<camera>.png`` (``follow/kxp`` -> ``follow_kxp.png``)."""
    output = _option(args, "output")
    if output:
        return output
    return _option(args, "camera").strip().replace("/", "_") + ".png"


def write_png(data: bytes, target: str) -> int:
    """Write PNG ``data`` to ``target`` ('-' = stdout) whole or not at all; bytes written.
    ValueError for data that is no PNG or an empty name; RenderError if it cannot be written."""
    if not isinstance(data, bytes | bytearray):
        raise TypeError(f"data: PNG bytes, not {type(data).__name__}")
    if not isinstance(target, str):
        raise TypeError(f"target: a file name, not {type(target).__name__}")
    if not data.startswith(PNG_MAGIC):
        raise ValueError("the simulator's answer holds no PNG image")
    if not target or "\0" in target:
        raise ValueError("target: give a file name (or '-' for standard output)")
    if target == "-":
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()
        return len(data)
    path = Path(target)
    try:
        # into a temporary file beside it, then renamed: never a half-written frame
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent or Path("."))
        with os.fdopen(fd, "wb") as out:
            out.write(data)
        umask = os.umask(0)  # mkstemp makes it 0600: give it the mode open() would have
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except OSError as exc:
        raise RenderError(f"cannot write {target}: {exc.strerror or exc}") from None
    return len(data)


def _call(proxy: Any, request: dict[str, Any], timeout: float) -> Any:
    """The service's answer within ``timeout`` wall seconds (a render runs in the sim thread)."""
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["value"] = proxy(**request)
        except Exception as exc:  # handed to the caller below
            box["error"] = exc

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(timeout)
    if worker.is_alive():
        raise RenderError(f"{SERVICE} did not answer within {timeout:g} s wall")
    if "error" in box:
        raise RenderError(f"{SERVICE} failed: {box['error']}")
    return box["value"]


def render(args: argparse.Namespace) -> str:
    """Ask the bridge for the frame and write it; the line that says what was written."""
    import rosgraph
    import rospy

    from tms_msg_sim.srv import Render

    if not rosgraph.is_master_online():
        raise RenderError(f"no ROS master at {rosgraph.get_master_uri()}; start the simulator "
                          f"(roslaunch tms_bringup tms_sim.launch) first")
    rospy.init_node("tms_sim_render", anonymous=True, disable_signals=True)
    try:
        rospy.wait_for_service(SERVICE, timeout=args.timeout)
    except rospy.ROSException:
        raise RenderError(f"service {SERVICE} is not available (waited {args.timeout:g} s "
                          f"wall); is the simulator (tms_sim_bridge) running?") from None
    proxy = rospy.ServiceProxy(SERVICE, Render)
    resp = _call(proxy, {"camera": args.camera.strip(), "width": args.width,
                         "height": args.height}, args.timeout)
    if not resp.ok:
        raise RenderError(f"the simulator refused: {resp.message}")
    target = output_path(args)
    try:
        size = write_png(bytes(resp.compressed.data), target)
    except ValueError as exc:  # no PNG in the answer, a name the OS refuses
        raise RenderError(str(exc)) from None
    where = "standard output" if target == "-" else target
    return (f"render: {resp.image.width}x{resp.image.height} from camera "
            f"{resp.compressed.header.frame_id or args.camera} at "
            f"{resp.compressed.header.stamp.to_sec():.2f} s sim -> {where} ({size} bytes)")


def main(argv: list[str] | None = None) -> int:
    """The command: 0 written, 1 failed (said why), 2 bad arguments."""
    parser = build_parser()
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        check_args(args)
    except ValueError as exc:
        parser.error(str(exc))
    try:
        line = render(args)
    except RenderError as exc:
        print(f"render: {exc}", file=sys.stderr, flush=True)
        return 1
    except KeyboardInterrupt:
        print("render: interrupted", file=sys.stderr, flush=True)
        return 130
    print(line, file=sys.stderr if args.output == "-" else sys.stdout, flush=True)
    return 0
