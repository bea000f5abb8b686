"""ROS-free parts of ``rosrun tms_ur request``: arguments, ids-or-names, following a run.

Ids may be given as numbers (``--robot 2002``) or as names/aliases from the database
(``--robot smartpal5_1``, ``--robot SmartPalV``). Names are looked up through a
:class:`NameSource` (the script backs it with the DB client; tests with a :class:`Vocabulary`).

A run is followed on the scheduler's topics (:class:`RunTracker`); :class:`ConnectionWatch`
notices when the ROS master or the scheduler restarted under the wait, and then the run's
outcome is read from the journal as well (a restarted scheduler ends the runs it finds running).
"""
from __future__ import annotations

import argparse
import reprlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from tms_ts.clocks import WALL, seconds, span
from tms_ur.text import ROLE_OF_TYPE, Entity, Request, Vocabulary
from tms_ur.text import resolve as resolve_text

EXIT_OK = 0
EXIT_FAILED = 1  # rejected, aborted, preempted, timed out, scheduler or DB not there
EXIT_USAGE = 2  # bad arguments or names that resolve to nothing (or to several things)
EXIT_INTERRUPTED = 130

DEFAULT_TIMEOUT = 600.0
DEFAULT_SERVICE_TIMEOUT = 5.0
# a bringup takes some seconds to start the master, the DB and the scheduler: wait that long
DEFAULT_CONNECT_TIMEOUT = 60.0
DEFAULT_USER = 1001

# option -> (entity types a name may have, best first; id ranges a number must fall in)
KINDS: dict[str, tuple[tuple[str, ...], tuple[tuple[int, int], ...]]] = {
    "task": (("task",), ((8000, 8999),)),
    "robot": (("robot",), ((2000, 2999),)),
    "user": (("person",), ((1000, 1999),)),
    # a task's object argument is its move target too, so furniture, people, robots will do
    "object": (("object", "furniture", "person", "robot"), ((1000, 7999),)),
    "place": (("furniture", "space", "structure"), ((4000, 6999),)),
}
TERMINAL = ("succeeded", "aborted", "preempted")


class CliError(ValueError):
    """A bad argument; the message names the option and the value."""


class NameSource(Protocol):
    """Where names are looked up."""

    def find(self, name: str) -> Sequence[Entity]:
        """Entities whose name or an alias is ``name`` (case-insensitive)."""

    def of_type(self, kind: str) -> Sequence[Entity]:
        """All entities of a DB type (person, robot, object, task, ...)."""


class VocabularySource:
    """A :class:`NameSource` over an in-memory :class:`Vocabulary`."""

    def __init__(self, vocabulary: Vocabulary) -> None:
        self.vocabulary = vocabulary

    def find(self, name: str) -> list[Entity]:
        return self.vocabulary.named(name)

    def of_type(self, kind: str) -> list[Entity]:
        return sorted((e for e in self.vocabulary.entities.values() if e.type == kind),
                      key=lambda e: e.id)


def _kind(kind: object) -> None:
    """CliError unless ``kind`` is one of KINDS."""
    if not isinstance(kind, str) or kind not in KINDS:
        raise CliError(f"{reprlib.repr(kind)} is not a kind of id (kinds: {', '.join(KINDS)})")


def _option(option: object) -> None:
    """CliError unless ``option`` (what a message names) is a str."""
    if not isinstance(option, str):
        raise CliError(f"an option name is a str, got {type(option).__name__}")


def parse_ref(value: str, option: str) -> int | str:
    """``'2002'`` -> 2002, ``'smartpal5_1'`` -> ``'smartpal5_1'``; CliError for empty or
    negative values or a value that is no str."""
    _option(option)
    if not isinstance(value, str):
        raise CliError(f"{option}: an id or name is a str, got {type(value).__name__}")
    text = value.strip()
    if not text:
        raise CliError(f"{option}: empty value")
    if text.lstrip("+-").isdigit():
        try:
            number = int(text)
        except ValueError:  # "+-1", "²" (a digit to isdigit), beyond 4300 digits
            raise CliError(f"{option}: {reprlib.repr(value)} is not an id") from None
        if number < 0:
            raise CliError(f"{option}: {value!r} is negative; ids are 0 or positive")
        return number
    return text


def check_id(ident: int, kind: str, option: str) -> int:
    """``ident`` if it lies in the id range of ``kind``; 0 (none/any) is allowed but for tasks.
    CliError for an unknown kind or an ident that is no int."""
    _kind(kind)
    _option(option)
    if isinstance(ident, bool) or not isinstance(ident, int):
        raise CliError(f"{option}: {reprlib.repr(ident)} is not an id (an integer)")
    _, ranges = KINDS[kind]
    if ident == 0 and kind != "task":
        return 0
    if any(lo <= ident <= hi for lo, hi in ranges):
        return ident
    spans = " or ".join(f"{lo}-{hi}" for lo, hi in ranges)
    zero = "" if kind == "task" else " (or 0 for none)"
    raise CliError(f"{option}: {ident} is not a {kind} id; {kind} ids are {spans}{zero}")


def resolve_ref(value: str, kind: str, source: NameSource | None,
                option: str | None = None) -> tuple[int, str]:
    """An id-or-name for ``kind`` -> ``(id, name)`` (name '' for a bare number).

    Names are looked up in ``source`` (exact name or alias, then the NFKC-normalised form);
    CliError when none, or several entities of the best-fitting type, answer to the name.
    """
    _kind(kind)
    option = option or f"--{kind}"
    ref = parse_ref(value, option)
    if isinstance(ref, int):
        return check_id(ref, kind, option), ""
    if source is None:
        raise CliError(f"{option}: {ref!r} is a name, but no database to look it up in")
    types, _ = KINDS[kind]
    found = [e for e in source.find(ref) if e.type in types]
    if not found:  # the DB matches case-insensitively; also try full-width/half-width forms
        vocab = Vocabulary([e for t in types for e in source.of_type(t)])
        found = [e for e in vocab.named(ref) if e.type in types]
    if not found:
        known = _known(source, types)
        raise CliError(f"{option}: no {kind} named {ref!r} in the database; known: {known}")
    best = min(types.index(e.type) for e in found)
    found = list({e.id: e for e in found if types.index(e.type) == best}.values())
    if len(found) > 1:
        cands = ", ".join(f"{e.name} ({e.id})" for e in found)
        raise CliError(f"{option}: {ref!r} names several {found[0].type}s: {cands}; give the id")
    return check_id(found[0].id, kind, option), found[0].name


def _known(source: NameSource, types: Iterable[str], limit: int = 8) -> str:
    ents = [e for t in types for e in source.of_type(t)]
    if not ents:
        return "none"
    text = ", ".join(e.label for e in ents[:limit])
    return text + (f" and {len(ents) - limit} more" if len(ents) > limit else "")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``rosrun tms_ur request``."""
    p = argparse.ArgumentParser(
        prog="rosrun tms_ur request",
        description="Request a task from the ROS-TMS task scheduler (service tms_ts_master). "
                    "Ids may be numbers or names/aliases from the database.",
        epilog="examples: request 8001 --robot 2002 --object 7001 --user 1001 --wait | "
               "request get_object --robot SmartPalV --object chipstar --user me | "
               "request --text 'SmartPalV, bring me the chipstar' --wait")
    p.add_argument("task", nargs="?", help="task id or name (8001, get_object, bring)")
    p.add_argument("--text", help="the request as a sentence, English or Japanese")
    p.add_argument("--robot", help="robot id or name (0: let the system choose)")
    p.add_argument("--object", help="object id or name")
    p.add_argument("--user", help="user (person) id or name; with --text also who 'me' is")
    p.add_argument("--place", help="place (furniture/space) id or name")
    p.add_argument("--priority", type=int, default=0, help="larger runs first (default 0)")
    p.add_argument("--wait", action="store_true",
                   help="follow the run on /tms_ts/task_status until it ends")
    p.add_argument("--timeout", type=_positive, default=DEFAULT_TIMEOUT,
                   help=f"with --wait, give up after this many seconds (default "
                        f"{DEFAULT_TIMEOUT:g})")
    p.add_argument("--connect-timeout", type=_positive, default=DEFAULT_CONNECT_TIMEOUT,
                   help=f"wall seconds to wait for the ROS master, tms_ts_master and "
                        f"tms_db_reader to appear, e.g. while a bringup starts them (default "
                        f"{DEFAULT_CONNECT_TIMEOUT:g})")
    p.add_argument("--service-timeout", type=_positive, default=DEFAULT_SERVICE_TIMEOUT,
                   help=f"wall seconds one call to tms_ts_master or tms_db_reader may take "
                        f"(default {DEFAULT_SERVICE_TIMEOUT:g})")
    return p


def _positive(value: str) -> float:
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{value!r} is not a number of seconds") from None
    if not number > 0 or number == float("inf"):
        raise argparse.ArgumentTypeError(f"{value!r}: must be a positive, finite number")
    return number


def check_args(args: argparse.Namespace) -> None:
    """Combinations argparse cannot check; CliError naming the problem."""
    if args.task is None and args.text is None:
        raise CliError("give a task (id or name) or --text")
    if args.task is not None and args.text is not None:
        raise CliError("give either a task or --text, not both")
    if args.text is not None and not args.text.strip():
        raise CliError("--text: empty sentence")


def needs_names(args: argparse.Namespace) -> bool:
    """Whether resolving ``args`` needs the database (a sentence or any non-numeric value)."""
    if args.text is not None:
        return True
    values = [args.task, args.robot, args.object, args.user, args.place]
    return any(v is not None and not v.strip().lstrip("+-").isdigit() for v in values)


def plan_request(args: argparse.Namespace, source: NameSource | None) -> Request:
    """The :class:`Request` the arguments ask for. ``--robot/--object/--user/--place`` given
    with ``--text`` override what the sentence says; ``--user`` is also who "me" is.
    Raises CliError or UnresolvedRequest."""
    check_args(args)
    names: dict[int, str] = {}

    def ref(value: str | None, kind: str) -> int | None:
        if value is None:
            return None
        ident, name = resolve_ref(value, kind, source)
        if name:
            names[ident] = name
        return ident

    user = ref(args.user, "user")
    if args.text is not None:
        if source is None:
            raise CliError("--text needs the database to resolve names")
        vocab = Vocabulary([e for t in ROLE_OF_TYPE for e in source.of_type(t)])
        req = resolve_text(args.text, vocab, default_user=user or DEFAULT_USER)
    else:
        req = Request(ref(args.task, "task") or 0)
    for attr, value, kind in (("robot_id", args.robot, "robot"),
                              ("object_id", args.object, "object"),
                              ("user_id", args.user, "user"), ("place_id", args.place, "place")):
        ident = user if kind == "user" else ref(value, kind)
        if ident is not None:
            setattr(req, attr, ident)
    req.names = {**req.names, **names}
    return req


def _field(msg: Any, name: str, kind: type | tuple[type, ...]) -> Any:
    """``msg.<name>`` if it is of ``kind``; TypeError naming the field otherwise (a message of
    another type, a malformed double)."""
    value = getattr(msg, name, _MISSING)
    if value is _MISSING:
        raise TypeError(f"{type(msg).__name__} has no field {name!r}")
    if isinstance(value, bool) and kind is not bool or not isinstance(value, kind):
        raise TypeError(f"field {name!r}: {type(value).__name__} where a message has "
                        f"{getattr(kind, '__name__', kind)}")
    return value


_MISSING = object()
_NUMBER = (int, float)


def describe_status(status: Any) -> str:
    """One line for a ``tms_msg_ts/TaskStatus``: state, done/total, running subtasks, message."""
    line = (f"run {_field(status, 'run_id', int)}: {_field(status, 'state', str)} "
            f"{_field(status, 'done', int)}/{_field(status, 'total', int)}")
    active = _field(status, "active", (list, tuple))
    if active:
        if not all(isinstance(a, str) for a in active):
            raise TypeError("field 'active': labels are strings")
        line += f" [{', '.join(active)}]"
    message = _field(status, "message", str)
    if message:
        line += f" - {message}"
    return line


def _stamp(msg: Any) -> float | None:
    """A message's header stamp in s (None without a header: test doubles, old messages)."""
    stamp = getattr(getattr(msg, "header", None), "stamp", None)
    if stamp is None or not callable(getattr(stamp, "to_sec", None)):
        return None
    value = stamp.to_sec()
    return float(value) if isinstance(value, _NUMBER) and not isinstance(value, bool) else None


def describe_event(event: Any, sim_seconds: float | None = None, sim: bool = False) -> str:
    """One line for a ``tms_msg_ts/SubtaskEvent`` that ended a subtask. Its ``duration`` is
    wall-clock time; under the simulator ``sim_seconds`` (from the events' stamps) is shown too."""
    label, what = _field(event, "label", str), _field(event, "event", str)
    line = f"  {label} {what}"
    if what != "started":
        duration = _field(event, "duration", _NUMBER)
        if sim and sim_seconds is not None:
            line += f" after {span(sim_seconds, duration, True, 2)}"
        else:
            line += f" after {seconds(duration, WALL, 2)}"
    message = _field(event, "message", str)
    if message:
        line += f": {message}"
    return line


def describe_journal_run(row: Mapping[str, Any]) -> str:
    """One line for a run as the journal holds it (``tms_msg_db/JournalRun`` fields)."""
    if not isinstance(row, Mapping):
        raise TypeError(f"row: a journal run (a mapping), not {type(row).__name__}")
    run_id, state, message = row.get("run_id"), row.get("state", ""), row.get("message", "")
    if isinstance(run_id, bool) or not isinstance(run_id, int) \
            or not isinstance(state, str) or not isinstance(message, str):
        raise TypeError("row: run_id an int, state and message strings (JournalRun)")
    line = f"run {run_id}: {state}"
    if message:
        line += f" - {message}"
    return line + " (from the journal)"


@dataclass
class RunTracker:
    """Follows one run: turns status messages and subtask events into lines to print, and
    notes how the run ended. ``sim``: ROS time is sim time (durations then say both)."""

    run_id: int
    sim: bool = False
    outcome: str | None = None
    reason: str = ""
    last_state: str = "unknown (no status received)"
    _last: tuple | None = None
    _last_failure: str = ""
    _started: dict[str, float] = field(default_factory=dict)

    def on_status(self, status: Any) -> str | None:
        """The line to print for ``status`` if it is of this run and says something new."""
        if status.run_id != self.run_id or self.outcome is not None:
            return None
        key = (status.state, tuple(status.active), status.done, status.total, status.message)
        if key == self._last:
            return None
        self._last = key
        self.last_state = f"{status.state} {status.done}/{status.total}"
        if status.state in TERMINAL:
            self.outcome = status.state
            self.reason = status.message or self._last_failure
        return describe_status(status)

    def on_event(self, event: Any) -> str | None:
        """The line to print for a subtask event of this run (ends only; starts show up in the
        status's active list)."""
        if event.run_id != self.run_id or self.outcome is not None:
            return None
        stamp = _stamp(event)
        if event.event == "started":
            if stamp is not None:
                self._started[event.label] = stamp
            return None
        if event.event != "succeeded":
            self._last_failure = f"subtask {event.label} {event.event}" + (
                f": {event.message}" if event.message else "")
        return self._describe(event, stamp)

    def on_late_event(self, event: Any) -> str | None:
        """The line for a subtask end of this run that came after its final status (events
        travel on a topic of their own)."""
        if event.run_id != self.run_id or event.event == "started":
            return None
        return self._describe(event, _stamp(event))

    def _describe(self, event: Any, stamp: float | None) -> str:
        began = self._started.pop(event.label, None)
        sim_seconds = stamp - began if stamp is not None and began is not None else None
        return describe_event(event, sim_seconds, self.sim)

    def on_journal(self, row: Mapping[str, Any]) -> str | None:
        """The line to print for the journal's row of this run, if it says the run ended."""
        line = describe_journal_run(row)  # checks the row
        if row["run_id"] != self.run_id or self.outcome is not None:
            return None
        state = row.get("state", "")
        if state not in TERMINAL:
            return None
        self.outcome, self.reason = state, row.get("message", "") or self._last_failure
        self.last_state = state
        return line


@dataclass(frozen=True)
class Look:
    """What one look at the ROS graph saw: the master's identity ((pid, /run_id), None when it
    does not answer) and the URI of the scheduler's service (None when none is registered)."""

    master: tuple[int, str] | None
    scheduler: str | None


@dataclass
class Verdict:
    """What to do after a look: lines to print, whether to subscribe again (a new master does
    not know this node's subscriptions), whether to read the run from the journal now."""

    notes: list[str] = field(default_factory=list)
    resubscribe: bool = False
    read_journal: bool = False


class ConnectionWatch:
    """Notices, from one :class:`Look` after another, that the master or the scheduler went
    away or was restarted while a run was followed.

    After either, the run's outcome may never come on the topics (a restarted scheduler ends
    the runs it finds running before this client is connected to it), so the journal is read at
    every look until a status of the run arrives again (:meth:`heard`) or the run ends.
    """

    def __init__(self, run_id: int, first: Look, master_uri: str) -> None:
        if not isinstance(first, Look):
            raise TypeError(f"first: a Look, not {type(first).__name__}")
        if isinstance(run_id, bool) or not isinstance(run_id, int) \
                or not isinstance(master_uri, str):
            raise TypeError("run_id: an int; master_uri: a string")
        self.run_id, self.master_uri = run_id, master_uri
        self.master, self.scheduler = first.master, first.scheduler
        self.journal_mode = False
        self._master_away = first.master is None
        self._scheduler_away = first.scheduler is None

    def heard(self) -> None:
        """A status of the run arrived: the topics carry the run again."""
        if not (self._master_away or self._scheduler_away):
            self.journal_mode = False

    def update(self, look: Look) -> Verdict:
        """What the look means; see :class:`Verdict`."""
        if not isinstance(look, Look):
            raise TypeError(f"look: a Look, not {type(look).__name__}")
        v = Verdict()
        if look.master is None:
            if not self._master_away:
                v.notes.append(f"the ROS master at {self.master_uri} does not answer; waiting "
                               f"for it (run {self.run_id}'s outcome is then read from the "
                               f"journal)")
            self._master_away = self.journal_mode = True
            return v
        if self.master is not None and not same_master(self.master, look.master):
            v.notes.append(f"the ROS master restarted ({_who(self.master)} -> "
                           f"{_who(look.master)}): subscribing again, and reading run "
                           f"{self.run_id} from the journal")
            v.resubscribe = True
            self.journal_mode = True
        elif self._master_away:
            v.notes.append(f"the ROS master at {self.master_uri} answers again")
        self.master, self._master_away = look.master, False
        if look.scheduler is None:
            if not self._scheduler_away:
                v.notes.append("the task scheduler (tms_ts_master) is gone; waiting for it to "
                               f"come back (run {self.run_id}'s outcome is then read from the "
                               "journal)")
            self._scheduler_away = self.journal_mode = True
        else:
            if self._scheduler_away:
                v.notes.append("the task scheduler is back")
            elif self.scheduler is not None and look.scheduler != self.scheduler \
                    and not v.resubscribe:
                v.notes.append(f"the task scheduler restarted; reading run {self.run_id} from "
                               "the journal")
                self.journal_mode = True
            self.scheduler, self._scheduler_away = look.scheduler, False
        v.read_journal = self.journal_mode
        return v


def same_master(seen: tuple[int, str], now: tuple[int, str]) -> bool:
    """Whether two (pid, /run_id) identities are one master: the same pid, and no two different
    run ids (a bare ``rosmaster`` gets its /run_id when roslaunch first starts nodes on it)."""
    for identity in (seen, now):
        if not (isinstance(identity, tuple) and len(identity) == 2
                and isinstance(identity[0], int) and isinstance(identity[1], str)):
            raise TypeError("a master's identity is a (pid, run_id) pair: (int, str)")
    return seen[0] == now[0] and (not seen[1] or not now[1] or seen[1] == now[1])


def _who(identity: tuple[int, str]) -> str:
    pid, run_id = identity
    return f"run_id {run_id}" if run_id else f"pid {pid}"


def first_line(exc: BaseException) -> str:
    """An exception as one line, for messages (no traceback)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__

