"""Sweeps: apply a rule set to every caption of a run and measure what changes.

For each rollout of the run: every recorded step is re-decided with the original captions and
with the rewritten ones (the recorded choices replayed, so both read the same trajectory) —
a *flip* is a step whose decision changes (steps whose prompt the rules leave unchanged are not
re-decided); then, with a policy, the episode is rolled out afresh
under the rewritten captions and scored. Results are grouped into slices (all, outcome, scan,
or any labelling function).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Sequence

from core.counterfactual.context import step_contexts
from core.counterfactual.decisions import Decider
from core.counterfactual.redecision import rerollout_from
from core.counterfactual.rules import Rule, RewrittenCaptions
from core.errors import ConfigError
from core.eval.metrics import METRIC_NAMES, EpisodeMetrics, aggregate, score_path
from core.eval.rollout import MAX_STEPS, EpisodeRollout, policy_prompt_options
from core.policy.base import Policy
from core.prompting.template import PromptOptions
from core.world.captions import CaptionSource
from core.world.dataset import Dataset

Slicer = Callable[["EpisodeSweep"], Iterable[str]]


@dataclass(frozen=True)
class EpisodeSweep:
    """One rollout under a rule set: flipped steps, the steps whose prompt the rules changed
    (``changed``: only those can flip) and metrics before / after (after = None without a policy)."""

    instr_id: str
    scan: str
    decisions: int
    flips: tuple[int, ...]
    metrics_before: EpisodeMetrics
    metrics_after: EpisodeMetrics | None
    path_after: tuple[str, ...] = ()
    changed: tuple[int, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        return {"instr_id": self.instr_id, "scan": self.scan, "decisions": self.decisions, "flips": list(self.flips),
                "changed": list(self.changed),
                "metrics_before": self.metrics_before.as_dict(),
                "metrics_after": self.metrics_after.as_dict() if self.metrics_after else None,
                "path_after": list(self.path_after)}


def default_slices(episode: EpisodeSweep) -> list[str]:
    """``all``, ``outcome=success|failure`` (of the original run) and ``scan=…``."""
    outcome = "success" if episode.metrics_before.sr > 0 else "failure"
    return ["all", f"outcome={outcome}", f"scan={episode.scan}"]


@dataclass
class SweepReport:
    """Per-episode results of a sweep and their per-slice summary."""

    rules: tuple[str, ...]
    episodes: list[EpisodeSweep] = field(default_factory=list)

    def slices(self, slicer: Slicer = default_slices) -> dict[str, dict[str, Any]]:
        """Per slice: episodes, decisions, flips, flip rate, metrics before/after and their change."""
        groups: dict[str, list[EpisodeSweep]] = defaultdict(list)
        for episode in self.episodes:
            for label in slicer(episode):
                groups[label].append(episode)
        return {label: slice_summary(items) for label, items in sorted(groups.items(), key=lambda kv: (kv[0] != "all", kv[0]))}

    def as_dict(self, slicer: Slicer = default_slices) -> dict[str, Any]:
        return {"rules": list(self.rules), "slices": self.slices(slicer), "episodes": [e.as_dict() for e in self.episodes]}


def slice_summary(items: Sequence[EpisodeSweep]) -> dict[str, Any]:
    """Counts and metric changes of a group of swept episodes (``changed``: decisions whose prompt
    the rules changed, 0 when the rules match no caption these episodes read)."""
    decisions = sum(e.decisions for e in items)
    flips = sum(len(e.flips) for e in items)
    before = aggregate(e.metrics_before for e in items)
    summary: dict[str, Any] = {"episodes": len(items), "decisions": decisions, "flips": flips,
                               "changed": sum(len(e.changed) for e in items),
                               "flip_rate": flips / decisions if decisions else None,
                               "episodes_with_flips": sum(bool(e.flips) for e in items), "before": before}
    if all(e.metrics_after is not None for e in items) and items:
        after = aggregate(e.metrics_after for e in items)  # type: ignore[misc]
        summary["after"] = after
        summary["change"] = {name: after[name] - before[name] for name in METRIC_NAMES if name in before}
    return summary


def sweep_run(
    dataset: Dataset, split: str, rollouts: Sequence[EpisodeRollout], decider: Decider, rules: Sequence[Rule],
    policy: Policy | None = None, captions: CaptionSource | None = None, options: PromptOptions | None = None,
    on_done: Callable[[str], None] | None = None, max_steps: int = MAX_STEPS,
) -> SweepReport:
    """Sweep ``rules`` over every rollout (module docstring). Needs at least one rule. ``options``
    (the run's prompt layout) None: the decider's own (`core.eval.rollout.policy_prompt_options`);
    ``max_steps`` the run's step cap, which the re-rollouts keep."""
    if not rules:
        raise ConfigError("rules", [], "at least one rule, e.g. 'hallway -> staircase' or 'drop-details'")
    options = policy_prompt_options(decider, options)  # None: the decider's own layout (an LM's trained one)
    base = captions or dataset.captions
    rewritten = RewrittenCaptions(base, rules)
    report = SweepReport(tuple(r.text for r in rules))
    for recorded in rollouts:
        episode, k = dataset.episode(split, recorded.instr_id)
        originals = step_contexts(dataset, episode, k, recorded, None, base, options, max_steps)
        edited = step_contexts(dataset, episode, k, recorded, None, rewritten, options, max_steps)
        changed = [(a, b) for a, b in zip(originals, edited) if a.prompt != b.prompt]  # unchanged text: same decision
        flips = tuple(a.step for a, b in changed if decider.decide(a.prompt, a.panorama).choice
                      != decider.decide(b.prompt, b.panorama).choice)
        graph = dataset.graph(episode.scan)
        before = score_path(graph, recorded.path, episode.path)
        after, path = None, ()
        if policy is not None:
            fresh = rerollout_from(edited[0], policy)
            after, path = fresh.metrics, tuple(fresh.rollout.path)
        report.episodes.append(EpisodeSweep(recorded.instr_id, episode.scan, len(originals), flips, before, after, path,
                                            tuple(a.step for a, _ in changed)))
        if on_done:
            on_done(recorded.instr_id)
    return report
