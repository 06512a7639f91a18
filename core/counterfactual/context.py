"""The decision context of one step of a recorded rollout, rebuilt under any caption source.

A recorded `EpisodeRollout` is replayed by its candidate indices (candidate order depends on the
graph only, never on captions), so the agent stands exactly where it stood; only the *text* is
re-rendered from the given captions — history included. The replay runs through the evaluator's
own `rollout()` loop with a scripted policy, so the prompt is byte-for-byte what a policy would
read (LANGNAV_FORMAT §6).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Mapping

from core.errors import DataError, UnknownIdError
from core.eval.rollout import MAX_STEPS, EpisodeRollout, StepResult, rollout
from core.policy.base import Action, Observation
from core.prompting.template import Panorama, PromptOptions, step_prompt
from core.world.captions import CaptionSource, ViewKey
from core.world.dataset import Dataset
from core.world.episodes import Episode
from core.world.simulator import Simulator


@dataclass(frozen=True)
class StepContext:
    """Everything that decided step ``step`` (1-based) of an episode under ``captions``.

    ``observation`` is what the policy read (prompt, panorama, position); ``teacher_choice`` the
    shortest-path teacher's candidate (None = stop); ``recorded`` the original step, if any;
    ``max_steps`` the step cap the run was made with (a re-rollout from here keeps it);
    ``probes`` the replacements this step's panorama alone shows over ``captions`` (a probe or a
    decision-scope edit: `core.counterfactual.redecision.edited_context`), so that an edit of an
    edited context keeps them.
    """

    dataset: Dataset
    episode: Episode
    instruction_index: int
    rollout: EpisodeRollout
    captions: CaptionSource
    options: PromptOptions
    observation: Observation
    teacher_choice: int | None
    max_steps: int = MAX_STEPS
    probes: Mapping[ViewKey, str] = field(default_factory=dict)

    @property
    def step(self) -> int:
        return self.observation.step

    @property
    def prompt(self) -> str:
        return self.observation.prompt

    @property
    def panorama(self) -> Panorama:
        return self.observation.panorama

    @property
    def instr_id(self) -> str:
        return self.rollout.instr_id

    @property
    def recorded(self) -> StepResult | None:
        steps = self.rollout.steps
        return steps[self.step - 1] if self.step <= len(steps) else None

    @property
    def recorded_choice(self) -> int | None:
        """The choice the rollout made here (None = stop; also None past the recorded end)."""
        return self.recorded.choice if self.recorded else None

    @property
    def prefix(self) -> str:
        """The prompt before ``Step {t}:`` (instruction and finished steps)."""
        tail = step_prompt("", self.step, self.panorama)
        return self.prompt[: len(self.prompt) - len(tail)]

    def view_key(self, candidate: int) -> ViewKey:
        """(scan, viewpoint, view) of a candidate's caption at this step."""
        return (self.observation.scan, self.observation.viewpoint, self.panorama.candidates[candidate].candidate.view)

    def view_keys(self) -> list[ViewKey]:
        """Distinct caption keys of this step's candidates, in candidate order."""
        keys: list[ViewKey] = []
        for index in range(len(self.panorama.candidates)):
            key = self.view_key(index)
            if key not in keys:
                keys.append(key)
        return keys

    def candidates_of(self, key: ViewKey) -> list[int]:
        """Candidate indices whose caption is the view ``key`` (several when they share a view)."""
        return [i for i in range(len(self.panorama.candidates)) if self.view_key(i) == key]

    def caption_text(self, key: ViewKey) -> str:
        """The current global caption of a view at this step (what its panorama shows): its probe,
        else the caption ``captions`` gives."""
        probe = self.probes.get(key)
        return probe if probe is not None else self.captions.caption(*key).global_cap

    def with_panorama(self, panorama: Panorama) -> "StepContext":
        """This step with only its own panorama replaced (history untouched): a one-decision probe."""
        prompt = step_prompt(self.prefix, self.step, panorama)
        obs = self.observation
        observation = Observation(obs.episode, obs.instruction_index, obs.step, obs.scan, obs.viewpoint,
                                  obs.view, obs.path, panorama, prompt)
        return replace(self, observation=observation)


class _ReplayPolicy:
    """Plays the recorded choices and captures the observations of the wanted steps.

    Stops the replay right after the last wanted step (its own choice is never executed).
    """

    name = "replay"

    def __init__(self, recorded: EpisodeRollout, wanted: set[int]):
        self.recorded = recorded
        self.wanted = wanted
        self.last = max(wanted)
        self.observations: dict[int, Observation] = {}

    def reset(self, episode: Episode, instruction_index: int) -> None:
        self.observations = {}

    def act(self, observation: Observation) -> Action:
        step = observation.step
        if step in self.wanted:
            self.observations[step] = observation
        if step >= self.last:
            return Action(None)
        recorded = self.recorded.steps[step - 1]
        if recorded.viewpoint != observation.viewpoint or recorded.candidates != tuple(
            c.candidate.viewpoint for c in observation.panorama.candidates
        ):
            raise DataError(
                f"rollout {self.recorded.instr_id}", f"recorded step {step} stands at {recorded.viewpoint} but the "
                f"replay reached {observation.viewpoint} (a rollout of another dataset or graph?)", f"steps[{step - 1}]")
        return Action(recorded.choice)


def step_contexts(
    dataset: Dataset, episode: Episode, instruction_index: int, recorded: EpisodeRollout,
    steps: list[int] | None = None, captions: CaptionSource | None = None,
    options: PromptOptions = PromptOptions(), max_steps: int = MAX_STEPS,
) -> list[StepContext]:
    """The contexts of ``steps`` (default: every recorded step) of ``recorded`` under ``captions``,
    of a run made with the step cap ``max_steps``.

    Raises `UnknownIdError` for a step outside 1..len(recorded.steps) and `DataError` when the
    rollout does not belong to this episode and dataset (other scan, other start, off-graph path).
    """
    _check_belongs(dataset, episode, instruction_index, recorded)
    wanted = list(range(1, len(recorded.steps) + 1)) if steps is None else sorted(set(steps))
    for step in wanted:
        if not 1 <= step <= len(recorded.steps):
            raise UnknownIdError(f"episode {recorded.instr_id} has steps 1..{len(recorded.steps)}, not {step}")
    if not wanted:
        return []
    source = captions or dataset.captions
    replay = _ReplayPolicy(recorded, set(wanted))
    replayed = rollout(Simulator(dataset, source), replay, episode, instruction_index, max_steps=max(wanted), options=options)
    teacher = {s.step: s.teacher_choice for s in replayed.steps}
    return [StepContext(dataset, episode, instruction_index, recorded, source, options, replay.observations[t], teacher[t],
                        max_steps) for t in wanted]


def step_context(
    dataset: Dataset, episode: Episode, instruction_index: int, recorded: EpisodeRollout, step: int,
    captions: CaptionSource | None = None, options: PromptOptions = PromptOptions(), max_steps: int = MAX_STEPS,
) -> StepContext:
    """The context of one step (see `step_contexts`)."""
    return step_contexts(dataset, episode, instruction_index, recorded, [step], captions, options, max_steps)[0]


def _check_belongs(dataset: Dataset, episode: Episode, index: int, recorded: EpisodeRollout) -> None:
    where = f"rollout {recorded.instr_id}"
    if recorded.instr_id != episode.instr_id(index):
        raise DataError(where, f"is not episode {episode.instr_id(index)}", "instr_id")
    if recorded.scan != episode.scan:
        raise DataError(where, f"scan {recorded.scan!r} differs from the episode's scan {episode.scan!r}", "scan")
    if not recorded.path or recorded.path[0] != episode.start:
        raise DataError(where, f"starts at {recorded.path[:1]} but the episode starts at {episode.start}", "path[0]")
    if not recorded.steps:
        raise DataError(where, "has no recorded steps", "steps")


def context_summary(context: StepContext) -> dict[str, Any]:
    """JSON-serialisable description of a step's candidates (for reports and the studio)."""
    return {"instr_id": context.instr_id, "step": context.step, "viewpoint": context.observation.viewpoint,
            "teacher_choice": context.teacher_choice, "recorded_choice": context.recorded_choice,
            "candidates": [{"index": i, "view": c.candidate.view, "direction": c.direction, "caption": c.answer}
                           for i, c in enumerate(context.panorama.candidates)]}
