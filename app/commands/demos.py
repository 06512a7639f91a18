"""``langnav demos``: write ρ demonstrations (LANGNAV_FORMAT §8) as JSONL records."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Iterator

from app.data import add_data_arguments, first_instructions, open_dataset, require_instructions, scans_option, warn_unmatchable
from app.errors import settings_as_flags
from app.output import emit, progress
from core.errors import ConfigError
from core.eval import MAX_STEPS
from core.prompting import PromptOptions
from core.training.demonstrations import DemoRecord, check_max_steps, check_rho, demonstrations, write_demos
from core.world import Dataset


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("demos", help="write teacher demonstrations with randomness rho (JSONL)")
    add_data_arguments(parser, split_default="train")
    add_demo_arguments(parser)
    parser.add_argument("--out", type=Path, required=True, help="JSONL file to write (a new file)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def add_demo_arguments(parser: argparse.ArgumentParser, training: bool = False) -> None:
    """Options shared by ``demos`` and ``train`` (``training``: the seed also seeds training)."""
    parser.add_argument("--rho", type=float, default=0.0, help="probability of a random action per step (default 0)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the random actions" + (" and of training (default 0)" if training else " (default 0)"))
    parser.add_argument("--limit", type=int, default=None, help="only the first N instructions")
    parser.add_argument("--max-steps", type=int, default=MAX_STEPS, help=f"step cap per episode (default {MAX_STEPS})")
    parser.add_argument("--objects", action="store_true", help="include object details in view descriptions")
    parser.add_argument("--scans", default="", help="only these comma-separated scans (e.g. a few houses to train on)")
    parser.add_argument("--exclude-scans", default="", help="comma-separated scans to leave out (your own unseen split); "
                                                            "not with --scans, which names every scan used")


def generate(dataset: Dataset, args: argparse.Namespace, show: bool = True, prefix: str = "demos: ") -> Iterator[DemoRecord]:
    """Records of ``args.split`` per the shared options, with a progress bar per instruction;
    notes on stderr start with ``prefix`` (the command's name)."""
    with settings_as_flags():  # named as typed (--rho, --max-steps), not as the library's fields
        check_rho(args.rho)
        check_max_steps(args.max_steps)
    if args.limit is not None and args.limit < 1:
        raise ConfigError("--limit", args.limit, "a positive number of instructions")
    instructions = _selected_instructions(dataset, args, prefix)
    if not dataset.has_goals(args.split):
        file = dataset.root / "annotations" / f"R2R_{args.split}.json"
        raise ConfigError("--split", args.split, f"a split with goals: demonstrations follow the teacher to the goal, and {file} "
                          "has none (its paths hold only the start, LANGNAV_FORMAT §1)")
    options = PromptOptions(object_details=args.objects)
    warn_unmatchable(dataset, {e.scan for e, _ in instructions})  # they would teach answers no reading can match
    with progress(len(instructions), f"demos {args.split}", enabled=show) as bar:
        for item in instructions:
            yield from demonstrations(dataset, args.split, args.rho, args.seed, args.max_steps, options, [item])
            bar.update()


def _selected_instructions(dataset: Dataset, args: argparse.Namespace, prefix: str) -> list:
    """The split's (episode, instruction index) pairs in ``--scans`` (all scans when empty) and
    outside ``--exclude-scans``, the first ``--limit`` of them (`app.data.first_instructions`: a
    limit past them says so, after ``prefix``). Each flag's scans must be the
    dataset's (`app.data.scans_option`), and the two are one or the other: with ``--scans`` every
    scan used is named, so a scan to leave out is one not listed there (named in both, it would
    be asked for and refused at once; named only in ``--exclude-scans``, it is out already). A
    `ConfigError` names the flag, also when no instruction is left."""
    scans = scans_option(dataset, args.scans, "--scans")
    excluded = scans_option(dataset, args.exclude_scans, "--exclude-scans")
    if scans and excluded:
        raise ConfigError("--exclude-scans", args.exclude_scans,
                          f"no scans to leave out with --scans {args.scans}: it names every scan used, so leave a scan "
                          "out by not listing it there")
    instructions = [(e, k) for e, k in dataset.instructions(args.split)
                    if (e.scan in scans if scans else e.scan not in excluded)]
    narrowed_by = " in --scans" if scans else " outside --exclude-scans" if excluded else ""
    require_instructions(args.split, instructions, dataset, narrowed_by)
    return first_instructions(instructions, args.limit, args.split, narrowed_by, prefix)


def run(args: argparse.Namespace) -> int:
    if args.out.expanduser().exists() and not args.overwrite:
        raise ConfigError("--out", str(args.out), "a new file (it exists; pass --overwrite to replace it)")
    dataset = open_dataset(args)
    count = write_demos(args.out, generate(dataset, args))
    emit({"records": count, "out": str(args.out), "split": args.split, "rho": args.rho, "seed": args.seed},
         args.json, f"wrote {count} records to {args.out}")
    return 0
