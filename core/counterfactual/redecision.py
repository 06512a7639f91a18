"""Re-deciding one step and re-rolling an episode from a step under caption overrides.

``overrides`` always maps caption keys ``(scan, viewpoint, view)`` to replacement global
captions, layered over the context's own caption source with a `CaptionOverlay`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal, Mapping, NamedTuple

from core.counterfactual.context import StepContext, step_context
from core.counterfactual.decisions import Decider, DecisionLike, brief, option_probability
from core.errors import ConfigError
from core.eval.metrics import EpisodeMetrics, score_path
from core.eval.rollout import EpisodeRollout, rollout
from core.policy.base import Action, Observation, Policy
from core.prompting.template import build_panorama
from core.world.captions import CaptionOverlay, CaptionSource, ViewKey
from core.world.dataset import Dataset
from core.world.episodes import Episode
from core.world.simulator import Candidate, Simulator

Scope = Literal["episode", "decision"]
SCOPES = ("episode", "decision")


class Redecision(NamedTuple):
    """Before/after decisions of one step; unpacks as ``before, after, flipped``."""

    before: DecisionLike
    after: DecisionLike
    flipped: bool

    def as_dict(self, teacher_choice: int | None | str = "unknown") -> dict[str, Any]:
        """JSON view; with ``teacher_choice`` given (None = stop), the teacher's probabilities too."""
        data: dict[str, Any] = {"before": brief(self.before), "after": brief(self.after), "flipped": self.flipped}
        if teacher_choice != "unknown":
            data["teacher_choice"] = teacher_choice
            data["p_teacher_before"] = option_probability(self.before, teacher_choice)
            data["p_teacher_after"] = option_probability(self.after, teacher_choice)
        return data


def edited_context(context: StepContext, overrides: Mapping[ViewKey, str], scope: Scope = "episode",
                   probes: Mapping[ViewKey, str] | None = None) -> StepContext:
    """The step's context with ``overrides`` applied.

    ``scope="episode"``: the overlay applies to the whole replay, so an edited view that also
    appeared in earlier steps changes the history text too (a correction of that view, and what
    `rerollout_from` sees); when no edited view lies at an earlier viewpoint the history cannot
    change and only the panorama is rebuilt (same result, no replay). ``scope="decision"``: only
    this step's panorama changes (a probe). ``probes``: more overrides for this step's panorama
    only, on top of ``overrides`` (a studio session's probes beside its corrections: the history
    shows the corrections, the panorama both).

    The result's ``captions`` hold the episode-wide edits and its ``probes`` the panorama-only
    ones, so an edited context edited again (an occlusion of the step as the studio shows it)
    keeps every earlier edit; a later edit of a view replaces an earlier one.
    """
    if scope not in SCOPES:
        raise ConfigError("scope", scope, f"one of {', '.join(SCOPES)}")
    if overrides:
        check_overrides(context, overrides)
    if probes:
        check_overrides(context, probes)
    if scope == "decision":  # a decision-scope edit is a probe
        overrides, probes = {}, {**overrides, **(probes or {})}
    edited = _corrected(context, overrides) if overrides else context
    shown = {**{key: text for key, text in context.probes.items() if key not in overrides}, **(probes or {})}
    return _probed(edited, shown) if shown != edited.probes else edited


def _corrected(context: StepContext, overrides: Mapping[ViewKey, str]) -> StepContext:
    """The context under ``overrides`` episode-wide (no probes): replayed when an edited view lies
    at an earlier viewpoint (the history may show it), else only the panorama re-read."""
    overlay = CaptionOverlay(context.captions, overrides)
    earlier = set(context.observation.path[:-1])
    if any(key[1] in earlier for key in overrides):
        return step_context(context.dataset, context.episode, context.instruction_index, context.rollout,
                            context.step, overlay, context.options, context.max_steps)
    return _probed(replace(context, captions=overlay), {})


def _probed(context: StepContext, probes: Mapping[ViewKey, str]) -> StepContext:
    """The context with this step's panorama re-read from its captions with ``probes`` on top
    (the history unchanged)."""
    obs, shown = context.observation, CaptionOverlay(context.captions, probes)
    recaptioned = [replace(c.candidate, caption=shown.caption(obs.scan, obs.viewpoint, c.candidate.view))
                   for c in obs.panorama.candidates]
    return replace(context.with_panorama(build_panorama(obs.view, recaptioned, context.options)), probes=dict(probes))


def check_overrides(context: StepContext, overrides: Mapping[ViewKey, str]) -> None:
    """`ConfigError` unless every key is a ``(scan, viewpoint, view)`` of the context's scan and
    every text one non-empty line (a line break would end the caption inside the prompt). Texts are
    not checked further: a probe may try text the greedy reading cannot match (capitals, say),
    which the scored reading still weighs; the edit log's rules are `storage.check_caption`'s."""
    scan = context.episode.scan
    for key, text in overrides.items():
        if not (isinstance(key, tuple) and len(key) == 3 and key[0] == scan and isinstance(key[1], str)
                and isinstance(key[2], int) and not isinstance(key[2], bool)):
            raise ConfigError("overrides", key, f"a (scan, viewpoint, view) key of scan {scan!r}, the view a pointId number")
        if not isinstance(text, str) or not text.strip() or "\n" in text or "\r" in text:
            raise ConfigError(f"overrides[{key!r}]", text, "one non-empty line of text (a caption ends at a line break)")


def _check_touches(context: StepContext, overrides: Mapping[ViewKey, str], scope: Scope,
                   probes: Mapping[ViewKey, str]) -> None:
    """`ConfigError` when no override is offered at the step (or, for ``episode`` scope, was
    offered at an earlier step, whose panorama the history repeats) and no probe is offered
    there: the re-decision could not differ, which is almost always a wrong key (a candidate's
    index given for its view)."""
    offered = context.view_keys()
    seen = _offered_before(context) if scope == "episode" and overrides else set()
    if not any(key in offered or key in seen for key in overrides) and not any(key in offered for key in probes):
        views = ", ".join(str(key[2]) for key in offered) or "none"
        raise ConfigError("overrides", sorted({**overrides, **probes}), f"a view offered at step {context.step} (views {views})"
                          + (" or at an earlier step" if scope == "episode" else "") + ": no edited view is, so the decision could not change")


def _offered_before(context: StepContext) -> set[ViewKey]:
    """The caption keys of the candidates offered at the steps before ``context.step`` (a
    neighbour's view is fixed by the geometry, `NavGraph.bearings`)."""
    scan = context.episode.scan
    graph = context.dataset.graph(scan)
    keys: set[ViewKey] = set()
    for step in context.rollout.steps[: context.step - 1]:
        offered = set(step.candidates)
        keys.update((scan, step.viewpoint, b.view) for b in graph.bearings(step.viewpoint) if b.viewpoint in offered)
    return keys


def redecide(
    decider: Decider, context: StepContext, overrides: Mapping[ViewKey, str], scope: Scope = "episode",
    before: DecisionLike | None = None, probes: Mapping[ViewKey, str] | None = None,
) -> Redecision:
    """Decide the step as it was and with ``overrides`` (and ``probes``, this step's panorama
    only: `edited_context`); ``flipped`` = the choice changed.

    Pass ``before`` (a decision of the unedited context) to save one decision. A `ConfigError`
    for malformed overrides (`check_overrides`) or when none of them can reach this step's prompt
    (no edited view offered here, nor, for ``episode`` scope, at an earlier step).
    """
    changed = edited_context(context, overrides, scope, probes)  # checks the overrides (`check_overrides`)
    if overrides or probes:
        _check_touches(context, overrides, scope, probes or {})
    first = before if before is not None else decider.decide(context.prompt, context.panorama)
    after = decider.decide(changed.prompt, changed.panorama)
    return Redecision(first, after, after.choice != first.choice)


@dataclass(frozen=True)
class Rerollout:
    """An episode re-run from ``step`` under an overlay, with metrics before and after."""

    step: int
    rollout: EpisodeRollout
    metrics: EpisodeMetrics
    original_metrics: EpisodeMetrics

    @property
    def success(self) -> bool:
        return self.metrics.sr > 0

    def as_dict(self) -> dict[str, Any]:
        return {"step": self.step, "instr_id": self.rollout.instr_id, "path": self.rollout.path,
                "trajectory": self.rollout.trajectory, "steps": [s.as_dict() for s in self.rollout.steps],
                "metrics": self.metrics.as_dict(), "original_metrics": self.original_metrics.as_dict(),
                "success": self.success}


class _ResumePolicy:
    """Replays recorded choices before ``step``, then lets the real policy decide."""

    def __init__(self, policy: Policy, recorded: EpisodeRollout, step: int):
        self.policy, self.recorded, self.step = policy, recorded, step
        self.name = getattr(policy, "name", "policy")

    def reset(self, episode: Episode, instruction_index: int) -> None:
        self.policy.reset(episode, instruction_index)

    def act(self, observation: Observation) -> Action:
        if observation.step < self.step:
            kept = self.recorded.steps[observation.step - 1]
            return Action(kept.choice, {**kept.details, "replayed": True})
        return self.policy.act(observation)


def rerollout_from(
    context: StepContext, policy: Policy, overrides: Mapping[ViewKey, str] | None = None,
    max_steps: int | None = None, probes: Mapping[ViewKey, str] | None = None,
) -> Rerollout:
    """Keep the recorded steps before ``context.step`` and run ``policy`` from there on, with
    ``overrides`` layered over the context's captions (history text included), up to
    ``max_steps`` decisions (None: the run's own cap, ``context.max_steps``).

    ``probes``: more replacements for the panorama of ``context.step`` alone, as `redecide`'s
    (the re-rolled step decides what ``redecide(..., probes=probes)`` decides there, and the
    history of later steps remembers what the agent saw at it); a visit to that viewpoint at
    any other step shows the captions without them. A `ConfigError` for malformed overrides or
    probes, or a probe of a view the step does not offer (it could change nothing). A context
    from `edited_context` re-rolls with its edits: its corrections everywhere, its probes at its step.

    The kept steps are re-rendered under the overlay (their ``details`` carry ``replayed``);
    the returned rollout is a complete `EpisodeRollout`, scored against the episode's path.
    """
    if overrides:
        check_overrides(context, overrides)
    probes = {**context.probes, **(probes or {})}  # an edited context's probes show at its step too
    source = CaptionOverlay(context.captions, overrides or {})
    simulator = Simulator(context.dataset, source)
    if probes:
        check_overrides(context, probes)
        _check_probes_offered(context, probes)
        simulator = _ProbedSimulator(context.dataset, source, context.step, probes)
    resume = _ResumePolicy(policy, context.rollout, context.step)
    result = rollout(simulator, resume, context.episode, context.instruction_index, max_steps or context.max_steps,
                     context.options)
    graph = context.dataset.graph(context.episode.scan)
    return Rerollout(context.step, result, score_path(graph, result.path, context.episode.path),
                     score_path(graph, context.rollout.path, context.episode.path))


def _check_probes_offered(context: StepContext, probes: Mapping[ViewKey, str]) -> None:
    offered = context.view_keys()
    stray = sorted(key for key in probes if key not in offered)
    if stray:
        views = ", ".join(str(key[2]) for key in offered) or "none"
        raise ConfigError("probes", stray, f"views offered at step {context.step} (views {views}): a probe edits that step's panorama only")


class _ProbedSimulator(Simulator):
    """A simulator whose candidates at step ``step`` (the episode's ``step``-th viewpoint) also
    show ``probes``; every other step reads ``captions`` alone."""

    def __init__(self, dataset: Dataset, captions: CaptionSource, step: int, probes: Mapping[ViewKey, str]):
        super().__init__(dataset, captions)
        self.probed_step, self.probed = step, CaptionOverlay(captions, probes)

    def candidates(self) -> list[Candidate]:
        candidates = super().candidates()
        state = self.state
        if len(state.path) != self.probed_step:  # the path holds one viewpoint per step so far
            return candidates
        return [replace(c, caption=self.probed.caption(state.scan, state.viewpoint, c.view)) for c in candidates]
