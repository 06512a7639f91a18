"""Queries the studio's browse and replay views need: every episode of a run, which episodes
have edits, and a stored episode back as a core `EpisodeRollout` (what the counterfactual tools
replay). Read-only; depends on core's plain types only.
"""

from __future__ import annotations

from sqlalchemy import select

from core.eval.rollout import EpisodeRollout, StepResult
from storage.database import Database
from storage.runs import EpisodeSummary, episode_row, get_run
from storage.schema import CaptionEditRow, EpisodeResultRow, StepDecisionRow


def run_episodes(db: Database, run_id: int) -> list[EpisodeSummary]:
    """Every episode result of a run (successes and failures), in storage order."""
    with db.read() as session:
        get_run(session, run_id)
        rows = session.scalars(select(EpisodeResultRow).where(EpisodeResultRow.run_id == run_id)
                               .order_by(EpisodeResultRow.id)).all()
        return [EpisodeSummary(r.id, r.run_id, r.instr_id, r.scan, r.success, r.ne, r.spl, r.ndtw,
                               r.first_wrong_step, r.n_steps) for r in rows]


def edited_instr_ids(db: Database, run_id: int) -> set[str]:
    """instr_ids of the run's episodes that have at least one caption-edit event on a decision."""
    query = (select(EpisodeResultRow.instr_id).distinct()
             .join(StepDecisionRow, StepDecisionRow.episode_id == EpisodeResultRow.id)
             .join(CaptionEditRow, CaptionEditRow.decision_id == StepDecisionRow.id)
             .where(EpisodeResultRow.run_id == run_id))
    with db.read() as session:
        return set(session.scalars(query))


def stored_rollout(db: Database, run_id: int, instr_id: str) -> tuple[EpisodeRollout, list[int]]:
    """The stored episode as an `EpisodeRollout` (steps with their decision details) and the
    database ids of its step decisions, in step order. `UnknownIdError` for an unknown run/episode."""
    with db.read() as session:
        episode = episode_row(session, run_id, instr_id)
        rows = session.scalars(select(StepDecisionRow).where(StepDecisionRow.episode_id == episode.id)
                               .order_by(StepDecisionRow.step)).all()
        steps = [StepResult(r.step, r.viewpoint, r.view, tuple(c["viewpoint"] for c in r.candidates), r.choice,
                            r.teacher_choice, r.answer, dict(r.details or {})) for r in rows]
        trajectory = [list(entry) for entry in episode.trajectory]
        path = [entry[0] for entry in trajectory]
        return EpisodeRollout(instr_id, episode.scan, path, trajectory, steps), [r.id for r in rows]
