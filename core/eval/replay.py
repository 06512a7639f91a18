"""Replaying a stored rollout: the exact panorama and prompt of every step, rebuilt from its choices.

A run stores, per step, the choice the policy made. Replaying those choices through the same
`Simulator` and templater gives back what the model saw at each step (candidates with their
captions, direction phrases, ambiguity flags, the prompt text), which the studio shows and the
counterfactual tools re-decide on. Pass a caption overlay to see edited captions instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from core.errors import DataError
from core.prompting.template import Panorama, PromptHistory, PromptOptions, answer_text, build_panorama
from core.world.captions import CaptionSource
from core.world.dataset import Dataset
from core.world.episodes import Episode
from core.world.simulator import Simulator
from core.world.teacher import teacher_choice


@dataclass(frozen=True)
class ReplayStep:
    """One replayed decision: where, what was offered (``panorama``), the prompt, and the
    stored choice next to the teacher's. ``path`` is the visited viewpoints up to and including
    the current one; ``details`` is the stored decision record (probabilities etc.)."""

    step: int
    viewpoint: str
    view: int
    panorama: Panorama
    prompt: str
    path: tuple[str, ...]
    choice: int | None
    teacher_choice: int | None
    details: Mapping[str, Any] = field(default_factory=dict)

    @property
    def answer(self) -> str:
        return answer_text(self.panorama, self.choice)


def replay_steps(
    dataset: Dataset, episode: Episode, instruction_index: int, steps: Sequence[Mapping[str, Any]],
    captions: CaptionSource | None = None, options: PromptOptions = PromptOptions(),
) -> list[ReplayStep]:
    """Rebuild every step of a stored rollout from its records (each with ``choice``).

    Raises `DataError` when a stored choice is not a candidate of the viewpoint it was made at
    (the run does not belong to this dataset).
    """
    simulator = Simulator(dataset, captions)
    state = simulator.reset(episode, instruction_index)
    graph = dataset.graph(episode.scan)
    history = PromptHistory(episode.instructions[instruction_index])
    replayed: list[ReplayStep] = []
    for number, record in enumerate(steps, start=1):
        candidates = simulator.candidates()
        panorama = build_panorama(state.view, candidates, options)
        choice = record.get("choice")
        if choice is not None and not (isinstance(choice, int) and 0 <= choice < len(candidates)):
            raise DataError(f"run of {episode.instr_id(instruction_index)}", f"choice {choice!r} is not one of the "
                            f"{len(candidates)} candidates at {state.viewpoint}", f"steps[{number - 1}].choice")
        teacher = teacher_choice(graph, state.viewpoint, episode.goal, [c.viewpoint for c in candidates])
        replayed.append(ReplayStep(number, state.viewpoint, state.view, panorama, history.prompt(panorama),
                                   tuple(state.path), choice, teacher, dict(record)))
        if choice is None:
            break
        history.commit(panorama, answer_text(panorama, choice))
        state = simulator.step(choice)
    return replayed
