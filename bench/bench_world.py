"""World benchmark: build time of the default world, milliseconds per rendered crop, and world
statistics of the generated world next to real R2R.

    .venv/bin/python bench/bench_world.py [--out DIR] [--r2r DIR] [--crops 360] [--caption-scans 12]

1. builds the default world (``WorldConfig()``) into ``--out`` (a temporary folder by default),
   timing the build (wall and CPU seconds) and checking its dataset fingerprint;
2. renders ``--crops`` 320x240 crops (36 views of the first viewpoints of the first scans, no disk
   cache) and reports milliseconds per crop (mean and p90), plus one panorama strip;
3. prints the census of the built world and of ``--r2r`` (default ``$LANGNAV_R2R_DIR`` or
   ``../shared/data/r2r``) side by side as a markdown table (captions of the first
   ``--caption-scans`` scans of each).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from core.procgen.census import caption_error_proxies, format_side_by_side, world_census  # noqa: E402
from core.procgen.render import RenderedImages  # noqa: E402
from core.procgen.world import DEFAULT_FINGERPRINT, WorldConfig, build_world, dataset_fingerprint  # noqa: E402
from core.world import Dataset  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="where to build (default: a temporary folder)")
    parser.add_argument("--r2r", type=Path, default=None, help="real R2R data for the side-by-side table")
    parser.add_argument("--crops", type=int, default=360, help="crops to render for the timing")
    parser.add_argument("--caption-scans", type=int, default=12, help="scans whose captions the census reads")
    args = parser.parse_args()
    print(f"machine: {platform.machine()} {os.cpu_count()} CPU(s), python {platform.python_version()}")
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / "world"
        wall, cpu = time.perf_counter(), time.process_time()
        build_world(out, WorldConfig(), force=True)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        fingerprint = dataset_fingerprint(out)
        print(f"build of the default world: {wall:.1f} s wall, {cpu:.1f} s CPU "
              f"(fingerprint {'matches' if fingerprint == DEFAULT_FINGERPRINT else 'DIFFERS: ' + fingerprint})")
        time_crops(out, args.crops)
        census_table(out, args.r2r, args.caption_scans)
    return 0


def time_crops(root: Path, count: int) -> None:
    dataset = Dataset(root)
    source = RenderedImages(root, cache_dir=None)
    timings, crops = [], 0
    for scan in dataset.scans():
        renderer = source.renderer(scan)  # the floor rasters are built once per house (not timed)
        for vp in renderer.house.viewpoints[:4]:
            for view in range(36):
                start = time.perf_counter()
                renderer.view(vp, view)
                timings.append(time.perf_counter() - start)
                crops += 1
                if crops >= count:
                    break
            if crops >= count:
                break
        if crops >= count:
            break
    timings.sort()
    mean = 1000 * sum(timings) / len(timings)
    print(f"render: {len(timings)} crops of 320x240, {mean:.1f} ms per crop (p90 {1000 * timings[(9 * len(timings)) // 10]:.1f} ms)")
    scan = dataset.scans()[0]
    vp = next(iter(dataset.graph(scan).viewpoints()))
    start = time.perf_counter()
    strip = source.panorama(scan, vp)
    print(f"panorama strip {strip.size[0]}x{strip.size[1]} (12 horizon crops, uncached): {1000 * (time.perf_counter() - start):.0f} ms")


def census_table(root: Path, r2r: Path | None, caption_scans: int) -> None:
    world = world_census(Dataset(root), caption_scans=caption_scans)
    real_root = r2r or Path(os.environ.get("LANGNAV_R2R_DIR") or Path(__file__).resolve().parents[2] / "shared" / "data" / "r2r")
    if not (real_root / "connectivity").is_dir():
        print(f"(no real R2R data at {real_root}: world statistics only)")
        real = {"scans": 0, "splits": {}, "captions": {}}
    else:
        real = world_census(Dataset(real_root), caption_scans=caption_scans)
    print()
    print(format_side_by_side(world, real, ("embedded world (default)", "real R2R (train + val_seen scans)")))
    print()
    for name, dataset in (("world", Dataset(root)), ("R2R", Dataset(real_root) if real["scans"] else None)):
        if dataset is not None:
            print(f"caption error proxies ({name}, horizon views of {caption_scans} scans): "
                  f"{caption_error_proxies(dataset, dataset.scans()[:caption_scans])}")
    print("identical captions on different candidate views (share of viewpoints): "
          f"world {world['captions']['viewpoints_with_identical_candidate_captions']:.3f}, "
          f"R2R {real.get('captions', {}).get('viewpoints_with_identical_candidate_captions', float('nan')):.3f}")


if __name__ == "__main__":
    sys.exit(main())
