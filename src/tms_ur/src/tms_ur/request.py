"""``rosrun tms_ur request``: request a task from the ROS-TMS task scheduler and optionally follow
the run to its end. The rospy side; arguments, names and following are in :mod:`tms_ur.cli`.

  rosrun tms_ur request 8001 --robot 2002 --object 7001 --user 1001 [--place N] [--priority N]
                        [--wait] [--timeout S] [--connect-timeout S] [--service-timeout S]
  rosrun tms_ur request get_object --robot SmartPalV --object chipstar --user me --wait
  rosrun tms_ur request --text "SmartPalV, bring me the chipstar" --wait

Waits, each bounded: for the ROS master, tms_ts_master and tms_db_reader to appear
(``--connect-timeout``, so a request may be sent while a bringup is still starting them); for
each call (``--service-timeout``); for the run to end (``--wait --timeout``). While it follows a
run it looks at the master and the scheduler every second: after either went away or restarted
(a relaunch), it subscribes again if the master is a new one (rospy does not register again by
itself) and reads the run from the journal (``tms_db/journal_read``), where a restarted scheduler
records how it ended the runs it found running.

Exit status: 0 accepted (with --wait: the run succeeded); 1 rejected, aborted, preempted, timed
out, or the scheduler/database not there; 2 bad arguments or names that resolve to nothing;
130 interrupted (with --wait the run is cancelled through /tms_ts/cancel first).
"""
from __future__ import annotations

import http.client
import queue
import sys
import threading
import time
import xmlrpc.client
from collections.abc import Callable
from typing import Any

from tms_ts.clocks import SIM, WALL, seconds
from tms_ur.cli import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    CliError,
    ConnectionWatch,
    Look,
    RunTracker,
    build_parser,
    check_args,
    first_line,
    needs_names,
    plan_request,
)
from tms_ur.text import Entity, UnresolvedRequest, entity_from_record

CALLER = "/tms_ur_request"
MASTER_SERVICE = "/tms_ts_master"
DB_SERVICE = "/tms_db_reader"
CANCEL_SERVICE = "/tms_ts/cancel"
STATUS_TOPIC = "/tms_ts/task_status"
EVENT_TOPIC = "/tms_ts/subtask_event"
SUBSCRIBE_TIMEOUT = 2.0  # for the status subscription to connect before the request goes out
CANCEL_TIMEOUT = 3.0
PROBE_TIMEOUT = 1.0  # one look at the master
POLL = 0.25  # between looks while waiting for something to appear
WATCH_PERIOD = 1.0  # between looks at the master and the scheduler while following a run
JOURNAL_PERIOD = 15.0  # between journal reads when nothing says the run's topics went quiet
JOURNAL_WAIT, JOURNAL_CALL = 1.0, 2.0  # bounds of one journal read
# a scheduler that serves before its journal is read back rejects with this (it is starting)
NOT_READY = "database not reachable: the task scheduler is still waiting"


class Failed(Exception):
    """Ends the script with a message and an exit status."""

    def __init__(self, message: str, code: int = EXIT_FAILED) -> None:
        super().__init__(message)
        self.code = code


def say(line: str) -> None:
    print(line, flush=True)


def complain(line: str) -> None:
    print(f"request: {line}", file=sys.stderr, flush=True)


def call_bounded(fn: Callable[[Any], Any], arg: Any, timeout: float, what: str) -> Any:
    """``fn(arg)`` in a helper thread, so a service that never answers cannot hang us."""
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["value"] = fn(arg)
        except Exception as exc:  # handed to the caller below
            box["error"] = exc

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(timeout)
    if worker.is_alive():
        raise Failed(f"{what} did not answer within {seconds(timeout, WALL, None)}")
    if "error" in box:
        raise Failed(f"{what} failed: {first_line(box['error'])}")
    return box["value"]


# -- the ROS graph, looked at over bounded XML-RPC (rosgraph's own calls can wait forever) ----

def _master_call(uri: str, method: str, *args: Any) -> Any:
    """The value of a master API call, or None if the master does not answer or refuses."""
    from tms_db.links import bounded_proxy

    try:
        code, _, value = getattr(bounded_proxy(uri, PROBE_TIMEOUT), method)(CALLER, *args)
    except (OSError, xmlrpc.client.Error, http.client.HTTPException, ValueError):
        return None
    return value if code == 1 else None


def master_identity(uri: str) -> tuple[int, str] | None:
    """(pid, /run_id or '') of the master at ``uri``; None if it does not answer. A restarted
    master has another pid (and roslaunch's another /run_id)."""
    pid = _master_call(uri, "getPid")
    if pid is None:
        return None
    run_id = _master_call(uri, "getParam", "/run_id")
    return int(pid), str(run_id) if run_id is not None else ""


def look(uri: str) -> Look:
    """The master's identity and the scheduler service's URI (a restarted scheduler serves on
    another port), as :class:`tms_ur.cli.ConnectionWatch` wants them."""
    identity = master_identity(uri)
    if identity is None:
        return Look(None, None)
    return Look(identity, _master_call(uri, "lookupService", MASTER_SERVICE))


def wait_until(deadline: float, ready: Callable[[], bool], notice: str) -> bool:
    """Poll ``ready`` until ``deadline`` (monotonic); say ``notice`` once if it is not at once."""
    said = False
    while True:
        if ready():
            return True
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        if not said:
            complain(notice.format(left=seconds(round(left, 1), WALL, None)))
            said = True
        time.sleep(min(POLL, left))


def master_uri() -> str:
    import rosgraph

    return rosgraph.get_master_uri()


def wait_for_master(connect_timeout: float, deadline: float) -> None:
    uri = master_uri()
    if not wait_until(deadline, lambda: master_identity(uri) is not None,
                      f"waiting up to {{left}} for the ROS master at {uri} "
                      f"(--connect-timeout)"):
        raise Failed(f"no ROS master at {uri} (waited {seconds(connect_timeout, WALL, None)}); "
                     f"start roscore and the task scheduler, or rosrun tms_bringup bringup, "
                     f"first")


def wait_for_service(name: str, what: str, how: str, deadline: float, waited: float) -> None:
    uri = master_uri()
    if not wait_until(deadline, lambda: _master_call(uri, "lookupService", name) is not None,
                      f"waiting up to {{left}} for {what} to offer {name} (--connect-timeout)"):
        raise Failed(f"service {name.lstrip('/')} is not available (waited "
                     f"{seconds(waited, WALL, None)}); is {what} ({how}) running?")


# -- names from the database -------------------------------------------------------------------

class DbSource:
    """Names from ``tms_db_reader`` through tms_db's client (a NameSource for tms_ur.cli)."""

    def __init__(self, timeout: float) -> None:
        try:
            from tms_db.client import DbClient, DbUnavailable
        except ImportError as exc:
            raise Failed(f"the database client (tms_db.client) cannot be loaded: {exc}") from None
        self._unavailable = DbUnavailable
        self._client = DbClient(service="tms_db_reader", timeout=timeout)
        self._types: dict[str, list[Entity]] = {}

    def _ask(self, what: str, fn: Callable[[Any], Any], arg: Any) -> Any:
        try:
            return fn(arg)
        except self._unavailable as exc:
            raise Failed(f"the database (tms_db_reader) is not available: {first_line(exc)}; "
                         f"give numeric ids or start tms_db") from None
        except Exception as exc:
            raise Failed(f"database query {what} failed: {first_line(exc)}") from None

    def _entity(self, row: Any) -> Entity:
        if row.type == "task" and not row.etcdata:
            # the RPN lives in the ID table; by_type merges it in, by_name may not
            full = self._ask(f"definition({row.id})", self._client.definition, int(row.id))
            row = full or row
        return entity_from_record({"id": row.id, "type": row.type or "?", "name": row.name,
                                   "note": row.note, "tag": row.tag, "etcdata": row.etcdata})

    def _entities(self, rows: Any) -> list[Entity]:
        seen: dict[int, Entity] = {}
        for row in rows:
            if row.name and int(row.id) not in seen:
                seen[int(row.id)] = self._entity(row)
        return list(seen.values())

    def find(self, name: str) -> list[Entity]:
        return self._entities(self._ask(f"by_name({name!r})", self._client.by_name, name))

    def of_type(self, kind: str) -> list[Entity]:
        if kind not in self._types:
            rows = self._ask(f"by_type({kind!r})", self._client.by_type, kind)
            self._types[kind] = sorted(self._entities(rows), key=lambda e: e.id)
        return self._types[kind]


# -- following a run -----------------------------------------------------------------------------

class Subscriptions:
    """The run's status and event topics into one queue; :meth:`renew` subscribes again (a
    restarted master knows nothing of this node: a new subscription registers it there)."""

    def __init__(self, rospy: Any) -> None:
        from tms_msg_ts.msg import SubtaskEvent, TaskStatus

        self.rospy, self.inbox = rospy, queue.Queue()
        self._types = ((STATUS_TOPIC, TaskStatus, "status"), (EVENT_TOPIC, SubtaskEvent, "event"))
        self.subs: list[Any] = []
        self.renew()

    def renew(self) -> None:
        for sub in self.subs:
            try:
                sub.unregister()  # tells the (new) master, which does not know it: harmless
            except Exception:  # noqa: BLE001 - a dead master's registrations are gone anyway
                pass
        self.subs = [self.rospy.Subscriber(topic, cls, self._put(kind), queue_size=1000)
                     for topic, cls, kind in self._types]

    def _put(self, kind: str) -> Callable[[Any], None]:
        return lambda msg: self.inbox.put((kind, msg))

    def wait_connected(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while (any(sub.get_num_connections() == 0 for sub in self.subs)
               and time.monotonic() < deadline):
            time.sleep(0.01)


class JournalReader:
    """The run's row from the journal, bounded; None when the DB cannot be reached (said once)."""

    def __init__(self, run_id: int) -> None:
        self.run_id = run_id
        self._client: Any = None
        self._said = False

    def read(self) -> dict | None:
        from tms_db.client import DbError, DbUnavailable, JournalClient

        if self._client is None:
            self._client = JournalClient(timeout=JOURNAL_WAIT, call_timeout=JOURNAL_CALL)
        try:
            runs, _, _ = self._client.read(run_id=self.run_id)
        except (DbUnavailable, DbError) as exc:
            self._client.close()  # a fresh connection next time (the DB may have restarted)
            if not self._said:
                complain(f"the journal (tms_db/journal_read) cannot be read: "
                         f"{first_line(exc)}")
                self._said = True
            return None
        self._said = False
        return runs[0] if runs else None

    def close(self) -> None:
        if self._client is not None:
            self._client.close()


def cancel(rospy: Any, run_id: int) -> None:
    """Ask the scheduler to cancel ``run_id``; bounded, reports but never raises."""
    from tms_msg_ts.srv import ts_cancel, ts_cancelRequest

    try:
        rospy.wait_for_service(CANCEL_SERVICE, timeout=CANCEL_TIMEOUT)
        proxy = rospy.ServiceProxy(CANCEL_SERVICE, ts_cancel)
        resp = call_bounded(proxy, ts_cancelRequest(run_id=run_id), CANCEL_TIMEOUT,
                            CANCEL_SERVICE)
    except (rospy.ROSException, Failed) as exc:
        complain(f"could not cancel run {run_id}: {first_line(exc)}")
        return
    if resp.result == 1:
        complain(f"cancelled run {run_id}" + (f": {resp.message}" if resp.message else ""))
    else:
        complain(f"cancel of run {run_id} refused: {resp.message or 'no reason given'}")


def follow(rospy: Any, subs: Subscriptions, run_id: int, timeout: float, sim: bool) -> int:
    """Print the run's progress until it ends; the exit status for how it ended."""
    tracker = RunTracker(run_id, sim=sim)
    uri = master_uri()
    watch = ConnectionWatch(run_id, look(uri), uri)
    journal = JournalReader(run_id)
    deadline = time.monotonic() + timeout
    next_look = time.monotonic() + WATCH_PERIOD
    next_journal = time.monotonic() + JOURNAL_PERIOD

    def from_journal() -> None:
        row = journal.read()
        line = tracker.on_journal(row) if row is not None else None
        if line:
            say(line)

    try:
        while tracker.outcome is None:
            now = time.monotonic()
            if now >= deadline:
                from_journal()  # the last word: it may know the end the topics did not bring
                if tracker.outcome is not None:
                    break
                complain(f"run {run_id} did not finish within {seconds(timeout, WALL, None)} "
                         f"(last state: {tracker.last_state}); as far as the scheduler's "
                         f"topics and the journal tell, it has not ended - cancel it with "
                         f"rosservice call {CANCEL_SERVICE} \"{{run_id: {run_id}}}\"")
                return EXIT_FAILED
            if rospy.is_shutdown():
                complain(f"ROS shut down while following run {run_id}")
                return EXIT_FAILED
            if now >= next_look:
                next_look = now + WATCH_PERIOD
                verdict = watch.update(look(uri))
                for note in verdict.notes:
                    complain(note)
                if verdict.resubscribe:
                    subs.renew()
                if verdict.read_journal or now >= next_journal:
                    next_journal = now + JOURNAL_PERIOD
                    from_journal()
                continue
            try:
                kind, msg = subs.inbox.get(timeout=min(0.2, deadline - now, next_look - now))
            except queue.Empty:
                continue
            if kind == "status" and msg.run_id == run_id:
                watch.heard()
            line = tracker.on_status(msg) if kind == "status" else tracker.on_event(msg)
            if line:
                say(line)
    except KeyboardInterrupt:
        complain(f"interrupted; cancelling run {run_id}")
        try:
            cancel(rospy, run_id)
        except KeyboardInterrupt:
            pass
        return EXIT_INTERRUPTED
    finally:
        journal.close()
    # the run's last subtask events travel on their own topic and may arrive just after the
    # final status: print those that come within a short, bounded moment
    drain_until = time.monotonic() + 0.3
    while (left := drain_until - time.monotonic()) > 0:
        try:
            kind, msg = subs.inbox.get(timeout=left)
        except queue.Empty:
            break
        line = tracker.on_late_event(msg) if kind == "event" else None
        if line:
            say(line)
    if tracker.outcome == "succeeded":
        say(f"run {run_id} succeeded")
        return EXIT_OK
    complain(f"run {run_id} {tracker.outcome}: {tracker.reason or 'no reason given'}")
    return EXIT_FAILED


# -- the request -------------------------------------------------------------------------------

def submit(rospy: Any, msg: Any, args: Any, deadline: float) -> Any:
    """Call tms_ts_master; a scheduler still reading its journal back says so and is asked again
    until the connect deadline."""
    from tms_msg_ts.srv import ts_req

    proxy = rospy.ServiceProxy(MASTER_SERVICE, ts_req)
    said = False
    while True:
        resp = call_bounded(proxy, msg, args.service_timeout, MASTER_SERVICE.lstrip("/"))
        if resp.result == 1 or not resp.message.startswith(NOT_READY) \
                or time.monotonic() >= deadline:
            return resp
        if not said:
            complain(f"the task scheduler is starting ({resp.message}); asking again for up to "
                     f"{seconds(round(deadline - time.monotonic(), 1), WALL, None)}")
            said = True
        time.sleep(min(0.5, max(0.0, deadline - time.monotonic())))


def run(argv: list[str]) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)  # exits 2 itself on bad syntax
    try:
        check_args(args)
        # numbers only: check them before touching ROS, so bad ids are exit 2 even offline
        req = None if needs_names(args) else plan_request(args, None)
    except CliError as exc:
        parser.error(str(exc))

    t0 = time.monotonic()
    deadline = t0 + args.connect_timeout
    wait_for_master(args.connect_timeout, deadline)
    import rospy

    from tms_msg_ts.srv import ts_reqRequest

    rospy.init_node("tms_ur_request", anonymous=True, disable_signals=True)
    sim = bool(rospy.get_param("/use_sim_time", False))

    if req is None:
        wait_for_service(DB_SERVICE, "the database", "rosrun tms_db tms_db_manager", deadline,
                         args.connect_timeout)
        try:
            req = plan_request(args, DbSource(args.service_timeout))
        except (CliError, UnresolvedRequest) as exc:
            raise Failed(str(exc), EXIT_USAGE) from None
    say(f"request: {req.explain()}" + (f", priority {args.priority}" if args.priority else ""))

    # Subscribed before the request goes out, so the run's first statuses are not missed.
    subs = Subscriptions(rospy) if args.wait else None
    wait_for_service(MASTER_SERVICE, "the task scheduler", "rosrun tms_ts tms_ts_master",
                     deadline, args.connect_timeout)
    if subs is not None:
        subs.wait_connected(SUBSCRIBE_TIMEOUT)

    msg = ts_reqRequest(rostime=rospy.Time.now().to_nsec(), task_id=req.task_id,
                        robot_id=req.robot_id, object_id=req.object_id, user_id=req.user_id,
                        place_id=req.place_id, priority=args.priority)
    resp = submit(rospy, msg, args, deadline)
    if resp.result != 1:
        raise Failed(f"rejected by the task scheduler: {resp.message or 'no reason given'}")
    robot = f", robot {resp.robot_id}" if resp.robot_id != req.robot_id else ""
    say(f"accepted: run {resp.run_id}{robot}" + (f" - {resp.message}" if resp.message else ""))
    clock = SIM if sim else WALL  # estimates are the robot's time: ROS time
    for c in resp.candidates:  # the system chose: show what it weighed
        verdict = (f"{seconds(c.cost, clock)} ({seconds(c.waiting, clock)} waiting + "
                   f"{seconds(c.duration, clock)}), {c.path_length:.2f} m" if c.capable
                   else f"not capable: {c.message}")
        say(f"  candidate {c.robot_id} {c.name}: {verdict}"
            + ("  <- chosen" if c.robot_id == resp.robot_id else ""))
    if subs is None:
        return EXIT_OK
    return follow(rospy, subs, resp.run_id, args.timeout, sim)


def main() -> int:
    """The script's entry point: run, turn every failure into a message and an exit status."""
    try:
        import rospy

        argv = rospy.myargv(sys.argv)[1:]  # drop ROS remappings (__name:=, ...)
    except ImportError:
        argv = sys.argv[1:]
    try:
        code = run(argv)
    except Failed as exc:
        complain(str(exc))
        code = exc.code
    except KeyboardInterrupt:
        complain("interrupted")
        code = EXIT_INTERRUPTED
    except Exception as exc:  # the promise is a message, never a traceback
        complain(f"error: {type(exc).__name__}: {first_line(exc)}")
        code = EXIT_FAILED
    try:
        import rospy

        if rospy.core.is_initialized():
            rospy.signal_shutdown("request done")
    except Exception:
        pass
    return code
