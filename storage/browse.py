"""Queries the studio's browse and replay views need: every episode of a run, which episodes
have edits, the captions each episode's decisions offered, and a stored episode back as a core `EpisodeRollout` (what the counterfactual tools
replay). Read-only; depends on core's plain types only.
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import case, func, select
from sqlalchemy.orm import Session

from core.counterfactual.comparison import RunComparison, compare_runs
from core.errors import LangNavError
from core.eval.browse import OfferedCaptions
from core.eval.rollout import EpisodeRollout, StepResult
from storage.chains import ChainLog, EditCount
from storage.database import Database
from storage.runs import _SUMMARY_COLUMNS, EpisodeSummary, episode_row, get_run
from storage.schema import CORRECTION_CHAIN, CaptionEditRow, CorrectionSetRow, EpisodeResultRow, StepDecisionRow
from storage.undos import CHUNK, undoing


def run_episodes(db: Database, run_id: int) -> list[EpisodeSummary]:
    """Every episode result of a run (successes and failures), in storage order; the summary's
    columns only (no trajectory read, no ORM objects for the session's end to expire)."""
    with db.read() as session:
        get_run(session, run_id)
        rows = session.execute(select(*_SUMMARY_COLUMNS).where(EpisodeResultRow.run_id == run_id)
                               .order_by(EpisodeResultRow.id)).all()
        return [EpisodeSummary(*row) for row in rows]


def run_metrics(db: Database, run_id: int) -> dict[str, dict[str, float]]:
    """Per-episode metrics of a run as `compare_runs` reads them: ``{instr_id: {sr, spl, ne, ndtw}}``."""
    return {e.instr_id: {"sr": float(e.success), "spl": e.spl, "ne": e.ne, "ndtw": e.ndtw} for e in run_episodes(db, run_id)}


def compare_stored_runs(db: Database, run_a: int, run_b: int, metric: str = "sr") -> tuple[RunComparison, str]:
    """Runs A and B compared episode by episode (``core.counterfactual.compare_runs``) and their
    split. `UnknownIdError` for an unknown run; `LangNavError` when the runs are of different
    splits or datasets (nothing to compare); `ConfigError` for an unknown metric."""
    if int(run_a) == int(run_b):
        raise LangNavError(f"run {run_a} compared with itself: choose two different runs")
    with db.read() as session:
        a, b = get_run(session, run_a), get_run(session, run_b)
        split_a, split_b = a.split, b.split
        same_dataset = a.dataset.fingerprint == b.dataset.fingerprint
    if split_a != split_b:
        raise LangNavError(f"run {run_a} is on split {split_a!r} and run {run_b} on {split_b!r}: compare runs of one split")
    if not same_dataset:
        raise LangNavError(f"runs {run_a} and {run_b} were made on different datasets: compare runs of one dataset")
    return compare_runs(run_metrics(db, run_a), run_metrics(db, run_b), metric), split_a


@dataclass(frozen=True)
class DecisionStats:
    """What an episode's stored decisions say about the agent's certainty: the smallest margin
    between its chosen option's probability and the runner-up's (None: no scores, e.g. a
    baseline), and how many greedy answers matched no offered caption (LANGNAV_FORMAT §7's
    "unmatched", executed as a stop)."""

    min_margin: float | None
    unmatched: int


def decision_stats(db: Database, run_id: int) -> dict[str, DecisionStats]:
    """`DecisionStats` of every episode of the run that has stored decisions, by instr_id (one
    grouped query over the decisions' ``details``: ``margin`` and ``greedy_kind``)."""
    margin = StepDecisionRow.details["margin"].as_float()
    unmatched = case((StepDecisionRow.details["greedy_kind"].as_string() == "unmatched", 1), else_=0)
    query = (select(EpisodeResultRow.instr_id, func.min(margin), func.sum(unmatched))
             .join(StepDecisionRow, StepDecisionRow.episode_id == EpisodeResultRow.id)
             .where(EpisodeResultRow.run_id == run_id).group_by(EpisodeResultRow.instr_id))
    with db.read() as session:
        return {instr_id: DecisionStats(None if low is None else float(low), int(count or 0))
                for instr_id, low, count in session.execute(query)}


def decisions_key(db: Database, run_id: int) -> tuple[int, int]:
    """(how many stored decisions the run has, the newest one's id): what `offered_captions`
    read, so a caller may keep its answer until this changes (an import can add decisions to an
    imported run; nothing changes a stored decision's candidates)."""
    with db.read() as session:
        return _decisions_key(session, run_id)


def _decisions_key(session: Session, run_id: int) -> tuple[int, int]:
    """`decisions_key` as ``session`` reads it."""
    query = (select(func.count(StepDecisionRow.id), func.max(StepDecisionRow.id))
             .join(EpisodeResultRow, StepDecisionRow.episode_id == EpisodeResultRow.id)
             .where(EpisodeResultRow.run_id == run_id))
    count, newest = session.execute(query).one()
    return int(count or 0), int(newest or 0)


def rows_key(db: Database, run_id: int, edits: EditCount | None = None) -> tuple[int, ...]:
    """What a run's browse rows are read from, in a few index lookups: (count, newest id) of its
    episodes, of its decisions (`decisions_key`) and of the whole edit log (every dataset's: a
    table's ``count(*)`` and ``max(id)`` come from its b-trees without reading the rows). These
    tables only grow (an edit, an undo, an import appends rows; none is updated or deleted), so
    while the key is the same, `run_episodes`, `decision_stats`, `offered_captions` and `edit_marks`
    give what they gave, and a caller may keep the rows built from them (the studio's Browse: the
    edit marks read the whole edit log, seconds on 100,000 edits, where a sort or a keystroke
    changes nothing). The count changes the key for an event committed below the newest id
    (PostgreSQL hands ids out before commit); an edit of another dataset changes it too (the rows
    are built again, the same: `edit_marks` reads the run's dataset's events only). Counting only
    the run's dataset's events (``ix_caption_edits_dataset_id``) walks as many index entries where
    one dataset holds the log, and on SQLite it is slower than ``count(*)``'s count of b-tree
    cells (14 against 2.4 ms for the key at 100,000 edits). With ``edits`` (kept by the caller) the
    edit log's two numbers are `storage.chains.EditCount`'s: the same, read from the ids logged
    since its last call instead of a count of the whole log."""
    episodes = select(func.count(EpisodeResultRow.id), func.max(EpisodeResultRow.id)).where(EpisodeResultRow.run_id == run_id)
    with db.read() as session:
        get_run(session, run_id)
        logged = edits.key(session) if edits is not None else (
            session.scalar(select(func.count()).select_from(CaptionEditRow)),
            session.scalar(select(func.max(CaptionEditRow.id))))  # two statements: together they scan the table
        counts = [*session.execute(episodes).one(), *logged]
        return (*(int(n or 0) for n in counts), *_decisions_key(session, run_id))


def offered_captions(db: Database, run_id: int) -> dict[str, OfferedCaptions]:
    """The distinct captions each episode's stored decisions offered (the candidates' ``caption``:
    the text the run read, e.g. the true captions of an ``eval --true-captions`` run), by
    instr_id, in step and candidate order; one query. Episodes without decisions are absent."""
    query = (select(EpisodeResultRow.instr_id, StepDecisionRow.candidates)
             .join(StepDecisionRow, StepDecisionRow.episode_id == EpisodeResultRow.id)
             .where(EpisodeResultRow.run_id == run_id).order_by(EpisodeResultRow.id, StepDecisionRow.step))
    found: dict[str, dict[str, None]] = {}
    with db.read() as session:
        for instr_id, candidates in session.execute(query):
            seen = found.setdefault(instr_id, {})
            for candidate in candidates or ():
                text = candidate.get("caption") if isinstance(candidate, dict) else None
                if isinstance(text, str):
                    seen.setdefault(text, None)
    return {instr_id: OfferedCaptions(tuple(texts)) for instr_id, texts in found.items()}


ViewKey = tuple[str, str, int]  # (scan, viewpoint, view)


@dataclass(frozen=True)
class EditMarks:
    """Which of a run's episodes Browse marks: ``edited`` (an edit made on one of its decisions
    is in effect), ``undone`` (edits were made there, every one undone since), ``corrected``
    (it offers a view whose correction, made anywhere, is in effect)."""

    edited: set[str]
    undone: set[str]
    corrected: set[str]


def edit_marks(db: Database, run_id: int, chains: ChainLog | None = None,
               offerings: dict[ViewKey, frozenset[str]] | None = None) -> EditMarks:
    """`EditMarks` of a run: the dataset's caption chains in effect (``chains``' fold, brought
    up to date; a fresh one, i.e. one pass over the whole edit log, when None), one query for the
    episodes edits were made on, and the episodes offering a corrected view: from ``offerings``
    (the run's `view_offerings`, when the caller keeps them), else one query for the steps at the
    corrected views' viewpoints."""
    with db.read() as session:
        run = get_run(session, run_id)
        chains = (chains or ChainLog()).in_effect(session, run.dataset_id)
        live = {decision for _, decision in chains.values() if decision is not None}
        edited_here = select(CaptionEditRow.id).where(CaptionEditRow.decision_id == StepDecisionRow.id).exists()
        made = session.execute(select(EpisodeResultRow.instr_id, StepDecisionRow.id)  # a semi-join: no row per edit
                               .join(StepDecisionRow, StepDecisionRow.episode_id == EpisodeResultRow.id)
                               .where(EpisodeResultRow.run_id == run_id, edited_here)).all()
        edited = {instr_id for instr_id, decision_id in made if decision_id in live}
        views = {key[:3] for key in chains if key[3] == CORRECTION_CHAIN}
        if offerings is None:
            corrected = _offering(session, run_id, views)
        else:
            corrected = set().union(*(offerings[view] for view in views if view in offerings))
    return EditMarks(edited, {instr_id for instr_id, _ in made} - edited, corrected)


def view_offerings(db: Database, run_id: int) -> dict[ViewKey, frozenset[str]]:
    """The run's episodes offering each view at some step (its stored decisions' candidates), by
    (scan, viewpoint, view); one query. A stored decision's candidates never change, so a caller
    may keep this while `decisions_key` is unchanged."""
    query = (select(EpisodeResultRow.instr_id, EpisodeResultRow.scan, StepDecisionRow.viewpoint, StepDecisionRow.candidates)
             .join(StepDecisionRow, StepDecisionRow.episode_id == EpisodeResultRow.id)
             .where(EpisodeResultRow.run_id == run_id))
    found: dict[ViewKey, set[str]] = {}
    with db.read() as session:
        for instr_id, scan, viewpoint, candidates in session.execute(query):
            for candidate in candidates or ():
                found.setdefault((scan, viewpoint, int(candidate["view"])), set()).add(instr_id)
    return {view: frozenset(ids) for view, ids in found.items()}


def _offering(session: Session, run_id: int, views: set[ViewKey]) -> set[str]:
    """instr_ids of the run's episodes that offer one of ``views`` at some step (the viewpoints
    asked about `CHUNK` at a time: one bound parameter each, and a log can correct more than a
    database binds in one query)."""
    scans = sorted({k[0] for k in views})  # a dataset's houses: few
    viewpoints = sorted({k[1] for k in views})
    found: set[str] = set()
    for start in range(0, len(viewpoints), CHUNK):
        decisions = session.execute(
            select(EpisodeResultRow.instr_id, EpisodeResultRow.scan, StepDecisionRow.viewpoint, StepDecisionRow.candidates)
            .join(StepDecisionRow, StepDecisionRow.episode_id == EpisodeResultRow.id)
            .where(EpisodeResultRow.run_id == run_id, EpisodeResultRow.scan.in_(scans),
                   StepDecisionRow.viewpoint.in_(viewpoints[start:start + CHUNK]))).all()
        found.update(instr_id for instr_id, scan, viewpoint, candidates in decisions
                     if any((scan, viewpoint, int(c["view"])) in views for c in candidates))
    return found


def live_edit_ids(db: Database) -> list[int]:
    """Ids of the edit events (``action='edit'``) in effect, oldest first: per caption chain (one
    view's corrections, or its probes at one decision), the newest edit not undone
    (`storage.undos.undoing`: an undo names the event it undoes as its parent; undoing an undo
    redoes); older edits of the chain are superseded by it, and a chain that reads its original
    text again contributes none."""
    edits = CaptionEditRow
    with db.read() as session:
        rows = session.execute(select(edits.id, edits.action, edits.parent_id, edits.dataset_id, edits.scan, edits.viewpoint,
                                      edits.view, edits.chain, edits.old_text, edits.new_text).order_by(edits.id)).all()
    undone = undoing(rows)
    live = {row.id for row in rows if row.action == "edit" and row.id not in undone}
    chain_rows: dict[tuple, list] = {}
    for row in rows:
        chain_rows.setdefault((row.dataset_id, row.scan, row.viewpoint, row.view, row.chain), []).append(row)
    effective = []
    for chain in chain_rows.values():
        if chain[-1].new_text == chain[0].old_text:
            continue  # back to the original text: nothing in effect
        newest = max((r.id for r in chain if r.id in live), default=None)
        if newest is not None:
            effective.append(newest)
    return sorted(effective)


def probes_among(db: Database, edit_ids: list[int]) -> int:
    """How many of ``edit_ids`` are probes (edits of one decision, not corrections of a view);
    the ids are counted `CHUNK` at a time (every edit in effect can be more than a query binds)."""
    ids = sorted(set(edit_ids))
    with db.read() as session:
        return sum(int(session.scalar(select(func.count()).select_from(CaptionEditRow).where(
            CaptionEditRow.id.in_(ids[start:start + CHUNK]), CaptionEditRow.scope == "probe")) or 0)
            for start in range(0, len(ids), CHUNK))


def set_names(db: Database) -> list[str]:
    """Names of every correction set in code-point order (``sorted``: "B" before "a"), the same on
    SQLite and on PostgreSQL whatever the database's collation (an ICU or ``en_US`` one sorted
    "a", "B" where SQLite's binary one sorts "B", "a")."""
    with db.read() as session:
        return sorted(session.scalars(select(CorrectionSetRow.name)))


@dataclass(frozen=True)
class StoredEpisode:
    """One stored episode: the run's split, the rollout, and its step decisions' database ids."""

    run_id: int
    split: str
    rollout: EpisodeRollout
    decision_ids: tuple[int, ...]

    def decision_id(self, step: int) -> int:
        return self.decision_ids[step - 1]


def stored_episode(db: Database, run_id: int, instr_id: str) -> StoredEpisode:
    """The stored episode as an `EpisodeRollout` (steps with their decision details) with the
    database ids of its step decisions, in step order. `UnknownIdError` for an unknown run/episode."""
    with db.read() as session:
        split = get_run(session, run_id).split
        episode = episode_row(session, run_id, instr_id)
        rows = session.scalars(select(StepDecisionRow).where(StepDecisionRow.episode_id == episode.id)
                               .order_by(StepDecisionRow.step)).all()
        steps = [StepResult(r.step, r.viewpoint, r.view, tuple(c["viewpoint"] for c in r.candidates), r.choice,
                            r.teacher_choice, r.answer, dict(r.details or {})) for r in rows]
        trajectory = [list(entry) for entry in episode.trajectory]
        path = [entry[0] for entry in trajectory]
        rollout = EpisodeRollout(instr_id, episode.scan, path, trajectory, steps)
        return StoredEpisode(run_id, split, rollout, tuple(r.id for r in rows))
