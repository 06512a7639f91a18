"""Rollouts on the `SyntheticWorld`: the oracle follows the reference, the random walk is
reproducible per seed, the step cap (15) holds, results files round-trip and score the same."""

from __future__ import annotations

import json

import pytest

from core.eval import (
    MAX_STEPS, policy_prompt_options, read_results, rollout, rollout_entries, run_rollouts, score_entries,
    score_rollouts, write_results,
)
from core.policy import Action, Observation, Policy, RandomPolicy, ShortestPathPolicy
from core.policy.factory import make_baseline
from core.prompting import PromptOptions
from core.world import Simulator


class Pacer:
    """Never stops: always takes the first candidate (drives the step cap)."""

    name = "pacer"

    def reset(self, episode, instruction_index):
        self.observations: list[Observation] = []

    def act(self, observation: Observation) -> Action:
        self.observations.append(observation)
        return Action(0, {"seen": len(observation.panorama.candidates)})


class Wild:
    """Picks a candidate that does not exist."""

    name = "wild"

    def reset(self, episode, instruction_index):
        pass

    def act(self, observation):
        return Action(len(observation.panorama.candidates))


@pytest.fixture
def dataset(synthetic_world):
    return synthetic_world.dataset()


def test_policies_satisfy_the_protocol(dataset):
    for policy in (RandomPolicy(1), ShortestPathPolicy(dataset), Pacer()):
        assert isinstance(policy, Policy)


def test_shortest_follows_the_reference(dataset):
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), ShortestPathPolicy(dataset))
    assert [r.instr_id for r in rollouts] == ["1_0", "1_1", "1_2", "2_0", "2_1", "2_2"]
    first = rollouts[0]
    assert first.path == ["e", "a", "c", "d"] and first.first_wrong_step is None
    assert [(s.step, s.viewpoint, s.choice, s.teacher_choice, s.answer) for s in first.steps] == [
        (1, "e", 0, 0, "e view 12"), (2, "a", 2, 2, "a hallway with a door"), (3, "c", 0, 0, "c view 24"),
        (4, "d", None, None, "Stop")]
    metrics, per_instr = score_rollouts(dataset, "val_seen", rollouts)
    assert metrics["count"] == 6 and metrics["sr"] == metrics["spl"] == metrics["osr"] == 1.0 and metrics["ne"] == 0.0


def test_step_cap(dataset):
    simulator, pacer = Simulator(dataset), Pacer()
    episode, index = dataset.episode("val_seen", "2_0")
    capped = rollout(simulator, pacer, episode, index)
    assert MAX_STEPS == 15
    assert len(capped.steps) == 15 and len(capped.path) == 16 and len(capped.trajectory) == 16
    assert all(s.choice == 0 and s.details == {"seen": len(s.candidates)} for s in capped.steps)
    assert [o.step for o in pacer.observations] == list(range(1, 16))
    # b -> c is the teacher's move too; at the goal c the teacher stops but the pacer walks on
    assert capped.path[:4] == ["b", "c", "d", "c"] and capped.first_wrong_step == 2
    assert capped.steps[1].teacher_choice is None
    assert len(rollout(simulator, pacer, episode, index, max_steps=3).steps) == 3


def test_observation_prompt_is_the_exact_prompt(dataset):
    pacer = Pacer()
    rollout(Simulator(dataset), pacer, *dataset.episode("val_seen", "1_0"), max_steps=2)
    first, second = pacer.observations
    assert first.prompt.endswith("Step 1:\n\n" + first.panorama.text + "\n\nYou chose:\n")
    assert second.prompt.startswith(first.prompt + "e view 12\n\nStep 2:\n\n")
    assert (first.instr_id, first.instruction, second.path) == ("1_0", "Walk north and climb the stairs. ", ("e", "a"))


def test_bad_choice_is_a_policy_bug(dataset):
    with pytest.raises(ValueError, match="policy 'wild' chose candidate 1 of 1"):
        rollout(Simulator(dataset), Wild(), *dataset.episode("val_seen", "1_0"))


def paths(rollouts):
    return {r.instr_id: r.path for r in rollouts}


def test_random_policy_is_reproducible_per_seed(dataset):
    instructions = dataset.instructions("val_seen")
    runs = {seed: paths(run_rollouts(dataset, instructions, RandomPolicy(seed))) for seed in range(12)}
    again = paths(run_rollouts(dataset, instructions[::-1], RandomPolicy(5)))  # order does not matter
    assert again == runs[5]
    assert len({json.dumps(p, sort_keys=True) for p in runs.values()}) > 3  # seeds differ
    assert all(len(p) <= MAX_STEPS + 1 for run in runs.values() for p in run.values())


def test_make_baseline(dataset):
    assert make_baseline("random", dataset, seed=3).seed == 3
    assert make_baseline("shortest", dataset).name == "shortest"


def test_results_round_trip(dataset, tmp_path):
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), RandomPolicy(2))
    out = tmp_path / "deep" / "results.json"
    write_results(out, rollout_entries(rollouts))
    raw = json.loads(out.read_text())
    assert raw[0]["trajectory"][0] == ["e", pytest.approx(3.141592653589793), 0.0]
    assert [s["step"] for s in raw[0]["steps"]] == list(range(1, len(rollouts[0].steps) + 1))
    entries = read_results(out, dataset, "val_seen")
    assert [e.path for e in entries] == [r.path for r in rollouts]
    from_file, per_file = score_entries(dataset, "val_seen", entries)
    in_memory, per_memory = score_rollouts(dataset, "val_seen", rollouts)
    assert from_file == in_memory and per_file == per_memory
    assert not (tmp_path / "deep" / "results.json.tmp").exists()


class ObjectReader(Pacer):
    """A pacer trained (so its ``prompt_options`` say) on prompts with object details."""

    prompt_options = PromptOptions(object_details=True)


def test_the_policy_s_own_prompt_layout_is_used_unless_options_are_given(dataset):
    """A model trained with object details must read them in the library as in the CLI: without
    ``options`` the rollout takes the policy's ``prompt_options``; explicit options win."""
    episode, index = dataset.episode("val_seen", "1_0")
    reader = ObjectReader()
    rollout(Simulator(dataset), reader, episode, index, max_steps=2)
    assert "\nDetails:\n" in reader.observations[1].prompt
    run_rollouts(dataset, [(episode, index)], reader, max_steps=2, options=PromptOptions())
    assert "Details:" not in reader.observations[1].prompt
    pacer = Pacer()  # no prompt_options: the default layout
    rollout(Simulator(dataset), pacer, episode, index, max_steps=2)
    assert "Details:" not in pacer.observations[1].prompt
    assert policy_prompt_options(reader) == PromptOptions(object_details=True)
    assert policy_prompt_options(reader, PromptOptions()) == PromptOptions()
