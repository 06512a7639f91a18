"""PEFT adapter directories: checked before loading, applied to a loaded base model.

An adapter loads from ``adapter_model.safetensors`` beside its ``adapter_config.json`` (never a
pickle), only over the base it was made for (our manifest's base fingerprint, or the local base
its config names), and only when it changes weights: a prompt-learning adapter (prefix or prompt
tuning: learnt virtual tokens) is refused. Failures raise `core.policy.checkpoint.CheckpointError`,
naming the directory or file and the fix.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

from core.errors import LangNavNote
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
    _grow_embeddings(model, adapter)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            model = PeftModel.from_pretrained(model, str(adapter), is_trainable=trainable, local_files_only=True)
    except (RuntimeError, ValueError, KeyError, SafetensorError) as exc:
        raise CheckpointError(adapter, f"adapter does not fit the base model {base_dir}: {load_failure(exc)}") from None
    unfit = _unfit_keys(adapter, caught, model)
    if unfit:
        raise CheckpointError(adapter, f"adapter does not fit the base model {base_dir}: {unfit}")
    note = unverified_base_note(adapter, Path(base_dir))
    if note:
        warnings.warn(LangNavNote(note), stacklevel=2)
    return model.merge_and_unload() if merge else model


def _grow_embeddings(model: Any, adapter: Path) -> None:
    """Resize ``model``'s token embeddings (and its head) to the rows the adapter's weights hold
    for them, when more than the base's: an adapter trained after tokens were added to the
    tokenizer (``resize_token_embeddings``) saves the grown embedding (``modules_to_save``, or
    peft's ``save_embedding_layers``), which did not fit the base's shape. The new rows are then
    loaded from the adapter."""
    rows = adapter_embedding_rows(adapter, model)
    if rows is not None and rows > model.get_input_embeddings().weight.shape[0]:
        model.resize_token_embeddings(rows, mean_resizing=False)


def adapter_embedding_rows(adapter: Path, model: Any) -> int | None:
    """The number of rows (tokens) of ``model``'s input embedding as ``adapter``'s weights file
    holds it (read from its header), or None when the adapter saves no embedding."""
    from safetensors import SafetensorError, safe_open

    embedding = model.get_input_embeddings()
    name = next((n for n, module in model.named_modules() if module is embedding), None)
    if not name:
        return None
    rows = None
    try:
        with safe_open(str(adapter / ADAPTER_WEIGHTS), "pt") as handle:
            for key in handle.keys():
                inner = key.removeprefix("base_model.model.")
                if inner.startswith(name + ".") and inner.endswith("weight"):
                    rows = max(rows or 0, int(handle.get_slice(key).get_shape()[0]))
    except SafetensorError:
        return None  # unreadable: peft names the file when it loads it
    return rows


def adapter_tokenizer_dir(adapter_dir: str | Path) -> Path | None:
    """The adapter's folder when it holds a tokenizer (one of `core.policy.checkpoint.TOKENIZER_FILES`,
    saved beside an adapter trained with tokens added), else None: it reads its base's."""
    from core.policy.checkpoint import TOKENIZER_FILES

    adapter = Path(adapter_dir).expanduser()
    return adapter if any((adapter / name).is_file() for name in TOKENIZER_FILES) else None


def _unfit_keys(adapter: Path, caught: list[Any], model: Any) -> str:
    """What peft's warnings while loading ``adapter`` (``caught``, recorded) onto ``model`` (the
    loaded peft model) say of tensors that do not fit the base, as a sentence ("" when none):
    tensors naming a module the base lacks (an adapter made for a deeper model of the same width)
    and modules its config targets that get no weights (renamed keys) — peft only warns, and the
    adapter then computes something else than it learnt. Two kinds of "unexpected" keys are no
    misfit: a ``….modules_to_save.weight`` beside the same tensor saved as ``….weight`` (peft
    saves a resized embedding both ways), and a ``….trainable_tokens_delta`` (the rows of
    ``trainable_token_indices``) that ``model`` holds with the same values (a head tied to the
    embedding shares the embedding's delta: peft saves it twice when the embedding was resized,
    and loads it once). Other warnings are shown again as they came."""
    import re

    found: dict[str, list[str]] = {"missing": [], "unexpected": []}
    for warning in caught:
        said = re.findall(r"(missing|unexpected) adapter keys(?: while loading the checkpoint)?: \[([^\]]*)\]", str(warning.message))
        for kind, listed in said:
            found[kind] += re.findall(r"'([^']*)'", listed)
        if not said:
            warnings.warn_explicit(warning.message, warning.category, warning.filename, warning.lineno)
    if found["unexpected"]:
        saved = _weight_names(adapter)
        found["unexpected"] = [k for k in found["unexpected"]
                               if (".modules_to_save." not in k or k.replace(".modules_to_save.", ".") not in saved)
                               and not _shared_token_rows(adapter, k, model)]
    said = {"missing": f"tensor(s) the base's targeted modules expect are not in {ADAPTER_WEIGHTS}",
            "unexpected": f"tensor(s) in {ADAPTER_WEIGHTS} have no module of that name in the base"}
    parts = [f"{len(keys)} {said[kind]} (e.g. {keys[0]})" for kind, keys in found.items() if keys]
    return "; ".join(parts) + ": it was made for another model" if parts else ""


def _shared_token_rows(adapter: Path, key: str, model: Any) -> bool:
    """Whether ``key`` of ``adapter``'s weights is a trainable-tokens delta that ``model`` (peft's,
    its adapter ``default``) holds under that name with exactly the saved values."""
    import torch
    from safetensors import safe_open

    if not key.endswith(".trainable_tokens_delta"):
        return False
    held = model.state_dict().get(f"{key}.default")
    with safe_open(str(adapter / ADAPTER_WEIGHTS), "pt") as handle:
        saved = handle.get_tensor(key) if key in handle.keys() else None
    return held is not None and saved is not None and held.shape == saved.shape and torch.equal(held.cpu().to(saved.dtype), saved)


def _weight_names(adapter: Path) -> set[str]:
    """The tensor names in ``adapter``'s weights file (its header only)."""
    from safetensors import safe_open

    with safe_open(str(adapter / ADAPTER_WEIGHTS), "pt") as handle:
        return set(handle.keys())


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
    A hub name, or a directory not on this machine, cannot be compared with weights: it is
    accepted (its tensors' names and shapes must still fit the base when it loads, and
    `apply_adapter` then says what was not checked: `unverified_base_note`)."""
    named = adapter_config(adapter).get("base_model_name_or_path")
    if not isinstance(named, str) or not named or not (Path(named).expanduser() / "config.json").is_file():
        return
    other = Path(named).expanduser()
    if other.resolve() != Path(base_dir).resolve() and base_fingerprint(other) != base_fingerprint(base_dir):
        raise CheckpointError(adapter, f"adapter_config.json names its base model {named}, whose weights differ from "
                                       f"{base_dir}'s: the adapter was made for another model (if {base_dir} holds that "
                                       "model saved again, in another precision or other shards, set key "
                                       f"'base_model_name_or_path' to {str(Path(base_dir).expanduser().resolve())!r})")



def unverified_base_note(adapter: Path, base_dir: Path) -> str:
    """What to say of an adapter loaded over ``base_dir`` whose config names its base (key
    ``base_model_name_or_path``) by a hub id such as ``meta-llama/Llama-2-7b-hf``, or a folder not
    on this machine: "" when it names none, a local model folder (`check_adapter_base` compared
    its weights), or when the base bears that name's last part (``Llama-2-7b-hf``; any case) as the name its
    config.json says it was saved from (``_name_or_path``, which older transformers wrote) or,
    when it says none, as its folder's name; else a note that the name cannot be checked, what
    the base says it is (when config.json says), and how to have it checked."""
    from core.policy.checkpoint import read_json_object

    named = adapter_config(adapter).get("base_model_name_or_path")
    if not isinstance(named, str) or not named or (Path(named).expanduser() / "config.json").is_file():
        return ""
    saved_from = read_json_object(base_dir / "config.json").get("_name_or_path")
    saved_from = saved_from if isinstance(saved_from, str) and saved_from.strip("/") else None
    own = _last_part(saved_from) if saved_from else Path(base_dir).expanduser().resolve().name.lower()
    if own == _last_part(named):
        return ""
    says = (f", and {base_dir / 'config.json'} says that base was saved from {saved_from!r} (key '_name_or_path')"
            if saved_from else "")
    return (f"{adapter / 'adapter_config.json'}: key 'base_model_name_or_path' names {named!r}, which is not a model "
            f"folder on this machine, so the adapter cannot be checked to be made for {base_dir}'s weights{says}: only "
            "that its tensors fit the base's modules and shapes is; if it is that model, set the key to "
            f"{str(Path(base_dir).expanduser().resolve())!r} and it is checked")


def _last_part(name: str) -> str:
    """``meta-llama/Llama-2-7b-hf`` → ``llama-2-7b-hf``: a hub id's or a path's last part, lower case."""
    return name.rstrip("/").rsplit("/", 1)[-1].lower()


__all__ = ["ADAPTER_WEIGHTS", "PROMPT_LEARNING", "adapter_config", "adapter_embedding_rows", "adapter_tokenizer_dir", "apply_adapter", "check_adapter_base", "check_adapter_dir",
           "unverified_base_note"]
