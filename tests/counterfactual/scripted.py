"""A policy that walks a fixed list of viewpoints, for tests that need a known path (revisits included)."""

from __future__ import annotations

from core.policy.base import Action


class ScriptedPolicy:
    """Walks a fixed list of viewpoints (then stops), keeping every observation it was given."""

    name = "scripted"

    def __init__(self, targets):
        self.targets, self.seen = list(targets), []

    def reset(self, episode, instruction_index):
        self.seen = []

    def act(self, observation):
        self.seen.append(observation)
        if observation.step > len(self.targets):
            return Action(None)
        target = self.targets[observation.step - 1]
        return Action(next(i for i, c in enumerate(observation.panorama.candidates) if c.candidate.viewpoint == target))
