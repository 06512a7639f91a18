"""Building a policy from its name (shared by the CLI and the studio)."""

from __future__ import annotations

from core.errors import ConfigError
from core.policy.base import Policy
from core.policy.baselines import RandomPolicy, ShortestPathPolicy
from core.world.dataset import Dataset

BASELINES = ("random", "shortest")


def make_baseline(name: str, dataset: Dataset, seed: int = 0) -> Policy:
    """``random`` (seeded) or ``shortest`` (the oracle)."""
    if name == "random":
        return RandomPolicy(seed)
    if name == "shortest":
        return ShortestPathPolicy(dataset)
    raise ConfigError("policy", name, f"one of {', '.join(BASELINES)}")
