"""PEFT adapter directories: checked before loading, applied to a loaded base model.

An adapter loads from ``adapter_model.safetensors`` beside its ``adapter_config.json`` (never a
pickle), only over the base it was made for (our manifest's base fingerprint, or the local base
its config names), and only when it changes weights: a prompt-learning adapter (prefix or prompt
tuning: learnt virtual tokens) is refused. Failures raise `core.policy.checkpoint.CheckpointError`,
naming the directory or file and the fix.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from core.policy.checkpoint import CheckpointError, load_failure, read_manifest
from core.policy.weights_identity import base_fingerprint

ADAPTER_WEIGHTS = "adapter_model.safetensors"


def check_adapter_dir(adapter_dir: str | Path) -> Path:
    """Validate a PEFT adapter directory's files before any loading; returns its path."""
    adapter = Path(adapter_dir).expanduser()
    if adapter.is_file():
        raise CheckpointError(adapter, "a file, not an adapter directory (pass the folder that holds adapter_config.json)")
    if not adapter.is_dir():
        raise CheckpointError(adapter, "adapter directory not found")
    if not (adapter / "adapter_config.json").is_file():
        raise CheckpointError(adapter, "no adapter_config.json: not a PEFT adapter directory")
    if not (adapter / ADAPTER_WEIGHTS).is_file():
        pickled = (adapter / "adapter_model.bin").is_file()
        raise CheckpointError(adapter, "only pickle weights (adapter_model.bin): pickle files can run code, so only "
                                       f"{ADAPTER_WEIGHTS} is loaded" if pickled else f"no adapter weights ({ADAPTER_WEIGHTS})")
    peft_type = adapter_config(adapter).get("peft_type")
    if peft_type in PROMPT_LEARNING:
        raise CheckpointError(adapter / "adapter_config.json", f"key 'peft_type': {peft_type} learns virtual prompt tokens, "
                              "which cannot be merged into the weights nor read by the decision engine's cached prompts: "
                              "use an adapter of the model's weights (LoRA, IA3, LoHa, …)")
    return adapter


#: PEFT types that prepend learnt virtual tokens instead of changing weights (peft's prompt learning)
PROMPT_LEARNING = ("PROMPT_TUNING", "MULTITASK_PROMPT_TUNING", "P_TUNING", "PREFIX_TUNING", "ADAPTION_PROMPT", "CPT")


def adapter_config(adapter: Path) -> dict[str, Any]:
    """``adapter/adapter_config.json`` as an object; a `CheckpointError` naming it otherwise."""
    try:
        config = json.loads((adapter / "adapter_config.json").read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(adapter / "adapter_config.json", f"not a JSON object ({exc})") from None
    if not isinstance(config, dict):
        raise CheckpointError(adapter / "adapter_config.json", "not a JSON object")
    return config


def apply_adapter(model: Any, base_dir: Path, adapter_dir: str | Path, merge: bool = True, trainable: bool = False) -> Any:
    """Load a PEFT adapter onto ``model``; refuses an adapter made for another base. With
    ``trainable`` its weights require gradients (``merge`` must then be off)."""
    if trainable and merge:
        raise ValueError("a merged adapter cannot be trained further: pass merge=False")
    from peft import PeftModel

    from safetensors import SafetensorError

    adapter = check_adapter_base(adapter_dir, base_dir)
    try:
        model = PeftModel.from_pretrained(model, str(adapter), is_trainable=trainable, local_files_only=True)
    except (RuntimeError, ValueError, KeyError, SafetensorError) as exc:
        raise CheckpointError(adapter, f"adapter does not fit the base model {base_dir}: {load_failure(exc)}") from None
    return model.merge_and_unload() if merge else model


def check_adapter_base(adapter_dir: str | Path, base_dir: str | Path) -> Path:
    """The adapter directory, checked to be an adapter made for ``base_dir`` as far as its files
    tell without loading it (its manifest's base fingerprint, or the base its adapter_config.json
    names); a `CheckpointError` otherwise."""
    adapter = check_adapter_dir(adapter_dir)
    expected = read_manifest(adapter).get("base_fingerprint")
    if expected and expected != base_fingerprint(base_dir):
        raise CheckpointError(adapter, f"adapter was trained for another base model, not {base_dir} (manifest base_fingerprint differs)")
    _check_named_base(adapter, Path(base_dir))
    return adapter


def _check_named_base(adapter: Path, base_dir: Path) -> None:
    """An adapter without our manifest (made by another tool) names its base in
    ``adapter_config.json`` (``base_model_name_or_path``): when that is a local model directory
    whose weights differ from ``base_dir``'s, the adapter was made for another model, an error.
    A hub name, or a directory not on this machine, cannot be checked and is accepted."""
    named = adapter_config(adapter).get("base_model_name_or_path")
    if not named or not (Path(named).expanduser() / "config.json").is_file():
        return
    other = Path(named).expanduser()
    if other.resolve() != Path(base_dir).resolve() and base_fingerprint(other) != base_fingerprint(base_dir):
        raise CheckpointError(adapter, f"adapter_config.json names its base model {named}, whose weights differ from "
                                       f"{base_dir}'s: the adapter was made for another model (if {base_dir} holds that "
                                       "model saved again, in another precision or other shards, set key "
                                       f"'base_model_name_or_path' to {str(Path(base_dir).expanduser().resolve())!r})")



__all__ = ["ADAPTER_WEIGHTS", "PROMPT_LEARNING", "adapter_config", "apply_adapter", "check_adapter_base", "check_adapter_dir"]
