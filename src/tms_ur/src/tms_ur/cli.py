"""ROS-free parts of ``rosrun tms_ur request``: arguments, ids-or-names, following a run.

Ids may be given as numbers (``--robot 2002``) or as names/aliases from the database
(``--robot smartpal5_1``, ``--robot SmartPalV``). Names are looked up through a
:class:`NameSource` (the script backs it with the DB client; tests with a :class:`Vocabulary`).
"""
from __future__ import annotations

import argparse
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from tms_ur.text import ROLE_OF_TYPE, Entity, Request, Vocabulary
from tms_ur.text import resolve as resolve_text

EXIT_OK = 0
EXIT_FAILED = 1  # rejected, aborted, preempted, timed out, scheduler or DB not there
EXIT_USAGE = 2  # bad arguments or names that resolve to nothing (or to several things)
EXIT_INTERRUPTED = 130

DEFAULT_TIMEOUT = 600.0
DEFAULT_SERVICE_TIMEOUT = 5.0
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


def parse_ref(value: str, option: str) -> int | str:
    """``'2002'`` -> 2002, ``'smartpal5_1'`` -> ``'smartpal5_1'``; CliError for empty or
    negative values."""
    text = value.strip()
    if not text:
        raise CliError(f"{option}: empty value")
    if text.lstrip("+-").isdigit():
        number = int(text)
        if number < 0:
            raise CliError(f"{option}: {value!r} is negative; ids are 0 or positive")
        return number
    return text


def check_id(ident: int, kind: str, option: str) -> int:
    """``ident`` if it lies in the id range of ``kind``; 0 (none/any) is allowed but for tasks."""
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
    p.add_argument("--service-timeout", type=_positive, default=DEFAULT_SERVICE_TIMEOUT,
                   help=f"how long to wait for tms_ts_master and tms_db_reader (default "
                        f"{DEFAULT_SERVICE_TIMEOUT:g} s)")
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


def describe_status(status: Any) -> str:
    """One line for a ``tms_msg_ts/TaskStatus``: state, done/total, running subtasks, message."""
    line = f"run {status.run_id}: {status.state} {status.done}/{status.total}"
    if status.active:
        line += f" [{', '.join(status.active)}]"
    if status.message:
        line += f" - {status.message}"
    return line


def describe_event(event: Any) -> str:
    """One line for a ``tms_msg_ts/SubtaskEvent`` that ended a subtask."""
    line = f"  {event.label} {event.event}"
    if event.event != "started":
        line += f" after {event.duration:.2f} s"
    if event.message:
        line += f": {event.message}"
    return line


@dataclass
class RunTracker:
    """Follows one run: turns status messages and subtask events into lines to print, and
    notes how the run ended."""

    run_id: int
    outcome: str | None = None
    reason: str = ""
    last_state: str = "unknown (no status received)"
    _last: tuple | None = None
    _last_failure: str = ""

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
        if event.run_id != self.run_id or self.outcome is not None or event.event == "started":
            return None
        if event.event != "succeeded":
            self._last_failure = f"subtask {event.label} {event.event}" + (
                f": {event.message}" if event.message else "")
        return describe_event(event)


def first_line(exc: BaseException) -> str:
    """An exception as one line, for messages (no traceback)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__

