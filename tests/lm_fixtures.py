"""Tiny real language models for the LM tests: a byte-level BPE tokenizer trained in-process on
the synthetic world's demonstrations and `LlamaForCausalLM` models built from a config.

* `untrained(...)`: random weights (choices arbitrary; greedy text leaves every option);
* `trained(...)`: the tiny preset fitted for a few seconds on the synthetic world's demos, so
  that greedy decoding produces real captions (the engine's on-trie path).
"""

from __future__ import annotations

from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
import tempfile

from core.training.demonstrations import demonstrations
from tests.conftest import SyntheticWorld


@lru_cache(maxsize=1)
def world() -> SyntheticWorld:
    return SyntheticWorld(Path(tempfile.mkdtemp(prefix="langnav-lm-")) / "r2r").write()


@lru_cache(maxsize=1)
def records() -> tuple:
    dataset = world().dataset()
    return tuple(r for split in ("train", "val_seen") for r in demonstrations(dataset, split, rho=0.0))


@lru_cache(maxsize=1)
def tokenizer():
    from core.training.recipe import tokenizer_corpus
    from core.training.tokenizer import train_tokenizer

    return train_tokenizer(tokenizer_corpus(records()) * 2, vocab_size=400)


def untrained(seed: int = 0, preset: str = "tiny", **overrides):
    from core.training.presets import build_model

    model = build_model(preset, tokenizer(), seed)
    for key, value in overrides.items():
        setattr(model.config, key, value)
    return model.eval()


@lru_cache(maxsize=1)
def trained():
    """The tiny preset trained (seed 0) until it reproduces the demonstrations' answers."""
    from core.training.sequences import build_sequences
    from core.training.trainer import TrainConfig, fit

    model = untrained(seed=0)
    sequences, _ = build_sequences(records(), tokenizer())
    config = TrainConfig(preset="tiny", epochs=40, lr=2e-2, warmup=0.05, val_fraction=0.0, batch_tokens=8192)
    fit(model, sequences, [], tokenizer().pad_token_id, config)
    return model.eval()


def save_trained(root: Path) -> Path:
    """`trained` saved with save_pretrained (safetensors) and `tokenizer` in ``root`` (the shared
    model itself is not changed: save it, never convert it in place)."""
    trained().save_pretrained(root, safe_serialization=True)
    tokenizer().save_pretrained(root)
    return root


#: tiny configs of other architectures than Llama (hidden 32, 2 layers), as ``(config class, kwargs)`` names
OTHER_ARCHITECTURES = {
    "gpt2": ("GPT2Config", {"n_embd": 32, "n_layer": 2, "n_head": 2, "n_positions": 1024}),
    "gpt_neox": ("GPTNeoXConfig", {"hidden_size": 32, "num_hidden_layers": 2, "num_attention_heads": 2, "intermediate_size": 64}),
    "qwen2": ("Qwen2Config", {"hidden_size": 32, "num_hidden_layers": 2, "num_attention_heads": 2, "num_key_value_heads": 1,
                              "intermediate_size": 64}),
    "phi": ("PhiConfig", {"hidden_size": 32, "num_hidden_layers": 2, "num_attention_heads": 2, "intermediate_size": 64}),
    "opt": ("OPTConfig", {"hidden_size": 32, "num_hidden_layers": 2, "num_attention_heads": 2, "ffn_dim": 64,
                          "word_embed_proj_dim": 32}),
    "cohere": ("CohereConfig", {"hidden_size": 32, "num_hidden_layers": 2, "num_attention_heads": 2, "intermediate_size": 64,
                                "logit_scale": 0.5}),
    "granite": ("GraniteConfig", {"hidden_size": 32, "num_hidden_layers": 2, "num_attention_heads": 2, "intermediate_size": 64,
                                  "logits_scaling": 4.0}),
}


def other_architecture(name: str, seed: int = 0, **overrides):
    """A random tiny model of `OTHER_ARCHITECTURES` ``name`` (a real transformers class built from
    its config) sized for `tokenizer`, with its special token ids."""
    import torch
    import transformers
    from transformers import AutoModelForCausalLM

    config_class, kwargs = OTHER_ARCHITECTURES[name]
    tok = tokenizer()
    config = getattr(transformers, config_class)(vocab_size=len(tok), bos_token_id=tok.bos_token_id,
                                                 eos_token_id=tok.eos_token_id, pad_token_id=tok.pad_token_id,
                                                 **{**kwargs, **overrides})
    torch.manual_seed(seed)
    return AutoModelForCausalLM.from_config(config).eval()


def save_other_architecture(name: str, root: Path, **overrides) -> Path:
    """`other_architecture` saved with save_pretrained (safetensors) and `tokenizer` in ``root``."""
    other_architecture(name, **overrides).save_pretrained(root)
    tokenizer().save_pretrained(root)
    return root
OTHER_ARCHITECTURES["mpt"] = ("MptConfig", {"d_model": 32, "n_layers": 2, "n_heads": 2, "max_seq_len": 1024})


@contextmanager
def tensors_default_to(device: str = "meta"):
    """Within: torch's default device is ``device`` (``meta``: tensors without data). Code that
    creates an input without naming the model's device then makes it there, and the model's
    forward fails on mixed devices: what a model on a GPU would meet, checked on a CPU."""
    import torch

    previous = torch.get_default_device()
    torch.set_default_device(device)
    try:
        yield
    finally:
        torch.set_default_device(previous)
