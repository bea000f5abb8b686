"""Exceptions of tms_db (ROS-free; re-exported by tms_db.store and tms_db.client)."""
from __future__ import annotations


class DbError(ValueError):
    """A bad query, write or seed file; the message names the field, id or value."""


class DbConnectionError(DbError):
    """The database itself cannot be reached or failed (not the caller's input): a retry later
    may succeed. The message names the database (a URL without its password)."""
