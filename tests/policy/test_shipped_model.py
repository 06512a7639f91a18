"""The shipped default checkpoint (`assets/default_model/`): loadable as any model directory,
consistent with its manifest, trained on the frozen default world, and actually trained.

"Actually trained" is checked on houses it never saw (a fresh world of another seed, same
generator): walking the teacher's path, its scored choice must agree with the teacher far more
often than an untrained model of the same architecture and tokenizer does.
"""

from __future__ import annotations

import pytest

from core.eval.rollout import run_rollouts
from core.policy.baselines import ShortestPathPolicy
from core.policy.checkpoint import check_model_dir, read_manifest
from core.policy.lm import LMPolicy, default_model_dir, load_lm_policy
from core.procgen.world import DEFAULT_FINGERPRINT, WorldConfig, build_world
from core.world.dataset import Dataset

SIZE_LIMIT = 30 * 1024 * 1024  # the cap on what ships in assets/


def test_shipped_model_matches_its_manifest_and_the_frozen_world():
    root = check_model_dir(default_model_dir())
    assert sum(f.stat().st_size for f in root.iterdir() if f.is_file()) <= SIZE_LIMIT
    manifest = read_manifest(root)
    assert manifest["kind"] == "scratch"
    assert manifest["data"]["world"]["default"] is True
    assert manifest["data"]["world"]["fingerprint"] == DEFAULT_FINGERPRINT
    assert manifest["data"]["split"] == "train"
    policy = load_lm_policy()
    assert sum(p.numel() for p in policy.model.parameters()) == manifest["model"]["parameters"]
    assert len(policy.tokenizer) == manifest["model"]["vocab_size"]
    assert policy.model.config.num_hidden_layers == manifest["model"]["preset"]["num_hidden_layers"]


class TeacherForced:
    """Walks the teacher's path (`ShortestPathPolicy`) and counts the steps at which ``lm``'s
    scored choice is the teacher's: a rollout policy, so `run_rollouts` drives the episodes."""

    name = "teacher-forced"

    def __init__(self, dataset: Dataset, lm: LMPolicy):
        self.teacher, self.lm, self.agreed, self.steps = ShortestPathPolicy(dataset), lm, 0, 0

    def reset(self, episode, instruction_index: int) -> None:
        self.teacher.reset(episode, instruction_index)

    def act(self, observation):
        action = self.teacher.act(observation)
        decision = self.lm.decide(observation.prompt, observation.panorama, mode="score")
        self.agreed, self.steps = self.agreed + (decision.scored_choice == action.choice), self.steps + 1
        return action


def teacher_agreement(dataset: Dataset, split: str, policy: LMPolicy, limit: int) -> tuple[int, int]:
    """(steps whose scored choice is the teacher's, steps) along the teacher's path of the first
    ``limit`` instructions of ``split``."""
    forced = TeacherForced(dataset, policy)
    run_rollouts(dataset, dataset.instructions(split)[:limit], forced)
    return forced.agreed, forced.steps


@pytest.mark.slow
def test_shipped_model_agrees_with_the_teacher_on_unseen_houses_far_above_an_untrained_twin(tmp_path):
    import torch
    from transformers import LlamaForCausalLM

    root = build_world(tmp_path / "fresh", WorldConfig(seed=11, scans=2, train_paths=1, val_seen_paths=1, val_unseen_paths=20))
    dataset = Dataset(root)
    shipped = load_lm_policy(max_new_tokens=2)  # only the scored reading is compared
    torch.manual_seed(0)
    twin = LMPolicy(LlamaForCausalLM(shipped.model.config).eval(), shipped.tokenizer, max_new_tokens=2)
    trained, steps = teacher_agreement(dataset, "val_unseen", shipped, limit=60)
    untrained, same_steps = teacher_agreement(dataset, "val_unseen", twin, limit=60)
    assert steps == same_steps and steps >= 300
    # measured 16 Dec: 42 % against 17 % (seed 11; seed 12: 45 % against 16 %)
    assert trained / steps >= untrained / steps + 0.15, (trained, untrained, steps)
