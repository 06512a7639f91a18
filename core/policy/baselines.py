"""Baselines: a seeded random walk and the shortest-path oracle (the §8 teacher)."""

from __future__ import annotations

import random

from core.policy.base import Action, Observation
from core.world.dataset import Dataset
from core.world.episodes import Episode
from core.world.teacher import teacher_choice


class RandomPolicy:
    """Each step, a uniformly random choice among the candidates and stop.

    Deterministic per (seed, instr_id), so a rollout does not depend on episode order.
    """

    name = "random"

    def __init__(self, seed: int = 0):
        self.seed = seed
        self._rng = random.Random(seed)

    def reset(self, episode: Episode, instruction_index: int) -> None:
        self._rng = random.Random(f"{self.seed}:{episode.instr_id(instruction_index)}")

    def act(self, observation: Observation) -> Action:
        options = len(observation.panorama.candidates)
        pick = self._rng.randrange(options + 1)
        return Action(None if pick == options else pick)


class ShortestPathPolicy:
    """The oracle: the next viewpoint of the shortest path to the goal, stop at the goal."""

    name = "shortest"

    def __init__(self, dataset: Dataset):
        self.dataset = dataset
        self._goal = ""

    def reset(self, episode: Episode, instruction_index: int) -> None:
        self._goal = episode.goal

    def act(self, observation: Observation) -> Action:
        graph = self.dataset.graph(observation.scan)
        viewpoints = [c.candidate.viewpoint for c in observation.panorama.candidates]
        return Action(teacher_choice(graph, observation.viewpoint, self._goal, viewpoints))
