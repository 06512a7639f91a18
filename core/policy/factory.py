"""Building a policy from its name (shared by the CLI and the studio)."""

from __future__ import annotations

from pathlib import Path

from core.errors import ConfigError
from core.policy.base import Policy
from core.policy.baselines import RandomPolicy, ShortestPathPolicy
from core.world.dataset import Dataset

BASELINES = ("random", "shortest")
POLICIES = BASELINES + ("lm",)


def make_baseline(name: str, dataset: Dataset, seed: int = 0) -> Policy:
    """``random`` (seeded) or ``shortest`` (the oracle)."""
    if name == "random":
        return RandomPolicy(seed)
    if name == "shortest":
        return ShortestPathPolicy(dataset)
    raise ConfigError("policy", name, f"one of {', '.join(BASELINES)}")


def make_policy(name: str, dataset: Dataset, seed: int = 0, model_dir: str | Path | None = None,
                adapter_dir: str | Path | None = None, decode: str | None = None, dtype: str | None = None,
                threads: int | None = None, device: str | None = None) -> Policy:
    """A baseline, or ``lm``: the causal LM at ``model_dir`` (default: the shipped checkpoint)
    with an optional PEFT adapter, decoding ``greedy`` (LangNav, the default) or ``score``, its
    weights in ``dtype`` (`core.policy.precision`; None: as saved), deciding on ``threads`` CPU
    threads (`core.policy.lm.set_threads`; None: its rule by model size), on ``device``
    (`core.policy.device`; None: the CPU).

    LM options (``model_dir``, ``adapter_dir``, ``decode``, ``dtype``, ``threads``, ``device``)
    given with a baseline are a `ConfigError` (nothing silently ignored)."""
    if name == "lm":
        from core.policy.lm import load_lm_policy

        return load_lm_policy(model_dir, adapter_dir, decode or "greedy", threads=threads, dtype=dtype, device=device)
    if name not in BASELINES:
        raise ConfigError("policy", name, f"one of {', '.join(POLICIES)}")
    if any(option is not None for option in (model_dir, adapter_dir, decode, dtype, threads, device)):
        raise ConfigError("policy", name, "--model, --adapter, --decode, --dtype, --threads and --device apply to --policy lm only")
    return make_baseline(name, dataset, seed)
