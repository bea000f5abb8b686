"""Motion commands leased to their caller's connection (ROS-free: works on the socket).

A motion a controller carries out for a caller only makes sense while that caller is there to
hear how it ended: when robot planning dies in the middle of a move (killed, crashed, its host
gone) the TCP connection of its service call closes, and the motion must stop then -- not run on
to its goal with nobody watching. :class:`Lease` watches the connection of the request being
served while the motion runs: the moment the peer hangs up (end of stream or a reset) it calls
``stop(reason)``, again every ``repeat`` seconds until the command has ended (a motion that was
just starting when the first stop came must not slip through).

A service client never sends anything while it waits for its response, so the socket turning
readable means the peer closed it. A request whose caller hung up before it was even started (a
call that queued while the controller was hung, given up by its caller) is not executed at all:
:func:`caller_gone` before the start says so.
"""
from __future__ import annotations

import os
import select
import socket
import threading
from collections.abc import Callable

__all__ = ["CallerGone", "Lease", "caller_gone"]


class CallerGone(RuntimeError):
    """The caller hung up before its command started; the command was not executed."""


def caller_gone(sock: socket.socket | None) -> bool:
    """True if the peer of ``sock`` has closed the connection (or it is broken); never blocks.

    None (no connection known) counts as present: without a connection there is nothing to watch.
    """
    if sock is None:
        return False
    try:
        if sock.fileno() < 0:
            return True
        readable, _, _ = select.select([sock], [], [], 0)
        if not readable:
            return False
        return sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) == b""
    except BlockingIOError:
        return False
    except (OSError, ValueError):
        return True


class Lease:
    """``with Lease(sock, stop, what, caller):`` around a motion: stops it if the caller hangs up.

    ``stop(reason)`` must be safe from another thread (the controllers' stops are). Entering
    raises :class:`CallerGone` if the caller has hung up already. ``on_lost(reason)`` (optional)
    is told once, e.g. to log it. Leaving the block ends the watch at once (a pipe wakes the
    watcher), so a normal command's answer is not delayed.
    """

    def __init__(self, sock: socket.socket | None, stop: Callable[[str], object], what: str,
                 caller: str = "the caller", on_lost: Callable[[str], None] | None = None,
                 repeat: float = 0.05) -> None:
        self.sock = sock
        self.stop = stop
        self.what = what
        self.caller = caller or "the caller"
        self.on_lost = on_lost
        self.repeat = repeat
        self.lost = False
        self._wake_r = self._wake_w = -1
        self._thread: threading.Thread | None = None
        self._done = threading.Event()

    @property
    def reason(self) -> str:
        return f"{self.caller} hung up (connection lost) during {self.what}: stopped"

    def __enter__(self) -> Lease:
        if caller_gone(self.sock):
            raise CallerGone(f"{self.what}: {self.caller} hung up before it started: "
                             "not executed")
        if self.sock is None:
            return self
        self._wake_r, self._wake_w = os.pipe()
        self._thread = threading.Thread(target=self._watch, name=f"lease {self.what}",
                                        daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        if self._thread is not None:
            os.write(self._wake_w, b"x")
            self._thread.join()
            os.close(self._wake_r)
            os.close(self._wake_w)

    def _watch(self) -> None:
        poller = select.poll()
        try:
            poller.register(self.sock, select.POLLIN | select.POLLPRI)
        except (OSError, ValueError):
            return  # the socket is gone already: the command is ending
        poller.register(self._wake_r, select.POLLIN)
        while not self._done.is_set():
            events = dict(poller.poll())
            if self._done.is_set() or self._wake_r in events:
                return
            if events and caller_gone(self.sock):
                break
            if events:  # data from a client that should be silent: keep watching for the close
                poller.unregister(self.sock)
                if self._done.wait(self.repeat):
                    return
                poller.register(self.sock, select.POLLIN | select.POLLPRI)
        else:
            return
        self.lost = True
        if self.on_lost is not None:
            self.on_lost(self.reason)
        while not self._done.is_set():  # until the motion has ended
            try:
                self.stop(self.reason)
            except Exception:  # noqa: BLE001 - a failing stop is retried; the command ends anyway
                pass
            self._done.wait(self.repeat)
