"""The caption edits that bear on one stored episode: those made on its decisions, the heads of
the chains of the views its steps offer (what a reload of it restores as pending edits), and its
edit history with where each event was made. Read-only; the log itself is `storage.edits`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from storage.database import Database
from storage.edits import EditEvent, StaleEditError, event_of, holds_a_probe
from storage.schema import CORRECTION_CHAIN, CaptionEditRow, EpisodeResultRow, RunRow, StepDecisionRow, probe_chain


def episode_edits(db: Database, run_id: int, instr_id: str) -> list[EditEvent]:
    """Edits made on the decisions of one episode of a run, oldest first."""
    from storage.runs import episode_row

    with db.read() as session:
        episode = episode_row(session, run_id, instr_id)
        edits = CaptionEditRow.__table__.c
        query = (select(*edits).join(StepDecisionRow.__table__, edits.decision_id == StepDecisionRow.__table__.c.id)
                 .where(StepDecisionRow.__table__.c.episode_id == episode.id).order_by(edits.id))
        return [event_of(r) for r in session.connection().execute(query)]


@dataclass(frozen=True)
class EditInEffect:
    """The head of one caption chain that bears on a stored episode, the first step of the
    episode that offers its view (`edits_in_effect`), and ``start``, the text the chain's first
    event replaced."""

    step: int
    event: EditEvent
    start: str = ""

    @property
    def holds_a_probe(self) -> bool:
        """Whether this is a probe chain with a probe in effect (`storage.edits.holds_a_probe`)."""
        return holds_a_probe(self.event, self.start)


def edits_in_effect(db: Database, run_id: int, instr_id: str) -> list[EditInEffect]:
    """What the log says the views of one stored episode read now, oldest event first: the head of
    the correction chain of every view a step of the episode offers as a candidate, and the head
    of every probe chain of its decisions (each with the first step offering its view; a head that
    undid its chain's last edit is included too: compare a correction's text with what the run
    read, and see `EditInEffect.holds_a_probe` for a probe's)."""
    with db.read() as session:
        found, first_step, step_of_chain = _episode_view_events(session, run_id, instr_id)
    heads: dict[tuple[str, str, int], EditEvent] = {}
    start: dict[tuple[str, str, int], str] = {}
    for event in found:  # ascending ids: the last event of a chain and view is its head
        heads[(event.chain, event.viewpoint, event.view)] = event
        start.setdefault((event.chain, event.viewpoint, event.view), event.old_text)
    found = [EditInEffect(step_of_chain.get(e.chain, first_step[(e.viewpoint, e.view)]), e, start[key]) for key, e in heads.items()]
    return sorted(found, key=lambda e: e.event.id)


def unseen_heads(db: Database, run_id: int, instr_id: str,
                 seen: Mapping[tuple[str, str, str, int], int | None]) -> list[EditEvent]:
    """The heads of the chains that bear on one stored episode (`edits_in_effect`) that are not
    the latest event ``seen`` ((chain, scan, viewpoint, view) → the id of the latest event a page
    has seen of that chain; absent or None: none) holds, oldest first: the edits, undos and
    imports logged since by someone else, on a chain the page saw edited or on one it never saw
    edited (a teammate's first correction of a view the episode shows). Empty when the page
    shows what the log holds."""
    return [f.event for f in edits_in_effect(db, run_id, instr_id) if seen.get((f.event.chain, *f.event.key)) != f.event.id]


def episode_log_key(db: Database, run_id: int, instr_id: str) -> tuple[int, int]:
    """(count, newest id) of the edit events of one stored episode's scan in its run's dataset: one
    query, an index range of the log (``ix_caption_edits_view``), not its rows. The log only grows,
    so while the key is the same no event was logged on a view of that scan, by anyone, and
    `unseen_heads` of a page on the episode gives what it gave. The count changes it for an event
    committed below the newest id (PostgreSQL hands ids out before commit). (0, 0) when the
    database holds no such episode or no event of its scan."""
    edits, runs, episodes = CaptionEditRow.__table__.c, RunRow.__table__.c, EpisodeResultRow.__table__.c
    query = (select(func.count(edits.id), func.max(edits.id))
             .select_from(RunRow.__table__.join(EpisodeResultRow.__table__, episodes.run_id == runs.id)
                          .join(CaptionEditRow.__table__, (edits.dataset_id == runs.dataset_id) & (edits.scan == episodes.scan)))
             .where(runs.id == run_id, episodes.instr_id == instr_id))
    with db.read() as session:
        count, newest = session.execute(query).one()
    return int(count or 0), int(newest or 0)


def check_episode_unmoved(db: Database, run_id: int, instr_id: str,
                          seen: Mapping[tuple[str, str, str, int], int | None]) -> None:
    """`StaleEditError` naming the first view of one stored episode whose chain has an event
    ``seen`` does not hold as its latest (`unseen_heads`): what a page shows is not what the log holds."""
    newer = unseen_heads(db, run_id, instr_id, seen)
    if newer:
        head, more = newer[0], f" (and {len(newer) - 1} more view(s))" if len(newer) > 1 else ""
        raise StaleEditError(f"{head.scan}/{head.viewpoint} view {head.view} changed since this page loaded it (its latest "
                             f"event is now edit {head.id} by {head.author}, {head.action}){more}: reload the episode "
                             "to re-run with what the log holds")


@dataclass(frozen=True)
class EpisodeEdit:
    """One event of an episode's edit history (`episode_history`) and where it was made:
    ``made_at`` is ``"step 2"`` (a decision of this episode), ``"1_0 step 1"`` (another
    episode's, ``"… (run 3)"`` of another run), or ``""`` (at no decision: a CLI or an import)."""

    event: EditEvent
    made_at: str


def episode_history(db: Database, run_id: int, instr_id: str) -> list[EpisodeEdit]:
    """Every event of the chains that bear on one stored episode, oldest first: the corrections of
    every view a step of it offers, wherever they were made (a teammate's, from a sibling
    episode at the same viewpoint, included), and the probes of its own decisions (another
    decision's probes edit only that decision), each with where it was made."""
    with db.read() as session:
        found, _, step_of_chain = _episode_view_events(session, run_id, instr_id)
        decisions = {e.decision_id for e in found if e.decision_id is not None}
        places = {row.id: (row.step, row.instr_id, row.run_id) for row in session.execute(
            select(StepDecisionRow.id, StepDecisionRow.step, EpisodeResultRow.instr_id, EpisodeResultRow.run_id)
            .join(EpisodeResultRow, StepDecisionRow.episode_id == EpisodeResultRow.id)
            .where(StepDecisionRow.id.in_(decisions)))} if decisions else {}
    return [EpisodeEdit(e, _made_at(places.get(e.decision_id), run_id, instr_id)) for e in found]


def _made_at(place: tuple[int, str, int] | None, run_id: int, instr_id: str) -> str:
    if place is None:
        return ""
    step, where, run = place
    if (where, run) == (instr_id, run_id):
        return f"step {step}"
    return f"{where} step {step}" + (f" (run {run})" if run != run_id else "")


def _episode_view_events(session: Session, run_id: int, instr_id: str
                         ) -> tuple[list[EditEvent], dict[tuple[str, int], int], dict[str, int]]:
    """(the events of the correction chains of the views the episode's steps offer and of its
    decisions' probe chains, oldest first; (viewpoint, view) → the first step offering it; probe
    chain → its decision's step)."""
    from storage.runs import episode_row

    episode = episode_row(session, run_id, instr_id)
    dataset_id = session.get(RunRow, run_id).dataset_id
    decisions = session.scalars(select(StepDecisionRow).where(StepDecisionRow.episode_id == episode.id)
                                .order_by(StepDecisionRow.step)).all()
    first_step: dict[tuple[str, int], int] = {}
    for d in decisions:
        for c in d.candidates:
            first_step.setdefault((d.viewpoint, int(c["view"])), d.step)
    step_of_chain = {probe_chain(d.id): d.step for d in decisions}
    rows = session.scalars(select(CaptionEditRow).where(
        CaptionEditRow.dataset_id == dataset_id, CaptionEditRow.scan == episode.scan,
        CaptionEditRow.viewpoint.in_({d.viewpoint for d in decisions}),
        CaptionEditRow.chain.in_([CORRECTION_CHAIN, *step_of_chain])).order_by(CaptionEditRow.id)).all()
    found = [event_of(row) for row in rows if (row.viewpoint, row.view) in first_step]
    return found, first_step, step_of_chain


__all__ = ["EditInEffect", "EpisodeEdit", "check_episode_unmoved", "edits_in_effect", "episode_log_key", "episode_edits",
           "episode_history", "unseen_heads"]
