"""Batch blame over the failures of a run, and its summary.

Summary shares are over the *blamed* failures (failed rollouts that have a first wrong step).
With a `CaptionTruth` (the embedded world's ledger), blame is scored against the truly corrupted
captions of each first wrong step: precision = blamed ∩ corrupted / blamed, recall = blamed ∩
corrupted / corrupted (micro-averaged over views); ``precision_where_corrupted`` counts only the
steps that show at least one corrupted caption (elsewhere no blame can be right); ``base_rate`` is
the precision of blaming a caption at random (corrupted / all distinct captions at those steps).
All ledger scores (culprits included) are over the *reproduced* blames: a first wrong step the
decider, re-run unedited, decides otherwise than the run is left out (and counted, see `ledger_scores`).
``by_basis`` splits precision by what chose the blamed views (a fix's kind, or occlusion).
``culprits`` scores blame against causal truth instead: a culprit is a corrupted view whose true
caption alone, restored, makes the decider take the teacher's choice (`EpisodeBlame.culprits`;
most corruptions change nothing); its recall is the share of culprits blame names, its precision
counts only the steps that have a culprit, and its base rate is a random caption's chance there.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Sequence

from core.counterfactual.blame import EpisodeBlame, blame_episode, failed_at_step
from core.counterfactual.decisions import Decider
from core.counterfactual.edits import CORRECTION_KINDS, EDIT_KINDS
from core.counterfactual.occlusion import NEUTRAL_CAPTION
from core.counterfactual.rules import Rule
from core.counterfactual.truth import CaptionTruth
from core.errors import DataError, LangNavError
from core.eval.metrics import score_path
from core.eval.rollout import MAX_STEPS, EpisodeRollout
from core.policy.base import Policy
from core.prompting.template import PromptOptions
from core.world.captions import CaptionSource
from core.world.dataset import Dataset


class NoFailuresError(LangNavError):
    """The run has no failed episode to blame."""


@dataclass
class BlameReport:
    """Blames of a run's failures plus the failures that could not be blamed (with why)."""

    blames: list[EpisodeBlame] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)
    failures: int = 0
    with_truth: bool = False

    def summary(self, top: int = 10) -> dict[str, Any]:
        return blame_summary(self.blames, self.failures, self.with_truth, top) | {"skipped": len(self.skipped)}


def failed_rollouts(dataset: Dataset, split: str, rollouts: Iterable[EpisodeRollout]) -> list[EpisodeRollout]:
    """The rollouts of ``split`` that did not succeed (SR = 0)."""
    failed = []
    for r in rollouts:
        episode, _ = dataset.episode(split, r.instr_id)
        if score_path(dataset.graph(episode.scan), r.path, episode.path).sr == 0:
            failed.append(r)
    return failed


def blame_run(
    dataset: Dataset, split: str, rollouts: Sequence[EpisodeRollout], decider: Decider, policy: Policy | None,
    truth: CaptionTruth | None = None, rules: Sequence[Rule] = (), captions: CaptionSource | None = None,
    options: PromptOptions | None = None, limit: int | None = None, kinds: Sequence[str] = EDIT_KINDS,
    neutral: str = NEUTRAL_CAPTION, on_done: Callable[[str], None] | None = None, max_steps: int = MAX_STEPS,
) -> BlameReport:
    """Blame every failed rollout (the first ``limit`` failures, in run order); ``options`` as for
    `blame_episode` (None: the decider's own prompt layout).

    Raises `NoFailuresError` when no rollout failed; `UnknownIdError`/`DataError` (before any work)
    when a rollout is not an episode of ``split`` in ``dataset`` (a run of another dataset).
    """
    for r in rollouts:  # validate first: nothing is computed for a run of another dataset
        episode, k = dataset.episode(split, r.instr_id)
        if r.scan != episode.scan or not r.path or r.path[0] != episode.start:
            raise DataError(f"rollout {r.instr_id}", f"does not match episode {r.instr_id} of split {split!r} in "
                            f"{dataset.root} (scan {r.scan!r}, start {r.path[:1]}): a run of another dataset?")
    failed = failed_rollouts(dataset, split, rollouts)
    if not failed:
        raise NoFailuresError(f"no failed episode among the {len(rollouts)} rollouts: nothing to blame")
    report = BlameReport(failures=len(failed), with_truth=truth is not None)
    for r in failed[:limit]:
        episode, k = dataset.episode(split, r.instr_id)
        if failed_at_step(dataset, episode, r) is None:
            report.skipped[r.instr_id] = "failed without leaving the teacher's path (step cap)"
        else:
            report.blames.append(blame_episode(dataset, decider, policy, episode, k, r, truth, rules,
                                               captions, options, kinds, neutral, max_steps))
        if on_done:
            on_done(r.instr_id)
    return report


def blame_summary(blames: Sequence[EpisodeBlame], failures: int, with_truth: bool, top: int = 10) -> dict[str, Any]:
    """Shares fixable by one edit and re-rollout successes, top blamed words and rooms, and (with
    truth) ledger precision/recall of blame."""
    n = len(blames)
    share = (lambda count: count / n) if n else (lambda count: None)
    words = Counter(w for b in blames for w in b.blamed_words())
    rooms = Counter(room for b in blames for room in b.blamed_rooms if room)
    fixable = sum(b.fixable for b in blames)
    summary: dict[str, Any] = {
        "failures": failures, "blamed": n, "not_reproduced": sum(not b.reproduced for b in blames),
        "not_reproduced_teacher": sum(not b.reproduced and b.search.before.choice == b.context.teacher_choice for b in blames),
        "fixable": fixable, "fixable_share": share(fixable),
        "fixable_without_truth": sum(b.fixable and b.search.best_without_truth is not None for b in blames),
        "fixable_without_truth_share": share(sum(b.fixable and b.search.best_without_truth is not None for b in blames)),
        "rerollout_success": sum(b.rerollout_success for b in blames),
        "rerollout_success_share": share(sum(b.rerollout_success for b in blames)),
        "edits_tried": sum(len(b.search.outcomes) for b in blames),
        "search_seconds": sum(b.search.seconds for b in blames),
        "fix_kinds": dict(Counter(b.search.best.edit.kind for b in blames if b.fixable and b.search.best)),
        **fixable_by_edit(blames, share),
        "top_words": words.most_common(top), "top_rooms": rooms.most_common(top),
    }
    if with_truth:
        summary["ledger"] = ledger_scores(blames)
    return summary


def fixable_by_edit(blames: Sequence[EpisodeBlame], share: Callable[[int], float | None]) -> dict[str, Any]:
    """What the fixable failures are fixable by (``fixable`` counts a fix of any kind):
    ``fixable_by_correction`` — some fix edits one caption to a text that could be its caption
    (`CORRECTION_KINDS`: restore, rule, rewrite); ``fixable_only_by_probe`` — only a neutral caption
    or a swap of two views' captions fixes it (no caption text to correct); ``fixable_by_kind`` —
    per edit kind, the failures some fix of that kind fixes (one failure counts under each kind
    that fixes it)."""
    fixed = [{o.edit.kind for o in b.search.fixes} for b in blames if b.fixable]
    by_correction = sum(bool(kinds & set(CORRECTION_KINDS)) for kinds in fixed)
    return {"fixable_by_correction": by_correction, "fixable_by_correction_share": share(by_correction),
            "fixable_only_by_probe": len(fixed) - by_correction,
            "fixable_by_kind": {k: n for k in EDIT_KINDS if (n := sum(k in kinds for kinds in fixed))}}


def ledger_scores(blames: Sequence[EpisodeBlame]) -> dict[str, Any]:
    """Blame against truth: precision, recall, and how many first wrong steps show a corruption,
    over the *reproduced* blames only (``scored_blames``): at a step the decider, re-run unedited,
    no longer decides as the run did, blame explains another decision than the run's (and names
    nothing where that is the teacher's), so its views and corrupted views would only dilute
    recall and the base rate. ``left_out_not_reproduced`` and ``left_out_corrupted_views`` say
    what was left out; ``culprits`` are scored over the same blames."""
    left_out = [b for b in blames if not b.reproduced]
    blames = [b for b in blames if b.reproduced]
    blamed = sum(len(b.blamed) for b in blames)
    corrupted = sum(len(b.corrupted) for b in blames)
    hits = sum(len(set(b.blamed) & set(b.corrupted)) for b in blames)
    with_corruption = [b for b in blames if b.corrupted]
    blamed_there = sum(len(b.blamed) for b in with_corruption)
    return {"blamed_views": blamed, "corrupted_views": corrupted, "hits": hits,
            "precision": hits / blamed if blamed else None, "recall": hits / corrupted if corrupted else None,
            "base_rate": corrupted / views if (views := sum(len(b.context.view_keys()) for b in blames)) else None,
            "steps_with_corruption": len(with_corruption),
            "precision_where_corrupted": hits / blamed_there if blamed_there else None,
            "fixable_where_corrupted": sum(b.fixable for b in with_corruption),
            "restore_fixes": sum(b.fixable and any(o.fixed and o.edit.kind == "restore" for o in b.search.outcomes)
                                 for b in blames),
            "by_basis": _precision_by_basis(blames), "culprits": culprit_scores(blames),
            "scored_blames": len(blames), "left_out_not_reproduced": len(left_out),
            "left_out_corrupted_views": sum(len(b.corrupted) for b in left_out)}


def culprit_scores(blames: Sequence[EpisodeBlame]) -> dict[str, Any]:
    """Blame against the culprits (corrupted captions whose restoration alone fixes the step):
    how many, how many blame names, recall, precision and a random caption's rate at the steps
    that have one."""
    with_culprit = [(b, set(culprits)) for b in blames if (culprits := b.culprits)]
    culprits = sum(len(c) for _, c in with_culprit)
    hits = sum(len(set(b.blamed) & c) for b, c in with_culprit)
    blamed = sum(len(b.blamed) for b, _ in with_culprit)
    views = sum(len(b.context.view_keys()) for b, _ in with_culprit)
    return {"steps": len(with_culprit), "views": culprits, "hits": hits,
            "recall": hits / culprits if culprits else None, "precision": hits / blamed if blamed else None,
            "base_rate": culprits / views if views else None}


def _precision_by_basis(blames: Sequence[EpisodeBlame]) -> dict[str, dict[str, Any]]:
    """Ledger precision split by what chose the blamed views (`EpisodeBlame.blame_basis`)."""
    counts: dict[str, list[int]] = {}
    for b in blames:
        entry = counts.setdefault(b.blame_basis, [0, 0])
        entry[0] += len(set(b.blamed) & set(b.corrupted))
        entry[1] += len(b.blamed)
    return {basis: {"hits": hits, "blamed_views": blamed, "precision": hits / blamed if blamed else None}
            for basis, (hits, blamed) in sorted(counts.items())}

