"""Properties of the decision engine (hypothesis): for random options and random edits of a
prompt, the engine's scores equal plain full-sequence forward passes, and a warm engine (its cache
holding an earlier prompt) decides as a fresh one does."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from core.policy.engine import DecisionEngine  # noqa: E402
from tests import lm_fixtures  # noqa: E402
from tests.policy.test_engine import TOLERANCE, episode_prompts, plain_greedy, plain_logp  # noqa: E402

WORDS = st.sampled_from(["a", "view", "hallway", "with", "door", "12", "kitchen", "stop", "Stop", " ", "é", "\u4e2d", "</s>", "<s>",
                         "[PAD]", "\t", "  "])
ANSWER = st.lists(WORDS, min_size=0, max_size=6).map(" ".join)
SETTINGS = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def records():
    return [r for run in episode_prompts()[:3] for r in run]


@SETTINGS
@given(st.integers(0, 10_000), st.lists(ANSWER, min_size=1, max_size=6), st.floats(0, 1), ANSWER, st.booleans())
def test_a_redecision_after_an_edit_scores_as_plain_passes_and_as_a_fresh_engine(pick, answers, where, inserted, trained):
    model = lm_fixtures.trained() if trained else lm_fixtures.untrained(seed=4)
    tokenizer = lm_fixtures.tokenizer()
    all_records = records()
    record = all_records[pick % len(all_records)]
    warm = DecisionEngine(model, tokenizer, max_new_tokens=12)
    warm.evaluate(record.prompt, answers + [record.answer])
    cut = int(where * len(record.prompt))
    edited = record.prompt[:cut] + inserted + record.prompt[cut:]
    options = answers + [record.answer]
    result = warm.evaluate(edited, options)
    fresh = DecisionEngine(model, tokenizer, max_new_tokens=12).evaluate(edited, options)
    ids = warm.encode_prompt(edited)
    for answer, (logp, n), (fresh_logp, fresh_n) in zip(options, result.logps, fresh.logps):
        expected, count = plain_logp(model, warm, ids, answer)
        assert n == count == fresh_n
        assert abs(logp - expected) < TOLERANCE, (answer, logp, expected)
        assert abs(fresh_logp - expected) < TOLERANCE, (answer, fresh_logp, expected)
    assert result.greedy_text == fresh.greedy_text == plain_greedy(model, tokenizer, ids, max_new_tokens=12)
