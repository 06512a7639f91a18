"""The counterfactual core driving the real LM policy: a tiny `LlamaForCausalLM` built from a
config and a byte-level BPE tokenizer trained in-process (core.training), decisions through the
KV-cached engine. Its choices are arbitrary (untrained), so every expectation is computed
independently: edited prompts are rebuilt by rolling the oracle out under a `CaptionOverlay`.
"""

from __future__ import annotations

import math

import pytest

from core.counterfactual import blame_run, candidate_edits, flip_search, occlusion, redecide, rerollout_from, step_context
from core.counterfactual.decisions import option_logp
from core.eval import rollout, run_rollouts
from core.policy import ShortestPathPolicy
from core.world import CaptionOverlay, Simulator
from tests.counterfactual.test_context import RecordingPolicy
from tests.counterfactual.world import story_world

pytest.importorskip("torch")


@pytest.fixture(scope="module")
def lm_factory():
    from core.policy.lm import LMPolicy
    from core.training.presets import build_model
    from core.training.tokenizer import train_tokenizer

    cache = {}

    def make(dataset, decode="score"):
        if "tokenizer" not in cache:
            oracle = RecordingPolicy(ShortestPathPolicy(dataset))
            run_rollouts(dataset, dataset.instructions("val_seen"), oracle)
            texts = [o.prompt for o in oracle.seen] * 2
            cache["tokenizer"] = train_tokenizer(texts, vocab_size=400)
            cache["model"] = build_model("tiny", cache["tokenizer"], seed=0)
        return LMPolicy(cache["model"], cache["tokenizer"], decode=decode)

    return make


def oracle_prompt(world, episode, k, step, overrides):
    """The prompt at ``step`` of the oracle's rollout under an overlay, built without the core."""
    recorder = RecordingPolicy(ShortestPathPolicy(world.dataset))
    rollout(Simulator(world.dataset, CaptionOverlay(world.captions, overrides)), recorder, episode, k)
    return recorder.seen[step - 1]


def test_redecide_and_occlusion_match_independent_prompts(synthetic_world, lm_factory):
    world = story_world(synthetic_world.dataset())
    lm = lm_factory(world.dataset)
    episode, k = world.dataset.episode("val_seen", "1_2")
    oracle = rollout(Simulator(world.dataset, world.captions), ShortestPathPolicy(world.dataset), episode, k)
    context = step_context(world.dataset, episode, k, oracle, 2, world.captions)
    same = redecide(lm, context, {})
    assert not same.flipped
    assert [s.logp_sum for s in same.after.scores] == pytest.approx([s.logp_sum for s in same.before.scores])
    assert sum(s.probability for s in same.before.scores) == pytest.approx(1.0)
    result = occlusion(lm, context, scope="episode")
    assert len(result.influences) == 3
    for influence in result.influences:
        seen = oracle_prompt(world, episode, k, 2, {influence.key: "a view"})
        direct = lm.decide(seen.prompt, seen.panorama)
        expected = option_logp(direct, result.choice) - option_logp(result.decision, result.choice)
        assert math.isclose(influence.delta_logp, expected, rel_tol=1e-5, abs_tol=1e-6)


def test_flip_search_outcomes_are_the_lm_decisions_on_edited_prompts(synthetic_world, lm_factory):
    world = story_world(synthetic_world.dataset())
    lm = lm_factory(world.dataset)
    episode, k = world.dataset.episode("val_seen", "1_0")
    oracle = rollout(Simulator(world.dataset, world.captions), ShortestPathPolicy(world.dataset), episode, k)
    context = step_context(world.dataset, episode, k, oracle, 2, world.captions)
    search = flip_search(lm, context, candidate_edits(context, world.truth))
    assert len(search.outcomes) >= 6
    for outcome in search.outcomes[:4]:
        seen = oracle_prompt(world, episode, k, 2, outcome.edit.mapping())
        direct = lm.decide(seen.prompt, seen.panorama)
        assert outcome.choice_after == direct.choice
        assert outcome.fixed == (direct.choice == context.teacher_choice)
        assert outcome.p_teacher_after == pytest.approx(direct.probability_of(context.teacher_choice), rel=1e-5)


def test_rerollout_and_batch_blame_with_the_lm_policy(synthetic_world, lm_factory):
    world = story_world(synthetic_world.dataset())
    lm = lm_factory(world.dataset, decode="score")
    instructions = world.dataset.instructions("val_seen")
    rollouts = run_rollouts(world.dataset, instructions, lm, captions=world.captions)
    longest = max(rollouts, key=lambda r: len(r.steps))
    episode, k = world.dataset.episode("val_seen", longest.instr_id)
    context = step_context(world.dataset, episode, k, longest, len(longest.steps), world.captions)
    again = rerollout_from(context, lm)
    assert again.rollout.path == longest.path and again.metrics == again.original_metrics
    report = blame_run(world.dataset, "val_seen", rollouts, lm, lm, world.truth, captions=world.captions)
    summary = report.summary()
    assert summary["failures"] == report.failures >= 1
    assert summary["blamed"] + summary["skipped"] == report.failures
    for blame in report.blames:
        assert blame.fixable == any(o.choice_after == blame.context.teacher_choice for o in blame.search.outcomes)
        if blame.rerollout:
            assert blame.rerollout.rollout.path[: blame.step] == blame.context.rollout.path[: blame.step]


def test_a_greedy_decoded_run_flips_only_when_its_greedy_answer_changes(synthetic_world, lm_factory):
    """LangNav's reading decides a greedy run: a re-decision is FLIPPED when the greedy answer's
    candidate changes, whatever the scores do (the scored choice moves under many of these edits)."""
    world = story_world(synthetic_world.dataset())
    lm = lm_factory(world.dataset, decode="greedy")
    episode, k = world.dataset.episode("val_seen", "1_2")
    oracle = rollout(Simulator(world.dataset, world.captions), ShortestPathPolicy(world.dataset), episode, k)
    scores_moved_alone = 0
    for step in range(1, len(oracle.steps) + 1):
        context = step_context(world.dataset, episode, k, oracle, step, world.captions)
        for key in context.view_keys():
            for text in ("a staircase going up", "a bathroom with a white sink", "a long hallway"):
                before, after, flipped = redecide(lm, context, {key: text})
                greedy_changed = after.greedy_parse.candidate != before.greedy_parse.candidate
                assert flipped == greedy_changed, (step, key, text)
                scores_moved_alone += after.scored_choice != before.scored_choice and not greedy_changed
    assert scores_moved_alone > 0  # cases where reading the scores would have said FLIPPED
