"""The stored identity of the policy a command runs (what `storage.provenance.ModelInfo` records)."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from storage.provenance import ModelInfo


def policy_identity(policy: Any, adapter: Path | None = None, seed: int = 0) -> ModelInfo:
    """`ModelInfo` of an LM policy (checkpoint path, adapter path, as revision the
    `weights_digest` of the checkpoint — with an adapter, a digest of both, so an adapter
    retrained in place is another model —, and as ``older_revision`` the sampled
    `base_fingerprint` runs stored before the digest carry, none with an adapter: those runs never
    identified the adapter's weights, so they are not reused) or of a baseline (its name; the seed
    as revision for the random walk)."""
    model_dir = getattr(policy, "model_dir", None)
    if not model_dir:
        return ModelInfo(policy.name, revision=f"seed={seed}" if policy.name == "random" else "")
    from core.policy.weights_identity import base_fingerprint

    root = Path(model_dir)
    revision = weights_revision(root, adapter)
    older = "" if adapter else base_fingerprint(root)  # the sampled fingerprint never covered an adapter's weights
    return ModelInfo(root.name or "model", str(root.resolve()), str(adapter.resolve()) if adapter else "", revision, older)


def weights_revision(model_dir: Path, adapter: Path | None = None) -> str:
    """The revision `policy_identity` stores for the model in ``model_dir`` (+ ``adapter``): the
    `weights_digest` of its weights, with an adapter a digest of both."""
    from core.policy.weights_identity import WEIGHTS_DIGEST_PREFIX, weights_digest

    revision = weights_digest(model_dir)
    if adapter:
        both = f"{revision}+{weights_digest(adapter, 'adapter_config.json')}"
        revision = WEIGHTS_DIGEST_PREFIX + hashlib.sha256(both.encode()).hexdigest()
    return revision


SIM_TO_REAL_NOTE = ("note: the shipped model knows only the procedural world; on real data it fails almost every episode "
                    "(the sim-to-real gap): pass --model with one trained on this data (README, Training)")


def sim_to_real_note(policy: Any, adapter: Path | None, dataset: Any) -> str:
    """`SIM_TO_REAL_NOTE` when ``policy`` is the shipped model (by its weights, wherever it was
    loaded from) without an adapter, on a dataset that is not a generated world; else ""."""
    model_dir = getattr(policy, "model_dir", None)
    if not model_dir or adapter is not None or (Path(dataset.root) / "world.json").is_file():
        return ""
    from core.policy.weights_identity import base_fingerprint
    from core.policy.lm import default_model_dir

    try:
        shipped = base_fingerprint(default_model_dir())
    except OSError:  # no shipped model on this install (its files missing or unreadable): nothing to compare with
        return ""
    return SIM_TO_REAL_NOTE if base_fingerprint(Path(model_dir)) == shipped else ""
