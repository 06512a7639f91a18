"""The decision benchmark's arithmetic floor (bench/decision_floor.py) runs on the models it claims."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import decision_floor  # noqa: E402
from tests import lm_fixtures  # noqa: E402


def _llama(kv_heads):
    from transformers import LlamaConfig, LlamaForCausalLM

    config = LlamaConfig(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=4,
                         num_key_value_heads=kv_heads, vocab_size=50, max_position_embeddings=64)
    return LlamaForCausalLM(config).eval()


@pytest.mark.parametrize("kv_heads", [4, 2])  # plain multi-head and grouped-query attention
def test_floor_runs_at_a_decisions_shapes(kv_heads):
    model = _llama(kv_heads)
    assert decision_floor.supported(model)
    for queries, keys, rows in ((1, 9, 1), (7, 30, 3), (12, 12, 12)):
        elapsed = decision_floor.pass_floor_ms(model, queries, keys, rows, repeats=2)
        assert math.isfinite(elapsed) and elapsed > 0
    assert decision_floor.engine_floor_ms(model, computed=5, trie_nodes=4, prompt_tokens=20) > 0
    assert decision_floor.naive_floor_ms(model, prompt_tokens=20, generated=3) > 0


def test_floor_runs_on_the_projects_own_preset():
    assert decision_floor.supported(lm_fixtures.untrained())
    assert decision_floor.pass_floor_ms(lm_fixtures.untrained(), 6, 20, 2, repeats=1) > 0


def test_floor_declines_models_without_llama_modules():
    from transformers import GPT2Config, GPT2LMHeadModel

    model = GPT2LMHeadModel(GPT2Config(n_layer=1, n_embd=16, n_head=2, vocab_size=50, n_positions=64))
    assert not decision_floor.supported(model)
