"""Counterfactual results: an edit set applied to one stored decision → the new decision.

Stores the new choice and probabilities (from a ``Decision`` or its ``as_dict()``), whether the
choice flipped, and optionally the re-rollout from that step (trajectory and metrics).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from functools import cached_property
from typing import Any, Iterable, Mapping

from sqlalchemy import select
from sqlalchemy.orm import Session

from core.errors import UnknownIdError
from storage.database import Database, json_value
from storage.idranges import among
from storage.runs import probabilities_of
from storage.schema import CaptionEditRow, CounterfactualEditRow, CounterfactualRow, StepDecisionRow, unprocessed

_CHUNK = 5000


@dataclass(frozen=True)
class CounterfactualResult:
    id: int
    decision_id: int
    edit_ids: tuple[int, ...]
    choice: int | None
    probabilities: list[float] | None
    flipped: bool
    trajectory: list[Any] | None
    metrics: dict[str, Any] | None
    details: dict[str, Any]
    created_at: datetime


def _as_dict(decision: Any) -> dict[str, Any]:
    return dict(decision.as_dict() if hasattr(decision, "as_dict") else decision)


def record_counterfactual(db: Database, decision_id: int, edit_ids: Iterable[int], after: Any, *,
                          trajectory: list[Any] | None = None, metrics: Mapping[str, Any] | None = None) -> int:
    """Store the decision ``after`` (a Decision or a dict with ``choice``, optional ``scores``)
    reached at stored decision ``decision_id`` under the edits ``edit_ids``; returns its id."""
    details = _as_dict(after)
    ids = sorted(set(edit_ids))

    def write(session: Session) -> int:
        decision = session.get(StepDecisionRow, decision_id)
        if decision is None:
            raise UnknownIdError(f"unknown step decision {decision_id}")
        found = set(session.scalars(select(CaptionEditRow.id).where(CaptionEditRow.id.in_(ids))))
        if len(found) != len(ids):
            raise UnknownIdError(f"unknown caption edit(s) {sorted(set(ids) - found)}")
        row = CounterfactualRow(decision_id=decision_id, choice=details.get("choice"), probabilities=probabilities_of(details),
                                details=details, flipped=details.get("choice") != decision.choice,
                                trajectory=trajectory, metrics=dict(metrics) if metrics is not None else None)
        session.add(row)
        session.flush()
        session.add_all(CounterfactualEditRow(counterfactual_id=row.id, edit_id=i) for i in ids)
        return row.id

    return db.write(write)


def counterfactuals_of(session: Session, decision_ids: Iterable[int]) -> dict[int, list[CounterfactualResult]]:
    """Counterfactual results per decision id, oldest first."""
    ids = list(decision_ids)
    table = CounterfactualRow.__table__
    rows: list[Any] = []
    for start in range(0, len(ids), _CHUNK):
        rows += session.connection().execute(select(table).where(table.c.decision_id.in_(ids[start:start + _CHUNK]))).all()
    rows.sort(key=lambda r: r.id)
    edits: dict[int, list[int]] = {}
    cf_ids = [r.id for r in rows]
    for start in range(0, len(cf_ids), _CHUNK):
        for cf, edit in session.connection().execute(select(CounterfactualEditRow.counterfactual_id, CounterfactualEditRow.edit_id)
                                        .where(CounterfactualEditRow.counterfactual_id.in_(cf_ids[start:start + _CHUNK]))):
            edits.setdefault(cf, []).append(edit)
    result: dict[int, list[CounterfactualResult]] = {}
    for r in rows:
        result.setdefault(r.decision_id, []).append(CounterfactualResult(
            r.id, r.decision_id, tuple(sorted(edits.get(r.id, []))), r.choice, r.probabilities, r.flipped,
            r.trajectory, r.metrics, dict(r.details), r.created_at))
    return result


def decision_counterfactuals(db: Database, decision_id: int) -> list[CounterfactualResult]:
    """Counterfactual results of one stored decision, oldest first."""
    with db.read() as session:
        return counterfactuals_of(session, [decision_id]).get(decision_id, [])


@dataclass(frozen=True)
class CounterfactualOutcome:
    """What an export reads of a counterfactual result: its edit set and outcome (no details).
    ``stored`` holds its probabilities, trajectory and metrics as read (`unprocessed`): an export
    reads one result per record of the several a decision may have, so each is parsed on first use."""

    edit_ids: frozenset[int]
    choice: int | None
    flipped: bool
    stored: tuple[Any, Any, Any]

    @cached_property
    def probabilities(self) -> list[float] | None:
        return json_value(self.stored[0])

    @cached_property
    def trajectory(self) -> list[Any] | None:
        return json_value(self.stored[1])

    @cached_property
    def metrics(self) -> dict[str, Any] | None:
        return json_value(self.stored[2])


def outcomes_of(session: Session, decision_ids: Iterable[int]) -> dict[int, list[CounterfactualOutcome]]:
    """Counterfactual outcomes per decision id, oldest first (results without edits left out:
    they cover no edit set). One joined query per 5,000 decisions (a range where they are dense)."""
    ids = sorted(set(decision_ids))
    cf, links = CounterfactualRow.__table__.c, CounterfactualEditRow.__table__.c
    rows: dict[int, tuple[Any, set[int]]] = {}
    for start in range(0, len(ids), _CHUNK):
        chunk = ids[start:start + _CHUNK]
        wanted = set(chunk)
        query = (select(cf.id, cf.decision_id, cf.choice, unprocessed(cf.probabilities), cf.flipped, unprocessed(cf.trajectory),
                        unprocessed(cf.metrics), links.edit_id)
                 .join(CounterfactualEditRow.__table__, links.counterfactual_id == cf.id).where(among(cf.decision_id, chunk)))
        for row in session.connection().execute(query).all():
            if row.decision_id in wanted:
                rows.setdefault(row.id, (row, set()))[1].add(row.edit_id)
    result: dict[int, list[CounterfactualOutcome]] = {}
    for cf_id in sorted(rows):
        r, edits = rows[cf_id]
        result.setdefault(r.decision_id, []).append(
            CounterfactualOutcome(frozenset(edits), r.choice, r.flipped, (r.probabilities, r.trajectory, r.metrics)))
    return result
