"""The arithmetic floor of a decision: its forward passes' matrix products and attention alone.

A lower bound on what any exact float32 implementation of a decision costs on this machine: for a
forward pass that reads ``queries`` new positions against ``keys`` cached-plus-new keys and needs
next-token logits at ``logit_rows`` of them (the last ones), `pass_floor_ms` times only the model's
own linear layers (with its real weights), its attention kernel and the output projection — no
framework, no cache bookkeeping, no norms, rotary embeddings or residual additions, no Python
beyond one call per product — best of ``repeats``. Only the work exactness cannot skip is done:
every position's keys and values in every layer, but in the last layer queries, attention and
MLP only for the positions whose logits are needed. Llama-style decoders (``model.model.layers[i].self_attn.q_proj``
…, ``mlp.gate_proj`` …, ``lm_head``) only; `supported` says whether a model is one.
"""

from __future__ import annotations

import time
from typing import Any

REPEATS = 5


def supported(model: Any) -> bool:
    """Whether ``model`` has the Llama-style modules the floor is computed from."""
    layers = getattr(getattr(model, "model", None), "layers", None)
    if not layers or getattr(model, "lm_head", None) is None:
        return False
    first = layers[0]
    return all(hasattr(first.self_attn, name) for name in ("q_proj", "k_proj", "v_proj", "o_proj")) and all(
        hasattr(first.mlp, name) for name in ("gate_proj", "up_proj", "down_proj"))


def pass_floor_ms(model: Any, queries: int, keys: int, logit_rows: int, repeats: int = REPEATS) -> float:
    """Best-of-``repeats`` wall time (ms) of one pass's products and attention at these shapes."""
    import torch
    import torch.nn.functional as F

    config = model.config
    heads, kv_heads = config.num_attention_heads, config.num_key_value_heads
    dim = getattr(config, "head_dim", None) or config.hidden_size // heads
    hidden = torch.randn(1, queries, config.hidden_size)
    cached_k = torch.randn(1, kv_heads, keys, dim)  # the whole key/value length, already laid out
    cached_v = torch.randn(1, kv_heads, keys, dim)
    mask = torch.zeros(1, 1, queries, keys) if queries > 1 else None
    best = float("inf")
    with torch.inference_mode():
        for _ in range(repeats):
            started = time.perf_counter()
            state, rows, layers = hidden, queries, model.model.layers
            for index, layer in enumerate(layers):
                attention, mlp = layer.self_attn, layer.mlp
                F.linear(state, attention.k_proj.weight)  # every position's keys and values are
                F.linear(state, attention.v_proj.weight)  # cached; (for free here) already laid out
                if index == len(layers) - 1:  # the last layer's output is only needed where logits are
                    state, rows = state[:, -logit_rows:], logit_rows
                q = F.linear(state, attention.q_proj.weight).view(1, rows, heads, dim).transpose(1, 2)
                rows_mask = mask[:, :, -rows:] if mask is not None else None
                out = F.scaled_dot_product_attention(q, cached_k, cached_v, attn_mask=rows_mask, enable_gqa=kv_heads != heads)
                state = F.linear(out.transpose(1, 2).reshape(1, rows, heads * dim), attention.o_proj.weight)
                gate = F.silu(F.linear(state, mlp.gate_proj.weight)) * F.linear(state, mlp.up_proj.weight)
                state = F.linear(gate, mlp.down_proj.weight)
            F.linear(state, model.lm_head.weight)
            best = min(best, time.perf_counter() - started)
    return best * 1000


def engine_floor_ms(model: Any, computed: int, trie_nodes: int, prompt_tokens: int) -> float:
    """The engine's one pass of a decision: its uncached prompt tokens and the answer trie's
    nodes, against the whole prompt and the trie; logits for the last prompt token and the nodes.
    (Draft verifications for off-option greedy answers are left out: the floor stays a lower bound.)"""
    return pass_floor_ms(model, computed + trie_nodes, prompt_tokens + trie_nodes, trie_nodes + 1)


def naive_floor_ms(model: Any, prompt_tokens: int, generated: int) -> float:
    """The naive loop's decision: a prefill of the whole prompt (logits for its last token), then
    one single-token pass per generated token but the last (``generate``'s decoding steps)."""
    total = pass_floor_ms(model, prompt_tokens, prompt_tokens, 1)
    for step in range(1, generated):
        total += pass_floor_ms(model, 1, prompt_tokens + step, 1)
    return total
