"""Building a whole world: houses → connectivity, captions, episodes, ledger, manifest.

`build_world(out_dir, config)` writes a dataset in the R2R layout (LANGNAV_FORMAT §1–§4, §10)
plus ``world.json`` (manifest) and ``ledger/`` (ground truth). The last houses (about one in six)
form ``val_unseen``; ``train`` and ``val_seen`` share the others with disjoint paths. The same
config gives the same bytes: every random choice comes from a string-seeded `random.Random`,
JSON is written with sorted keys and rounded floats, and nothing records time or place.
The world is written to a temporary folder beside ``out_dir`` and moved into place at the end,
so an interrupted build never leaves a half world behind.
"""

from __future__ import annotations

import hashlib
import json
import math
import random
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

from core.errors import ConfigError, LangNavError, first_few
from core.procgen.episodes import sample_paths
from core.procgen.houses import House, make_house
from core.procgen.scan_files import scan_files
from core.procgen.corruption import DEFAULT_RATE
from core.textfiles import json_text

GENERATOR = "langnav-procgen"
GENERATOR_VERSION = 1
#: `dataset_fingerprint` of the default world (WorldConfig()): frozen, the shipped model is trained on it
DEFAULT_FINGERPRINT = "b058863ede829c2de5ecd734648d14f0fabfeeb67da72272fe04a1e2e7d6340e"
DATASET_FOLDERS = ("annotations", "captions", "connectivity")
MAX_SCANS = 400
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class WorldConfig:
    """What a world is built from; validated at construction (`ConfigError` names the field).

    ``scans``: number of houses (2..400; about one in six, at least one, is val_unseen);
    ``seed``: any integer ≥ 0; ``caption_error_rate``: probability that a view's caption is
    corrupted (0..1); per-house path counts of each split.
    """

    seed: int = 0
    scans: int = 36
    caption_error_rate: float = DEFAULT_RATE
    train_paths: int = 40
    val_seen_paths: int = 4
    val_unseen_paths: int = 20

    def __post_init__(self) -> None:
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or not 0 <= self.seed < 2**63:
            raise ConfigError("seed", self.seed, "an integer from 0 to 2**63-1")
        if not isinstance(self.scans, int) or isinstance(self.scans, bool) or not 2 <= self.scans <= MAX_SCANS:
            raise ConfigError("scans", self.scans, f"an integer from 2 to {MAX_SCANS} (at least one train and one val_unseen house)")
        rate = self.caption_error_rate
        if not isinstance(rate, (int, float)) or isinstance(rate, bool) or not math.isfinite(rate) or not 0.0 <= rate <= 1.0:
            raise ConfigError("caption_error_rate", rate, "a number from 0 to 1 (probability that a view's caption is wrong)")
        for name in ("train_paths", "val_seen_paths", "val_unseen_paths"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= 500:
                raise ConfigError(name, value, "an integer from 1 to 500 (paths per house)")

    @property
    def unseen_scans(self) -> int:
        """How many of the houses (the last ones) are held out as val_unseen."""
        return max(1, round(self.scans / 6))

    def to_json(self) -> dict:
        return asdict(self)


def manifest(config: WorldConfig, scans: list[str], counts: dict[str, int], fingerprint: str, default: bool = False) -> dict:
    """The ``world.json`` manifest: generator, version, config, seed, scans, split sizes and the
    fingerprint of the dataset files."""
    return {"generator": GENERATOR, "version": GENERATOR_VERSION, "config": config.to_json(), "seed": config.seed,
            "scans": scans, "splits": counts, "fingerprint": fingerprint, "default": default}


def dataset_fingerprint(root: str | Path) -> str:
    """sha256 over the lines ``"{sha256 of file}  {relative path}\n"`` of every file under
    ``annotations/``, ``captions/`` and ``connectivity/`` sorted by path (what
    ``find annotations captions connectivity -type f | sort | xargs sha256sum | sha256sum`` prints
    in the C locale). The ledger and manifest are not part of it."""
    base = Path(root)
    files = sorted(str(p.relative_to(base)) for folder in DATASET_FOLDERS for p in (base / folder).rglob("*") if p.is_file())
    lines = "".join(f"{hashlib.sha256((base / name).read_bytes()).hexdigest()}  {name}\n" for name in files)
    return hashlib.sha256(lines.encode()).hexdigest()


def read_manifest(root: str | Path) -> dict | None:
    """The manifest of a built world, or None when ``root`` holds none (or an unreadable one)."""
    path = Path(root) / "world.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("generator") == GENERATOR else None


def build_world(out_dir: str | Path, config: WorldConfig = WorldConfig(), progress: Progress | None = None,
                force: bool = False, default: bool = False) -> Path:
    """Generate a world into ``out_dir`` and return its path.

    ``out_dir`` must be absent, empty, or already hold the identical world (same generator
    version and config); with ``force``, any generated world (a world.json of this generator),
    which is replaced. Otherwise a `LangNavError` says so: a folder of other files, or one whose
    world.json is not this generator's, is refused even with ``force`` (`check_target`). An
    identical, complete world is left as it is (no rebuild) unless ``force`` is set.
    ``progress(done, total)`` is called after each house.
    """
    out = Path(out_dir).expanduser().resolve()
    check_target(out, config, force)
    if not force and is_built(out, config):
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = out.parent / f".{out.name}.building"
    if staging.exists():
        shutil.rmtree(staging)
    for folder in ("connectivity", "annotations", "captions", "ledger"):
        (staging / folder).mkdir(parents=True)
    splits: dict[str, list[dict]] = {"train": [], "val_seen": [], "val_unseen": []}
    scans = []
    next_path_id = 1
    for index in range(config.scans):
        house = make_house(config.seed, index)
        unseen = index >= config.scans - config.unseen_scans
        episodes = _episodes(house, config, unseen, next_path_id)
        next_path_id += sum(len(v) for v in episodes.values())
        files = scan_files(house, config.seed, config.caption_error_rate, [e for v in episodes.values() for e in v])
        for folder, payload in files.items():
            _write_json(staging / folder / f"{house.scan}{'_connectivity' if folder == 'connectivity' else ''}.json", payload)
        for split, items in episodes.items():
            splits[split] += items
        scans.append(house.scan)
        if progress:
            progress(index + 1, config.scans)
    (staging / "connectivity" / "scans.txt").write_text("".join(s + "\n" for s in scans), encoding="utf-8")
    for split, items in splits.items():
        _write_json(staging / "annotations" / f"R2R_{split}.json", items)
    counts = {split: len(items) for split, items in splits.items()}
    _write_json(staging / "world.json", manifest(config, scans, counts, dataset_fingerprint(staging), default))
    if out.exists():
        shutil.rmtree(out)
    staging.rename(out)
    return out


def _episodes(house: House, config: WorldConfig, unseen: bool, first_id: int) -> dict[str, list[dict]]:
    rng = random.Random(f"paths:{config.seed}:{house.scan}")
    if unseen:
        wanted = {"val_unseen": config.val_unseen_paths}
    else:
        wanted = {"train": config.train_paths, "val_seen": config.val_seen_paths}
    picked = sample_paths(house, sum(wanted.values()), rng)
    out: dict[str, list[dict]] = {"train": [], "val_seen": [], "val_unseen": []}
    cursor = 0
    for split in ("val_seen", "val_unseen", "train"):
        take = min(wanted.get(split, 0), max(0, len(picked) - cursor))
        for path, heading, distance in picked[cursor:cursor + take]:
            out[split].append({"path_id": first_id, "scan": house.scan, "path": path, "heading": heading,
                               "instructions": [], "distance": distance})
            first_id += 1
        cursor += take
    return out


def is_built(root: Path, config: WorldConfig) -> bool:
    """Whether ``root`` already holds this world, complete (manifest of this version and config,
    a ledger, and dataset files matching the manifest's fingerprint)."""
    existing = read_manifest(root)
    if not existing or existing.get("version") != GENERATOR_VERSION or existing.get("config") != config.to_json():
        return False
    return (root / "ledger").is_dir() and existing.get("fingerprint") == dataset_fingerprint(root)


#: what `build_world` writes into a world folder: with only these, the folder may be replaced whole
WORLD_ENTRIES = frozenset({"annotations", "captions", "connectivity", "ledger", "world.json"})


def check_target(out: Path, config: WorldConfig, force: bool) -> None:
    """Refuse (`LangNavError`) an ``out`` that holds anything but nothing or this very world;
    with ``force``, anything but nothing or a generated world (a world.json of this generator, that
    `read_manifest` reads): building replaces ``out`` whole, so a folder of other files (a home
    directory, a repository), or one whose world.json we cannot confirm we wrote, is never removed."""
    if not out.exists():
        return
    if not out.is_dir():
        raise LangNavError(f"{out} exists and is not a directory: choose another --out path")
    held = sorted(p.name for p in out.iterdir())
    if not held:
        return
    existing = read_manifest(out)
    if not existing and not (out / "world.json").is_file():
        raise LangNavError(f"{out} already holds other files ({first_few(held)}), not a generated world: --force replaces only a "
                           "world; choose another --out path, or empty that folder yourself")
    others = [name for name in held if name not in WORLD_ENTRIES]
    if others:  # a world.json beside other files (a home directory that holds one): building would remove them
        raise LangNavError(f"{out} holds a world.json but also other files ({first_few(others)}), which building the world there "
                           "would remove: choose another --out path, or move them out yourself")
    if not existing:  # a world.json we cannot confirm we wrote: the folder may be anyone's
        raise LangNavError(f"{out / 'world.json'}: {manifest_problem(out / 'world.json')}, so {out} is not known to be a generated "
                           "world and is not replaced, even with --force: choose another --out path, or remove that folder yourself")
    if force or (existing.get("version") == GENERATOR_VERSION and existing.get("config") == config.to_json()):
        return
    raise LangNavError(f"{out} already holds a different generated world: pass --force to replace it, or choose another --out path")


def manifest_problem(path: Path) -> str:
    """Why the ``world.json`` at ``path``, which `read_manifest` would not take, is not one of this
    generator's: not readable, not JSON, not an object, or another ``generator``."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError
        return f"not valid JSON ({getattr(exc, 'msg', exc)})"
    if not isinstance(data, dict):
        return "not a JSON object"
    return f"generator is {data.get('generator')!r}, not {GENERATOR!r}"


def _write_json(path: Path, payload) -> None:
    path.write_text(json_text(payload, path, sort_keys=True, separators=(",", ":"), ensure_ascii=False) + "\n", encoding="utf-8")


def ensure_default_world(path: str | Path, progress: Progress | None = None) -> Path:
    """The default world at ``path``: reused when present with the current version and default
    config, rebuilt when ``path`` holds an outdated default world, built when absent. A folder
    holding anything else is left alone (`LangNavError`; for a world of other settings, one naming
    ``--data`` and ``world build --force``, the ways on)."""
    root = Path(path).expanduser()
    existing = read_manifest(root)
    config = WorldConfig()
    if existing and existing.get("version") == GENERATOR_VERSION and existing.get("config") == config.to_json():
        return root
    outdated_default = bool(existing and existing.get("default"))
    if existing and not outdated_default:  # a world of one's own there (world build --out): left as it is, said how to go on
        raise LangNavError(f"{root} holds a generated world that is not the default one (seed {existing.get('seed')}, "
                           f"{len(existing.get('scans') or ()) or '?'} scans; built with world build --out), where the "
                           f"embedded world goes: open it with --data {root}, or replace it with the default world by "
                           "`langnav world build --force`")
    return build_world(root, config, progress, force=outdated_default, default=True)
