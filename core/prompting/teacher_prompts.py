"""Prompts along the teacher's path: what `langnav prompt` prints and demonstrations reuse."""

from __future__ import annotations

from typing import Iterator

from core.errors import ConfigError, UnknownIdError
from core.prompting.template import Panorama, PromptHistory, PromptOptions, answer_text, build_panorama
from core.world.dataset import Dataset
from core.world.episodes import Episode
from core.world.simulator import Simulator
from core.world.teacher import teacher_choice


def teacher_prompt(dataset: Dataset, split: str, instr_id: str, step: int,
                   options: PromptOptions = PromptOptions()) -> tuple[str, str]:
    """(prompt, teacher answer) at 1-based ``step`` when following the teacher from the start.

    Raises `ConfigError` for a step that is no int, `UnknownIdError` for an unknown instr_id, or for a step outside 1..N where the
    teacher stops at step N (the message names N); `NoGoalError` for an episode without a goal.
    """
    if not isinstance(step, int) or isinstance(step, bool):
        raise ConfigError("step", step, "a step number (an int, counting from 1)")
    episode, index = dataset.episode(split, instr_id)
    last = 0
    for last, prompt, answer in teacher_steps(dataset, episode, index, options):
        if last == step:
            return prompt, answer
    below = "steps count from 1 and " if step < 1 else ""
    raise UnknownIdError(f"{instr_id}: {below}the teacher stops at step {last}; there is no step {step}")


def teacher_walk(simulator: Simulator, episode: Episode, options: PromptOptions = PromptOptions()
                 ) -> list[tuple[Panorama, int | None, str]]:
    """(panorama, teacher choice, viewpoint) of every step of the teacher's path to its stop,
    under ``simulator``'s captions. It does not depend on the instruction, so one walk serves all
    of an episode's instructions (`storage.demonstrations` writes them from one)."""
    state = simulator.reset(episode, 0)
    graph = simulator.dataset.graph(episode.scan)
    walk = []
    while True:  # a shortest path to the goal: it ends
        candidates = simulator.candidates()
        choice = teacher_choice(graph, state.viewpoint, episode.goal, [c.viewpoint for c in candidates])
        walk.append((build_panorama(state.view, candidates, options), choice, state.viewpoint))
        if choice is None:
            return walk
        state = simulator.step(choice)


def teacher_steps(dataset: Dataset, episode: Episode, index: int,
                  options: PromptOptions = PromptOptions()) -> Iterator[tuple[int, str, str]]:
    """(1-based step, prompt, teacher answer) of each step along the teacher's path, its stop last."""
    history = PromptHistory(episode.instructions[index])
    for step, (panorama, choice, _) in enumerate(teacher_walk(Simulator(dataset), episode, options), start=1):
        answer = answer_text(panorama, choice)
        yield step, history.prompt(panorama), answer
        history.commit(panorama, answer)
