"""``langnav train``: train the LangNav LM on demonstrations: from scratch, LoRA on a base, a
base's PEFT adapter further (``--adapter``), or a full finetune of a base."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

from app.commands.demos import add_demo_arguments, generate
from app.data import add_data_arguments, open_dataset, require_empty_dir
from app.errors import settings_as_flags
from app.model_settings import add_device_argument, add_dtype_argument
from app.output import emit, progress, training_reporter
from core.errors import ConfigError
from core.policy.adapters import check_adapter_base
from core.policy.checkpoint import CheckpointError, check_model_dir
from core.policy.device import check_device
from core.training.demonstrations import read_demos
from core.training.presets import PRESETS
from core.training.trainer import TrainConfig


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("train", help="train the LM policy on teacher demonstrations")
    add_data_arguments(parser, split_default="train")
    add_demo_arguments(parser, training=True)
    parser.add_argument("--demos", type=Path, default=None, help="train on this JSONL file instead of generating demonstrations")
    parser.add_argument("--tokenizer-demos", type=Path, action="append", default=[], metavar="JSONL",
                        help="from scratch: the tokenizer also learns from these demonstrations' text (not trained on), "
                             "e.g. the domain you will finetune on; repeatable")
    parser.add_argument("--out", type=Path, required=True, help="model (or adapter) directory to write (new or empty)")
    parser.add_argument("--overwrite", action="store_true", help="replace the model or adapter folder --out, all its files (default: refuse a non-empty --out; a "
                             "folder without a checkpoint's mark (a config.json with a model_type, an adapter_config.json or a langnav "
                             "manifest.json) is always refused, as is one holding --demos or --tokenizer-demos)")
    parser.add_argument("--preset", default="small", choices=sorted(PRESETS), help="model size when training from scratch (default small; not with --base)")
    parser.add_argument("--vocab-size", type=int, default=TrainConfig.vocab_size, help=f"tokenizer size from scratch (default {TrainConfig.vocab_size})")
    parser.add_argument("--max-token-length", type=int, default=TrainConfig.max_token_length,
                        help=f"longest token in characters, from scratch (default {TrainConfig.max_token_length})")
    parser.add_argument("--epochs", type=float, default=TrainConfig.epochs, help=f"passes over the data (default {TrainConfig.epochs})")
    parser.add_argument("--lr", type=float, default=TrainConfig.lr, help=f"peak learning rate (default {TrainConfig.lr})")
    parser.add_argument("--batch-tokens", type=int, default=TrainConfig.batch_tokens, help=f"padded tokens per batch (default {TrainConfig.batch_tokens})")
    parser.add_argument("--val-fraction", type=float, default=TrainConfig.val_fraction, help=f"share of paths held out for validation (default {TrainConfig.val_fraction})")
    parser.add_argument("--val-seed", type=int, default=None, metavar="S",
                        help="seed of the held-out validation paths (default: --seed); fix it to compare training seeds on one validation set")
    parser.add_argument("--augment", type=int, default=0, metavar="N",
                        help="add N copies of every training run with room and object names consistently permuted (default 0)")
    parser.add_argument("--max-minutes", type=float, default=None, help="stop training after this many minutes")
    parser.add_argument("--no-pack", action="store_true", help="one sequence per step instead of packed runs (slower, same loss)")
    parser.add_argument("--base", type=Path, default=None,
                        help="start from this model directory: with --lora, train an adapter on it; alone, finetune all of its "
                             "weights (its tokenizer kept)")
    parser.add_argument("--lora", type=int, default=None, metavar="RANK", help="LoRA: adapter rank (with --base)")
    parser.add_argument("--adapter", type=Path, default=None, metavar="ADAPTER_DIR",
                        help="with --base: train this PEFT adapter of the base further (its rank and alpha kept; "
                             "--out gets the new adapter)")
    add_dtype_argument(parser, "auto: the --base as its weights were saved",
                       "bfloat16 or float16 only with --lora or --adapter: the base stays frozen, the adapter "
                       "trains in float32")
    parser.add_argument("--lora-alpha", type=float, default=None, help=f"LoRA: alpha (default {TrainConfig.lora_alpha:g}; with --lora only)")
    parser.add_argument("--threads", type=int, default=1, help="CPU threads for torch (default 1: fastest for small models on a shared CPU)")
    add_device_argument(parser, "trains")
    parser.add_argument("--json", action="store_true", help="print the manifest as one JSON object")
    parser.set_defaults(func=run, demo_defaults={name: parser.get_default(name) for _, name in DEMO_OPTIONS},
                        scratch_defaults={name: parser.get_default(name) for _, name in SCRATCH_OPTIONS})


def _config(args: argparse.Namespace) -> TrainConfig:
    if args.adapter and args.lora_alpha is not None:
        raise ConfigError("--lora-alpha", args.lora_alpha, "no alpha with --adapter: the adapter keeps its own")
    with settings_as_flags():
        return TrainConfig(
            preset=args.preset, vocab_size=args.vocab_size, max_token_length=args.max_token_length, epochs=args.epochs,
            lr=args.lr, batch_tokens=args.batch_tokens, val_fraction=args.val_fraction, seed=args.seed,
            val_seed=args.val_seed, max_minutes=args.max_minutes, pack=not args.no_pack,
            base=str(args.base) if args.base else None, lora_rank=args.lora,
            lora_alpha=TrainConfig.lora_alpha if args.lora_alpha is None else args.lora_alpha, threads=args.threads,
            augment=args.augment, adapter=str(args.adapter) if args.adapter else None, dtype=args.dtype or "auto",
            device=check_device(args.device),
        )


def _data_info(args: argparse.Namespace) -> tuple[list, dict[str, Any]]:
    if args.demos:
        return read_demos(args.demos), {"demos": str(args.demos)}
    dataset = open_dataset(args)
    records = list(generate(dataset, args, prefix="train: "))
    info: dict[str, Any] = {"root": str(dataset.root), "split": args.split, "rho": args.rho, "limit": args.limit,
                            "max_steps": args.max_steps, "objects": args.objects, "scans": args.scans,
                            "exclude_scans": args.exclude_scans}
    world = dataset.root / "world.json"
    if world.is_file():
        info["world"] = json.loads(world.read_text(encoding="utf-8"))
    return records, info


def _command_line() -> str | None:
    """The command as typed, when run as the ``langnav`` program or as ``python -m app.cli``
    (the same program: written as ``langnav …``); None when ``main`` was called otherwise
    (tests), where ``sys.argv`` is another program's."""
    program = Path(sys.argv[0])
    is_langnav = program.name == "langnav" or (program.name == "cli.py" and program.parent.name == "app")
    return shlex.join(["langnav"] + sys.argv[1:]) if is_langnav else None


def dropped_text(manifest: dict) -> str:
    """A warning line when training steps were left out for not fitting the model's context."""
    packing = manifest["data"]["packing"]
    if not packing.get("dropped"):
        return ""
    total = packing["dropped"] + packing["steps"]
    return (f"\nwarning: {packing['dropped']} of {total} training steps were left out: longer than the model's context "
            f"({manifest['model']['context']} tokens); manifest data.packing counts them")


def _check_starting_points(args: argparse.Namespace, config: TrainConfig) -> None:
    """`CheckpointError` for a ``--base`` that is no model directory (an adapter named so), one
    whose training would not fit in memory (`check_training_memory`) or an ``--adapter`` that is
    no adapter directory: before the demonstrations are made, not after."""
    if args.base:
        base = args.base.expanduser()
        if (base / "adapter_config.json").is_file() and not (base / "config.json").is_file():
            raise CheckpointError(args.base, "a PEFT adapter, not a model directory: --base takes a Hugging Face model "
                                             "directory (e.g. the model this adapter was trained on)")
        check_training_memory(check_model_dir(base), config)
    if args.adapter:  # not an adapter, or one of another base (`_config` made sure --base is given)
        check_adapter_base(args.adapter.expanduser(), args.base.expanduser())


def check_training_memory(base: Path, config: TrainConfig) -> None:
    """A `CheckpointError` naming ``base`` when training on it would not fit in this machine's
    available memory: its weights in ``config.base_dtype`` for an adapter (the frozen base:
    `core.policy.precision.memory_problem`, which loading asks again), four times that for a full
    finetune (`core.policy.precision.finetune_memory_problem`)."""
    from core.policy.precision import available_memory, finetune_memory_problem, memory_problem

    check = memory_problem if config.trains_adapter else finetune_memory_problem
    problem = check(base, config.base_dtype, available_memory())
    if problem:
        raise CheckpointError(base, problem)


#: the options that shape the demonstrations ``train`` makes (flag, attribute): a ``--demos`` file
#: holds demonstrations made already, so with it they would change nothing
DEMO_OPTIONS = (("--data", "data"), ("--split", "split"), ("--rho", "rho"), ("--limit", "limit"),
                ("--max-steps", "max_steps"), ("--objects", "objects"), ("--scans", "scans"), ("--exclude-scans", "exclude_scans"))


def _given(args: argparse.Namespace, options: tuple[tuple[str, str], ...], defaults: dict[str, Any]) -> list[tuple[str, Any]]:
    """(flag, value) of each of ``options`` (flag, attribute) whose value differs from its default in
    ``defaults`` (attribute → the parser's default), in the order of ``options``."""
    return [(flag, getattr(args, name)) for flag, name in options if name in defaults and getattr(args, name) != defaults[name]]


def _check_demo_options_unused(args: argparse.Namespace) -> None:
    """With ``--demos``, a `ConfigError` naming the first of `DEMO_OPTIONS` given another value
    than its default (``args.demo_defaults``, set by `register`): it would be ignored silently.
    ``--seed`` also seeds training, so it stays."""
    given = _given(args, DEMO_OPTIONS, getattr(args, "demo_defaults", {}))
    if args.demos and given:
        flags = ", ".join(flag for flag, _ in given)
        raise ConfigError(given[0][0], given[0][1], f"no {flags} with --demos {args.demos}: the file holds demonstrations "
                                                    "made already (make them with 'langnav demos' and these options, or drop --demos)")


#: the options that shape a model trained from scratch (flag, attribute): a ``--base`` keeps its own
#: size and tokenizer, so with it they would change nothing
SCRATCH_OPTIONS = (("--preset", "preset"), ("--vocab-size", "vocab_size"), ("--max-token-length", "max_token_length"))


def _check_options_apply(args: argparse.Namespace) -> None:
    """A `ConfigError` naming an option the training would ignore silently: one of `SCRATCH_OPTIONS`
    given another value than its default (``args.scratch_defaults``, set by `register`) with
    ``--base``, or ``--lora-alpha`` without ``--lora`` (a full finetune or a model from scratch has
    no adapter; ``--adapter`` keeps its own alpha, `_config` says so)."""
    given = _given(args, SCRATCH_OPTIONS, getattr(args, "scratch_defaults", {}))
    if args.base and given:
        flags = ", ".join(flag for flag, _ in given)
        raise ConfigError(given[0][0], given[0][1], f"no {flags} with --base {args.base}: a model trained from scratch "
                                                    "only; the base keeps its own size and tokenizer")
    if args.lora_alpha is not None and args.lora is None and not args.adapter:
        raise ConfigError("--lora-alpha", args.lora_alpha, "LoRA's alpha: only with --base MODEL_DIR --lora RANK "
                                                           "(this trains no LoRA adapter)")


def _check_demos_outside(args: argparse.Namespace) -> None:
    """A `ConfigError` naming ``--demos`` or ``--tokenizer-demos`` for a file inside ``--out``:
    saving the new checkpoint replaces that folder and all its files, the user's demonstrations
    too. A link there to a file elsewhere is fine (only the link goes)."""
    out = args.out.expanduser().resolve()
    named = [("--demos", args.demos)] if args.demos else []
    for flag, path in named + [("--tokenizer-demos", p) for p in args.tokenizer_demos]:
        if out in path.expanduser().resolve().parents:
            raise ConfigError(flag, str(path), f"a file outside --out {args.out}: saving the new checkpoint replaces that "
                                               "folder and every file in it, this one too; move the file out of it first")


def run(args: argparse.Namespace) -> int:
    from core.training.recipe import check_out_replaceable, train_from_records

    config = _config(args)
    _check_options_apply(args)
    require_empty_dir(args.out, "--out", "pass --overwrite to replace the model there", args.overwrite)
    check_out_replaceable(args.out, config)
    _check_demos_outside(args)
    _check_demo_options_unused(args)
    if args.tokenizer_demos and config.base:
        raise ConfigError("--tokenizer-demos", [str(p) for p in args.tokenizer_demos],
                          "only when training from scratch: --base keeps the base model's tokenizer")
    _check_starting_points(args, config)
    tokenizer_records = [record for path in args.tokenizer_demos for record in read_demos(path)]
    records, info = _data_info(args)
    if args.tokenizer_demos:
        info["tokenizer_demos"] = [str(p) for p in args.tokenizer_demos]
    with progress(1, "train") as bar:
        manifest = train_from_records(records, args.out, config, info, training_reporter(bar), command=_command_line(),
                                      tokenizer_records=tokenizer_records)
    text = trained_text(args.out, manifest)
    emit(manifest, args.json, text)
    return 0


def trained_text(out: Path, manifest: dict[str, Any]) -> str:
    """What `train` prints for the checkpoint written to ``out``: its size, the optimisation's
    steps, speed and time, the whole training call's time (tokenizer, loading, packing,
    validation, saving), the adapter it trained further (if any) and the final metrics."""
    sizes, training = manifest["model"], manifest["training"]
    further = f": adapter {manifest['continued_from']['adapter']}, trained further" if manifest.get("continued_from") else ""
    trained = f", {sizes['trainable']:,} trained" if sizes["trainable"] != sizes["parameters"] else ""
    steps = f"{training['steps']} step{'' if training['steps'] == 1 else 's'}"
    return (f"wrote {out}{further} ({sizes['parameters']:,} parameters{trained}, {steps}, {training['tokens_per_s']:.0f} tokens/s, "
            f"{training['wall_s']:.0f} s of optimisation, {manifest['total_wall_s']:.0f} s with loading, validation and saving)\n"
            + "  ".join(f"{k}={v:.4f}" if isinstance(v, float) else f"{k}={v}" for k, v in manifest["metrics"].items())
            + no_validation_text(manifest) + dropped_text(manifest) + stopped_early_text(manifest))


def stopped_early_text(manifest: dict[str, Any]) -> str:
    """A warning line when ``--max-minutes`` ended the optimisation before its planned steps (the
    manifest's ``training.stopped_early``): the weights are not those the full schedule gives."""
    training = manifest["training"]
    if not training.get("stopped_early"):
        return ""
    minutes = manifest.get("config", {}).get("max_minutes")
    cap = f"--max-minutes {minutes:g}" if minutes else "--max-minutes"
    return (f"\nwarning: stopped early at {cap}: {training['steps']} of {training['planned_steps']} planned steps "
            "(manifest training.stopped_early); raise --max-minutes for the whole schedule")


def no_validation_text(manifest: dict[str, Any]) -> str:
    """Why the metrics hold no val_loss when no path was held out (too few paths for --val-fraction)."""
    val, fraction = manifest["data"].get("val"), manifest.get("config", {}).get("val_fraction")
    if not val or val.get("steps") or not fraction:
        return ""
    return (f"  (no validation: --val-fraction {fraction:g} of so few paths holds out none; give more instructions "
            "or a larger --val-fraction to measure val_loss)")
