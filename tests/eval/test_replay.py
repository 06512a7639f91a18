"""Replaying stored choices rebuilds exactly the prompts the policy saw during the rollout."""

from __future__ import annotations

import pytest

from core.errors import DataError
from core.eval import rollout
from core.eval.replay import replay_steps
from core.policy import RandomPolicy
from core.world import CaptionOverlay, Simulator


class RecordingPolicy:
    """A real policy (seeded random walk) that also keeps every prompt it was shown."""

    name = "recording"

    def __init__(self, seed):
        self.inner = RandomPolicy(seed)
        self.prompts = []

    def reset(self, episode, index):
        self.inner.reset(episode, index)

    def act(self, observation):
        self.prompts.append(observation.prompt)
        return self.inner.act(observation)


@pytest.mark.parametrize("seed", range(6))
def test_replay_prompts_equal_rollout_prompts(synthetic_world, seed):
    dataset = synthetic_world.dataset()
    episode, index = dataset.episode("val_seen", "1_0")
    policy = RecordingPolicy(seed)
    result = rollout(Simulator(dataset), policy, episode, index)
    replayed = replay_steps(dataset, episode, index, [s.as_dict() for s in result.steps])
    assert [r.prompt for r in replayed] == policy.prompts
    assert [r.teacher_choice for r in replayed] == [s.teacher_choice for s in result.steps]
    assert replayed[-1].path == tuple(result.path) or replayed[-1].choice is not None


def test_replay_with_overlay_shows_edited_caption(synthetic_world):
    dataset = synthetic_world.dataset()
    episode, index = dataset.episode("val_seen", "1_0")
    overlay = CaptionOverlay(dataset.captions, {("synth01", "e", 12): "<b>edited</b>"})
    first = replay_steps(dataset, episode, index, [{"choice": None}], overlay)[0]
    assert "<b>edited</b>" in first.prompt and first.choice is None


def test_choice_outside_candidates_is_a_data_error(synthetic_world):
    dataset = synthetic_world.dataset()
    episode, index = dataset.episode("val_seen", "1_0")
    with pytest.raises(DataError, match=r"steps\[0\]\.choice"):
        replay_steps(dataset, episode, index, [{"choice": 7}])
