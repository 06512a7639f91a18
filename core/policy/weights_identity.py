"""Which weights a model folder holds, as stored runs identify them.

`weights_digest` (a sha256 of config.json, the tokenizer and generation files and every weights
file that loads) matches runs wherever the model was loaded from; `base_fingerprint` (sampled) is
the identity runs stored before digests existed were matched by, kept so that they still are.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path


def base_fingerprint(model_dir: str | Path) -> str:
    """A cheap identity of a model's weights: sha256 over config.json and, per safetensors file
    that loads (`digested_weights`: in a sharded checkpoint the shards its index names, so a stale
    shard of an earlier save beside them changes nothing; a checkpoint without one keeps the
    fingerprint it had), its size and first and last MiB (distinguishes retrained weights without
    reading 27 GB)."""
    root = Path(model_dir)
    digest = hashlib.sha256((root / "config.json").read_bytes())
    for weights in digested_weights(root):
        size = weights.stat().st_size
        digest.update(f"{weights.name}:{size}".encode())
        with weights.open("rb") as handle:
            digest.update(handle.read(1 << 20))
            handle.seek(max(0, size - (1 << 20)))
            digest.update(handle.read(1 << 20))
    return digest.hexdigest()


WEIGHTS_DIGEST_PREFIX = "sha256:"


#: files beside the weights that change what a model does with the same weights (its tokenizer, its generation defaults)
BEHAVIOUR_FILES = ("generation_config.json", "special_tokens_map.json", "tokenizer.json", "tokenizer.model",
                   "tokenizer_config.json")


def weights_digest(model_dir: str | Path, config: str = "config.json") -> str:
    """The identity stored runs are matched by wherever the model was loaded from:
    ``WEIGHTS_DIGEST_PREFIX`` and the sha256 of the name and whole content of ``config`` (an
    adapter's: adapter_config.json), of each of `BEHAVIOUR_FILES` present and of the safetensors
    files that load (`digested_weights`). It reads every weights file (on the 2-core dev machine: 5 ms for the
    shipped 4.7 MB model, 0.90 s per GiB from the page cache, so about 12 s for a 13 GB
    LLaMA-2-7B), where `base_fingerprint` samples them and so cannot tell weights apart that
    differ only inside. Within one process the files are read once while their size,
    modification and change times and inode stay the same (the studio's launch and its model
    notes ask for the same digest)."""
    root = Path(model_dir).resolve()
    beside = [root / name for name in BEHAVIOUR_FILES if (root / name).is_file()]
    files = [root / config, *beside, *digested_weights(root)]
    return _digest_of(root, tuple(_signature(f) for f in files))


def digested_weights(root: Path) -> list[Path]:
    """The safetensors files `weights_digest` reads, sorted by name: in a sharded checkpoint
    (``model.safetensors.index.json`` and no ``model.safetensors``) the shards its index names
    (`check_shard_index`, which refuses a broken index), so a stale shard of an earlier save
    beside them, which never loads, does not change the digest; else every ``*.safetensors``
    file. The index itself is not read: digests stored before stale shards were left out did not
    cover it, and a checkpoint without stale shards keeps that digest (its shards hold every tensor)."""
    from core.policy.checkpoint import SAFE_WEIGHTS, check_shard_index  # it imports this module

    if (root / SAFE_WEIGHTS[1]).is_file() and not (root / SAFE_WEIGHTS[0]).is_file():
        return sorted((root / name for name in check_shard_index(root / SAFE_WEIGHTS[1])), key=lambda p: p.name)
    return sorted(root.glob("*.safetensors"))


def _signature(path: Path) -> tuple:
    """What tells a file rewritten since: its name, size, modification time, change time (which
    an edit that puts the modification time back still moves) and inode."""
    stat = path.stat()
    return path.name, stat.st_size, stat.st_mtime_ns, stat.st_ctime_ns, stat.st_ino


@functools.lru_cache(maxsize=32)
def _digest_of(root: Path, signature: tuple) -> str:
    """`weights_digest` of ``root`` read from disk (``signature``: its files' names and stat, the cache key)."""
    digest = hashlib.sha256()
    for name, *_ in signature:
        digest.update(f"\0{name}\0".encode())
        with (root / name).open("rb") as handle:
            for block in iter(lambda: handle.read(1 << 23), b""):
                digest.update(block)
    return WEIGHTS_DIGEST_PREFIX + digest.hexdigest()


__all__ = ["BEHAVIOUR_FILES", "WEIGHTS_DIGEST_PREFIX", "base_fingerprint", "digested_weights", "weights_digest"]
