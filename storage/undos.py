"""Undo semantics of the caption-edit log, shared by every reader that asks what is in effect.

An undo is an event (``action='undo'``) whose parent is the event it undoes, always its chain's
head (`storage.edits.undo_edit`). Undoing an undo redoes: the original edit is back in effect.
So an edit is *undone* when the undo events hanging off it, each the parent of the next, are odd
in number; an undo event (one put in a correction set) is out of effect once it was undone
itself. `undoing` is that rule over rows in id order (the one copy: `storage.browse` and the
correction-set readers use it); `undone_events` applies it to the whole log's undo events, read
in one query.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable

from sqlalchemy import select
from sqlalchemy.orm import Session

from storage.schema import CaptionEditRow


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


def undone_events(session: Session) -> dict[int, Undo]:
    """Every event of the log out of effect now (`undoing`), each with its `Undo`: one query over
    the log's undo events only (no index holds ``action``: a scan that reads ~20 ms per 100,000
    events on SQLite, where a walk from a large set's items through ``parent_id`` costs as much as
    reading the items; undo events are few, so its answer is small). Callers look their ids up."""
    edits = CaptionEditRow.__table__.c
    rows = session.execute(select(edits.id, edits.action, edits.parent_id, edits.author)
                           .where(edits.action == "undo").order_by(edits.id)).all()
    return {event_id: Undo(row.id, row.author) for event_id, row in undoing(rows).items()}
