"""Blame and sweep results of the counterfactual tools, and reading a stored run back for them.

Tables (Alembic revision ``0002_blame_and_sweep_results``):

* ``blame_reports``: one batch blame of a run (configuration: rules, edit kinds, neutral text,
  limit; the summary of `core.counterfactual.BlameReport.summary`);
* ``episode_blames``: one blamed episode of a report (first wrong step, its stored decision,
  fixable, re-rollout success, blame source and the full JSON of ``EpisodeBlame.as_dict()``);
* ``sweep_reports``: one rule sweep over a run (rules, per-slice summary, per-episode results).

Rows are written once and never updated. Torch-free; depends on core's plain types only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Mapping, NamedTuple, Sequence

from sqlalchemy import Boolean, ForeignKey, Integer, String, select
from sqlalchemy import text as sql_text
from sqlalchemy.orm import Mapped, Session, mapped_column

from core.errors import DataError, UnknownIdError
from core.eval.rollout import MAX_STEPS, EpisodeRollout, StepResult
from core.prompting.template import PromptOptions
from core.world.captions import CaptionOverlay
from core.world.dataset import Dataset
from storage.database import Database
from storage.provenance import fingerprints
from storage.runs import get_run, stored_prompt_options
from storage.schema import Base, EpisodeResultRow, Json, StepDecisionRow, UtcDateTime, utcnow


class BlameReportRow(Base):
    __tablename__ = "blame_reports"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    config: Mapped[dict[str, Any]] = mapped_column(Json("blame_reports.config"), default=dict)
    summary: Mapped[dict[str, Any]] = mapped_column(Json("blame_reports.summary"), default=dict)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class EpisodeBlameRow(Base):
    __tablename__ = "episode_blames"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    report_id: Mapped[int] = mapped_column(ForeignKey("blame_reports.id", ondelete="CASCADE"), index=True)
    episode_id: Mapped[int] = mapped_column(ForeignKey("episode_results.id", ondelete="CASCADE"), index=True)
    decision_id: Mapped[int | None] = mapped_column(ForeignKey("step_decisions.id", ondelete="CASCADE"))
    instr_id: Mapped[str] = mapped_column(String(64))
    step: Mapped[int] = mapped_column(Integer)
    fixable: Mapped[bool] = mapped_column(Boolean)
    rerollout_success: Mapped[bool] = mapped_column(Boolean)
    blame_source: Mapped[str] = mapped_column(String(16))
    result: Mapped[dict[str, Any]] = mapped_column(Json("episode_blames.result"))


class SweepReportRow(Base):
    __tablename__ = "sweep_reports"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    rules: Mapped[list[str]] = mapped_column(Json("sweep_reports.rules"))
    slices: Mapped[dict[str, Any]] = mapped_column(Json("sweep_reports.slices"))
    episodes: Mapped[list[dict[str, Any]]] = mapped_column(Json("sweep_reports.episodes"))
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    #: how the sweep re-decided (`record_sweep`); {} for one stored before it kept this (migration 0006)
    config: Mapped[dict[str, Any]] = mapped_column(Json("sweep_reports.config"), default=dict, server_default=sql_text("'{}'"))


@dataclass(frozen=True)
class RunSource:
    """What a stored run was made from: split, dataset (path, fingerprint), model, decode mode."""

    run_id: int
    split: str
    dataset_path: str
    dataset_fingerprint: str
    model_path: str
    adapter: str  # "" without an adapter
    decode: str
    config: dict[str, Any]
    #: its model's revision: a "sha256:" weights digest (`core.policy.weights_identity.weights_digest`), an earlier
    #: langnav's sampled `base_fingerprint`, a random walk's seed, or ""
    model_revision: str = ""

    def captions(self, dataset: Dataset) -> CaptionOverlay | None:
        """The captions the run read (`record_run`'s ``caption_overrides`` over ``dataset``'s), or
        None when it read the dataset's own."""
        overrides = self.config.get("caption_overrides")
        if not overrides:
            return None
        return CaptionOverlay(dataset.captions, {(scan, viewpoint, int(view)): text for scan, viewpoint, view, text in overrides})

    def options(self) -> PromptOptions:
        """The prompt layout the run was made with (`record_run`'s ``prompt_options``; the
        default, no object details, for runs that stored none)."""
        return stored_prompt_options(self.config)

    def dtype(self) -> str | None:
        """The precision the run's model computed in (`storage.evaluated.dtype_config`), to load it
        so again; None for a run stored without one (it loaded the weights as saved: ``--dtype auto``)."""
        stored = self.config.get("dtype")
        return stored if isinstance(stored, str) else None

    def precision(self) -> str:
        """The precision the run's model computed in, also for a run stored without one: the one
        its model's weights were saved in (`core.policy.precision.run_precision`)."""
        from core.policy.precision import run_precision

        return run_precision(self.config.get("dtype"), self.model_path)

    def max_steps(self) -> int:
        """The step cap the run was made with (``eval --max-steps``, kept as ``max_steps``; the
        default, `MAX_STEPS`, for runs that stored none: the studio's, and a loop's before it kept one)."""
        return int(self.config.get("max_steps") or MAX_STEPS)


@dataclass(frozen=True)
class StoredBlameReport:
    id: int
    run_id: int
    config: dict[str, Any]
    summary: dict[str, Any]
    created_at: datetime
    episodes: tuple[dict[str, Any], ...]


@dataclass(frozen=True)
class StoredSweep:
    id: int
    run_id: int
    rules: tuple[str, ...]
    slices: dict[str, Any]
    episodes: tuple[dict[str, Any], ...]
    created_at: datetime
    config: dict[str, Any] = field(default_factory=dict)  # how it re-decided (`record_sweep`); {}: not recorded


def run_source(db: Database, run_id: int) -> RunSource:
    """Provenance of a run (`UnknownIdError` for an unknown run)."""
    with db.read() as session:
        run = get_run(session, run_id)
        return RunSource(run.id, run.split, run.dataset.path, run.dataset.fingerprint, run.model.path,
                         run.model.adapter, run.decode, dict(run.config), run.model.revision or "")


def check_run_dataset(db: Database, run_id: int, dataset: Dataset) -> RunSource:
    """The run's provenance, after checking it was made on ``dataset`` (same file fingerprint);
    a `DataError` naming both otherwise (nothing is written)."""
    source = run_source(db, run_id)
    if fingerprints(dataset)[0] != source.dataset_fingerprint:
        raise DataError(dataset.root, other_dataset(run_id, source.dataset_path, dataset, "pass --data"))
    return source


def other_dataset(run_id: int, run_path: str, dataset: Dataset, how: str) -> str:
    """Why a run cannot be read on ``dataset`` (its files' fingerprint differs): made on another
    folder (``how`` it: e.g. "pass --data"), or on this folder before its files changed."""
    if Path(run_path).resolve() == Path(dataset.root).resolve():
        return (f"run {run_id} was made on {run_path} as its files were then: they have changed since (another "
                "annotation, caption or graph file), so its episodes cannot be replayed; restore the files, or "
                "evaluate a new run on them")
    return f"run {run_id} was made on another dataset ({run_path}): {how} {run_path}"


def run_rollouts(db: Database, run_id: int, failed_only: bool = False, dataset: Dataset | None = None) -> list[EpisodeRollout]:
    """Every stored episode of a run (or only its failures) as core `EpisodeRollout`s (steps with
    their decision details), in storage order; two queries for the whole run. Given the run's
    ``dataset``, the steps an episode does not store (an imported run keeps only its records'
    decisions) are rebuilt from its trajectory (`_completed_steps`), so that a blame or sweep
    numbers and re-decides each step as the run took it."""
    with db.read() as session:
        run = get_run(session, run_id)
        query = select(EpisodeResultRow).where(EpisodeResultRow.run_id == run_id)
        if failed_only:
            query = query.where(EpisodeResultRow.success.is_(False))
        episodes = session.scalars(query.order_by(EpisodeResultRow.id)).all()
        steps: dict[int, list[StepResult]] = {e.id: [] for e in episodes}
        rows = session.scalars(select(StepDecisionRow).join(EpisodeResultRow, EpisodeResultRow.id == StepDecisionRow.episode_id)
                               .where(EpisodeResultRow.run_id == run_id)
                               .order_by(StepDecisionRow.episode_id, StepDecisionRow.step)).all()
        for r in rows:
            if r.episode_id in steps:
                steps[r.episode_id].append(StepResult(r.step, r.viewpoint, r.view, tuple(c["viewpoint"] for c in r.candidates),
                                                      r.choice, r.teacher_choice, r.answer, dict(r.details or {})))
        result = []
        for e in episodes:
            trajectory = [list(entry) for entry in e.trajectory]
            stored = steps[e.id]
            if dataset is not None and [s.step for s in stored] != list(range(1, e.n_steps + 1)):
                stored = _completed_steps(dataset, run.split, e, stored)
            result.append(EpisodeRollout(e.instr_id, e.scan, [t[0] for t in trajectory], trajectory, stored))
        return result


def _completed_steps(dataset: Dataset, split: str, row: EpisodeResultRow, stored: list[StepResult]) -> list[StepResult]:
    """Every step of a stored episode: its stored decisions as they are, the others rebuilt by
    replaying its trajectory's choices (`storage.replay.replay` of `storage.records.choices_of`,
    as the export rebuilds them), with the teacher's choice there and no answer or details (what
    an imported episode did not bring)."""
    from core.world.teacher import teacher_choice
    from storage.records import choices_of
    from storage.replay import replay

    episode, index = dataset.episode(split, row.instr_id)
    kept = {s.step: s for s in stored}
    graph = dataset.graph(episode.scan)
    choices = choices_of(dataset, row)
    steps = []
    for replayed, choice in zip(replay(dataset, episode, index, choices), choices):
        candidates = tuple(p.candidate.viewpoint for p in replayed.panorama.candidates)
        teacher = teacher_choice(graph, replayed.viewpoint, episode.goal, candidates) if episode.has_goal else None
        steps.append(kept.get(replayed.step) or StepResult(replayed.step, replayed.viewpoint, replayed.view, candidates,
                                                           choice, teacher, "", {}, episode.has_goal))
    return steps


def _episode_ids(session: Session, run_id: int) -> dict[str, int]:
    rows = session.execute(select(EpisodeResultRow.instr_id, EpisodeResultRow.id).where(EpisodeResultRow.run_id == run_id))
    return dict(rows.all())


def _decision_id(session: Session, episode_id: int, step: int) -> int | None:
    return session.scalar(select(StepDecisionRow.id).where(StepDecisionRow.episode_id == episode_id,
                                                           StepDecisionRow.step == step))


def record_blame(db: Database, run_id: int, summary: Mapping[str, Any], blames: Sequence[Mapping[str, Any]],
                 config: Mapping[str, Any] | None = None) -> int:
    """Store a batch blame (``blames`` = ``EpisodeBlame.as_dict()`` each) in one transaction; its id.

    `UnknownIdError` for an unknown run or an episode the run does not have.
    """
    def write(session: Session) -> int:
        get_run(session, run_id)
        episodes = _episode_ids(session, run_id)
        report = BlameReportRow(run_id=run_id, config=dict(config or {}), summary=dict(summary))
        session.add(report)
        session.flush()
        for blame in blames:
            instr = blame["instr_id"]
            if instr not in episodes:
                raise UnknownIdError(f"run {run_id} has no episode {instr!r}")
            session.add(EpisodeBlameRow(
                report_id=report.id, episode_id=episodes[instr], decision_id=_decision_id(session, episodes[instr], blame["step"]),
                instr_id=instr, step=blame["step"], fixable=bool(blame["fixable"]),
                rerollout_success=bool(blame["rerollout_success"]), blame_source=blame["blame_source"], result=dict(blame)))
        return report.id

    return db.write(write)


def blame_reports(db: Database, run_id: int | None = None) -> list[StoredBlameReport]:
    """Blame reports (of one run, or all), newest first, without their episodes."""
    query = select(BlameReportRow).order_by(BlameReportRow.id.desc())
    if run_id is not None:
        query = query.where(BlameReportRow.run_id == run_id)
    with db.read() as session:
        return [StoredBlameReport(r.id, r.run_id, dict(r.config), dict(r.summary), r.created_at, ())
                for r in session.scalars(query)]


def blame_report(db: Database, report_id: int) -> StoredBlameReport:
    """One blame report with every blamed episode (``EpisodeBlame.as_dict()``), in run order."""
    with db.read() as session:
        row = session.get(BlameReportRow, report_id)
        if row is None:
            raise UnknownIdError(f"unknown blame report {report_id} in this database")
        episodes = session.scalars(select(EpisodeBlameRow.result).where(EpisodeBlameRow.report_id == report_id)
                                   .order_by(EpisodeBlameRow.id)).all()
        return StoredBlameReport(row.id, row.run_id, dict(row.config), dict(row.summary), row.created_at,
                                 tuple(dict(e) for e in episodes))


def episode_blame(db: Database, run_id: int, instr_id: str) -> dict[str, Any] | None:
    """The newest stored blame of one episode of a run (``EpisodeBlame.as_dict()``), or None."""
    query = (select(EpisodeBlameRow.result).join(BlameReportRow, BlameReportRow.id == EpisodeBlameRow.report_id)
             .where(BlameReportRow.run_id == run_id, EpisodeBlameRow.instr_id == instr_id)
             .order_by(EpisodeBlameRow.id.desc()).limit(1))
    with db.read() as session:
        result = session.scalar(query)
        return dict(result) if result is not None else None


def record_sweep(db: Database, run_id: int, rules: Sequence[str], slices: Mapping[str, Any],
                 episodes: Sequence[Mapping[str, Any]], config: Mapping[str, Any] | None = None) -> int:
    """Store a sweep (``SweepReport.as_dict()`` parts) and ``config``, how it re-decided (the
    model, adapter and precision that made its "after", whether it re-rolled); returns its id."""
    def write(session: Session) -> int:
        get_run(session, run_id)
        row = SweepReportRow(run_id=run_id, rules=list(rules), slices=dict(slices), episodes=[dict(e) for e in episodes],
                             config=dict(config or {}))
        session.add(row)
        session.flush()
        return row.id

    return db.write(write)


def sweep_reports(db: Database, run_id: int | None = None) -> list[StoredSweep]:
    """Stored sweeps (of one run, or all), newest first."""
    query = select(SweepReportRow).order_by(SweepReportRow.id.desc())
    if run_id is not None:
        query = query.where(SweepReportRow.run_id == run_id)
    with db.read() as session:
        return [StoredSweep(r.id, r.run_id, tuple(r.rules), dict(r.slices), tuple(r.episodes), r.created_at,
                            dict(r.config or {}))
                for r in session.scalars(query)]


class ProposedFix(NamedTuple):
    """One suggested caption fix: the view, its new text, why; and where it was found (the blamed
    episode and step of a run; None for a fix found at no decision)."""

    key: tuple[str, str, int]
    text: str
    reason: str
    instr_id: str | None = None
    step: int | None = None


def propose_fixes(db: Database, dataset: Dataset, fixes: Sequence[ProposedFix | tuple],
                  set_name: str, author: str, run_id: int | None = None) -> list[int]:
    """Record suggested caption fixes as *correction* edit events and add them, as drafts, to the
    correction set ``set_name`` (created if new) for review. ``fixes`` = `ProposedFix` or plain
    (view key, new text, reason) tuples. With ``run_id``, a fix that names its episode and step
    is recorded at that decision of the run, as the studio records an edit made there (an export
    record then carries the decision's context; `UnknownIdError` for a step the run lacks). A view
    whose current corrected text already equals the fix is skipped; a view fixed twice keeps the
    first; no set is created when nothing is proposed. Every fix's decision and the set's name are
    checked first, and the fixes and the set's items written in one transaction: a refused (or
    interrupted) proposal logs none of them.
    Returns the new edit ids."""
    from storage.corrections import add_items_in, ensure_set_in
    from storage.edits import NewEdit, appending, check_name, edits_writer, view_history
    from storage.runs import decision_id

    check_name(set_name, "set name")  # before any fix is logged: a fix in no set is one no one reviews
    edits: list[NewEdit] = []
    seen: set[tuple[str, str, int]] = set()
    for fix in (ProposedFix(*f) for f in fixes):
        if fix.key in seen:
            continue
        seen.add(fix.key)
        chain = view_history(db, dataset, *fix.key, scope="correction")
        current = chain[-1].new_text if chain else dataset.captions.caption(*fix.key).global_cap
        if current == fix.text:
            continue
        at = decision_id(db, run_id, fix.instr_id, fix.step) if run_id is not None and fix.instr_id is not None else None
        edits.append(NewEdit(*fix.key, fix.text, "correction", chain[-1].id if chain else None, fix.reason[:200], at))
    if not edits:  # no set is made for nothing to review
        return []
    write_edits, where = edits_writer(dataset, edits, author=author)

    def write(session: Session) -> list[int]:
        ids = [event.id for event in write_edits(session)]
        ensure_set_in(session, set_name, author, notes="suggested by langnav blame")
        add_items_in(session, set_name, ids)
        return ids

    return appending(db, write, where)
