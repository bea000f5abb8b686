"""smach_viewer's introspection protocol for running task machines, without ROS.

smach_ros's ``IntrospectionServer`` is not available on this platform; this module produces the
same messages (as plain field dicts) so a real smach_viewer shows our runs. The ROS side
(publishers, header stamps) is :mod:`tms_ts.introspection_ros`.

Layout: ONE root container (``/ROS_TMS``, as the original ROS-TMS) whose children are the runs,
``/ROS_TMS/run_12_get_object`` (run id and task name in the label), each with its machine's
containers below it. The root lists every running run and the last ``keep_ended`` (3) ended
ones; its structure goes out again whenever a run is added or leaves that list, and its status's
``active_states`` are the running runs' labels (smach_viewer highlights those).

Protocol facts (smach_ros's introspection server, noetic-devel; smach_viewer 4.1.0, whose rules
tests/test_ts_introspection.py states and checks against a model of the viewer):

* Topics are ``<server>/smach/container_structure`` and ``<server>/smach/container_status``;
  smach_viewer finds servers by the status topic's type and strips that suffix.
* One message of each kind per *container* (leaves are only names in ``children``). A container's
  path is its parent's path + ``/`` + its label; the label (last segment) is all the viewer shows
  of it. The viewer takes every path whose parent path is ``''`` as a root of its tree view and
  never forgets one; wx's tree allows one root, so a second top-level path ever seen stops the
  viewer (``AddRoot(): tree can have only one root``). Hence the single root above.
* The viewer never deletes a container either: a run leaves the view only because its parent's
  ``children`` no longer name it; a status for a path whose structure it has not seen is dropped.
  So structures go out parents first and before their statuses, and the heartbeat resends all.
* Structure: ``children`` = child labels in order; one edge per (outcome, from, to) in
  ``internal_outcomes``/``outcomes_from``/``outcomes_to``: for a StateMachine every transition
  of every child, ``to`` being ``'None'`` where the outcome falls through to the container
  outcome of the same name (smach_viewer draws those as implicit); for a Concurrence one edge per
  entry of its outcome map (child outcome, child, container outcome). Our parallel block decides
  by a policy instead of an outcome map, so it gets the edges of that policy: each child's
  succeeded/aborted/preempted leads to the block's outcome of the same name.
  ``container_outcomes`` = the container's registered outcomes. The root has no edges and no
  outcomes: runs are not states of one machine.
* Status: ``initial_states`` (StateMachine: its initial label; Concurrence: every child),
  ``active_states`` (StateMachine: ``[current label]``, ``['None']`` when not running;
  Concurrence: the children still running), ``local_data`` and a free ``info`` text
  (``HEARTBEAT`` for the periodic ones, as upstream).
* ``local_data`` is what the viewer unpickles: upstream (noetic) sends
  ``base64(pickle.dumps(userdata, protocol 2))`` as ASCII text, which smach_viewer 4.1.0 decodes
  (its later master branch unpickles the text itself and so decodes no base64 at all). We send a
  pickle of a plain dict of builtins that *we* make (run id, task name, robot id ...), never the
  machine's userdata, and never an empty string (the viewer's unpickling of it fails). Nothing
  here ever unpickles anything.
* ``<server>/smach/container_init`` (SmachContainerInitialStatusCmd) is deliberately not
  subscribed: it carries a pickle from any node on the master (unpickling it would run whatever
  code it names) and would restart a container at another state, skipping subtasks behind the
  scheduler's back.

Threading: smach calls the callbacks on its own threads, inside a Concurrence even while holding
its internal lock, many times a second. A callback only snapshots the container's active states
into a bounded FIFO; one worker thread builds and publishes the messages in that order, and also
republishes the root and every listed run every ``period`` s. Woken, the worker lets snapshots
gather for :data:`COALESCE` s first: a wake-up a transition would take the interpreter from the
run's thread once a subtask.
"""
from __future__ import annotations

import base64
import logging
import math
import pickle
import re
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from tms_ts import clocks
from tms_ts.containers import OUTCOMES, ParallelContainer
from tms_ts.smach_compat import smach

__all__ = ["Introspector", "KEEP_ENDED", "ROOT", "STATUS_TOPIC", "STRUCTURE_TOPIC",
           "encode_local_data", "run_path", "status_fields", "structure_fields"]

STATUS_TOPIC = "/smach/container_status"
STRUCTURE_TOPIC = "/smach/container_structure"
PICKLE_PROTOCOL = 2  # upstream's choice; loadable by every Python a viewer may run on
MAX_QUEUE = 10000    # pending status snapshots kept; beyond that the oldest are dropped
COALESCE = 0.01      # s the worker lets snapshots gather before it publishes them
ROOT = "/ROS_TMS"    # the one top-level container every run hangs under (as the original's)
KEEP_ENDED = 3       # ended runs still listed under the root (the most recent ones)
MAX_KEEP_ENDED = 1000
_PLAIN = (str, int, float, bool, type(None))
_PATH_RE = re.compile(r"^(/[A-Za-z0-9_.\-]+)+$")

_log = logging.getLogger("tms_ts.introspection")


# --------------------------------------------------------------------------------------------
# Field dicts

def run_path(run_id: int, task_name: str = "") -> str:
    """The root path recommended for one run: ``/run_12`` or ``/run_12_get_object``."""
    if isinstance(run_id, bool) or not isinstance(run_id, int) or run_id < 0:
        raise ValueError(f"run_id {run_id!r} is not a non-negative integer")
    name = re.sub(r"[^A-Za-z0-9_]+", "_", task_name or "").strip("_")[:40]
    return f"/run_{run_id}" + (f"_{name}" if name else "")


def _check_path(path: str) -> str:
    if not isinstance(path, str) or not _PATH_RE.match(path):
        raise ValueError(f"introspection path {path!r} must look like '/run_12' (a '/' then "
                         "letters, digits, '_', '.', '-'; no trailing '/')")
    return path


def _check_segment(path: str, what: str) -> str:
    # one segment: a run sits directly under the root, and the root directly under '/'
    if _check_path(path).count("/") != 1:
        raise ValueError(f"introspection {what} {path!r} must be one segment like '/run_12', "
                         "not a nested path")
    return path


def encode_local_data(data: dict[str, Any] | None) -> str:
    """``data`` as smach_viewer's ``local_data``: base64 text of a protocol-2 pickle.

    Only a flat dict with ``str`` keys and values of ``str``/``int``/``float``/``bool``/``None``
    (or lists/tuples of those) is accepted, so the pickle holds builtins only. ``None`` gives
    the pickle of ``{}``.
    """
    if data is not None and not isinstance(data, Mapping):
        raise TypeError(f"local_data must be a dict (or None), not {type(data).__name__}")
    plain: dict[str, Any] = {}
    for key, value in (data or {}).items():
        if not isinstance(key, str):
            raise TypeError(f"local_data key {key!r} is not a string")
        if isinstance(value, list | tuple):
            bad = [v for v in value if not isinstance(v, _PLAIN)]
            if bad:
                raise TypeError(f"local_data[{key!r}] holds {type(bad[0]).__name__}, "
                                "not a plain str/int/float/bool/None")
            value = list(value)
        elif not isinstance(value, _PLAIN):
            raise TypeError(f"local_data[{key!r}] is a {type(value).__name__}, "
                            "not a plain str/int/float/bool/None")
        plain[key] = value
    return base64.b64encode(pickle.dumps(plain, PICKLE_PROTOCOL)).decode("ascii")


def _containers(root: Any, path: str) -> list[tuple[str, Any]]:
    """(path, container) of every container in the tree, parents first (iterative)."""
    found: list[tuple[str, Any]] = []
    todo = [(path, root)]
    while todo:
        p, c = todo.pop()
        found.append((p, c))
        kids = [(f"{p}/{label}", child) for label, child in c.get_children().items()
                if isinstance(child, smach.Container)]
        todo.extend(reversed(kids))
    return found


def _ordered_outcomes(outcomes: Any) -> list[str]:
    # smach keeps outcomes in a set: give them a stable order (ours first, as declared)
    names = [str(o) for o in outcomes]
    known = [o for o in OUTCOMES if o in names]
    return known + sorted(o for o in names if o not in OUTCOMES)


def _structure(container: Any, path: str) -> dict[str, Any]:
    edges = [(str(o), str(f), str(t)) for o, f, t in container.get_internal_edges()]
    outcomes = _ordered_outcomes(container.get_registered_outcomes())
    if not edges and isinstance(container, ParallelContainer):
        # its outcome comes from a policy, not an outcome map: draw that policy
        for label, child in container.get_children().items():
            child_outcomes = {str(o) for o in child.get_registered_outcomes()}
            edges.extend((o, label, o) for o in outcomes if o in child_outcomes)
    return {
        "path": path,
        "children": [str(label) for label in container.get_children()],
        "internal_outcomes": [e[0] for e in edges],
        "outcomes_from": [e[1] for e in edges],
        "outcomes_to": [e[2] for e in edges],
        "container_outcomes": outcomes,
    }


def _states(container: Any) -> tuple[list[str], list[str]]:
    """(initial, active) labels; tolerant of a Concurrence resetting its children mid-read."""
    for _ in range(3):
        try:
            return ([str(s) for s in container.get_initial_states()],
                    [str(s) for s in container.get_active_states()])
        except RuntimeError:  # dict changed size while a Concurrence starts its children
            continue
    return [str(s) for s in container.get_initial_states()], []


def _status(path: str, initial: list[str], active: list[str], local_data: str,
            info: str) -> dict[str, Any]:
    return {"path": path, "initial_states": initial, "active_states": active,
            "local_data": local_data, "info": info}


def structure_fields(container: Any, path: str) -> list[dict[str, Any]]:
    """SmachContainerStructure fields (all but ``header``) of every container in the tree rooted
    at ``container`` with root path ``path``, parents before children."""
    _check_path(path)
    return [_structure(c, p) for p, c in _containers(container, path)]


def status_fields(container: Any, path: str, info: str = "",
                  local_data: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """SmachContainerStatus fields (all but ``header``) of every container in the tree, parents
    before children; ``local_data`` as for :func:`encode_local_data`."""
    _check_path(path)
    encoded = encode_local_data(local_data)
    return [_status(p, *_states(c), encoded, info) for p, c in _containers(container, path)]


# --------------------------------------------------------------------------------------------
# The publisher core

@dataclass(eq=False)
class _Tree:
    name: str                        # as given to add: '/run_12_get_object'
    path: str                        # as published: '/ROS_TMS/run_12_get_object'
    nodes: list[tuple[str, Any]]     # (path, container), parents first; emptied once ended
    structures: list[dict[str, Any]]
    local_data: str
    hooks: list[tuple[Any, str, tuple]] = field(default_factory=list)  # (container, list, entry)
    live: bool = True
    final: list[tuple] = field(default_factory=list)  # ended: (path, initial, active) of each

    @property
    def label(self) -> str:
        return self.name[1:]


class Introspector:
    """Publishes structure and status of added container trees through two callables.

    Every tree hangs under one root container ``root`` (default ``/ROS_TMS``): ``add('/run_12',
    sm)`` publishes ``sm`` as ``/ROS_TMS/run_12``. The root lists the running trees and the last
    ``keep_ended`` removed ones (their final status is kept and republished), oldest first.

    ``publish_structure(fields)`` / ``publish_status(fields)`` get one dict per container (the
    message fields but ``header``); they are called from one worker thread, in event order, and
    may raise (logged, never passed on). ``period`` s after the last heartbeat (by ``clock``)
    the root and every listed tree are republished. ``log`` receives warnings (default: this
    module's logger).
    """

    def __init__(self, publish_structure: Callable[[dict], None],
                 publish_status: Callable[[dict], None], period: float = 2.0,
                 clock: Callable[[], float] = time.monotonic,
                 log: Callable[[str], None] | None = None, root: str = ROOT,
                 keep_ended: int = KEEP_ENDED) -> None:
        try:
            seconds = clocks.real(period, "period", "a positive number of seconds")
        except TypeError:  # said below: a ValueError, as it always was
            seconds = math.nan
        if not (math.isfinite(seconds) and seconds > 0):
            raise ValueError(f"period {period!r:.40} must be a positive number of seconds")
        _check_segment(root, "root")
        if isinstance(keep_ended, bool) or not isinstance(keep_ended, int) or not (
                0 <= keep_ended <= MAX_KEEP_ENDED):
            raise ValueError(f"keep_ended {keep_ended!r} must be an integer 0..{MAX_KEEP_ENDED}")
        self._pub_structure, self._pub_status = publish_structure, publish_status
        self.period = float(period)
        self.root, self.keep_ended = root, keep_ended
        self._clock = clock
        self._warn = log or _log.warning
        self._trees: dict[str, _Tree] = {}   # running, by name
        self._shown: dict[str, _Tree] = {}   # the root's children, by name, in order of add
        self._queue: deque = deque()
        self._cond = threading.Condition()
        self._queued = 0      # items ever queued (structure bursts count as one)
        self._handled = 0     # items the worker has finished
        self._closed = False
        self.dropped = 0      # status snapshots dropped because the queue was full
        self.errors = 0       # publish or callback failures
        self._next_beat = clock() + self.period
        self._worker = threading.Thread(target=self._run, name="tms_ts.introspection",
                                        daemon=True)
        self._worker.start()

    # ---------------------------------------------------------------- public API
    def add(self, path: str, container: Any, local_data: dict[str, Any] | None = None) -> None:
        """Start publishing the tree rooted at ``container`` as the root's child ``path``
        (one segment, e.g. ``/run_12_get_object``).

        Publishes the root's new structure, the tree's structure, then their status at once,
        then a status on every start, transition and termination of any container in it.
        Re-adding the name of a listed ended tree replaces it. Raises ValueError/TypeError for a
        bad path, a path already running, a non-container or unplain ``local_data``.
        """
        _check_segment(path, "path")
        if not isinstance(container, smach.Container):
            raise TypeError(f"introspection of {path!r}: {type(container).__name__} is not a "
                            "smach container")
        encoded = encode_local_data(local_data)
        full = self.root + path
        nodes = _containers(container, full)
        tree = _Tree(path, full, nodes, [_structure(c, p) for p, c in nodes], encoded)
        with self._cond:
            if self._closed:
                raise RuntimeError("introspection is closed")
            if path in self._trees:
                raise ValueError(f"introspection path {path!r} is already added")
            self._shown.pop(path, None)  # an ended tree of that name: listed again at the end
            self._trees[path] = self._shown[path] = tree
            # parent before child: the viewer draws a new container at once only if its parent
            # is known, and drops the status of a container whose structure it has not seen
            self._push(("structure", [self._root_structure()]))
            self._push(("structure", tree.structures))
            self._push(("status", *self._root_status(f"ADDED {tree.label}")))
            for p, c in nodes:
                self._push(("status", p, *_states(c), encoded, "INITIAL"))
        for p, c in nodes:
            self._hook(tree, p, c)

    def remove(self, path: str, info: str = "REMOVED") -> bool:
        """End ``path``'s tree: a final status of each of its containers (``info`` as its
        text), kept under the root as one of the last ``keep_ended`` ended trees (the oldest
        beyond that leaves the root's children). Returns False if ``path`` is not running."""
        with self._cond:
            tree = self._trees.pop(path, None)
            if tree is None:
                return False
            tree.live = False
            info = str(info)
            for p, c in tree.nodes:
                try:
                    initial, active = _states(c)
                except Exception as exc:  # noqa: BLE001 - the run has ended; still list it
                    self._failed(f"introspection status of {p!r} failed: {exc!r}")
                    initial, active = [], []
                tree.final.append((p, initial, active, tree.local_data, info))
                self._push(("status", p, initial, active, tree.local_data, info))
            tree.nodes = []  # the machine is not kept alive for the view
            ended = [name for name, t in self._shown.items() if not t.live]
            for name in ended[:max(0, len(ended) - self.keep_ended)]:
                del self._shown[name]
            # the root's status before its structure: smach_viewer 4.1.0 misses a change that
            # arrives while it lays out a new structure (its graph thread waits without a
            # predicate), and a layout made after the status draws the run as ended
            self._push(("status", *self._root_status(f"ENDED {tree.label}")))
            self._push(("structure", [self._root_structure()]))
        for container, attr, entry in tree.hooks:
            try:  # leave the machine as we found it (smach has no unregister)
                getattr(container, attr).remove(entry)
            except (AttributeError, ValueError):
                pass
        tree.hooks = []
        return True

    def paths(self) -> list[str]:
        """Paths (as given to ``add``) of the trees running now."""
        with self._cond:
            return list(self._trees)

    def shown(self) -> list[str]:
        """Published paths of the root's children: running trees and the kept ended ones."""
        with self._cond:
            return [t.path for t in self._shown.values()]

    def flush(self, timeout: float = 2.0) -> bool:
        """Wait (at most ``timeout`` s) until everything queued so far is published."""
        deadline = time.monotonic() + timeout
        with self._cond:
            target = self._queued
            while self._handled < target and self._worker.is_alive():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
            return self._handled >= target

    def close(self, timeout: float = 2.0) -> bool:
        """Publish what is queued, then stop the worker (waiting at most ``timeout`` s).
        Returns True if it stopped. Later callbacks are ignored; ``add`` raises."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._worker.join(max(0.0, timeout))
        return not self._worker.is_alive()

    # ---------------------------------------------------------------- the root
    def _root_structure(self) -> dict[str, Any]:
        # caller holds self._cond
        return {"path": self.root, "children": [t.label for t in self._shown.values()],
                "internal_outcomes": [], "outcomes_from": [], "outcomes_to": [],
                "container_outcomes": []}

    def _root_status(self, info: str) -> tuple:
        # caller holds self._cond; (path, initial, active, local_data, info) as queued
        running = [t.label for t in self._shown.values() if t.live]
        ended = [t.label for t in self._shown.values() if not t.live]
        data = encode_local_data({"running": running, "ended": ended,
                                  "keep_ended": self.keep_ended})
        return self.root, [], running, data, info

    # ---------------------------------------------------------------- smach side
    def _hook(self, tree: _Tree, path: str, container: Any) -> None:
        def on_start(_ud: Any, _initial: Any, *_a: Any) -> None:
            self._event(tree, path, container, None, "START")

        def on_transition(_ud: Any, active: Any, *_a: Any) -> None:
            self._event(tree, path, container, active, "TRANSITION")

        def on_termination(_ud: Any, _terminal: Any, outcome: Any, *_a: Any) -> None:
            self._event(tree, path, container, None, f"TERMINATED {outcome}")

        for register, attr, cb in ((container.register_start_cb, "_start_cbs", on_start),
                                   (container.register_transition_cb, "_transition_cbs",
                                    on_transition),
                                   (container.register_termination_cb, "_termination_cbs",
                                    on_termination)):
            register(cb)
            entries = getattr(container, attr, None)
            if isinstance(entries, list) and entries and entries[-1][0] is cb:
                tree.hooks.append((container, attr, entries[-1]))

    def _event(self, tree: _Tree, path: str, container: Any, active: Any, info: str) -> None:
        # runs on smach's threads: snapshot and queue only; never raise
        try:
            if not tree.live or self._closed:
                return
            initial = [str(s) for s in container.get_initial_states()]
            if active is None:
                active = _states(container)[1]
            active = [str(s) for s in active]
            with self._cond:
                if tree.live and not self._closed:
                    if info == "TRANSITION":
                        info = f"TRANSITION {active!r}"
                    self._push(("status", path, initial, active, tree.local_data, info))
        except Exception as exc:  # noqa: BLE001 - a viewer must never break a run
            self._failed(f"introspection callback for {path!r} failed: {exc!r}")

    def _push(self, item: tuple) -> None:
        # caller holds self._cond
        if len(self._queue) >= MAX_QUEUE:
            self._queue.popleft()
            self.dropped += 1
            self._handled += 1  # so flush() does not wait for it
        self._queue.append(item)
        self._queued += 1
        self._cond.notify_all()

    def _failed(self, text: str) -> None:
        self.errors += 1
        if self.errors <= 5 or self.errors % 1000 == 0:  # say it, without flooding the log
            try:
                self._warn(f"{text} (failure {self.errors})")
            except Exception:  # noqa: BLE001 - a broken logger must not break a run
                pass

    # ---------------------------------------------------------------- worker
    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._closed:
                    left = self._next_beat - self._clock()
                    if left <= 0:
                        break
                    # bounded by period so a test clock that jumps is noticed too (and by
                    # threading's longest wait, for a period of centuries)
                    self._cond.wait(min(left, self.period, threading.TIMEOUT_MAX))
                gather = bool(self._queue) and not self._closed
            if gather:  # outside the lock: the run's callbacks go on queueing meanwhile
                time.sleep(COALESCE)
            with self._cond:
                items = list(self._queue)
                self._queue.clear()
                closing = self._closed
            for item in items:
                self._publish(item)
                with self._cond:
                    self._handled += 1
                    self._cond.notify_all()
            if closing:
                with self._cond:
                    if not self._queue:
                        return
                continue
            if self._clock() >= self._next_beat:
                self._heartbeat()
                self._next_beat = self._clock() + self.period

    def _heartbeat(self) -> None:
        with self._cond:
            root = self._root_structure()
            root_status = self._root_status("HEARTBEAT")
            trees = [(t, t.live, list(t.nodes), list(t.final)) for t in self._shown.values()]
        self._publish(("structure", [root]))
        for tree, _live, _nodes, _final in trees:
            self._publish(("structure", tree.structures))
        self._publish(("status", *root_status))
        for tree, live, nodes, final in trees:
            if not live:  # ended: its last status again, as it was
                for p, initial, active, data, info in final:
                    self._publish(("status", p, initial, active, data, info))
                continue
            for p, c in nodes:
                try:
                    states = _states(c)
                except Exception as exc:  # noqa: BLE001
                    self._failed(f"introspection status of {p!r} failed: {exc!r}")
                    continue
                self._publish(("status", p, *states, tree.local_data, "HEARTBEAT"))

    def _publish(self, item: tuple) -> None:
        if item[0] == "structure":
            # a copy each time: the callee may keep or change what it gets
            messages = [{k: list(v) if isinstance(v, list) else v for k, v in fields.items()}
                        for fields in item[1]]
            publish = self._pub_structure
        else:
            messages, publish = [_status(*item[1:])], self._pub_status
        for fields in messages:
            try:
                publish(fields)
            except Exception as exc:  # noqa: BLE001 - publishing must not stop the worker
                self._failed(f"introspection publish of {fields['path']!r} failed: {exc!r}")
