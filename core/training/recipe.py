"""The whole training recipe: demonstrations → tokenizer → sequences → model → fit → checkpoint.

`train_from_records` is what ``langnav train`` runs. From scratch it trains a tokenizer on the
demonstration corpus and builds a `LlamaForCausalLM` preset; with ``config.base`` it loads that
base (safely, `core.policy.checkpoint`) and, with ``config.lora_rank``, trains a new LoRA adapter
on it, with ``config.adapter`` that adapter of it further (the manifest's ``continued_from``
names it), with neither every weight of the base (a full finetune, its tokenizer kept). The
output directory then holds a Hugging Face model (``config.json``, ``model.safetensors``,
``tokenizer.json``) or a PEFT adapter (``adapter_config.json``, ``adapter_model.safetensors``),
plus ``manifest.json``: config, data fingerprint, seed, figures.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Sequence

from core.errors import ConfigError, LangNavError, first_few
from core.policy.device import check_device, model_device
from core.policy.precision import dtype_name
from core.training.augmentation import augment_runs
from core.training.demonstrations import DemoRecord
from core.training.presets import PRESETS, build_model
from core.training.sequences import build_sequences
from core.textfiles import json_text
from core.training.trainer import Progress, TrainConfig, config_dict, fit, sequence_stats, split_validation

MANIFEST_FORMAT = "langnav-checkpoint/1"


def records_fingerprint(records: Sequence[DemoRecord]) -> str:
    """sha256 over the records' JSON lines (order matters): identifies the training data."""
    digest = hashlib.sha256()
    for record in records:
        digest.update(json.dumps(record.as_dict(), sort_keys=True, ensure_ascii=False).encode())
        digest.update(b"\n")
    return digest.hexdigest()


def tokenizer_corpus(records: Sequence[DemoRecord]) -> list[str]:
    """The text a tokenizer learns from: each run's last prompt + answer (it contains the run's
    earlier prompts), without repeating texts."""
    last: dict[str, DemoRecord] = {}
    for record in records:
        last[record.instr_id] = record
    return list(dict.fromkeys(r.prompt + r.answer for r in last.values()))


def _scratch(records: Sequence[DemoRecord], config: TrainConfig, tokenizer_records: Sequence[DemoRecord]) -> tuple[Any, Any]:
    from core.training.tokenizer import train_tokenizer

    corpus = list(dict.fromkeys(tokenizer_corpus(records) + tokenizer_corpus(tokenizer_records)))
    tokenizer = train_tokenizer(corpus, config.vocab_size, max_token_length=config.max_token_length)
    return build_model(config.preset, tokenizer, config.seed), tokenizer


def _model_for(records: Sequence[DemoRecord], config: TrainConfig, tokenizer_records: Sequence[DemoRecord]) -> tuple[Any, Any]:
    """LoRA on the base, an adapter of the base trained further, the base itself (a full
    finetune: all its weights train, its tokenizer kept), or a fresh model and a tokenizer
    learnt from the training records (+ ``tokenizer_records``). A base loads in
    ``config.base_dtype`` (a full finetune: float32 unless told); an adapter's own weights train
    in float32 whatever the base's (PEFT's ``autocast_adapter_dtype``). The model is returned on
    ``config.device``."""
    from core.policy.checkpoint import load_model

    if config.adapter:
        return load_model(config.base, config.adapter, merge=False, trainable=True, dtype=config.base_dtype,
                          device=config.device)
    if config.lora_rank:
        return _lora(config)
    if config.base:
        return load_model(config.base, dtype=config.base_dtype, device=config.device)
    model, tokenizer = _scratch(records, config, tokenizer_records)
    return model.to(config.device), tokenizer


def _lora(config: TrainConfig) -> tuple[Any, Any]:
    import torch
    from peft import LoraConfig, get_peft_model

    from core.policy.checkpoint import load_model

    torch.manual_seed(config.seed)
    model, tokenizer = load_model(config.base, dtype=config.base_dtype, device=config.device)
    conv1d = any(type(module).__name__ == "Conv1D" for module in model.modules())  # GPT-2's (in, out) weights
    lora = LoraConfig(r=config.lora_rank, lora_alpha=config.lora_alpha, lora_dropout=0.0,
                      target_modules="all-linear", task_type="CAUSAL_LM", fan_in_fan_out=conv1d)
    return get_peft_model(model, lora), tokenizer


def _weights_dtype(model: Any) -> str:
    """The precision of the model's (for an adapter: its frozen base's) weights, e.g. ``bfloat16``:
    its input embedding's, as the manifest's ``model.dtype`` records it."""
    return dtype_name(model.get_input_embeddings().weight.dtype)


def _continued_from(config: TrainConfig) -> dict[str, str] | None:
    """The adapter trained further (its absolute path and `weights_digest`), or None."""
    if not config.adapter:
        return None
    from core.policy.adapters import check_adapter_dir
    from core.policy.weights_identity import weights_digest

    adapter = check_adapter_dir(config.adapter)
    return {"adapter": str(adapter.resolve()), "digest": weights_digest(adapter, "adapter_config.json")}


def _config_record(config: TrainConfig, model: Any) -> dict[str, Any]:
    """The manifest's ``config``: `config_dict`, its ``base`` and ``adapter`` absolute paths (as the
    manifest's ``base`` and ``continued_from`` are, not as typed: '.' or 'runs/a1' name nothing
    once read from elsewhere), with an adapter trained further its PEFT type (``adapter_type``)
    and the rank and alpha it kept (its own, not `TrainConfig`'s unused defaults; null for a kind
    that has none, such as IA3)."""
    record = config_dict(config)
    for key in ("base", "adapter"):
        if record[key]:
            record[key] = str(Path(record[key]).expanduser().resolve())
    if config.adapter:
        adapter = next(iter(model.peft_config.values()))
        alpha = getattr(adapter, "lora_alpha", getattr(adapter, "alpha", None))  # LoHa and LoKr call it alpha
        record.update(lora_rank=getattr(adapter, "r", None), lora_alpha=alpha,
                      adapter_type=getattr(adapter.peft_type, "value", str(adapter.peft_type)))
    return record


def train_from_records(records: Sequence[DemoRecord], out_dir: str | Path, config: TrainConfig,
                       data: dict[str, Any] | None = None, progress: Progress | None = None,
                       command: str | None = None, tokenizer_records: Sequence[DemoRecord] = ()) -> dict[str, Any]:
    """Train on ``records`` and save to ``out_dir``; returns the manifest (also written).

    ``tokenizer_records`` (from scratch only) are demonstrations whose text the new tokenizer also
    learns from, but the model never trains on: e.g. the target domain's, so that a model
    trained on one corpus and finetuned on another reads both with one compact vocabulary.
    Torch runs with ``config.threads`` threads meanwhile, and the process gets its own number
    back afterwards (a loop evaluates after its finetune: a large model had gone on with one)."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    try:
        return _train_and_save(records, out_dir, config, data, progress, command, tokenizer_records)
    finally:
        torch.set_num_threads(previous)


def _train_and_save(records: Sequence[DemoRecord], out_dir: str | Path, config: TrainConfig, data: dict[str, Any] | None,
                    progress: Progress | None, command: str | None, tokenizer_records: Sequence[DemoRecord]) -> dict[str, Any]:
    """`train_from_records`' work, in the threads it set."""
    import torch

    from core.policy.engine import context_length

    if not records:
        raise LangNavError("no demonstration records to train on")
    if tokenizer_records and config.base:
        raise ConfigError("--tokenizer-demos", len(tokenizer_records), "only from scratch: a base model keeps its tokenizer")
    check_device(config.device)
    out = Path(out_dir).expanduser()
    check_out_replaceable(out, config)
    out = out.resolve()  # saving replaces the folder: with --out '.' there, the working directory, so '.' would be gone
    started = time.monotonic()
    torch.manual_seed(config.seed)
    train_records, val_records = split_validation(records, config.val_fraction, config.validation_seed)
    if not train_records:
        raise LangNavError(f"all {len(records)} records went to validation: lower --val-fraction")
    continued = _continued_from(config)  # read before anything is saved: --out may be the adapter's own folder
    model, tokenizer = _model_for(train_records, config, tokenizer_records)
    train_records = augment_runs(train_records, config.augment, config.seed)  # validation stays as is
    context = context_length(model, tokenizer)  # the engine's: a step kept here fits when the model is evaluated
    train, train_counts = build_sequences(train_records, tokenizer, config.pack, context)
    val, _ = build_sequences(val_records, tokenizer, config.pack, context)
    if not train:
        raise LangNavError(f"every training example is longer than the model's context ({context} tokens)")
    figures = fit(model, train, val, tokenizer.pad_token_id, config, progress)
    manifest = {
        "format": MANIFEST_FORMAT, "kind": "lora" if config.trains_adapter else "finetune" if config.base else "scratch",
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"), "command": command,
        "seed": config.seed, "config": _config_record(config, model),
        "model": {"architecture": type(model).__name__, "parameters": sum(p.numel() for p in model.parameters()),
                  "trainable": sum(p.numel() for p in model.parameters() if p.requires_grad),
                  "preset": None if config.base else PRESETS[config.preset], "context": context,
                  "vocab_size": len(tokenizer), "dtype": _weights_dtype(model)},
        "data": {**(data or {}), "records": len(records), "fingerprint": records_fingerprint(records),
                 "train_records": len(train_records), "val_records": len(val_records),
                 "val_fingerprint": records_fingerprint(val_records),
                 "packing": train_counts, "train": sequence_stats(train), "val": sequence_stats(val),
                 **({"tokenizer_records": len(tokenizer_records), "tokenizer_fingerprint": records_fingerprint(tokenizer_records)}
                    if tokenizer_records else {})},
        **({"continued_from": continued} if continued else {}),
        "training": {k: v for k, v in figures.items() if k != "metrics"},
        "metrics": figures["metrics"],
        "machine": {"python": platform.python_version(), "torch": torch.__version__, "threads": torch.get_num_threads(),
                    "device": str(model_device(model))},
    }
    save_checkpoint(model, tokenizer, out, manifest, config)
    manifest["total_wall_s"] = time.monotonic() - started
    write_manifest(out, manifest)
    return manifest


#: files that mark a folder as a model or adapter checkpoint, which saving may replace whole
CHECKPOINT_MARKERS = ("config.json", "adapter_config.json", "manifest.json")


def check_out_replaceable(out: Path, config: TrainConfig) -> None:
    """A `ConfigError` naming ``--out`` unless saving may replace it (`save_checkpoint` replaces
    ``out`` and whatever it holds): it must be missing, empty or a checkpoint (`not_a_checkpoint`
    finds nothing against it, and it holds no folder), and neither be nor hold ``config.base``,
    nor hold ``config.adapter`` (it may be the adapter's own folder: the adapter is read before
    saving)."""
    target = out.expanduser().resolve()
    for flag, folder, itself in (("--base", config.base, True), ("--adapter", config.adapter, False)):
        inside = Path(folder).expanduser().resolve() if folder else None
        if inside is not None and ((itself and inside == target) or target in inside.parents):
            raise ConfigError("--out", str(out), f"a directory that does not hold {flag} {folder} (the new "
                                                 "checkpoint replaces what --out holds)")
    held = sorted(target.iterdir()) if target.is_dir() else []
    folders = [p.name for p in held if p.is_dir()]
    if folders:  # a checkpoint is files only: a repository or home directory with a config.json in it is not one
        raise ConfigError("--out", str(out), f"a new, empty or model folder: saving replaces what it holds, and it holds "
                                             f"folders ({first_few(folders)}), which no model or adapter checkpoint has")
    doubt = not_a_checkpoint(target) if held else None
    if doubt:
        raise ConfigError("--out", str(out), f"a new, empty or model folder: saving replaces what it holds, and it holds "
                                             f"{first_few([p.name for p in held])} but {doubt}")


def not_a_checkpoint(folder: Path) -> str | None:
    """None when ``folder`` holds a model or adapter checkpoint's mark: a config.json with a
    ``model_type`` (a Hugging Face model config), an adapter_config.json, or a manifest.json of
    `MANIFEST_FORMAT`; otherwise what its `CHECKPOINT_MARKERS` lack, e.g. "no config.json or …"
    or "its config.json has no model_type (not a Hugging Face model config)". A project's own
    config.json is no sign of a model."""
    present = [name for name in CHECKPOINT_MARKERS if (folder / name).is_file()]
    if not present:
        return f"no {' or '.join(CHECKPOINT_MARKERS)}"
    doubts = [_marker_doubt(folder / name) for name in present]
    return None if None in doubts else "; ".join(doubts)


def _marker_doubt(file: Path) -> str | None:
    """Why ``file`` (one of `CHECKPOINT_MARKERS`) does not mark a checkpoint, or None when it does."""
    if file.name == "adapter_config.json":
        return None
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        return f"its {file.name} cannot be read as JSON ({getattr(exc, 'msg', exc)})"
    if not isinstance(data, dict):
        return f"its {file.name} is not a JSON object"
    if file.name == "config.json":
        return None if "model_type" in data else "its config.json has no model_type (not a Hugging Face model config)"
    found = data.get("format")
    return None if found == MANIFEST_FORMAT else f"its manifest.json has format {found!r}, not {MANIFEST_FORMAT!r}"


def _own_tokenizer(config: TrainConfig) -> bool:
    """Whether the adapter trained further (``config.adapter``) has a tokenizer of its own in its
    folder (tokens were added: `core.policy.adapters.adapter_tokenizer_dir`), which it was read
    with and the new adapter keeps."""
    from core.policy.adapters import adapter_tokenizer_dir

    return bool(config.adapter) and adapter_tokenizer_dir(config.adapter) is not None


def save_checkpoint(model: Any, tokenizer: Any, out: Path, manifest: dict[str, Any], config: TrainConfig) -> None:
    """HF format with safetensors: the full model and tokenizer, or only the LoRA adapter; a model
    made from a base (LoRA or finetune) records the base and its fingerprint. transformers' own
    progress bar stays off while it is written (`no_transformers_bars`), then as it was.

    ``out`` ends up holding this checkpoint alone: it is written to a sibling folder that then
    replaces ``out`` and whatever it held, since files left from an earlier model there (weights,
    a tokenizer, a config.json beside an adapter) would be loaded, and digested by
    `weights_digest`, as part of this one."""
    out = out.resolve()  # a symlinked --out keeps pointing at it
    staging = out.parent / f".{out.name}.saving"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    if config.base:
        from core.policy.weights_identity import base_fingerprint

        manifest["base"] = str(Path(config.base).expanduser().resolve())
        manifest["base_fingerprint"] = base_fingerprint(Path(config.base).expanduser())
    if config.trains_adapter:
        sort_adapter_sets(model)
    from core.policy.checkpoint import no_transformers_bars

    with no_transformers_bars():  # not transformers' "Writing model shards" after langnav's own bars
        model.save_pretrained(str(staging), safe_serialization=True)
    if not config.trains_adapter or _own_tokenizer(config):  # an adapter reads its base's tokenizer, or its own
        tokenizer.save_pretrained(str(staging))
    write_manifest(staging, manifest)
    _as_umask_allows(staging)
    if out.exists():
        shutil.rmtree(out)
    staging.rename(out)


def _as_umask_allows(folder: Path) -> None:
    """Give every file in ``folder`` the permissions a newly created file gets (0666 less the
    umask): transformers writes weights through a temporary file, mode 0600, so a checkpoint
    on a shared disk could be read by its trainer alone (a teammate's studio: permission denied)."""
    probe = folder / ".mode"  # os.umask() would change the whole process's mask, however briefly
    os.close(os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
    mode = probe.stat().st_mode & 0o777
    probe.unlink()
    for path in folder.iterdir():
        if path.is_file() and not path.is_symlink():
            path.chmod(mode)


def sort_adapter_sets(model: Any) -> None:
    """Turn every set in ``model``'s PEFT adapter configs (``target_modules``: ``all-linear``
    expands to a set of module names) into a sorted list. PEFT writes a set to
    ``adapter_config.json`` as ``list(set)``, whose order follows Python's per-process string hash
    (PYTHONHASHSEED), so the same training gave a different file, and `weights_digest`, each run.
    Only the order changes: PEFT reads the list back as a set."""
    for adapter in model.peft_config.values():
        for name, value in vars(adapter).items():
            if isinstance(value, (set, frozenset)):
                setattr(adapter, name, sorted(value))


def write_manifest(out: Path, manifest: dict[str, Any]) -> None:
    (out / "manifest.json").write_text(json_text(manifest, out / "manifest.json", indent=1, sort_keys=True) + "\n", encoding="utf-8")
