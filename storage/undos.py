"""Undo semantics of the caption-edit log, shared by every reader that asks what is in effect.

An undo is an event (``action='undo'``) whose parent is the event it undoes, always its chain's
head (`storage.edits.undo_edit`). Undoing an undo redoes: the original edit is back in effect.
So an edit is *undone* when the undo events hanging off it, each the parent of the next, are odd
in number; an undo event (one put in a correction set) is out of effect once it was undone
itself. `undoing` is that rule over rows in id order (`storage.browse` reads the whole log
anyway); `undone_among` applies the same rule to chosen events by walking their undo children
(the overlay, correction sets, export).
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
    `Undo` that has it out — the rule of `undoing`, read by following each event's undo children
    down the log's unique ``parent_id`` index (an event has at most one child: an undo names its
    chain's head), so the cost grows with the ids asked about and their undo events, not with the
    log (a page of 100 items: a few index lookups; the log's other undo events are never read)."""
    table = CaptionEditRow.__table__
    parent = table.alias("parent")
    first = select(table.c.id, table.c.parent_id, table.c.author, parent.c.action).join_from(
        table, parent, parent.c.id == table.c.parent_id)
    rows = _undo_children(session, first, edit_ids)
    runs = {row.parent_id: [row] for row in rows}  # asked-about event → its run of undo children, in order
    is_undo = {row.parent_id: row.action == "undo" for row in rows}
    frontier = {row.id: row.parent_id for row in rows}  # the last undo of each run → its asked-about event
    while frontier:
        below = _undo_children(session, select(table.c.id, table.c.parent_id, table.c.author), list(frontier))
        frontier, reached = {}, frontier
        for row in below:
            event = frontier[row.id] = reached[row.parent_id]
            runs[event].append(row)
    # an undo event is out once undone; an edit while its run of undos is odd (undoing an undo redoes)
    return {event: Undo(run[0].id, run[0].author) if is_undo[event] else Undo(run[-1].id, run[-1].author)
            for event, run in runs.items() if is_undo[event] or len(run) % 2}


def _undo_children(session: Session, query: Select, parent_ids: Iterable[int] | Select) -> list[Any]:
    """The undo events among the children of ``parent_ids`` (``query`` picks their columns),
    looked up through the unique ``parent_id`` index, in chunks for a list of ids."""
    column = CaptionEditRow.__table__.c
    query = query.where(column.action == "undo", column.parent_id.is_not(None))
    if isinstance(parent_ids, Select):
        return list(session.execute(query.where(column.parent_id.in_(parent_ids.scalar_subquery()))))
    ids = list(parent_ids)
    return [row for start in range(0, len(ids), CHUNK)
            for row in session.execute(query.where(column.parent_id.in_(ids[start:start + CHUNK])))]
