"""What robot planning does when it (re)starts, before it serves rp_cmd (ROS-free).

A planner that starts does not know what its robots are doing: after a crash of the previous
planner a controller without a lease on its caller (tms_rc's have one) may still be carrying out
the last command it was given. :func:`stop_at_start` tells every controller that is up to stand
still, all at once and bounded, so no robot moves on for a planner that is gone. A controller that
is not up yet has nothing to stop; one that does not answer is reported and skipped.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping

from tms_rp.interfaces import Controller

__all__ = ["stop_at_start"]


def stop_at_start(controllers: Mapping[int, Controller | None], bound: float = 5.0,
                  log: Callable[[str], None] | None = None) -> dict[int, str]:
    """Stop each robot's controller in parallel, waiting at most ``bound`` wall seconds in all;
    {robot id: "stopped" or why not} (a robot still pending at the bound: "no answer yet")."""
    if isinstance(bound, bool) or not isinstance(bound, int | float) or not 0 <= bound <= 3600:
        raise ValueError(f"stop_at_start: bound {bound!r} must be 0..3600 wall seconds")
    results: dict[int, str] = {}
    lock = threading.Lock()

    def stop(rid: int, ctl: Controller) -> None:
        try:
            ctl.stop()
            outcome = "stopped"
        except Exception as exc:  # noqa: BLE001 - reported below; the planner starts anyway
            outcome = str(exc)
        with lock:
            results[rid] = outcome

    workers = [threading.Thread(target=stop, args=(rid, ctl), name=f"stop {rid} at start",
                                daemon=True)
               for rid, ctl in controllers.items() if ctl is not None]
    for w in workers:
        w.start()
    deadline = time.monotonic() + bound
    for w in workers:
        w.join(max(0.0, deadline - time.monotonic()))
    with lock:
        out = dict(results)
    for rid, ctl in controllers.items():
        if ctl is not None:
            out.setdefault(rid, f"no answer within {bound:g} s")
    if log is not None:
        stopped = sorted(r for r, m in out.items() if m == "stopped")
        others = "; ".join(f"{r}: {m}" for r, m in sorted(out.items()) if m != "stopped")
        log(f"at start: stopped robot(s) {stopped or 'none'}"
            + (f"; not stopped: {others}" if others else ""))
    return out
