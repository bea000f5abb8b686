"""A stand-in ``tms_db_reader`` for the user-request tests, run inside the pytest node.

Answers tms_msg_db/TmsdbGetData by the reader's conventions, from plain entity records: the first
non-empty of id (+100000: the ID-table row), name (name or a ``;`` alias in ``note``,
case-insensitive, ``_`` = space), type. Anything else is refused with an error, as tms_db does.
"""
from __future__ import annotations

from tms_msg_db.msg import Tmsdb
from tms_msg_db.srv import TmsdbGetData, TmsdbGetDataResponse

DEFINITION_OFFSET = 100000


def _key(name: str) -> str:
    return " ".join(name.replace("_", " ").casefold().split())


class FakeDb:
    """In-process fake of tms_db_reader over a list of record dicts; records the queries."""

    def __init__(self, rospy, records: list[dict], service: str = "tms_db_reader") -> None:
        self.rows = [Tmsdb(**r) for r in records]
        self.queries: list[Tmsdb] = []
        self.service = rospy.Service(service, TmsdbGetData, self._on_query)

    def close(self) -> None:
        self.service.shutdown("test over")

    def _on_query(self, req):
        q = req.tmsdb
        self.queries.append(q)
        if q.id:
            ident = q.id - DEFINITION_OFFSET if q.id >= DEFINITION_OFFSET else q.id
            found = [r for r in self.rows if r.id == ident]
        elif q.name.strip():
            key = _key(q.name)
            found = [r for r in self.rows
                     if key in {_key(n) for n in [r.name, *r.note.split(";")] if n}]
        elif q.type.strip():
            found = [r for r in self.rows if r.type == q.type]
        else:
            raise ValueError("query names no id, name or type")
        return TmsdbGetDataResponse(tmsdb=found)
