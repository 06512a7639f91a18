"""The stored identity of the policy a command runs (what `storage.provenance.ModelInfo` records)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from storage.provenance import ModelInfo


def policy_identity(policy: Any, adapter: Path | None = None, seed: int = 0) -> ModelInfo:
    """`ModelInfo` of an LM policy (checkpoint path, adapter, weights fingerprint) or of a
    baseline (its name; the seed as revision for the random walk)."""
    model_dir = getattr(policy, "model_dir", None)
    if not model_dir:
        return ModelInfo(policy.name, revision=f"seed={seed}" if policy.name == "random" else "")
    from core.policy.checkpoint import base_fingerprint

    root = Path(model_dir)
    return ModelInfo(root.name or "model", str(root.resolve()), str(adapter.resolve()) if adapter else "",
                     base_fingerprint(root))
