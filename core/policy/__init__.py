"""Policies: the `Policy` protocol and baselines (torch-free); the LM policy imports torch lazily.

``load_lm_policy``, ``LMPolicy``, ``trained_object_details`` and ``trained_prompt_options`` are
importable from here too; they load on first use (module ``__getattr__``), so ``import
core.policy`` stays torch-free.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from core.policy.base import Action, Observation, Policy
from core.policy.baselines import RandomPolicy, ShortestPathPolicy

_LAZY = {
    "LMPolicy": "core.policy.lm", "load_lm_policy": "core.policy.lm", "default_model_dir": "core.policy.lm",
    "CheckpointError": "core.policy.checkpoint", "trained_object_details": "core.policy.checkpoint",
    "trained_prompt_options": "core.policy.checkpoint",
}

__all__ = ["Action", "Observation", "Policy", "RandomPolicy", "ShortestPathPolicy", *_LAZY]


def __getattr__(name: str) -> Any:
    """The LM names of ``_LAZY``, imported when first asked for."""
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
