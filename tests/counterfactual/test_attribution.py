"""Token attributions with a tiny real LM: integrated gradients are complete, spans are right."""

from __future__ import annotations

import pytest

from core.counterfactual import step_context
from core.counterfactual.attribution import token_attributions
from core.errors import ConfigError
from core.eval import rollout
from core.policy import ShortestPathPolicy
from core.world import Simulator
from tests.counterfactual.test_real_lm import lm_factory  # noqa: F401  (fixture)
from tests.counterfactual.world import story_world

pytest.importorskip("torch")


@pytest.fixture
def context(synthetic_world):
    world = story_world(synthetic_world.dataset())
    episode, k = world.dataset.episode("val_seen", "1_0")
    oracle = rollout(Simulator(world.dataset, world.captions), ShortestPathPolicy(world.dataset), episode, k)
    return world, step_context(world.dataset, episode, k, oracle, 2, world.captions)


def test_integrated_gradients_are_complete_and_match_the_engine(context, lm_factory):  # noqa: F811
    world, ctx = context
    lm = lm_factory(world.dataset)
    result = token_attributions(lm, ctx, candidate=1, method="integrated_gradients", steps=48)
    decision = lm.decide(ctx.prompt, ctx.panorama)
    assert result.target == pytest.approx(next(s.logp_sum for s in decision.scores if s.index == 1), abs=1e-3)
    assert result.total == pytest.approx(result.target - result.baseline_target, rel=0.05, abs=0.05)
    assert result.answer == ctx.panorama.candidates[1].answer
    # gradients are taken for the embeddings only: the (shared, studio-wide) model gathers no .grad
    assert all(p.grad is None for p in lm.model.parameters()) and not lm.model.training


def test_pieces_cover_the_step_and_captions_get_their_own_tokens(context, lm_factory):  # noqa: F811
    world, ctx = context
    lm = lm_factory(world.dataset)
    result = token_attributions(lm, ctx, method="input_x_gradient")
    text = "".join(p for p, _ in result.pieces)
    assert text.endswith("You chose:\n") and "walk to the stairs" in text
    assert set(result.captions) == set(range(len(ctx.panorama.candidates)))
    shared = [i for i, c in enumerate(ctx.panorama.candidates) if c.shares_view]
    assert len(shared) == 2 and result.captions[shared[0]] == result.captions[shared[1]]  # one text, one score
    with pytest.raises(ConfigError, match="method"):
        token_attributions(lm, ctx, method="saliency")


def test_attributions_create_their_inputs_on_the_models_device(context, lm_factory):  # noqa: F811
    from tests.lm_fixtures import tensors_default_to

    world, ctx = context
    lm = lm_factory(world.dataset)
    expected = token_attributions(lm, ctx, candidate=1, method="input_x_gradient")
    with tensors_default_to("meta"):  # an input made without the model's device would land there
        result = token_attributions(lm, ctx, candidate=1, method="input_x_gradient")
    assert result.pieces == expected.pieces and result.target == expected.target
