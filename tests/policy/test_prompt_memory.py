"""The memory a decision of a long prompt needs: the load-time check counts at most `KV_TOKENS`
prompt tokens (or the model's shorter context) and says which; the engine checks a longer prompt
against the memory free before its pass, refusing it by a clear error rather than being killed.
Tiny `LlamaForCausalLM`s (tests/lm_fixtures.py), the memory free injected as the load check's is
(``core.policy.precision.available_memory``)."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

import core.policy.precision as precision  # noqa: E402
from core.policy.engine import DecisionEngine, PromptMemoryError  # noqa: E402
from core.policy.lm import LMPolicy  # noqa: E402
from core.policy.precision import kv_cache, memory_problem, weights_bytes  # noqa: E402
from core.prompting import STOP_ANSWER  # noqa: E402
from tests import lm_fixtures  # noqa: E402
from tests.policy.test_engine import episode_prompts  # noqa: E402


def _saved(root, **config):
    model = lm_fixtures.untrained(seed=3, **config)
    model.save_pretrained(root, safe_serialization=True)
    lm_fixtures.tokenizer().save_pretrained(root)
    return root


def test_the_load_check_counts_the_model_s_context_or_kv_tokens_and_says_which(tmp_path):
    """The check's message said "a 4096-token prompt" whether that was the model's context or
    `KV_TOKENS` cutting a longer one, whose prompts the engine reads to the end of its context
    (a 13,925-token prompt held 2.68 GiB more than counted). It now says which."""
    short = kv_cache(_saved(tmp_path / "short", max_position_embeddings=256), "float32")
    long = kv_cache(_saved(tmp_path / "long", max_position_embeddings=32768), "float32")
    assert (short.tokens, long.tokens) == (256, precision.KV_TOKENS)
    assert "the KV cache of a 256-token prompt (the model's context) " in short.describe()
    assert (f"the KV cache of a {precision.KV_TOKENS}-token prompt (KV_TOKENS, shorter than the model's context of "
            "32768: a longer prompt is checked before it is read) ") in long.describe()
    weights = weights_bytes(tmp_path / "long", "float32")
    assert "(KV_TOKENS, shorter than the model's context of 32768" in memory_problem(tmp_path / "long", "float32", weights,
                                                                                     decides=True)


def _need(model, tokens, computed):
    """Bytes a pass over ``computed`` of ``tokens`` cached tokens needs beyond the cache it keeps,
    written out from the config: the KV cache's growth, each computed token's transients
    ((4 x intermediate + 4 x hidden) x 4 bytes) and 3 masks of computed x tokens."""
    config = model.config
    head_dim = config.hidden_size // config.num_attention_heads
    growth = config.num_hidden_layers * 2 * config.num_key_value_heads * head_dim * computed * 4
    return growth + computed * (4 * config.intermediate_size + 4 * config.hidden_size) * 4 + 3 * computed * tokens * 4


def test_a_prompt_longer_than_counted_is_refused_when_memory_is_short_and_decided_as_before_when_not(monkeypatch):
    """The engine read any prompt its context allowed, however much longer than the load check
    counted, and was killed where the memory ran out. Now, before the pass over such a prompt,
    it compares what the pass needs (computed here from the config) with the memory free: one
    byte short is refused naming the tokens and both sizes; enough decides exactly as before;
    the next step, its prefix cached, needs only its new tokens' share."""
    tokenizer, model = lm_fixtures.tokenizer(), lm_fixtures.untrained(seed=3)
    first, second = (record.prompt for record in max(episode_prompts(), key=len)[:2])
    reference = DecisionEngine(model, tokenizer, max_new_tokens=8)
    expected = [reference.evaluate(prompt, [STOP_ANSWER]) for prompt in (first, second)]
    ids = [reference.encode_prompt(prompt) for prompt in (first, second)]
    nodes = len(reference.answer_ids(STOP_ANSWER))
    monkeypatch.setattr(precision, "KV_TOKENS", 32)  # the load check counted 32 tokens: every prompt is longer
    need = _need(model, len(ids[0]) + nodes, len(ids[0]) + nodes)
    monkeypatch.setattr(precision, "available_memory", lambda: need - 1)
    engine = DecisionEngine(model, tokenizer, max_new_tokens=8)
    with pytest.raises(PromptMemoryError, match=rf"^prompt of {len(ids[0])} tokens: longer than the 32 tokens the memory "
                                                rf"check counted when the model loaded, reading it needs {need / 2**30:.2g} "
                                                rf"GiB .* to {len(ids[0]) + nodes} tokens .* but {(need - 1) / 2**30:.2g} GiB "
                                                r"is available \(MemAvailable \+ SwapFree, /proc/meminfo\): use shorter"):
        engine.evaluate(first, [STOP_ANSWER])
    monkeypatch.setattr(precision, "available_memory", lambda: need)
    assert engine.evaluate(first, [STOP_ANSWER]) == expected[0]
    step = _need(model, len(ids[1]) + nodes, expected[1].computed_tokens + nodes)  # its prefix cached
    assert expected[1].computed_tokens < len(ids[1]) and step < need
    monkeypatch.setattr(precision, "available_memory", lambda: step - 1)
    with pytest.raises(PromptMemoryError, match=rf"^prompt of {len(ids[1])} tokens"):
        engine.evaluate(second, [STOP_ANSWER])
    monkeypatch.setattr(precision, "available_memory", lambda: need)
    engine.evaluate(first, [STOP_ANSWER])  # the refusal dropped the cache: read the first step again
    monkeypatch.setattr(precision, "available_memory", lambda: step)
    assert engine.evaluate(second, [STOP_ANSWER]) == expected[1]


def test_within_what_the_load_check_counted_no_prompt_is_checked_again(monkeypatch):
    tokenizer, model = lm_fixtures.tokenizer(), lm_fixtures.untrained(seed=3)
    prompt = max(episode_prompts(), key=len)[-1].prompt
    expected = DecisionEngine(model, tokenizer).evaluate(prompt, [STOP_ANSWER, "a view"])
    monkeypatch.setattr(precision, "available_memory", lambda: 0)  # 4096 counted: the prompt is shorter
    assert DecisionEngine(model, tokenizer).evaluate(prompt, [STOP_ANSWER, "a view"]) == expected


def test_a_refused_prompt_names_the_model_and_the_step(synthetic_world, monkeypatch):
    from core.eval import run_rollouts

    dataset = synthetic_world.dataset()
    policy = LMPolicy(lm_fixtures.untrained(seed=3), lm_fixtures.tokenizer(), max_new_tokens=4, model_dir="models/tiny-long")
    monkeypatch.setattr(precision, "KV_TOKENS", 32)
    monkeypatch.setattr(precision, "available_memory", lambda: 1000)
    with pytest.raises(PromptMemoryError, match=r"^models/tiny-long: 1_0 step 1: prompt of \d+ tokens: longer than the 32 "
                                                r"tokens .* but 9.3e-07 GiB is available"):
        run_rollouts(dataset, dataset.instructions("val_seen")[:1], policy)
