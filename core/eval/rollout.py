"""Rollouts: drive any `Policy` through the `Simulator` with LangNav's step cap.

The same loop serves evaluation, the studio's replays and re-rollouts after an edit, so what
the studio shows is exactly what the model saw.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

from core.policy.base import Action, Observation, Policy
from core.prompting.template import PromptHistory, PromptOptions, answer_text, build_panorama
from core.world.captions import CaptionSource
from core.world.dataset import Dataset
from core.world.episodes import Episode
from core.world.simulator import Simulator
from core.world.teacher import teacher_choice

MAX_STEPS = 15  # LangNav's cap on decisions per episode


@dataclass(frozen=True)
class StepResult:
    """One decision: where it was taken, what was offered, what the policy and teacher chose
    (``teacher_choice`` None: the teacher stops; ``has_teacher`` False: an episode without a
    goal, where there is no teacher and the dict form has no ``teacher_choice``)."""

    step: int
    viewpoint: str
    view: int
    candidates: tuple[str, ...]
    choice: int | None
    teacher_choice: int | None
    answer: str
    details: dict[str, Any]
    has_teacher: bool = True

    def as_dict(self) -> dict[str, Any]:
        teacher = {"teacher_choice": self.teacher_choice} if self.has_teacher else {}
        return {"step": self.step, "viewpoint": self.viewpoint, "view": self.view,
                "candidates": list(self.candidates), "choice": self.choice,
                **teacher, "answer": self.answer, **self.details}


@dataclass
class EpisodeRollout:
    """A finished episode: the trajectory (leaderboard format) and every step's decision."""

    instr_id: str
    scan: str
    path: list[str]
    trajectory: list[list]
    steps: list[StepResult] = field(default_factory=list)

    @property
    def first_wrong_step(self) -> int | None:
        """1-based step where the choice first differs from the teacher's, or None (also when
        there is no teacher: an episode without a goal)."""
        return next((s.step for s in self.steps if s.has_teacher and s.choice != s.teacher_choice), None)


def policy_prompt_options(policy: Policy, options: PromptOptions | None = None) -> PromptOptions:
    """The prompt layout to show ``policy``: ``options`` when given; else the policy's own
    ``prompt_options`` when it has one (an LM policy's: the layout its manifest says it was
    trained with); else the default, no object details. Duck-typed, so core.eval imports no
    policy module."""
    if options is not None:
        return options
    own = getattr(policy, "prompt_options", None)
    return own if isinstance(own, PromptOptions) else PromptOptions()


def rollout(
    simulator: Simulator, policy: Policy, episode: Episode, instruction_index: int,
    max_steps: int = MAX_STEPS, options: PromptOptions | None = None,
    on_step: Callable[[StepResult], None] | None = None,
) -> EpisodeRollout:
    """Run one instruction to a stop (or the step cap) and record every decision; ``on_step`` is
    called after each (progress: a 7B model takes minutes per decision). Prompts are laid out by
    ``options``, or when None by the policy's own layout (`policy_prompt_options`)."""
    options = policy_prompt_options(policy, options)
    state = simulator.reset(episode, instruction_index)
    policy.reset(episode, instruction_index)
    history = PromptHistory(episode.instructions[instruction_index])
    graph = simulator.dataset.graph(episode.scan)
    steps: list[StepResult] = []
    for step in range(1, max_steps + 1):
        candidates = simulator.candidates()
        panorama = build_panorama(state.view, candidates, options)
        observation = Observation(
            episode, instruction_index, step, state.scan, state.viewpoint, state.view,
            tuple(state.path), panorama, history.prompt(panorama),
        )
        action = _checked(policy.act(observation), len(candidates), policy)
        teacher = (teacher_choice(graph, state.viewpoint, episode.goal, [c.viewpoint for c in candidates])
                   if episode.has_goal else None)  # a test split: no goal, no teacher
        answer = answer_text(panorama, action.choice)
        steps.append(StepResult(step, state.viewpoint, state.view, tuple(c.viewpoint for c in candidates),
                                action.choice, teacher, answer, dict(action.details), episode.has_goal))
        if on_step:
            on_step(steps[-1])
        if action.is_stop:
            break
        history.commit(panorama, answer)
        state = simulator.step(action.choice)  # type: ignore[arg-type]
    simulator.stop()
    return EpisodeRollout(episode.instr_id(instruction_index), episode.scan, list(state.path), state.trajectory(), steps)


def _checked(action: Action, count: int, policy: Policy) -> Action:
    if action.choice is not None and not 0 <= action.choice < count:
        raise ValueError(f"policy {policy.name!r} chose candidate {action.choice} of {count}")
    return action


def run_rollouts(
    dataset: Dataset, instructions: Iterable[tuple[Episode, int]], policy: Policy,
    captions: CaptionSource | None = None, max_steps: int = MAX_STEPS,
    options: PromptOptions | None = None, on_done: Callable[[EpisodeRollout], None] | None = None,
    on_step: Callable[[StepResult], None] | None = None,
) -> list[EpisodeRollout]:
    """Roll out every (episode, instruction index); ``on_done`` is called after each, ``on_step``
    after each decision (progress). ``options`` None: the policy's own prompt layout
    (`policy_prompt_options`)."""
    simulator = Simulator(dataset, captions)
    results = []
    for episode, index in instructions:
        result = rollout(simulator, policy, episode, index, max_steps, options, on_step)
        results.append(result)
        if on_done:
            on_done(result)
    return results
