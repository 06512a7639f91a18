"""``langnav world build``: generate the embedded world (or any seed/size of it) in the R2R layout."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from app.output import emit, progress
from core.errors import ConfigError
from core.procgen.world import WorldConfig, build_world, check_target, is_built, read_manifest


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("world", help="build the embedded procedural world")
    actions = parser.add_subparsers(dest="world_command", required=True, metavar="ACTION")
    build = actions.add_parser("build", help="generate a world in the R2R layout (plus world.json and ledger/)")
    defaults = WorldConfig()
    build.add_argument("--out", type=Path, required=True, help="output directory (must be new, empty, or hold the same world)")
    build.add_argument("--seed", type=str, default=defaults.seed, help=f"random seed (default {defaults.seed})")
    build.add_argument("--scans", type=str, default=defaults.scans, help=f"number of houses (default {defaults.scans})")
    build.add_argument("--caption-error-rate", type=str, default=defaults.caption_error_rate,
                       help=f"probability that a view's caption is wrong (default {defaults.caption_error_rate})")
    build.add_argument("--force", action="store_true", help="replace whatever --out holds")
    build.add_argument("--json", action="store_true", help="print one JSON object")
    build.set_defaults(func=run_build)


def _integer(flag: str, text: str) -> int:
    try:
        return int(str(text))
    except ValueError:
        raise ConfigError(flag, text, "an integer") from None


def _number(flag: str, text: str) -> float:
    try:
        return float(str(text))
    except ValueError:
        raise ConfigError(flag, text, "a number from 0 to 1") from None


def run_build(args: argparse.Namespace) -> int:
    config = _config(args)
    out = args.out.expanduser().resolve()
    check_target(out, config, args.force)
    reused = not args.force and is_built(out, config)
    started = time.perf_counter()
    with progress(config.scans, "world build", enabled=not reused) as bar:
        build_world(out, config, progress=lambda done, total: bar.update(done - bar.n), force=args.force)
    seconds = time.perf_counter() - started
    manifest = read_manifest(out) or {}
    splits = manifest.get("splits", {})
    payload = {"out": str(out), "config": config.to_json(), "splits": splits, "seconds": round(seconds, 2),
               "reused": reused, "fingerprint": manifest.get("fingerprint")}
    head = f"already built (same version and config): {out}" if reused else f"built {config.scans} houses in {seconds:.1f} s: {out}"
    lines = [head]
    lines += [f"{split:>12}  {count} paths ({3 * count} instructions)" for split, count in splits.items()]
    emit(payload, args.json, "\n".join(lines))
    return 0


def _config(args: argparse.Namespace) -> WorldConfig:
    seed, scans = _integer("--seed", args.seed), _integer("--scans", args.scans)
    rate = _number("--caption-error-rate", args.caption_error_rate)
    try:
        return WorldConfig(seed=seed, scans=scans, caption_error_rate=rate)
    except ConfigError as exc:
        raise ConfigError("--" + exc.field.replace("_", "-"), exc.value, exc.expected) from None
