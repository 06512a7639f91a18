"""Undo semantics of the caption-edit log, shared by every reader that asks what is in effect.

An undo is an event (``action='undo'``) whose parent is the event it undoes, always its chain's
head (`storage.edits.undo_edit`). Undoing an undo redoes: the original edit is back in effect.
So an edit is *undone* when the undo events hanging off it, each the parent of the next, are odd
in number; an undo event (one put in a correction set) is out of effect once it was undone
itself. `undoing` is that rule over rows in id order (the one copy: `storage.browse` and the
correction-set readers use it); `undone_among` fetches the undo chains of chosen events in one
recursive query (through the ``parent_id`` index) and applies it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable

from sqlalchemy import or_, select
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
    undone. Rows other than undo events only count as parents. The answer for an event is right
    when ``rows`` hold every undo event that descends from it through undo events."""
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


def undone_among(session: Session, edit_ids: Any) -> dict[int, Undo]:
    """Which of the events ``edit_ids`` (ids, or a SELECT of one id column) are out of effect
    (`undoing`), each with its `Undo`: one recursive query over the undo events among them and
    those descending from them through undo events, followed through the ``parent_id`` index (it
    reads nothing of chains without undos), and, when some are out, one over those ids to drop
    the other keys of `undoing`'s answer (read from part of a chain, they mean nothing)."""
    edits = CaptionEditRow.__table__.c
    later = CaptionEditRow.__table__.alias("later")
    chains = (select(edits.id, edits.parent_id, edits.author)
              .where(edits.action == "undo", or_(edits.parent_id.in_(edit_ids), edits.id.in_(edit_ids)))
              .cte("undo_chains", recursive=True))
    chains = chains.union(select(later.c.id, later.c.parent_id, later.c.author)  # union: a row reached twice counts once
                          .join(chains, later.c.parent_id == chains.c.id).where(later.c.action == "undo"))
    rows = session.execute(select(chains.c.id, chains.c.parent_id, chains.c.author).order_by(chains.c.id)).all()
    undone = undoing(_UndoRow(r.id, r.parent_id, r.author) for r in rows)
    chosen = set(session.scalars(select(edits.id).where(edits.id.in_(list(undone)), edits.id.in_(edit_ids)))) if undone else set()
    return {event_id: Undo(row.id, row.author) for event_id, row in undone.items() if event_id in chosen}


@dataclass(frozen=True)
class _UndoRow:
    id: int
    parent_id: int
    author: str
    action: str = "undo"
