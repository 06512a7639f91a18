"""Resolving the dataset a command works on."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Iterable

from app.settings import DATA, embedded_world_dir
from core.errors import ConfigError, LangNavError, first_few
from core.world import Dataset


def add_data_arguments(parser: argparse.ArgumentParser, split_default: str = "val_seen") -> None:
    parser.add_argument("--data", default=None, help=DATA.help + f" [env {DATA.env}]")
    parser.add_argument("--split", default=split_default, help=f"annotation split (default {split_default})")


def open_dataset(args: argparse.Namespace) -> Dataset:
    """The dataset named by ``--data``, ``$LANGNAV_DATA``, or the embedded world if built."""
    root = args.data or DATA.value()
    if root:
        return Dataset(root)
    world = embedded_world_dir()
    if (world / "connectivity").is_dir():
        return Dataset(world)
    raise LangNavError(f"no dataset: pass --data DIR (R2R layout) or build the embedded world ({world}) with 'langnav world build'")


def default_world() -> Path:
    """The embedded default world, built under ``$LANGNAV_HOME`` on first use (benchmarks, scripts)."""
    from core.procgen.world import ensure_default_world

    return ensure_default_world(embedded_world_dir())


def scan_list(scans: list[str], shown: int = 3) -> str:
    """``"2 scans: a, b"`` / ``"36 scans: a, b, c, …"``: what a dataset has, for error messages."""
    return f"{len(scans)} scan(s): {first_few(scans, shown)}"


def check_scans(dataset: Dataset, scans: set[str], flag: str) -> None:
    """`ConfigError` naming ``flag`` when a scan of ``scans`` is not in ``dataset``."""
    unknown = scans - set(dataset.scans())
    if unknown:
        raise ConfigError(flag, ",".join(sorted(unknown)),
                          f"scans of {dataset.root}, which has no such scan ({scan_list(dataset.scans())})")


def scans_option(dataset: Dataset, text: str, flag: str) -> set[str]:
    """The scans a comma-separated option value names (``--scans``, ``--exclude-scans``; empty
    for ""), each checked to be one of ``dataset``'s (`check_scans`); a `ConfigError` naming
    ``flag`` for a value of commas and spaces only."""
    scans = {s.strip() for s in text.split(",") if s.strip()}
    if text.strip() and not scans:
        raise ConfigError(flag, text, "scan names separated by commas")
    check_scans(dataset, scans, flag)
    return scans


def require_empty_dir(path: Path, flag: str, hint: str, overwrite: bool = False) -> None:
    """`ConfigError` naming ``flag`` unless ``path`` is missing or an empty directory (with
    ``overwrite``: any directory); checked before any work, ``hint`` says what to do instead."""
    path = path.expanduser()
    if path.exists() and not path.is_dir():
        raise ConfigError(flag, str(path), "a directory (this is a file)")
    held = sorted(p.name for p in path.iterdir()) if path.is_dir() and not overwrite else []
    if held:
        raise ConfigError(flag, str(path), f"a new or empty directory (it holds {first_few(held)}); {hint}")


def warn_unmatchable(dataset: Dataset, scans: Iterable[str], prefix: str = "", tokenizer: Any = None) -> int:
    """Print, on stderr, a note about the captions of ``scans`` the greedy reading can never
    choose (capitals, surrounding spaces, ``</s>``, "stop", the text of one of ``tokenizer``'s
    special tokens when a model is loaded: `core.prompting.answers.unmatchable`), naming the first
    file and key; returns how many there are."""
    from core.policy.tokens import special_texts
    from core.prompting.answers import unmatchable_captions, unmatchable_note

    found = unmatchable_captions(dataset.captions, scans, special_texts(tokenizer))
    if found:
        print(prefix + unmatchable_note(found), file=sys.stderr)
    return len(found)


def require_instructions(split: str, instructions: list, dataset: Dataset, narrowed_by: str = "") -> None:
    """A `ConfigError` naming ``--split`` when no instruction is left to work on (every
    instruction filtered out by ``narrowed_by``'s option; an episodes file holding ``[]`` is
    `Dataset.episodes`' `DataError`, naming the file)."""
    if not instructions:
        raise ConfigError("--split", split, f"a split with instructions{narrowed_by} ({dataset.root} has none)")


def first_instructions(instructions: list, limit: int | None, split: str, narrowed_by: str = "", prefix: str = "") -> list:
    """The first ``limit`` of ``instructions`` (all of them when None). A ``limit`` past their
    number takes all of them and says so in one line on stderr (``"--limit 100000 is past
    val_seen's 1021 instructions: all of them"``), so a clipped run is not taken for the size asked."""
    if limit is not None and limit > len(instructions):
        print(f"{prefix}note: --limit {limit} is past {split}'s {len(instructions)} instruction"
              f"{'s' if len(instructions) > 1 else ''}{narrowed_by}: all of them", file=sys.stderr)
    return instructions[:limit]
