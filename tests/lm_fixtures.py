"""Tiny real language models for the LM tests: a byte-level BPE tokenizer trained in-process on
the synthetic world's demonstrations and `LlamaForCausalLM` models built from a config.

* `untrained(...)`: random weights (choices arbitrary; greedy text leaves every option);
* `trained(...)`: the tiny preset fitted for a few seconds on the synthetic world's demos, so
  that greedy decoding produces real captions (the engine's on-trie path).
"""

from __future__ import annotations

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
