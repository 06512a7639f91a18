"""What a policy sees: base caption files + accepted corrections (+ one decision's probes).

The base files are never modified; the result is a core `CaptionOverlay` over them.
"""

from __future__ import annotations

from typing import Iterable

from sqlalchemy import select
from sqlalchemy.orm import Session

from core.world.captions import CaptionOverlay, CaptionSource, ViewKey
from core.world.dataset import Dataset
from storage.database import Database
from storage.edits import EditEvent, event_of, holds_a_probe
from storage.provenance import find_dataset
from storage.schema import CaptionEditRow, CorrectionItemRow, CorrectionSetRow, probe_chain
from storage.undos import undone_among


def accepted_corrections(session: Session, dataset_id: int, include_pending: bool = False,
                         set_names: Iterable[str] | None = None) -> dict[ViewKey, str]:
    """(scan, viewpoint, view) → text of the latest correction-scope edit that is an item with
    status submitted and review accepted (or pending too, with ``include_pending``) and is in
    effect: an item whose edit was undone since (and not redone) is left out, so an earlier item
    of the view, if any, applies (`storage.undos`). An edit superseded by a later edit that is no
    item stays in effect. One query for the items, then their undo events by index (`undone_among`)."""
    reviews = ["accepted", "pending"] if include_pending else ["accepted"]
    query = (select(CaptionEditRow.id, CaptionEditRow.scan, CaptionEditRow.viewpoint, CaptionEditRow.view,
                    CaptionEditRow.new_text)
             .join(CorrectionItemRow, CorrectionItemRow.edit_id == CaptionEditRow.id)
             .where(CaptionEditRow.dataset_id == dataset_id, CaptionEditRow.scope == "correction",
                    CorrectionItemRow.status == "submitted", CorrectionItemRow.review.in_(reviews)))
    if set_names is not None:
        query = query.join(CorrectionSetRow, CorrectionItemRow.set_id == CorrectionSetRow.id).where(
            CorrectionSetRow.name.in_(list(set_names)))
    rows = session.execute(query.order_by(CaptionEditRow.id)).all()
    undone = undone_among(session, [row.id for row in rows]) if rows else {}
    overrides: dict[ViewKey, str] = {}
    for edit_id, scan, viewpoint, view, text in rows:
        if edit_id not in undone:
            overrides[(scan, viewpoint, view)] = text  # later edits win
    return overrides


def probe_overrides(session: Session, decision_id: int) -> dict[ViewKey, str]:
    """The probes in effect of one decision, its counterfactual captions: the head of each of its
    probe chains that holds a probe (`storage.edits.holds_a_probe`; a chain an undo took back to
    its start holds none, and the view reads what it reads without it)."""
    query = (select(CaptionEditRow.__table__).where(CaptionEditRow.chain == probe_chain(decision_id))
             .order_by(CaptionEditRow.id))
    heads: dict[ViewKey, EditEvent] = {}
    starts: dict[ViewKey, str] = {}
    for row in session.connection().execute(query):  # ascending ids: a view's last event is its chain's head
        key = (row.scan, row.viewpoint, row.view)
        heads[key] = event_of(row)
        starts.setdefault(key, row.old_text)
    return {key: head.new_text for key, head in heads.items() if holds_a_probe(head, starts[key])}


def accepted_overlay(db: Database, dataset: Dataset, base: CaptionSource | None = None, *,
                     include_pending: bool = False, set_names: Iterable[str] | None = None,
                     probe_decision: int | None = None) -> CaptionOverlay:
    """A `CaptionOverlay` over ``base`` (default the dataset's files) with the accepted corrections
    of ``dataset`` and, when ``probe_decision`` is given, that decision's probe edits on top."""
    overrides: dict[ViewKey, str] = {}
    with db.read() as session:
        row = find_dataset(session, dataset)
        if row is not None:
            overrides = accepted_corrections(session, row.id, include_pending, set_names)
        if probe_decision is not None:
            overrides.update(probe_overrides(session, probe_decision))
    return CaptionOverlay(base or dataset.captions, overrides)
