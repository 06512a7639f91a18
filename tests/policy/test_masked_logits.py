"""A model that masks tokens: their logits are -inf (some checkpoints so mask the padded rows of
their vocabulary, by a -inf head bias). Such a token's probability is exactly 0, no fault: the
model loads, an option whose answer needs it scores with probability 0 and a finite stored
log-probability (`core.policy.decision.MASKED_LOGP`), a note names the token once, and only a
decision that leaves no option (or a float16 one, where -inf may be an overflow) is refused,
naming the token. Before, loading refused such a model ("its weights hold inf or NaN (a diverged
training?)"), and so did every decision."""

from __future__ import annotations

import json
import warnings

import pytest

torch = pytest.importorskip("torch")

from core.errors import LangNavNote  # noqa: E402
from core.policy.decision import MASKED_LOGP  # noqa: E402
from core.policy.lm import ScoreError, check_finite, load_lm_policy  # noqa: E402
from core.prompting import STOP_ANSWER  # noqa: E402
from tests import lm_fixtures  # noqa: E402


def _masking_model(root, token: int):
    """A random tiny Phi (its head has a bias) whose head bias masks ``token`` and the 10 last rows
    of the vocabulary, saved with the fixtures' tokenizer."""
    model = lm_fixtures.other_architecture("phi")
    with torch.no_grad():
        model.lm_head.bias[token] = float("-inf")
        model.lm_head.bias[-10:] = float("-inf")
    model.save_pretrained(root)
    lm_fixtures.tokenizer().save_pretrained(root)
    return root


def test_an_option_needing_a_masked_token_scores_probability_zero_and_the_others_as_before(tmp_path):
    from core.eval import run_rollouts

    stop_token = lm_fixtures.tokenizer()(STOP_ANSWER, add_special_tokens=False)["input_ids"][-1]
    root = _masking_model(tmp_path / "masked", stop_token)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        policy = load_lm_policy(root, decode="score", threads=1)
        dataset = lm_fixtures.world().dataset()
        rollout, = run_rollouts(dataset, dataset.instructions("val_seen")[:1], policy, max_steps=4)
    notes = [str(w.message) for w in caught if issubclass(w.category, LangNavNote)]
    assert len(notes) == 1 and notes[0].startswith(f"{root}: the option 'Stop' needs the token 'op' (id {stop_token}), "
                                                   "whose logit the model masks (-inf; not a diverged training)")
    assert len(rollout.steps) == 4  # it never stops: Stop has probability 0
    for step in rollout.steps:
        scores = step.details["scores"]
        stop, = [s for s in scores if s["index"] is None]
        assert stop["probability"] == 0.0 and stop["logp_sum"] == stop["logp_mean"] == MASKED_LOGP
        assert sum(s["probability"] for s in scores) == pytest.approx(1.0)
        assert all(-1e3 < s["logp_sum"] < 0 for s in scores if s["index"] is not None)
        json.dumps(step.details, allow_nan=False)  # what storage keeps is finite
    assert not any(rollout.steps[-1].details["greedy_text"].endswith(t) for t in ("op", "Stop"))


def test_a_decision_leaving_no_option_or_in_float16_is_refused_naming_the_masked_token():
    tokenizer = lm_fixtures.tokenizer()
    token = tokenizer(" door", add_special_tokens=False)["input_ids"][-1]
    options = [(0, "a door"), (None, STOP_ANSWER)]
    infinite = [(float("-inf"), 3), (float("-inf"), 3)]
    with pytest.raises(ScoreError, match=r"^the log-probabilities of 2 of 2 options are -inf \(the first: 'a door', at its "
                                         rf"token 'or' \(id {token}\)\): every option needs a token whose logit the model "
                                         r"masks \(-inf, probability 0; not a diverged training\)"):
        check_finite(options, infinite, "float32", [token, token], tokenizer)
    with pytest.raises(ScoreError, match=r"1 of 2 options are -inf .*: in float16 the model's values passed its range"):
        check_finite(options, [(float("-inf"), 3), (-2.0, 3)], "float16", [token, None], tokenizer)
    check_finite(options, [(float("-inf"), 3), (-2.0, 3)], "bfloat16", [token, None], tokenizer)
    with pytest.raises(ScoreError, match="not finite .*: in float32 that means its weights hold inf or NaN"):
        check_finite(options, [(float("nan"), 3), (-2.0, 3)], "float32")
