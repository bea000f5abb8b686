#!/usr/bin/env python3
"""A configurable in-process test double of ROS-TMS's ``rp_cmd`` service (robot planning).

In a test process that is a rospy node (fixture ``rospy_node``)::

    from doubles.rp_double import RpCmdDouble

    rp = RpCmdDouble("/rp_cmd_1")              # advertised at once
    rp.delay = {9001: 0.5}                      # seconds per command (or one float for all)
    rp.fail = {9002: "gripper could not close"} # -> result 0 with that message
    rp.error = {9003: "planner crashed"}        # -> the handler raises: the caller sees a
                                                #    rospy.ServiceException
    rp.block()                                  # hold every call until rp.release()
    rp.wait_calls(1)                            # block until one call has *started*
    rp.wait_in_flight(4)                        # block until 4 calls run at the same time
    [(c.command, c.robot_id, c.arg) for c in rp.calls]
    rp.shutdown()                               # like the server process exiting
    rp.start()                                  # ... and coming back (same name)

Each call is recorded as a :class:`Call` when it *arrives* (``end`` is None while it runs), with
``time.monotonic()`` start/end times, the result sent and the caller id. ``shutdown()`` also closes
the server side of every open connection, as a real server exit does, so clients holding
persistent connections see EOF (rospy alone keeps them answering after ``Service.shutdown()``).
Blocked and delayed calls wake up on ``shutdown()``. ``responder(req)`` may return a custom
response (or None for the default one).

Run as a separate node process (for real restarts)::

    python tests/doubles/rp_double.py --name /rp_cmd_x [--delay 0.1] [--fail 9002=msg]
        [--record calls.jsonl]

``--record`` appends one JSON line per finished call.
"""
from __future__ import annotations

import argparse
import functools
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any


@dataclass
class Call:
    """One rp_cmd call as the double saw it."""

    command: int
    robot_id: int
    arg: tuple[float, ...]
    start: float  # time.monotonic() when the request arrived
    end: float | None = None  # time.monotonic() when the handler returned; None while running
    result: int | None = None  # result sent; None if the handler raised or was shut down
    message: str = ""
    caller: str = ""  # callerid of the client connection
    request: Any = field(default=None, repr=False)


class RpCmdDouble:
    """In-process rp_cmd server whose behaviour each test sets (see the module docstring)."""

    def __init__(self, name: str = "rp_cmd", delay: float | dict[int, float] = 0.0,
                 fail: dict[int, str] | None = None, error: dict[int, str] | None = None, *,
                 blocked: bool = False, block_timeout: float = 30.0,
                 responder: Callable[[Any], Any] | None = None,
                 on_call: Callable[[Call], None] | None = None, start: bool = True) -> None:
        self.name = name
        self.delay = delay
        self.fail: dict[int, str] = dict(fail or {})
        self.error: dict[int, str] = dict(error or {})
        self.block_timeout = block_timeout  # a blocked call gives up after this, result 0
        self.responder = responder
        self.on_call = on_call
        self.gate = threading.Event()  # calls proceed while set
        if not blocked:
            self.gate.set()
        self.calls: list[Call] = []
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._service: Any = None
        if start:
            self.start()

    # -- lifecycle -----------------------------------------------------------------------------

    def start(self) -> RpCmdDouble:
        """Advertise the service (again, after ``shutdown``)."""
        from tms_msg_rp.srv import rp_cmd

        if self._service is not None:
            raise RuntimeError(f"RpCmdDouble {self.name} is already advertised")
        self._stop.clear()
        self._service = _closing_service_class()(self.name, rp_cmd, self._handle)
        return self

    def shutdown(self) -> None:
        """Unadvertise and close every client connection, like a server process exiting."""
        service, self._service = self._service, None
        if service is None:
            return
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        service.shutdown("RpCmdDouble shutdown")
        service.close_connections()

    def restart(self) -> None:
        self.shutdown()
        self.start()

    def __enter__(self) -> RpCmdDouble:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()

    # -- control and inspection ----------------------------------------------------------------

    def block(self) -> None:
        """Hold every new and running call at the gate until :meth:`release`."""
        self.gate.clear()

    def release(self) -> None:
        self.gate.set()

    @property
    def commands(self) -> list[int]:
        return [c.command for c in self.calls]

    def in_flight(self) -> list[Call]:
        with self._cond:
            return [c for c in self.calls if c.end is None]

    def clear(self) -> None:
        with self._cond:
            self.calls = []

    def wait_calls(self, n: int, timeout: float = 5.0) -> list[Call]:
        """Wait until at least ``n`` calls have arrived; TimeoutError naming the count if not."""
        return self._wait(lambda: len(self.calls) >= n, timeout,
                          lambda: f"{n} calls to {self.name} (got {len(self.calls)})")

    def wait_in_flight(self, n: int, timeout: float = 5.0) -> list[Call]:
        """Wait until at least ``n`` calls run at the same time."""
        return self._wait(lambda: sum(c.end is None for c in self.calls) >= n, timeout,
                          lambda: f"{n} concurrent calls to {self.name}")

    def _wait(self, pred: Callable[[], bool], timeout: float, what: Callable[[], str]) -> list:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not pred():
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"timed out after {timeout} s waiting for {what()}")
                self._cond.wait(left)
            return list(self.calls)

    # -- the handler ---------------------------------------------------------------------------

    def _delay_for(self, command: int) -> float:
        if isinstance(self.delay, dict):
            return float(self.delay.get(command, 0.0))
        return float(self.delay)

    def _handle(self, req: Any) -> Any:
        import rospy

        from tms_msg_rp.srv import rp_cmdResponse

        header = getattr(req, "_connection_header", None) or {}
        call = Call(int(req.command), int(req.robot_id), tuple(req.arg), time.monotonic(),
                    caller=header.get("callerid", ""), request=req)
        with self._cond:
            self.calls.append(call)
            self._cond.notify_all()
        try:
            gate_deadline = time.monotonic() + self.block_timeout
            while not self.gate.wait(0.02):
                if self._stop.is_set():
                    raise rospy.ServiceException("rp_cmd double shut down")
                if time.monotonic() > gate_deadline:
                    call.result, call.message = 0, "rp_cmd double: call was never released"
                    return rp_cmdResponse(result=0, val=[], message=call.message)
            delay = self._delay_for(call.command)
            if delay > 0 and self._stop.wait(delay):
                raise rospy.ServiceException("rp_cmd double shut down")
            if call.command in self.error:
                raise rospy.ServiceException(self.error[call.command])
            resp = self.responder(req) if self.responder is not None else None
            if resp is None:
                if call.command in self.fail:
                    resp = rp_cmdResponse(result=0, val=[], message=self.fail[call.command])
                else:
                    resp = rp_cmdResponse(result=1, val=[], message="")
            call.result, call.message = int(resp.result), str(resp.message)
            return resp
        finally:
            call.end = time.monotonic()
            with self._cond:
                self._cond.notify_all()
            if self.on_call is not None:
                self.on_call(call)


@functools.cache
def _closing_service_class() -> type:
    import rospy  # lazy: importing the double needs no ROS

    class ClosingService(rospy.Service):
        """rospy.Service that can close the server side of its open connections."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            # before registering: a connection may arrive as soon as super().__init__ returns
            self._conn_lock = threading.Lock()
            self._conns: set = set()
            self._closing = False
            super().__init__(*args, **kwargs)

        def handle(self, transport: Any, header: dict) -> None:
            with self._conn_lock:
                if self._closing:
                    transport.close()
                    return
                self._conns.add(transport)
            try:
                super().handle(transport, header)
            except Exception:
                if not self._closing:  # errors after our own close are expected
                    raise
            finally:
                with self._conn_lock:
                    self._conns.discard(transport)

        def close_connections(self) -> None:
            with self._conn_lock:
                self._closing = True
                conns = list(self._conns)
            for t in conns:
                t.close()

    return ClosingService


def main(argv: list[str] | None = None) -> None:
    """Serve the double as its own node until killed."""
    import rospy

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--name", default="rp_cmd")
    ap.add_argument("--delay", type=float, default=0.0)
    ap.add_argument("--fail", action="append", default=[], metavar="CMD=MESSAGE")
    ap.add_argument("--record", default=None, help="append a JSON line per finished call")
    args = ap.parse_args(rospy.myargv(argv)[1:] if argv is None else argv)
    fail = {}
    for item in args.fail:
        cmd, sep, msg = item.partition("=")
        if not sep or not cmd.strip().isdigit():
            ap.error(f"--fail expects CMD=MESSAGE, got {item!r}")
        fail[int(cmd)] = msg
    lock = threading.Lock()

    def record(call: Call) -> None:
        if args.record:
            row = {f.name: getattr(call, f.name) for f in fields(call) if f.name != "request"}
            with lock, open(args.record, "a") as f:
                f.write(json.dumps(row) + "\n")

    rospy.init_node("rp_double", anonymous=True, disable_signals=False)
    RpCmdDouble(args.name, delay=args.delay, fail=fail, on_call=record)
    rospy.spin()


if __name__ == "__main__":
    main()


class RpStopDouble:
    """In-process ``tms_rp/stop`` server: records each stop; ``on_stop(robot_id, reason)`` may
    act on it (e.g. release the rp_cmd double's blocked calls)."""

    def __init__(self, name: str = "/tms_rp/stop",
                 on_stop: Callable[[int, str], None] | None = None) -> None:
        import rospy

        from tms_msg_rp.srv import rp_stop

        self.name, self.on_stop = name, on_stop
        self.stops: list[tuple[int, str, float]] = []
        self._cond = threading.Condition()
        self._service = rospy.Service(name, rp_stop, self._handle)

    def _handle(self, req: Any) -> Any:
        from tms_msg_rp.srv import rp_stopResponse

        with self._cond:
            self.stops.append((int(req.robot_id), str(req.reason), time.monotonic()))
            self._cond.notify_all()
        if self.on_stop is not None:
            self.on_stop(int(req.robot_id), str(req.reason))
        return rp_stopResponse(result=1, message="stopped", interrupted=1)

    def wait_stops(self, n: int, timeout: float = 5.0) -> list[tuple[int, str, float]]:
        deadline = time.monotonic() + timeout
        with self._cond:
            while len(self.stops) < n:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"{n} stops on {self.name} (got {len(self.stops)})")
                self._cond.wait(left)
            return list(self.stops)

    def shutdown(self) -> None:
        self._service.shutdown("RpStopDouble shutdown")


class RpEstimateDouble:
    """In-process ``tms_rp/estimate`` server: ``costs[robot_id] = (metres, seconds)`` for the
    whole list of subtasks (split evenly into ``durations``); a robot in ``infeasible`` gets
    result 0 with that message; robots in neither get result 0 "unknown robot"."""

    def __init__(self, name: str = "/tms_rp/estimate",
                 costs: dict[int, tuple[float, float]] | None = None,
                 infeasible: dict[int, str] | None = None) -> None:
        import rospy

        from tms_msg_rp.srv import rp_estimate

        self.name = name
        self.costs = dict(costs or {})
        self.infeasible = dict(infeasible or {})
        self.calls: list[tuple[int, list[tuple[int, tuple[float, ...]]]]] = []
        self._service = rospy.Service(name, rp_estimate, self._handle)

    def _handle(self, req: Any) -> Any:
        from tms_msg_rp.srv import rp_estimateResponse

        rid = int(req.robot_id)
        self.calls.append((rid, [(int(s.command), tuple(s.arg)) for s in req.subtasks]))
        if rid in self.infeasible:
            return rp_estimateResponse(result=0, message=self.infeasible[rid])
        if rid not in self.costs:
            return rp_estimateResponse(result=0, message=f"unknown robot {rid}")
        metres, seconds = self.costs[rid]
        n = max(1, len(req.subtasks))
        return rp_estimateResponse(result=1, path_length=metres, duration=seconds,
                                   durations=[seconds / n] * len(req.subtasks))

    def shutdown(self) -> None:
        self._service.shutdown("RpEstimateDouble shutdown")
