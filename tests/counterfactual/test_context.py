"""Step contexts rebuilt by replay equal what the policy read, on real R2R and synthetic data."""

from __future__ import annotations

import pytest

from core.counterfactual import step_context, step_contexts
from core.errors import DataError, UnknownIdError
from core.eval import rollout, run_rollouts
from core.policy import ShortestPathPolicy
from core.policy.base import Action
from core.world import CaptionOverlay, Simulator
from tests.counterfactual.overlap_decider import OverlapDecider


class RecordingPolicy:
    """Wraps a policy and keeps every observation it was given."""

    def __init__(self, inner):
        self.inner, self.name, self.seen = inner, inner.name, []

    def reset(self, episode, k):
        self.inner.reset(episode, k)

    def act(self, observation) -> Action:
        self.seen.append(observation)
        return self.inner.act(observation)


@pytest.mark.real_data
def test_replayed_prompts_equal_what_the_policy_read_on_r2r(r2r_dataset):
    instructions = r2r_dataset.instructions("val_seen")[:6]
    for episode, k in instructions:
        recorder = RecordingPolicy(OverlapDecider())
        recorded = rollout(Simulator(r2r_dataset), recorder, episode, k)
        contexts = step_contexts(r2r_dataset, episode, k, recorded)
        assert [c.prompt for c in contexts] == [o.prompt for o in recorder.seen]
        assert [c.teacher_choice for c in contexts] == [s.teacher_choice for s in recorded.steps]
        assert [c.recorded_choice for c in contexts] == [s.choice for s in recorded.steps]
        for c in contexts:
            assert c.prompt.startswith(c.prefix) and c.prompt.endswith("\nYou chose:\n")


@pytest.mark.real_data
def test_context_under_an_overlay_matches_a_rollout_under_it(r2r_dataset):
    """The oracle's choices ignore captions, so its rollout under an overlay is a replay."""
    episode, k = r2r_dataset.instructions("val_seen")[3]
    oracle = ShortestPathPolicy(r2r_dataset)
    recorded = rollout(Simulator(r2r_dataset), oracle, episode, k)
    first = step_context(r2r_dataset, episode, k, recorded, 1)
    overlay = CaptionOverlay(r2r_dataset.captions, {key: f"edited {i}" for i, key in enumerate(first.view_keys())})
    recorder = RecordingPolicy(oracle)
    rollout(Simulator(r2r_dataset, overlay), recorder, episode, k)
    replayed = step_contexts(r2r_dataset, episode, k, recorded, captions=overlay)
    assert [c.prompt for c in replayed] == [o.prompt for o in recorder.seen]
    assert "edited 0" in replayed[-1].prompt  # the edit reaches the history of later steps


def test_view_keys_merge_candidates_that_share_a_view(synthetic_world):
    dataset = synthetic_world.dataset()
    episode, k = dataset.episode("train", "3_0")  # starts at a: b and f share view 12
    recorded = rollout(Simulator(dataset), OverlapDecider(), episode, k)
    context = step_context(dataset, episode, k, recorded, 1)
    assert len(context.panorama.candidates) == 4
    keys = context.view_keys()
    assert len(keys) == 3
    shared = next(key for key in keys if len(context.candidates_of(key)) == 2)
    assert shared[2] == 12


def test_bad_steps_and_foreign_rollouts_are_clear_errors(synthetic_world):
    dataset = synthetic_world.dataset()
    (first, k1), (second, k2) = dataset.instructions("val_seen")[0], dataset.instructions("val_seen")[3]
    recorded = run_rollouts(dataset, [(first, k1)], ShortestPathPolicy(dataset))[0]
    with pytest.raises(UnknownIdError, match=r"has steps 1\.\.4, not 9"):
        step_context(dataset, first, k1, recorded, 9)
    with pytest.raises(UnknownIdError, match="not 0"):
        step_context(dataset, first, k1, recorded, 0)
    with pytest.raises(DataError, match="is not episode 2_0"):
        step_context(dataset, second, k2, recorded, 1)
    moved = type(recorded)(recorded.instr_id, recorded.scan, ["b", *recorded.path[1:]], recorded.trajectory, recorded.steps)
    with pytest.raises(DataError, match="starts at"):
        step_context(dataset, first, k1, moved, 1)
