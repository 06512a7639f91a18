"""What identifying a model for its stored runs costs: `weights_digest` (sha256 of the whole
weights and the files beside them) against the sampled `base_fingerprint` it replaced.

    .venv/bin/python bench/bench_identity.py [--gib 1] [--repeats 20] [--json]

Times both on the shipped model (the studio's launch digests it once per process: the cached
repeat is timed too) and on a synthetic model folder holding ``--gib`` GiB of random weights,
read from the page cache (the folder is written, read once, then timed), and prints what it
measured with the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import times_ms  # noqa: E402
from core.policy.weights_identity import _digest_of, base_fingerprint, weights_digest  # noqa: E402
from core.policy.lm import default_model_dir  # noqa: E402


def _ms(function, repeats: int) -> float:
    """Median wall time of ``function()`` in milliseconds over ``repeats`` calls."""
    return statistics.median(times_ms(function, repeats, warm=False))


def _uncached_digest(folder: Path) -> str:
    _digest_of.cache_clear()
    return weights_digest(folder)


def _synthetic_model(root: Path, gib: float) -> Path:
    """A model folder of config.json and ``gib`` GiB of random safetensors bytes."""
    (root / "config.json").write_text("{}")
    with open(root / "model.safetensors", "wb") as handle:
        for _ in range(int(gib * 1024)):
            handle.write(os.urandom(1 << 20))
    return root


def measure(gib: float, repeats: int) -> dict:
    shipped = default_model_dir()
    figures = {"shipped_mb": sum(f.stat().st_size for f in shipped.iterdir() if f.is_file()) / 1e6,
               "shipped_digest_ms": _ms(lambda: _uncached_digest(shipped), repeats),
               "shipped_digest_cached_ms": _ms(lambda: weights_digest(shipped), repeats),
               "shipped_fingerprint_ms": _ms(lambda: base_fingerprint(shipped), repeats)}
    with tempfile.TemporaryDirectory() as folder:
        model = _synthetic_model(Path(folder), gib)
        _uncached_digest(model)  # into the page cache
        seconds = _ms(lambda: _uncached_digest(model), 3) / 1000
        figures.update({"synthetic_gib": gib, "synthetic_digest_s": seconds, "gib_per_s": gib / seconds,
                        "synthetic_fingerprint_ms": _ms(lambda: base_fingerprint(model), repeats)})
    figures["machine"] = {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}
    return figures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gib", type=float, default=1.0, help="size of the synthetic weights file (default 1)")
    parser.add_argument("--repeats", type=int, default=20, help="timed calls per figure (default 20)")
    parser.add_argument("--json", action="store_true", help="print JSON")
    args = parser.parse_args()
    f = measure(args.gib, args.repeats)
    if args.json:
        print(json.dumps(f, indent=2))
        return 0
    print(f"shipped model ({f['shipped_mb']:.1f} MB): weights_digest {f['shipped_digest_ms']:.1f} ms, "
          f"cached {f['shipped_digest_cached_ms']:.2f} ms; base_fingerprint {f['shipped_fingerprint_ms']:.1f} ms")
    print(f"{f['synthetic_gib']:g} GiB of weights (page cache): weights_digest {f['synthetic_digest_s']:.2f} s "
          f"({f['gib_per_s']:.2f} GiB/s); base_fingerprint {f['synthetic_fingerprint_ms']:.1f} ms")
    print(f"machine: {f['machine']['cpus']} CPUs, Python {f['machine']['python']}, {f['machine']['platform']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
