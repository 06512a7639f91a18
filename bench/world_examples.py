"""Write the example crops of docs/world.md (docs/images/world_*.png) and print their captions.

    .venv/bin/python bench/world_examples.py [--data DIR] [--out docs/images]

``--data`` is a built default world (built into a temporary folder when omitted). For each
example kind it takes the first view (scan order, viewpoint order, view order) that fits: a true
caption naming a bed or a couch that dominates the view, a staircase seen from the stair room, a
long hallway, a kitchen, and one corrupted horizon caption of each corruption kind (the crop
shows what is really there).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from core.procgen.ledger import load_ledger  # noqa: E402
from core.procgen.render import RenderedImages  # noqa: E402
from core.procgen.sight import SightModel  # noqa: E402
from core.procgen.world import WorldConfig, build_world  # noqa: E402
from core.world import Dataset  # noqa: E402

#: example name -> (object kind that must dominate the view, or None; room type of the view, or None; caption word)
TRUE_EXAMPLES = {"bed": ("bed", None, "bed"), "couch": ("couch", None, "couch"), "staircase": (None, "stairs", "stair case"),
                 "hallway": (None, "hallway", "long hallway"), "kitchen": ("refrigerator", "kitchen", "kitchen")}
CORRUPTED = ("room_confusion", "hallucinated_object", "dropped_object", "vague")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "docs" / "images")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.data or build_world(Path(tmp) / "world", WorldConfig())
        write_examples(root, args.out)
    return 0


def write_examples(root: Path, out: Path) -> None:
    dataset, source = Dataset(root), RenderedImages(root)
    out.mkdir(parents=True, exist_ok=True)
    wanted = dict(TRUE_EXAMPLES)
    kinds = set(CORRUPTED)
    for scan in dataset.scans():
        ledger = load_ledger(root, scan)
        sight = SightModel(ledger.house)
        for vp in ledger.house.viewpoints:
            seen = sight.viewpoint_views(vp)
            for view, truth in enumerate(ledger.truths[vp.id]):
                corruption = ledger.corruption(vp.id, view)
                name = None
                if corruption is None:
                    name = next((n for n, rule in wanted.items() if _fits(rule, truth, seen[view], view, vp.role)), None)
                    if name:
                        del wanted[name]
                elif corruption.kind in kinds and view // 12 == 1 and seen[view].objects and seen[view].objects[0].share > 0.05:
                    kinds.discard(corruption.kind)
                    name = f"wrong_{corruption.kind}"
                if name:
                    source.view_image(scan, vp.id, view).save(out / f"world_{name}.png", optimize=True)
                    shown = corruption.corrupted_text if corruption else truth.true_caption
                    extra = f" (true: {corruption.true_text!r}; {corruption.kind})" if corruption else ""
                    print(f"world_{name}.png  {scan} {vp.id} view {view}: {shown!r}{extra}")
                if not wanted and not kinds:
                    return


def _fits(rule, truth, seen, view: int, role: str) -> bool:
    kind, room, word = rule
    if word not in truth.true_caption or view // 12 == 2:
        return False
    if room and truth.room_type != room:
        return False
    if kind:
        return bool(seen.objects) and seen.objects[0].kind == kind and seen.objects[0].share > 0.12
    return seen.wall_distance > 4.0 and (room != "stairs" or (seen.stairs and view // 12 == 0 and role == "room"))


if __name__ == "__main__":
    sys.exit(main())
