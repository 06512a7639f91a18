"""Rebuilding what the model saw at stored decisions: panoramas and exact prompts.

A stored episode keeps its choices; replaying them through core's `Simulator` and templater with
any caption source reproduces the prompt of every step (what `core.eval.rollout` built), so a
prompt can be rebuilt with edited captions without storing prompt text.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Sequence

from core.errors import DataError
from core.prompting.template import Panorama, PromptHistory, PromptOptions, answer_text, build_panorama
from core.world.captions import CaptionSource
from core.world.dataset import Dataset
from core.world.episodes import Episode
from core.world.simulator import Simulator


@dataclass(frozen=True)
class ReplayedStep:
    """One replayed decision: where, the panorama, the history before it and the prompt."""

    step: int
    viewpoint: str
    view: int
    panorama: Panorama
    finished: tuple[str, ...]
    prompt: str


def prompt_hash(prompt: str) -> str:
    """sha256 hex digest of a prompt's UTF-8 text."""
    return hashlib.sha256(prompt.encode("utf-8")).hexdigest()


def replay(dataset: Dataset, episode: Episode, index: int, choices: Sequence[int | None],
           captions: CaptionSource | None = None, options: PromptOptions = PromptOptions(),
           expected_candidates: Sequence[Sequence[str]] | None = None) -> list[ReplayedStep]:
    """Replay ``choices`` (one per step; the last may be None = stop) from the episode's start.

    ``expected_candidates`` (candidate viewpoints per step, as stored) are checked against the
    dataset; a mismatch raises `DataError` (the data changed since the decisions were stored).
    """
    simulator = Simulator(dataset, captions)
    state = simulator.reset(episode, index)
    history = PromptHistory(episode.instructions[index])
    where = f"annotations/R2R: {episode.instr_id(index)}"
    steps: list[ReplayedStep] = []
    for number, choice in enumerate(choices, start=1):
        candidates = simulator.candidates()
        if expected_candidates is not None and tuple(expected_candidates[number - 1]) != tuple(c.viewpoint for c in candidates):
            raise DataError(where, f"stored candidates do not match the dataset's graph at {state.viewpoint}", f"step {number}")
        panorama = build_panorama(state.view, candidates, options)
        steps.append(ReplayedStep(number, state.viewpoint, state.view, panorama, tuple(history.finished), history.prompt(panorama)))
        if choice is None:
            break
        if not 0 <= choice < len(candidates):
            raise DataError(where, f"choice {choice} is not a candidate (there are {len(candidates)})", f"step {number}")
        history.commit(panorama, answer_text(panorama, choice))
        state = simulator.step(choice)
    return steps

