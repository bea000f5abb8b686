"""Reading the seed file (config/seed.yaml): the ID table and initial states. ROS-free.

The format is documented at the top of config/seed.yaml and in the package README.
"""
from __future__ import annotations

import os
from typing import Any

import yaml

from tms_db.store import (
    FIELD_KINDS,
    STATE_FIELDS,
    TYPES,
    DbError,
    approach_poses,
    check_etcdata,
    check_record,
    format_approach_poses,
    format_capabilities,
    format_deadline,
    parse_angle,
    type_of_id,
)

# libyaml's loader when PyYAML has it (several times faster; the same documents)
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

# Convenience keys of a seed row on top of the Tmsdb fields (the section a key is for, if one).
_EXTRA_KEYS = ("aliases", "approach", "capabilities", "deadline")
_KEY_SECTION = {"capabilities": "robot", "deadline": "subtask"}


def load_seed(path: str) -> list[dict[str, Any]]:
    """Rows of the seed file as [{"definition": record, "state": record or None}], in file order.

    ``state`` is set for rows that give a pose, place or state: that seeds the current state.
    """
    if not isinstance(path, str | os.PathLike):  # open(True) would open, then close, fd 1
        raise DbError(f"seed file: a path is a string, got {type(path).__name__}")
    try:
        with open(path, encoding="utf-8") as f:
            doc = yaml.load(f, Loader=_LOADER)  # a safe loader (no Python objects)
    except FileNotFoundError:
        raise DbError(f"seed file {path} not found") from None
    except yaml.YAMLError as exc:
        raise DbError(f"seed file {path} is not valid YAML: {exc}") from None
    except RecursionError:
        raise DbError(f"seed file {path}: nested too deeply") from None
    if doc is None:
        return []
    if not isinstance(doc, dict):
        raise DbError(f"seed file {path}: the top level must map a type to a list of rows")
    rows: list[dict[str, Any]] = []
    seen: dict[int, str] = {}
    for section, entries in doc.items():
        if section not in TYPES.values():
            raise DbError(f"seed file {path}: unknown section {section!r}; sections are the "
                          f"types {', '.join(TYPES.values())}")
        if entries is None:
            continue
        if not isinstance(entries, list):
            raise DbError(f"seed file {path}: section {section!r} must be a list of rows")
        for index, entry in enumerate(entries):
            where = f"seed file {path}: {section}[{index}]"
            row = _row(entry, section, where)
            rid = row["definition"]["id"]
            if rid in seen:
                raise DbError(f"{where}: id {rid} is defined twice (also in {seen[rid]})")
            seen[rid] = f"{section}[{index}]"
            rows.append(row)
    return rows


def _row(entry: Any, section: str, where: str) -> dict[str, Any]:
    if not isinstance(entry, dict):
        raise DbError(f"{where}: a row must be a mapping of fields, got {entry!r}")
    if "id" not in entry:
        raise DbError(f"{where}: row without 'id'")
    rid = entry["id"]
    if isinstance(rid, bool) or not isinstance(rid, int):
        raise DbError(f"{where}: field 'id' must be an integer, got {rid!r}")
    where = f"{where} (id {rid})"
    try:
        expected = type_of_id(rid)
    except DbError as exc:
        raise DbError(f"{where}: {exc}") from None
    if expected != section:
        raise DbError(f"{where}: id {rid} is a {expected} id but sits in section {section!r}")
    unknown = sorted(set(entry) - set(FIELD_KINDS) - set(_EXTRA_KEYS))
    if unknown:
        raise DbError(f"{where}: unknown key(s) {', '.join(map(str, unknown))}; use Tmsdb field "
                      f"names, 'aliases', 'approach', 'capabilities' (robots) or 'deadline' "
                      f"(subtasks)")
    for key, only in _KEY_SECTION.items():
        if key in entry and section != only:
            raise DbError(f"{where}: {key!r} is for {only} rows, not {section!r}")
    rec: dict[str, Any] = {}
    for key, value in entry.items():
        if key in _EXTRA_KEYS:
            continue
        if FIELD_KINDS[key] is float:
            try:
                value = parse_angle(value)
            except ValueError as exc:
                raise DbError(f"{where}: field {key!r}: {exc}") from None
        rec[key] = value
    if rec.get("type", section) != section:
        raise DbError(f"{where}: field 'type' = {rec['type']!r} does not fit section {section!r}")
    rec["type"] = section
    if "aliases" in entry:
        if "note" in entry:
            raise DbError(f"{where}: give either 'aliases' or 'note', not both")
        rec["note"] = _aliases(entry["aliases"], where)
    # approach poses, capabilities and a deadline are key;value pairs of one etcdata string
    etc = []
    if "approach" in entry:
        etc.append(_approach(entry["approach"], where))
    if "capabilities" in entry:
        etc.append(_capabilities(entry["capabilities"], where))
    if "deadline" in entry:
        etc.append(_deadline(entry["deadline"], where))
    if etc:
        if "etcdata" in entry:
            given = [k for k in ("approach", "capabilities", "deadline") if k in entry]
            raise DbError(f"{where}: give either {' / '.join(map(repr, given))} or 'etcdata', "
                          f"not both")
        rec["etcdata"] = ";".join(t for t in etc if t)
    if not isinstance(rec.get("name"), str) or not rec["name"].strip():
        raise DbError(f"{where}: row needs a non-empty 'name'")
    definition = check_record(rec, where)
    check_etcdata(section, definition["etcdata"], where)
    state = dict(definition) if any(k in entry for k in STATE_FIELDS) else None
    return {"definition": definition, "state": state}


def _aliases(value: Any, where: str) -> str:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list):
        raise DbError(f"{where}: 'aliases' must be a list of names, got {value!r}")
    names = []
    for k, name in enumerate(value):
        if not isinstance(name, str | int | float) or isinstance(name, bool):
            raise DbError(f"{where}: aliases[{k}] must be a name, got {name!r}")
        name = str(name).strip()  # YAML may read an alias such as 1 or yes as a non-string
        if not name or ";" in name:
            raise DbError(f"{where}: aliases[{k}] {name!r} is empty or contains ';'")
        names.append(name)
    return ";".join(names)


def _approach(value: Any, where: str) -> str:
    if not isinstance(value, dict):
        raise DbError(f"{where}: 'approach' must map a robot name to [x, y, yaw], got {value!r}")
    poses = {}
    for robot, pose in value.items():
        if not isinstance(robot, str) or not robot.strip() or ";" in robot or "," in robot:
            raise DbError(f"{where}: approach robot name {robot!r} is empty or contains ; or ,")
        if not isinstance(pose, list) or len(pose) != 3:
            raise DbError(f"{where}: approach pose of {robot!r} must be [x, y, yaw], got {pose!r}")
        try:
            values = [parse_angle(v) for v in pose]
        except ValueError as exc:
            raise DbError(f"{where}: approach pose of {robot!r}: {exc}") from None
        poses[robot.strip()] = values
    text = format_approach_poses(poses)
    approach_poses(text)  # rejects NaN/inf with a clear message
    return text


def _capabilities(value: Any, where: str) -> str:
    if not isinstance(value, list):
        raise DbError(f"{where}: 'capabilities' must be a list of subtask ids, got {value!r}")
    for k, sid in enumerate(value):
        if isinstance(sid, bool) or not isinstance(sid, int):
            raise DbError(f"{where}: capabilities[{k}] must be a subtask id, got {sid!r}")
    try:
        return format_capabilities(value)
    except DbError as exc:
        raise DbError(f"{where}: 'capabilities': {exc}") from None


def _deadline(value: Any, where: str) -> str:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DbError(f"{where}: 'deadline' must be a number of seconds, got {value!r}")
    try:
        return format_deadline(value)
    except (DbError, OverflowError) as exc:
        raise DbError(f"{where}: 'deadline' = {value!r}: {exc}") from None
