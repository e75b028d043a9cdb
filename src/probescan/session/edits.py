"""Deleting and restoring probed points, journalled: nothing measured is ever lost.

A point's row is never changed or removed. Each delete or restore is a row of its own in
the table ``point_edit`` (created in the journal the first time a point is edited, so a
session that was never edited keeps its original schema):

=========== =======================================================================
column      meaning
=========== =======================================================================
id          the edit's number, in the order the edits were made
point_id    the point edited
action      ``delete`` or ``restore``
time_utc    when (ISO 8601, ms)
note        why (the operator's words, may be empty)
=========== =======================================================================

A point is deleted when its latest edit is a ``delete``. Undo is one more edit, the
inverse of the latest one, so the history itself is kept too.
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass
from datetime import UTC, datetime

from probescan.errors import InputError
from probescan.session.journal import Session

ACTIONS = ("delete", "restore")

EDIT_SCHEMA = """CREATE TABLE IF NOT EXISTS point_edit (
    id INTEGER PRIMARY KEY,
    point_id INTEGER NOT NULL REFERENCES point(id),
    action TEXT NOT NULL CHECK (action IN ('delete', 'restore')),
    time_utc TEXT NOT NULL,
    note TEXT NOT NULL DEFAULT ''
)"""


@dataclass(frozen=True)
class PointEdit:
    """One journalled delete or restore of a point."""

    id: int
    point_id: int
    action: str
    time_utc: str
    note: str


def point_edits(session: Session) -> list[PointEdit]:
    """Every edit of the session's points, oldest first (none when never edited)."""
    conn = _conn(session)
    if not _has_table(conn):
        return []
    rows = conn.execute("SELECT id, point_id, action, time_utc, note FROM point_edit ORDER BY id")
    return [PointEdit(int(r[0]), int(r[1]), str(r[2]), str(r[3]), str(r[4])) for r in rows]


def deleted_point_ids(session: Session) -> set[int]:
    """Ids of the points whose latest edit is a delete."""
    latest: dict[int, str] = {}
    for e in point_edits(session):
        latest[e.point_id] = e.action
    return {pid for pid, action in latest.items() if action == "delete"}


def edit_point(session: Session, point_id: int, action: str, *, note: str = "") -> PointEdit:
    """Delete or restore a point (one journal row, committed before it returns).

    Raises
    ------
    InputError
        No such point, an unknown action, or the point already in that state (deleting a
        deleted point, restoring one that is not deleted).
    """
    if action not in ACTIONS:
        raise InputError("point edit", f"action must be one of {ACTIONS}, got {action!r}")
    conn = _conn(session)
    found = conn.execute("SELECT 1 FROM point WHERE id = ?", (int(point_id),)).fetchone()
    if found is None:
        raise InputError(f"point {point_id}", "no such point in the session")
    deleted = int(point_id) in deleted_point_ids(session)
    if deleted == (action == "delete"):
        state = "deleted" if deleted else "not deleted"
        raise InputError(f"point {point_id}", f"is {state} already")
    when = datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
    with conn:
        conn.execute(EDIT_SCHEMA)  # with the first edit
        cur = conn.execute(
            "INSERT INTO point_edit (point_id, action, time_utc, note) VALUES (?, ?, ?, ?)",
            (int(point_id), action, when, str(note)),
        )
    return PointEdit(int(cur.lastrowid), int(point_id), action, when, str(note))


def undo_last_edit(session: Session) -> PointEdit:
    """Journal the inverse of the latest edit (a delete undone is a restore, and back).

    Raises
    ------
    InputError
        Nothing edited yet.
    """
    edits = point_edits(session)
    if not edits:
        raise InputError("undo", "no point has been deleted or restored in this session")
    last = edits[-1]
    inverse = "restore" if last.action == "delete" else "delete"
    return edit_point(session, last.point_id, inverse, note=f"undo of edit {last.id}")


def _conn(session: Session) -> sqlite3.Connection:
    conn = session._conn  # the writer's connection: the edit commits under its lock
    if conn is None:
        raise InputError(str(session.path), "the session is closed")
    return conn


def _has_table(conn: sqlite3.Connection) -> bool:
    row = conn.execute(
        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'point_edit'"
    ).fetchone()
    return row is not None
