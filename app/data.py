"""Resolving the dataset a command works on."""

from __future__ import annotations

import argparse

from app.settings import DATA, embedded_world_dir
from core.errors import LangNavError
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
    raise LangNavError(f"no dataset: pass --data DIR (R2R layout) or build the embedded world with 'langnav world build --out {world}'")


def scan_list(scans: list[str], shown: int = 3) -> str:
    """``"2 scans: a, b"`` / ``"36 scans: a, b, c, …"``: what a dataset has, for error messages."""
    more = ", …" if len(scans) > shown else ""
    return f"{len(scans)} scan(s): {', '.join(scans[:shown])}{more}"
