"""Undo semantics of the caption-edit log, shared by every reader that asks what is in effect.

An undo is an event (``action='undo'``) whose parent is the event it undoes, always its chain's
head (`storage.edits.undo_edit`). Undoing an undo redoes: the original edit is back in effect.
So an edit is *undone* when the undo events hanging off it, each the parent of the next, are odd
in number; an undo event (one put in a correction set) is out of effect once it was undone
itself. `undoing` is that rule over rows in id order (`storage.browse` reads the whole log
anyway); `undone_among` applies it to chosen events over their undo descendants only, found
through the ``parent_id`` index (the overlay, correction sets, export).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable

from sqlalchemy import Select, select
from sqlalchemy.orm import Session

from storage.schema import CaptionEditRow

CHUNK = 5_000  # ids per IN list (SQLite's default limit on bound parameters is 32,766)


@dataclass(frozen=True)
class Undo:
    """The undo event that has an edit out of effect: its id and who undid it."""

    id: int
    author: str


def undoing(rows: Iterable[Any]) -> dict[int, Any]:
    """Event id → the row of the undo event that has that event out of effect now, over ``rows``
    (objects with ``id``, ``action``, ``parent_id``) in id order. An edit is out while the undo
    events hanging off it are odd in number (an undo of an undo re-applies the edit the first
    one undid, and undoing that takes it out once more); an undo event is out once it was itself
    undone. Rows other than undo events only count as parents; ``rows`` must hold every undo event
    that descends from an event through undo events for its answer to be right."""
    target_of: dict[int, int] = {}  # undo event id → the edit it toggles
    undone: dict[int, Any] = {}
    for row in rows:
        if row.action != "undo" or row.parent_id is None:
            continue
        if row.parent_id in target_of:  # an undo undone: out of effect for good (a later one redoes, not it)
            undone[row.parent_id] = row
        target = target_of.get(row.parent_id, row.parent_id)
        target_of[row.id] = target
        if undone.pop(target, None) is None:
            undone[target] = row
    return undone


def undone_among(session: Session, edit_ids: Iterable[int] | Select) -> dict[int, Undo]:
    """Which of ``edit_ids`` (ids, or a ``select`` of ids) are out of effect now, each with the
    `Undo` that has it out: `undoing` over those of them that have undo children and all their
    undo descendants, found by following undo children down the log's unique ``parent_id`` index
    (an event has at most one child: an undo names its chain's head), so the cost grows with the
    ids asked about and their undo events, not with the log (a page of 100 items: a few index
    lookups)."""
    column = CaptionEditRow.__table__.c
    columns = select(column.id, column.action, column.parent_id, column.author)
    undos = columns.where(column.action == "undo", column.parent_id.is_not(None))
    level = _rows(session, undos, column.parent_id, edit_ids)
    asked = {row.parent_id for row in level}  # an asked event without an undo child is in effect
    found = {row.id: row for row in _rows(session, columns, column.id, list(asked))}  # an asked undo's own target first
    while level:
        found.update((row.id, row) for row in level)
        level = [row for row in _rows(session, undos, column.parent_id, [row.id for row in level]) if row.id not in found]
    undone = undoing(sorted(found.values(), key=lambda row: row.id))
    return {event: Undo(row.id, row.author) for event, row in undone.items() if event in asked}


def _rows(session: Session, query: Select, column: Any, ids: Iterable[int] | Select) -> list[Any]:
    """``query``'s rows whose ``column`` is one of ``ids`` (a ``select`` of ids, or ids sent in
    chunks of `CHUNK`)."""
    if isinstance(ids, Select):
        return list(session.execute(query.where(column.in_(ids.scalar_subquery()))))
    ids = list(ids)
    return [row for start in range(0, len(ids), CHUNK) for row in session.execute(query.where(column.in_(ids[start:start + CHUNK])))]
