"""Runs, episode results and step decisions: recording what `core.eval` produced, and the
studio's queries over them.

`record_run` takes core objects (the `Dataset`, `EpisodeRollout`s whose steps carry
``Action.details`` = the LM's ``Decision.as_dict()``), so the CLI and the studio store a run with
one call. Per step it keeps the candidates with direction and caption as the model read them,
the probabilities (one per candidate, then Stop), the generated text, the choice, the teacher's
choice and the sha256 of the exact prompt (rebuilt by replaying the stored choices).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any, Iterable, Mapping, Sequence

from sqlalchemy import insert, select
from sqlalchemy.orm import Session

from core.errors import UnknownIdError
from core.eval.metrics import score_path
from core.eval.rollout import EpisodeRollout
from core.prompting.template import PromptOptions
from core.world.captions import CaptionSource
from core.world.dataset import Dataset
from storage.database import Database
from storage.id_lengths import check_ids_fit
from storage.provenance import ModelInfo, ensure_dataset, ensure_model, fingerprints, template_revision
from storage.replay import prompt_hash, replay
from storage.schema import EpisodeResultRow, RunRow, StepDecisionRow

_BATCH = 5000


@dataclass(frozen=True)
class RunSummary:
    id: int
    split: str
    decode: str
    model: str
    dataset_path: str
    created_at: datetime
    metrics: dict[str, Any]
    config: dict[str, Any]
    dataset_fingerprint: str = ""
    adapter: str = ""  # the PEFT adapter directory applied to the model ("" for none)
    model_path: str = ""  # the model's checkpoint directory ("" for a baseline)


@dataclass(frozen=True)
class EpisodeSummary:
    """One episode result (the studio's failure list rows)."""

    id: int
    run_id: int
    instr_id: str
    scan: str
    success: bool
    ne: float
    spl: float
    ndtw: float
    first_wrong_step: int | None
    n_steps: int


def probabilities_of(details: Mapping[str, Any]) -> list[float] | None:
    """Per-option probabilities from a ``Decision.as_dict()`` (None when there are no scores)."""
    scores = details.get("scores")
    if not isinstance(scores, list) or not scores:
        return None
    return [float(s["probability"]) for s in scores]


def record_run(db: Database, dataset: Dataset, model: ModelInfo, split: str, decode: str,
               rollouts: Sequence[EpisodeRollout], metrics: Mapping[str, float] | None = None, *,
               captions: CaptionSource | None = None, options: PromptOptions = PromptOptions(),
               config: Mapping[str, Any] | None = None) -> int:
    """Store a finished run and return its id (one transaction: all of it or nothing).

    ``captions`` is the source the rollouts saw (default: the dataset's files); the global
    captions where it differs from the dataset's, on every view the run showed, are kept in the
    run's config as ``caption_overrides`` (`RunSource.captions` rebuilds the overlay, so replay,
    blame and sweeps read what the run read). ``options`` (the prompt layout) other than the
    default are kept as ``prompt_options`` (`RunSource.options`). Raises `UnknownIdError` for an
    instr_id not in ``split`` and `DataError` when a rollout's stored candidates disagree with
    the dataset or an id of the dataset is longer than its column (`storage.id_lengths`).
    """
    check_ids_fit(dataset, split, [dataset.episode(split, r.instr_id) for r in rollouts])  # before any row
    episodes, steps = _rows(dataset, split, rollouts, captions, options)
    config = dict(config or {})
    if captions is not None:
        config["caption_overrides"] = _caption_overrides(dataset, captions, episodes, steps)
    if options != PromptOptions():
        config["prompt_options"] = options.as_dict()
    fingerprints(dataset)  # hash the files before taking the write lock

    def write(session: Session) -> int:
        run = RunRow(dataset_id=ensure_dataset(session, dataset).id, model_id=ensure_model(session, model).id,
                     split=split, decode=decode, template_revision=template_revision(options),
                     config=config, metrics=dict(metrics or {}))
        session.add(run)
        session.flush()
        ids: dict[str, int] = {}
        for start in range(0, len(episodes), _BATCH):
            chunk = [{**e, "run_id": run.id} for e in episodes[start:start + _BATCH]]
            result = session.execute(insert(EpisodeResultRow).returning(
                EpisodeResultRow.id, EpisodeResultRow.instr_id, sort_by_parameter_order=True), chunk)
            ids.update({instr: id_ for id_, instr in result})
        rows = [{k: v for k, v in s.items() if k != "instr_id"} | {"episode_id": ids[s["instr_id"]]} for s in steps]
        for start in range(0, len(rows), _BATCH):
            session.execute(insert(StepDecisionRow), rows[start:start + _BATCH])
        return run.id

    return db.write(write)


def _rows(dataset: Dataset, split: str, rollouts: Iterable[EpisodeRollout], captions: CaptionSource | None,
          options: PromptOptions) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    episodes, steps = [], []
    for r in rollouts:
        episode, index = dataset.episode(split, r.instr_id)
        scored = score_path(dataset.graph(episode.scan), r.path, episode.path)
        episodes.append({
            "instr_id": r.instr_id, "scan": r.scan, "trajectory": r.trajectory, "ne": scored.ne,
            "success": bool(scored.sr), "oracle_success": bool(scored.osr), "spl": scored.spl, "tl": scored.tl,
            "ndtw": scored.ndtw, "sdtw": scored.sdtw, "first_wrong_step": r.first_wrong_step, "n_steps": len(r.steps),
        })
        replayed = replay(dataset, episode, index, [s.choice for s in r.steps], captions, options,
                          expected_candidates=[s.candidates for s in r.steps])
        for s, again in zip(r.steps, replayed):
            steps.append({
                "instr_id": r.instr_id, "step": s.step, "viewpoint": s.viewpoint, "view": s.view,
                "candidates": [{"viewpoint": p.candidate.viewpoint, "view": p.candidate.view,
                                "direction": p.direction, "caption": p.answer} for p in again.panorama.candidates],
                "probabilities": probabilities_of(s.details), "generated_text": s.details.get("greedy_text"),
                "choice": s.choice, "teacher_choice": s.teacher_choice, "answer": s.answer,
                "prompt_hash": prompt_hash(again.prompt), "details": dict(s.details),
            })
    return episodes, steps


def _caption_overrides(dataset: Dataset, captions: CaptionSource, episodes: Sequence[dict[str, Any]],
                       steps: Sequence[dict[str, Any]]) -> list[list[Any]]:
    """``[scan, viewpoint, view, text]`` of every view the run showed whose global caption under
    ``captions`` differs from the dataset's, sorted."""
    scans = {e["instr_id"]: e["scan"] for e in episodes}
    keys = {(scans[s["instr_id"]], s["viewpoint"], c["view"]) for s in steps for c in s["candidates"]}
    found = []
    for key in sorted(keys):
        text = captions.caption(*key).global_cap
        if text != dataset.captions.caption(*key).global_cap:
            found.append([*key, text])
    return found


# --------------------------------------------------------------------------- queries


def list_runs(db: Database) -> list[RunSummary]:
    """Every run, newest first."""
    with db.read() as session:
        runs = session.scalars(select(RunRow).order_by(RunRow.id.desc())).all()
        return [RunSummary(r.id, r.split, r.decode, r.model.name, r.dataset.path, r.created_at, dict(r.metrics), dict(r.config),
                           r.dataset.fingerprint, r.model.adapter or "", r.model.path or "")
                for r in runs]


def get_run(session: Session, run_id: int) -> RunRow:
    """The run ``run_id``; an `UnknownIdError` saying which runs the database holds (not where it
    is: the studio shows this message to its web users)."""
    run = session.get(RunRow, run_id)
    if run is None:
        raise UnknownIdError(f"unknown run {run_id} in this database ({_runs_held(session)})")
    return run


def _runs_held(session: Session, shown: int = 8) -> str:
    """Which runs the database holds, for an unknown run's message: ``"it holds runs 1, 2, 5"``,
    ``"it holds runs 1–11"``, ``"it holds runs 9–17 and 2 older ones (1, 3)"`` (the newest ``shown``
    ids and the rest of a consecutive stretch they end in, consecutive ones as a range, then how
    many lower ids there are and which: `_id_ranges`, or only the lowest and highest when that is
    long), ``"it holds run 5"``, or ``"it holds no runs"``."""
    ids = session.scalars(select(RunRow.id).order_by(RunRow.id.desc())).all()
    if not ids:
        return "it holds no runs"
    cut = _newest_cut(ids, shown)
    text = f"it holds run{'s' if len(ids) > 1 else ''} {_id_ranges(sorted(ids[:cut]))}"
    older = sorted(ids[cut:])
    if older:
        ranges = _id_ranges(older)
        which = ranges if ranges.count(",") < 3 else f"{older[0]} to {older[-1]}, with gaps"
        text += f" and {len(older)} older one{'s' if len(older) > 1 else ''} ({which})"
    return text


def _newest_cut(ids: list[int], shown: int) -> int:
    """How many of the descending ``ids`` to name one by one: ``shown``, or more where the
    ``shown``-th continues a consecutive stretch (runs 1–9 read "1–9", not "2–9 and 1 older one")."""
    cut = min(shown, len(ids))
    while cut < len(ids) and ids[cut] == ids[cut - 1] - 1:
        cut += 1
    return cut


def _id_ranges(ids: list[int]) -> str:
    """Ascending ``ids`` as text, three or more consecutive ones as a range: ``"1, 2, 4–7, 9"``."""
    pieces, start = [], 0
    for end in range(len(ids)):
        if end + 1 == len(ids) or ids[end + 1] != ids[end] + 1:
            run = ids[start:end + 1]
            pieces.extend([f"{run[0]}–{run[-1]}"] if len(run) > 2 else map(str, run))
            start = end + 1
    return ", ".join(pieces)


_SUMMARY_COLUMNS = (EpisodeResultRow.id, EpisodeResultRow.run_id, EpisodeResultRow.instr_id, EpisodeResultRow.scan,
                    EpisodeResultRow.success, EpisodeResultRow.ne, EpisodeResultRow.spl, EpisodeResultRow.ndtw,
                    EpisodeResultRow.first_wrong_step, EpisodeResultRow.n_steps)


def failures(db: Database, run_id: int, scan: str | None = None, limit: int = 100, offset: int = 0) -> list[EpisodeSummary]:
    """Failed episodes (SR = 0) of a run, optionally of one scan, in storage order (one page)."""
    query = select(*_SUMMARY_COLUMNS).where(EpisodeResultRow.run_id == run_id, EpisodeResultRow.success.is_(False))
    if scan is not None:
        query = query.where(EpisodeResultRow.scan == scan)
    with db.read() as session:
        get_run(session, run_id)
        rows = session.execute(query.order_by(EpisodeResultRow.id).limit(limit).offset(offset)).all()
        return [EpisodeSummary(*row) for row in rows]


def episode_row(session: Session, run_id: int, instr_id: str) -> EpisodeResultRow:
    row = session.scalar(select(EpisodeResultRow).where(EpisodeResultRow.run_id == run_id, EpisodeResultRow.instr_id == instr_id))
    if row is None:
        get_run(session, run_id)
        raise UnknownIdError(f"run {run_id} has no episode {instr_id!r}")
    return row


def decision_row(session: Session, run_id: int, instr_id: str, step: int) -> StepDecisionRow:
    """The stored decision of ``step`` (1-based) of an episode; `UnknownIdError` names what is unknown."""
    episode = episode_row(session, run_id, instr_id)
    row = session.scalar(select(StepDecisionRow).where(StepDecisionRow.episode_id == episode.id, StepDecisionRow.step == step))
    if row is None:
        raise UnknownIdError(f"run {run_id}, episode {instr_id}: no step {step} (it has {episode.n_steps})")
    return row


def decision_id(db: Database, run_id: int, instr_id: str, step: int) -> int:
    """Id of the stored decision at (run, instr_id, step)."""
    with db.read() as session:
        return decision_row(session, run_id, instr_id, step).id


def episode_steps(db: Database, run_id: int, instr_id: str) -> list[dict[str, Any]]:
    """Every stored decision of an episode, in step order, as plain dicts (with their ids)."""
    with db.read() as session:
        episode = episode_row(session, run_id, instr_id)
        rows = session.scalars(select(StepDecisionRow).where(StepDecisionRow.episode_id == episode.id)
                               .order_by(StepDecisionRow.step)).all()
        return [{"id": r.id, "step": r.step, "viewpoint": r.viewpoint, "view": r.view, "candidates": r.candidates,
                 "probabilities": r.probabilities, "generated_text": r.generated_text, "choice": r.choice,
                 "teacher_choice": r.teacher_choice, "answer": r.answer, "prompt_hash": r.prompt_hash,
                 "details": r.details} for r in rows]


def stored_prompt_options(config: Mapping[str, Any] | None) -> PromptOptions:
    """The prompt layout a run's stored ``config`` records (`record_run` keeps it as
    ``prompt_options`` when not the default; the default, no object details, otherwise)."""
    return PromptOptions.from_dict((config or {}).get("prompt_options"))
