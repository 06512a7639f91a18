"""``langnav world build``: generate the embedded world (or any seed/size of it) in the R2R layout;
``langnav world render``: write the picture of one view or a viewpoint's panorama strip."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from app.data import add_data_arguments, open_dataset
from app.output import emit, progress
from app.settings import embedded_world_dir, home_dir
from core.errors import ConfigError, LangNavError
from core.world.images import PANORAMA_ROW, SUFFIXES_SHOWN, open_image_source
from core.world.views import HEADING_BINS
from core.procgen.world import WorldConfig, build_world, check_target, is_built, read_manifest


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("world", help="build a procedural world, or render one of its views (build, render)")
    actions = parser.add_subparsers(dest="world_command", required=True, metavar="ACTION")
    build = actions.add_parser("build", help="generate a world in the R2R layout (plus world.json and ledger/)")
    defaults = WorldConfig()
    build.add_argument("--out", type=Path, default=None,
                       help="output directory (must be new, empty, or hold the same world; default: the embedded world's "
                            "place, $LANGNAV_HOME/world, for the default settings only)")
    build.add_argument("--seed", type=str, default=defaults.seed, help=f"random seed (default {defaults.seed})")
    build.add_argument("--scans", type=str, default=defaults.scans, help=f"number of houses (default {defaults.scans})")
    build.add_argument("--caption-error-rate", type=str, default=defaults.caption_error_rate,
                       help=f"probability that a view's caption is wrong (default {defaults.caption_error_rate})")
    build.add_argument("--force", action="store_true", help="replace the generated world --out holds (a folder of other files, "
                       "or one whose world.json is not this generator's, is always refused)")
    build.add_argument("--json", action="store_true", help="print one JSON object")
    build.set_defaults(func=run_build)
    render = actions.add_parser("render", help="write the picture of one view (or a viewpoint's panorama strip) as PNG")
    add_data_arguments(render)
    render.add_argument("--instr-id", default=None, help="take scan and viewpoint from this instruction's start (PATHID_K)")
    render.add_argument("--scan", default=None, help="scan id (with --viewpoint)")
    render.add_argument("--viewpoint", default=None, help="viewpoint id (with --scan)")
    render.add_argument("--view", type=str, default=None, help="view 0..35 (default: the panorama strip)")
    render.add_argument("--images-dir", "--images", dest="images_dir", type=Path, default=None,
                        help="a directory of per-view images, {scan}/{viewpoint}_{view}.jpg|jpeg|png|webp|tif|tiff (suffix in any case), instead of the renderer")
    render.add_argument("--out", type=Path, required=True, help="picture file to write (.png, .jpg/.jpeg or .webp: the format follows)")
    render.add_argument("--json", action="store_true", help="print one JSON object")
    render.set_defaults(func=run_render)


PICTURE_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".webp": "WEBP"}


def run_render(args: argparse.Namespace) -> int:
    """Write one view crop (``--view``) or the panorama strip of a viewpoint."""
    kind = PICTURE_FORMATS.get(args.out.suffix.lower())
    if kind is None:
        raise ConfigError("--out", str(args.out), f"a picture file ending in {', '.join(PICTURE_FORMATS)}")
    dataset = open_dataset(args)
    if args.instr_id:
        episode, _ = dataset.episode(args.split, args.instr_id)
        scan, viewpoint = episode.scan, episode.start
    elif args.scan and args.viewpoint:
        scan, viewpoint = args.scan, args.viewpoint
    else:
        raise ConfigError("--scan/--viewpoint", None, "give --instr-id, or both --scan and --viewpoint")
    dataset.graph(scan).position(viewpoint)  # unknown scan or viewpoint: a clear error
    view = None if args.view is None else _integer("--view", args.view)
    if view is not None and not 0 <= view < 36:
        raise ConfigError("--view", view, "a view index from 0 to 35")
    source = open_image_source(dataset.root, home_dir() / "cache" / "views", args.images_dir)
    image = source.panorama(scan, viewpoint) if view is None else source.view_image(scan, viewpoint, view)
    if image is None:
        if not args.images_dir:
            where = "this dataset has no images (pass --images-dir DIR)"
        elif view is None:
            first = HEADING_BINS * PANORAMA_ROW
            where = (f"{args.images_dir} lacks some of the strip's views {scan}/{viewpoint}_{first}..{first + HEADING_BINS - 1} (.jpg|jpeg|png|webp|tif|tiff) "
                     "(pass --view N for one view)")
        else:
            where = f"{args.images_dir} has no {scan}/{viewpoint}_{view} with {SUFFIXES_SHOWN}"
        raise LangNavError(f"no picture for scan {scan} viewpoint {viewpoint}{'' if view is None else f' view {view}'}: {where}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    (image.convert("RGB") if kind == "JPEG" else image).save(args.out, format=kind)  # JPEG has no alpha
    payload = {"out": str(args.out), "scan": scan, "viewpoint": viewpoint, "view": view, "size": list(image.size)}
    emit(payload, args.json, f"wrote {args.out} ({image.size[0]}x{image.size[1]})")
    return 0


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
    out = _out(args.out, config)
    check_target(out, config, args.force)
    reused = not args.force and is_built(out, config)
    started = time.perf_counter()
    with progress(config.scans, "world build", enabled=not reused) as bar:
        build_world(out, config, progress=lambda done, total: bar.update(done - bar.n), force=args.force,
                    default=is_default_world(out, config))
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


def _out(out: Path | None, config: WorldConfig) -> Path:
    """Where to build: ``--out``, else the embedded world's place (`embedded_world_dir`), which
    holds the default world only (the studio and every command without ``--data`` open it as
    that): other settings without ``--out`` are a `LangNavError`, before anything is written."""
    if out is not None:
        return out.expanduser().resolve()
    if config != WorldConfig():
        d = WorldConfig()
        raise LangNavError(f"--out DIR is needed for a world of other settings than the default (seed {d.seed}, {d.scans} "
                           f"scans, caption error rate {d.caption_error_rate}): without it the world goes to "
                           f"{embedded_world_dir()}, the embedded world's place, which holds the default world only")
    return embedded_world_dir().resolve()


def is_default_world(out: Path, config: WorldConfig) -> bool:
    """Whether a world built at ``out`` with ``config`` is the embedded default world (its
    manifest's ``default``, so `ensure_default_world`, which the studio builds it with, rebuilds it
    when a later langnav makes it outdated): the default settings at the embedded world's place."""
    return config == WorldConfig() and out == embedded_world_dir().resolve()


def _config(args: argparse.Namespace) -> WorldConfig:
    seed, scans = _integer("--seed", args.seed), _integer("--scans", args.scans)
    rate = _number("--caption-error-rate", args.caption_error_rate)
    try:
        return WorldConfig(seed=seed, scans=scans, caption_error_rate=rate)
    except ConfigError as exc:
        raise ConfigError("--" + exc.field.replace("_", "-"), exc.value, exc.expected) from None
