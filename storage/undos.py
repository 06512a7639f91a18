"""Undo semantics of the caption-edit log, shared by every reader that asks what is in effect.

An undo is an event (``action='undo'``) whose parent is the event it undoes, always its chain's
head (`storage.edits.undo_edit`). Undoing an undo redoes: the original edit is back in effect.
So an edit is *undone* when the undo events hanging off it, each the parent of the next, are odd
in number. `undoing` is that rule over rows in id order (the one copy: `storage.browse` and the
correction-set readers use it); `undone_among` fetches the undo chains of chosen edits in one
recursive query (indexed by ``parent_id``) and applies it.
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
    """Edit id → the row of the undo event that has that edit out of effect now, over ``rows``
    (objects with ``id``, ``action``, ``parent_id``) in id order. Rows other than undo events are
    ignored; an undo of an undo re-applies the edit the first one undid (it leaves the mapping),
    and undoing that again takes it out once more. ``rows`` must hold each undo chain it touches
    whole, from the first undo of an edit on."""
    target_of: dict[int, int] = {}  # undo event id → the edit it toggles
    undone: dict[int, Any] = {}
    for row in rows:
        if row.action != "undo" or row.parent_id is None:
            continue
        target = target_of.get(row.parent_id, row.parent_id)
        target_of[row.id] = target
        if undone.pop(target, None) is None:
            undone[target] = row
    return undone


def undone_among(session: Session, edit_ids: Any) -> dict[int, Undo]:
    """Which of ``edit_ids`` (ids, or a SELECT of one id column) are undone, each with its
    `Undo`: one recursive query that follows each edit's chain of undo events through the
    ``parent_id`` index (it reads nothing of chains without undos)."""
    edits = CaptionEditRow.__table__.c
    later = CaptionEditRow.__table__.alias("later")
    chains = (select(edits.id, edits.parent_id, edits.author)
              .where(edits.action == "undo", edits.parent_id.in_(edit_ids)).cte("undo_chains", recursive=True))
    chains = chains.union_all(select(later.c.id, later.c.parent_id, later.c.author)
                              .join(chains, later.c.parent_id == chains.c.id).where(later.c.action == "undo"))
    rows = session.execute(select(chains.c.id, chains.c.parent_id, chains.c.author).order_by(chains.c.id)).all()
    undo_rows = [_UndoRow(r.id, r.parent_id, r.author) for r in rows]
    return {edit_id: Undo(row.id, row.author) for edit_id, row in undoing(undo_rows).items()}


@dataclass(frozen=True)
class _UndoRow:
    id: int
    parent_id: int
    author: str
    action: str = "undo"
