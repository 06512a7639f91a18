"""Prompts along the teacher's path: what `langnav prompt` prints and demonstrations reuse."""

from __future__ import annotations

from core.errors import UnknownIdError
from core.prompting.template import PromptHistory, PromptOptions, answer_text, build_panorama
from core.world.dataset import Dataset
from core.world.simulator import Simulator
from core.world.teacher import teacher_choice


def teacher_prompt(dataset: Dataset, split: str, instr_id: str, step: int,
                   options: PromptOptions = PromptOptions()) -> tuple[str, str]:
    """(prompt, teacher answer) at 1-based ``step`` when following the teacher from the start.

    Raises `UnknownIdError` for an unknown instr_id or a step past the teacher's stop.
    """
    episode, index = dataset.episode(split, instr_id)
    simulator = Simulator(dataset)
    state = simulator.reset(episode, index)
    graph = dataset.graph(episode.scan)
    history = PromptHistory(episode.instructions[index])
    for current in range(1, step + 1):
        candidates = simulator.candidates()
        panorama = build_panorama(state.view, candidates, options)
        choice = teacher_choice(graph, state.viewpoint, episode.goal, [c.viewpoint for c in candidates])
        answer = answer_text(panorama, choice)
        if current == step:
            return history.prompt(panorama), answer
        if choice is None:
            raise UnknownIdError(f"{instr_id}: the teacher stops at step {current}; there is no step {step}")
        history.commit(panorama, answer)
        state = simulator.step(choice)
    raise AssertionError("unreachable")
