"""Named `LlamaForCausalLM` sizes for models trained from scratch.

``tiny`` is for tests (builds in milliseconds); ``small`` is the shipped default (a few MB,
trains in minutes on a 2-core CPU); ``base`` is a larger option for more data or a GPU.
``max_position_embeddings`` (the context) is 4096 tokens for all: RoPE costs nothing for unused
positions, and a 15-step R2R prompt stays under ~3,000 tokens.
"""

from __future__ import annotations

from typing import Any

from core.errors import ConfigError

PRESETS: dict[str, dict[str, int]] = {
    "tiny": {"hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 2, "num_attention_heads": 2},
    "small": {"hidden_size": 128, "intermediate_size": 384, "num_hidden_layers": 4, "num_attention_heads": 4},
    "base": {"hidden_size": 256, "intermediate_size": 768, "num_hidden_layers": 6, "num_attention_heads": 8},
}
CONTEXT = 4096


def llama_config(preset: str, vocab_size: int, bos_id: int, eos_id: int, pad_id: int) -> Any:
    """The `LlamaConfig` of a named preset for a tokenizer of ``vocab_size`` tokens."""
    from transformers import LlamaConfig

    if preset not in PRESETS:
        raise ConfigError("preset", preset, f"one of {', '.join(PRESETS)}")
    return LlamaConfig(
        vocab_size=vocab_size, max_position_embeddings=CONTEXT, rms_norm_eps=1e-5,
        bos_token_id=bos_id, eos_token_id=eos_id, pad_token_id=pad_id, tie_word_embeddings=True,
        attn_implementation="sdpa", **PRESETS[preset],
    )


def build_model(preset: str, tokenizer: Any, seed: int) -> Any:
    """A freshly initialised `LlamaForCausalLM` of ``preset`` sized for ``tokenizer`` (seeded)."""
    import torch
    from transformers import LlamaForCausalLM

    config = llama_config(preset, len(tokenizer), tokenizer.bos_token_id, tokenizer.eos_token_id, tokenizer.pad_token_id)
    torch.manual_seed(seed)
    return LlamaForCausalLM(config)
