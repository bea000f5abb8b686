"""Plain-text user requests ("SmartPalV, bring me the chipstar") -> task request ids.

ROS-free. A :class:`Vocabulary` holds the spoken names of the database entities (name, aliases
from the ID table's ``note``, tags from ``tag``, the task's RPN from ``etcdata``); :func:`resolve`
finds them in a sentence and returns a :class:`Request`, or raises :class:`UnresolvedRequest`
saying which part it could not resolve.

Matching works on a normalised text (NFKC, case-folded, punctuation turned into spaces), so
full-width and half-width forms, case and punctuation do not matter. Latin aliases must match
whole words; Japanese aliases match anywhere, because Japanese is written without spaces. Where
matches overlap the longest wins.
"""
from __future__ import annotations

import re
import reprlib
import unicodedata
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

# Which request field an entity type fills.
ROLE_OF_TYPE = {
    "task": "task",
    "robot": "robot",
    "object": "object",
    "person": "user",
    "furniture": "place",
    "space": "place",
    "structure": "place",
}
PLACEHOLDERS = ("oid", "uid", "pid", "rid")
# First-person words mean the speaker (the default user), whoever the DB gives them to.
SPEAKER_WORDS = frozenset(
    {"me", "i", "my", "myself", "私", "わたし", "わたくし", "僕", "ぼく", "俺", "おれ", "あたし"})
# Words that are no entity and carry nothing; left out of "unrecognised" reports.
_STOPWORDS = frozenset(
    "a an the please for to from with and of some one can could would will you it this that "
    "here there now up over on in at by".split()
    + ["ください", "下さい", "から", "まで", "して", "お願い", "おねがい", "します"])
# Japanese particles stripped from the edges of an unrecognised chunk ("バナナを" -> "バナナ").
_PARTICLES = "をにがはのへとでもやよね"
_LIST_MAX = 8


class UnresolvedRequest(ValueError):
    """A part of the request could not be resolved; the message says which and what is known.

    ``part`` is the request field concerned (task, robot, object, user, place, text) and
    ``candidates`` the entity names that matched when the problem is an ambiguity.
    """

    def __init__(self, message: str, part: str, candidates: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.part = part
        self.candidates = list(candidates)


@dataclass(frozen=True)
class Entity:
    """One database entity as far as naming is concerned."""

    id: int
    type: str
    name: str
    aliases: tuple[str, ...] = ()
    tags: tuple[str, ...] = ()
    rpn: str = ""

    @property
    def needs(self) -> frozenset[str]:
        """The placeholders (oid, uid, pid, rid) the task's subtask string uses."""
        return task_placeholders(self.rpn)

    @property
    def label(self) -> str:
        """``name (first alias)`` as shown in lists of known entities."""
        return f"{self.name} ({self.aliases[0]})" if self.aliases else self.name


def task_placeholders(rpn: str) -> frozenset[str]:
    """Placeholders used as subtask arguments in an RPN string (``9001$oid 9003$uid +``)."""
    if not isinstance(rpn, str):
        raise TypeError(f"an RPN string is a str, got {type(rpn).__name__}")
    found = set()
    for token in rpn.split():
        found.update(arg for arg in token.split("$")[1:] if arg in PLACEHOLDERS)
    return frozenset(found)


def split_list(value: Any) -> tuple[str, ...]:
    """``'a;b; c'`` or a sequence of strings -> ``('a', 'b', 'c')`` (empty parts dropped).
    TypeError for anything else (a sequence's items may be numbers too, made strings)."""
    if value is None:
        return ()
    if isinstance(value, str):
        parts = value.split(";")
    elif isinstance(value, Iterable) and not isinstance(value, bytes | bytearray | Mapping):
        parts = []
        for v in value:
            # str() of a container would make a name of its repr (none at all, nested deep)
            if isinstance(v, bool) or not isinstance(v, str | int | float):
                raise TypeError(f"a list of names holds {reprlib.repr(v)}, not a name")
            parts.append(str(v))
    else:
        raise TypeError(f"a list of names is a ';'-separated str or a sequence of str, got "
                        f"{type(value).__name__}")
    return tuple(p.strip() for p in parts if p and p.strip())


def entity_from_record(record: Mapping[str, Any]) -> Entity:
    """An :class:`Entity` from a dict with id, type, name and optionally note/aliases, tag/tags,
    etcdata/rpn. Raises ValueError naming the missing or bad field (TypeError for a record
    that is no map)."""
    if not isinstance(record, Mapping):
        raise TypeError(f"an entity record is a map, got {type(record).__name__}")
    for key in ("id", "type", "name"):
        if key not in record or _empty(record[key]):
            # reprlib: a record nested deep has no repr at all
            raise ValueError(f"entity record {reprlib.repr(dict(record))} has no {key!r}")
    try:
        ident = int(record["id"])
    except (TypeError, ValueError, OverflowError):  # OverflowError: int(inf)
        raise ValueError(f"entity record field 'id' is not an integer: "
                         f"{reprlib.repr(record['id'])}") from None
    for key in ("type", "name"):
        if isinstance(record[key], bool) or not isinstance(record[key], str | int | float):
            raise ValueError(f"entity record field {key!r} is not a name: "
                             f"{reprlib.repr(record[key])}")
    aliases = split_list(record.get("aliases", record.get("note")))
    tags = split_list(record.get("tags", record.get("tag")))
    kind = str(record["type"]).strip().lower()
    # Only a task's etcdata is an RPN string (furniture keeps approach poses there).
    rpn = (record.get("rpn", record.get("etcdata")) or "") if kind == "task" else ""
    if not isinstance(rpn, str):
        raise ValueError(f"entity record {ident}: the RPN (etcdata) is not a str: "
                         f"{reprlib.repr(rpn)}")
    return Entity(ident, kind, str(record["name"]).strip(), aliases, tags, rpn)


def _empty(value: object) -> bool:
    """None or ''; ``value in (None, "")`` would compare a numpy array elementwise."""
    return value is None or (isinstance(value, str) and value == "")


def normalise(text: str) -> str:
    """NFKC, case-folded, every character that is no letter, digit or mark turned into a space,
    runs of spaces collapsed. Used on both the sentence and the names."""
    out = []
    for ch in unicodedata.normalize("NFKC", text).casefold():
        out.append(ch if unicodedata.category(ch)[0] in "LNM" else " ")
    return re.sub(r" +", " ", "".join(out)).strip()


def _spaced(ch: str) -> bool:
    """Whether ``ch`` belongs to a script written with spaces between words (so a match must
    not start or end inside a word). Wide/full-width characters (CJK, kana) are not."""
    return ch.isalnum() and unicodedata.east_asian_width(ch) not in ("W", "F")


def _find_all(text: str, needle: str) -> list[tuple[int, int]]:
    """Spans of ``needle`` in ``text``, whole-word at edges that are Latin-like."""
    spans = []
    start = text.find(needle)
    while start >= 0:
        end = start + len(needle)
        ok_left = not (_spaced(needle[0]) and start > 0 and _spaced(text[start - 1]))
        ok_right = not (_spaced(needle[-1]) and end < len(text) and _spaced(text[end]))
        if ok_left and ok_right:
            spans.append((start, end))
        start = text.find(needle, start + 1)
    return spans


_SPEAKER = Entity(0, "person", "(the speaker)")


@dataclass
class Request:
    """The ids of a task request, as sent to ``tms_ts_master`` (0 = not given)."""

    task_id: int
    robot_id: int = 0
    object_id: int = 0
    user_id: int = 0
    place_id: int = 0
    names: dict[int, str] = field(default_factory=dict, compare=False, repr=False)

    def explain(self) -> str:
        """``task 8001 get_object, robot 2002 smartpal5_1, object 7001 chipstar_red, ...``."""
        def part(kind: str, ident: int) -> str:
            name = self.names.get(ident)
            return f"{kind} {ident} {name}" if name else f"{kind} {ident}"

        parts = [part("task", self.task_id)]
        parts.append(part("robot", self.robot_id) if self.robot_id
                     else "robot 0 (the system chooses)")
        for kind, ident in (("object", self.object_id), ("user", self.user_id),
                            ("place", self.place_id)):
            if ident:
                parts.append(part(kind, ident))
        return ", ".join(parts)


class Vocabulary:
    """The spoken names of a set of entities, indexed for :func:`resolve`."""

    def __init__(self, records: Iterable[Mapping[str, Any] | Entity]) -> None:
        """Build from entity dicts (see :func:`entity_from_record`) or :class:`Entity` values."""
        self.entities: dict[int, Entity] = {}
        for rec in records:
            ent = rec if isinstance(rec, Entity) else entity_from_record(rec)
            self.entities[ent.id] = ent
        # normalised name/alias/id -> entities, as written in the DB (for exact look-ups)
        self.names: dict[str, list[Entity]] = {}
        for ent in self.entities.values():
            for form in {normalise(s) for s in (ent.name, str(ent.id), *ent.aliases)}:
                if form:
                    self.names.setdefault(form, []).append(ent)
        # normalised spoken form -> entities, for sentences: request words only, and the
        # speaker words go to the speaker only
        self.index: dict[str, list[Entity]] = {}
        for word in SPEAKER_WORDS:
            self.index[normalise(word)] = [_SPEAKER]
        for ent in self.entities.values():
            if ent.type not in ROLE_OF_TYPE:
                continue  # subtasks, sensors: their names ("move", "give") are no request words
            for form in {normalise(s) for s in (ent.name, str(ent.id), *ent.aliases)}:
                if form and form not in SPEAKER_WORDS:
                    bucket = self.index.setdefault(form, [])
                    if ent not in bucket:
                        bucket.append(ent)

    @classmethod
    def from_tmsdb(cls, msgs: Iterable[Any]) -> Vocabulary:
        """Build from ``tms_msg_db/Tmsdb`` messages (anything with id, type, name, note, tag,
        etcdata attributes): aliases from ``note``, tags from ``tag``, a task's RPN from
        ``etcdata``. TypeError naming the message that lacks one."""
        if isinstance(msgs, str | bytes) or not isinstance(msgs, Iterable):
            raise TypeError(f"Tmsdb messages come as a sequence, got {type(msgs).__name__}")
        records = []
        for i, m in enumerate(msgs):
            try:
                records.append({k: getattr(m, k) for k in
                                ("id", "type", "name", "note", "tag", "etcdata")})
            except AttributeError as exc:
                raise TypeError(f"msgs[{i}] is not a Tmsdb message: {exc}") from None
        return cls(records)

    def of_role(self, role: str) -> list[Entity]:
        """Entities that fill ``role`` (task, robot, object, user, place), by id."""
        return sorted((e for e in self.entities.values() if ROLE_OF_TYPE.get(e.type) == role),
                      key=lambda e: e.id)

    def known(self, role: str) -> str:
        """``smartpal5_1 (SmartPalV), kxp (KXP)`` for messages; long lists are cut."""
        ents = self.of_role(role)
        if not ents:
            return "none in the database"
        text = ", ".join(e.label for e in ents[:_LIST_MAX])
        if len(ents) > _LIST_MAX:
            text += f" and {len(ents) - _LIST_MAX} more"
        return text

    def named(self, name: str) -> list[Entity]:
        """Entities whose name, an alias or id is ``name`` (normalised: case, width,
        punctuation do not matter)."""
        return list(self.names.get(normalise(name), []))

    def lookup(self, name: str, role: str | None = None) -> Entity:
        """The entity whose name, alias or id is exactly ``name`` (normalised), optionally of a
        role. Raises :class:`UnresolvedRequest` when there is none or more than one."""
        found = [e for e in self.named(name)
                 if role is None or ROLE_OF_TYPE.get(e.type) == role]
        what = role or "entity"
        if not found:
            known = f"; known {what}s: {self.known(role)}" if role else ""
            raise UnresolvedRequest(f"no {what} named {name!r}{known}", role or "text")
        if len(found) > 1:
            cands = [f"{e.name} ({e.id})" for e in found]
            raise UnresolvedRequest(
                f"{name!r} names {len(found)} {what}s: {', '.join(cands)}; use a full name or id",
                role or "text", cands)
        return found[0]


@dataclass
class _Group:
    """Entities matched by the same span of the text."""

    start: int
    end: int
    entities: list[Entity]


def _match(text: str, vocab: Vocabulary) -> list[_Group]:
    hits = [(s, e, form) for form in vocab.index for s, e in _find_all(text, form)]
    hits.sort(key=lambda h: (h[0] - h[1], h[0]))  # longest first, then leftmost
    groups: list[_Group] = []
    for s, e, form in hits:
        same = next((g for g in groups if (g.start, g.end) == (s, e)), None)
        if same is not None:
            same.entities.extend(x for x in vocab.index[form] if x not in same.entities)
        elif not any(s < g.end and g.start < e for g in groups):
            groups.append(_Group(s, e, list(vocab.index[form])))
    return sorted(groups, key=lambda g: g.start)


def _leftover(text: str, spans: Iterable[tuple[int, int]]) -> list[str]:
    """The words of ``text`` that no span covers, minus stopwords and particles."""
    chars = list(text)
    for s, e in spans:
        chars[s:e] = " " * (e - s)
    words = []
    for chunk in "".join(chars).split():
        chunk = chunk.strip(_PARTICLES)
        if chunk and chunk not in _STOPWORDS and chunk not in words:
            words.append(chunk)
    return words


def resolve(text: str, vocabulary: Vocabulary, *, default_user: int = 1001,
            allow_no_robot: bool = True) -> Request:
    """Resolve a spoken request into task request ids.

    The task must be named; the ids its subtask string needs (oid, uid, pid) must be found —
    except the user, who defaults to ``default_user`` (also meant by "me", "私", ...). Ids named
    but not needed are kept. With no robot named the robot id is 0 when ``allow_no_robot`` (the
    scheduler then chooses or rejects), otherwise that is an error. Raises
    :class:`UnresolvedRequest` saying which part failed.
    """
    norm = normalise(text)
    quoted = repr(text.strip())
    if not norm:
        raise UnresolvedRequest("the request text is empty", "text")
    vocab = vocabulary
    groups = _match(norm, vocab)
    tag_spans, tagged = _tags_in(norm, vocab)
    unrecognised = _leftover(norm, [(g.start, g.end) for g in groups] + tag_spans)

    def hint() -> str:
        return f" (not understood: {', '.join(map(repr, unrecognised))})" if unrecognised else ""

    # One entity per span: break ties by tags named in the text ("red chipstar"), else ambiguous.
    chosen: dict[str, list[tuple[Entity, str]]] = {}
    for g in groups:
        ents = g.entities
        if len(ents) > 1:
            best = max(len(tagged.get(e.id, ())) for e in ents)
            if best:
                ents = [e for e in ents if len(tagged.get(e.id, ())) == best]
        spoken = norm[g.start:g.end]
        if len(ents) > 1:
            cands = [f"{e.name} ({e.type} {e.id})" for e in ents]
            raise UnresolvedRequest(
                f"{spoken!r} in {quoted} could mean {len(ents)} entities: {', '.join(cands)}; "
                f"say which, by its full name", _role(ents[0]), cands)
        role = "user" if ents[0] is _SPEAKER else ROLE_OF_TYPE[ents[0].type]
        chosen.setdefault(role, []).append((ents[0], spoken))

    speaker = vocab.entities.get(default_user, Entity(default_user, "person", ""))
    picked: dict[str, Entity] = {}
    for role, items in chosen.items():
        distinct: dict[int, tuple[Entity, str]] = {}
        for ent, spoken in items:
            ent = speaker if ent is _SPEAKER else ent
            distinct.setdefault(ent.id, (ent, spoken))
        if len(distinct) > 1:
            cands = [f"{e.name} ({spoken!r})" for e, spoken in distinct.values()]
            raise UnresolvedRequest(
                f"more than one {role} named in {quoted}: {', '.join(cands)}; name only one",
                role, cands)
        picked[role] = next(iter(distinct.values()))[0]

    task = picked.get("task")
    if task is None:
        raise UnresolvedRequest(
            f"no task named in {quoted}{hint()}; known tasks: {vocab.known('task')}", "task")
    needs = task.needs
    req = Request(task.id)

    robot = picked.get("robot")
    if robot is not None:
        req.robot_id = robot.id
    elif not allow_no_robot:
        raise UnresolvedRequest(
            f"no robot named in {quoted}{hint()}; known robots: {vocab.known('robot')}; say one, "
            f"or use robot_id 0 to let the system choose", "robot")

    place = picked.get("place")
    obj = picked.get("object")
    if obj is None and "oid" in needs:
        # The move target of e.g. simple_task may be furniture ("go to the shelf").
        obj = place or _by_tags(vocab, tagged, quoted)
        if obj is None:
            raise UnresolvedRequest(
                f"task {task.name} needs an object, but none is named in {quoted}{hint()}; "
                f"known objects: {vocab.known('object')}", "object")
    if place is None and "pid" in needs:
        raise UnresolvedRequest(
            f"task {task.name} needs a place, but none is named in {quoted}{hint()}; "
            f"known places: {vocab.known('place')}", "place")
    user = picked.get("user")
    if user is None and "uid" in needs:
        user = speaker

    if place is not None and obj is place and "pid" not in needs:
        place = None  # it was the move target; sending it twice would say nothing more
    req.object_id = obj.id if obj else 0
    req.place_id = place.id if place else 0
    req.user_id = user.id if user else 0
    req.names = {e.id: e.name for e in (task, robot, obj, place, user) if e and e.name}
    return req


def _role(ent: Entity) -> str:
    return "user" if ent is _SPEAKER else ROLE_OF_TYPE.get(ent.type, "text")


def _tags_in(text: str, vocab: Vocabulary) -> tuple[list[tuple[int, int]], dict[int, set[str]]]:
    """Spans of tags found in the text, and per entity id the tags of it found."""
    spans: list[tuple[int, int]] = []
    tagged: dict[int, set[str]] = {}
    for ent in vocab.entities.values():
        for tag in ent.tags:
            form = normalise(tag)
            found = _find_all(text, form) if form else []
            if found:
                spans.extend(found)
                tagged.setdefault(ent.id, set()).add(form)
    return spans, tagged


def _by_tags(vocab: Vocabulary, tagged: Mapping[int, set[str]], quoted: str) -> Entity | None:
    """The one object whose tags the text names most ("bring me a snack"); None if no object
    tag is named; UnresolvedRequest if several objects fit equally."""
    scored = [(len(tagged[e.id]), e) for e in vocab.of_role("object") if e.id in tagged]
    if not scored:
        return None
    best = max(n for n, _ in scored)
    top = [e for n, e in scored if n == best]
    if len(top) > 1:
        cands = [f"{e.name} ({e.id})" for e in top]
        raise UnresolvedRequest(
            f"the object in {quoted} could be any of {', '.join(cands)}; say which, by its name",
            "object", cands)
    return top[0]
