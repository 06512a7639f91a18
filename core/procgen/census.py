"""World statistics of any dataset in the R2R layout (real R2R or a generated world), so that the
generator can be compared with R2R side by side (docs/benchmarks/world.md)."""

from __future__ import annotations

import re
import statistics
from collections import Counter
from typing import Iterable

from core.world.dataset import Dataset
from core.world.views import ROW_THRESHOLD


def summary(values: Iterable[float]) -> dict[str, float]:
    """mean, p10, median, p90, min, max of some numbers (empty → zeros)."""
    data = sorted(values)
    if not data:
        return {k: 0.0 for k in ("mean", "p10", "median", "p90", "min", "max")}
    n = len(data)
    return {"mean": round(statistics.fmean(data), 2), "p10": round(data[n // 10], 2), "median": round(data[n // 2], 2),
            "p90": round(data[(9 * n) // 10], 2), "min": round(data[0], 2), "max": round(data[-1], 2)}


def world_census(dataset: Dataset, splits: Iterable[str] | None = None, caption_scans: int | None = None) -> dict:
    """Graph, episode and caption statistics of a dataset.

    Graph: viewpoints per scan, candidates per viewpoint, edge lengths, share of edges steeper
    than ±15° (stairs). Episodes (per split): viewpoints per path, start–goal distance, words per
    instruction. Captions (first ``caption_scans`` scans, all when None): words per global caption,
    distinct captions, detector regions per view, share of candidate views sharing a caption.
    """
    scans = dataset.scans()
    sizes, degrees, lengths, steep = [], [], [], 0
    for scan in scans:
        graph = dataset.graph(scan)
        sizes.append(len(graph))
        for vp in graph.viewpoints():
            bearings = graph.bearings(vp)
            degrees.append(len(bearings))
            for b in bearings:
                if b.viewpoint > vp:
                    lengths.append(b.distance)
                    steep += abs(b.elevation) > ROW_THRESHOLD
    result = {
        "scans": len(scans),
        "viewpoints_per_scan": summary(sizes),
        "candidates_per_viewpoint": summary(degrees),
        "edge_length_m": summary(lengths),
        "steep_edge_share": round(steep / max(1, len(lengths)), 4),
        "splits": {},
    }
    for split in splits if splits is not None else dataset.splits():
        episodes = dataset.episodes(split)
        result["splits"][split] = {
            "paths": len(episodes), "scans": len({e.scan for e in episodes}),
            "instructions": sum(len(e.instructions) for e in episodes),
            "viewpoints_per_path": summary(len(e.path) for e in episodes),
            "path_length_counts": dict(sorted(Counter(len(e.path) for e in episodes).items())),
            "distance_m": summary(dataset.graph(e.scan).distance(e.start, e.goal) for e in episodes),
            "words_per_instruction": summary(len(t.split()) for e in episodes for t in e.instructions),
        }
    result["captions"] = _caption_census(dataset, scans[:caption_scans] if caption_scans else scans)
    return result


def _caption_census(dataset: Dataset, scans: list[str]) -> dict:
    words, regions, texts = [], [], Counter()
    shared = total = 0
    for scan in scans:
        captions = dataset.captions.scan(scan)
        graph = dataset.graph(scan)
        for vp, views in captions.items():
            for view in views:
                words.append(len(view.global_cap.split()))
                regions.append(len(view.dense_cap))
                texts[view.global_cap] += 1
            if vp in graph:
                seen = [views[b.view].global_cap for b in graph.bearings(vp)]
                pids = [b.view for b in graph.bearings(vp)]
                total += 1
                shared += any(seen[i] == seen[j] and pids[i] != pids[j] for i in range(len(seen)) for j in range(i))
    count = max(1, len(words))
    return {"views": len(words), "words_per_caption": summary(words), "distinct_share": round(len(texts) / count, 4),
            "regions_per_view": summary(regions), "viewpoints_with_identical_candidate_captions": round(shared / max(1, total), 4),
            "top_first_words": [w for w, _ in Counter(" ".join(t.split()[:3]) for t in texts.elements()).most_common(12)]}


_ROOM_WORDS = ("living room", "kitchen", "bathroom", "bedroom", "hallway", "dining room", "office", "laundry", "garage", "closet")
#: things an empty scanned house does not contain: a caption naming one is a hallucination
_IMPOSSIBLE = re.compile(r"\b(person|man|woman|people|cat|dog|skateboard|horse|bird|boat|train|bus|sheep|cow|elephant|"
                         r"giraffe|airplane|motorcycle|pizza|cake|umbrella)\b")
_VAGUE = re.compile(r"^(a room with|a view of|a close up|a blurry|an empty room|a white room|a room that|a corner of|a picture of|a white wall)")


def caption_error_proxies(dataset: Dataset, scans: Iterable[str]) -> dict[str, float]:
    """Lower-bound proxies of how often horizon captions are wrong, measurable without ground truth.

    ``impossible_object``: share naming something an empty house cannot hold (people, animals,
    vehicles, food); ``isolated_room_flip``: among horizon views whose two neighbouring headings
    name the same room type, the share naming another one; ``vague_opening``: share opening with a
    content-free phrase ("a view of", "a room with", "a close up", …).
    """
    texts, flips, agreeing = [], 0, 0
    for scan in scans:
        for views in dataset.captions.scan(scan).values():
            horizon = [views[12 + h].global_cap for h in range(12)]
            texts += horizon
            rooms = [next((r for r in _ROOM_WORDS if r in t), None) for t in horizon]
            for h in range(12):
                before, here, after = rooms[h - 1], rooms[h], rooms[(h + 1) % 12]
                if before and here and before == after:
                    agreeing += 1
                    flips += here != before
    count = max(1, len(texts))
    return {"views": len(texts), "impossible_object": round(sum(bool(_IMPOSSIBLE.search(t)) for t in texts) / count, 4),
            "isolated_room_flip": round(flips / max(1, agreeing), 4),
            "vague_opening": round(sum(bool(_VAGUE.search(t)) for t in texts) / count, 4)}


def format_side_by_side(left: dict, right: dict, names: tuple[str, str]) -> str:
    """A markdown table of the headline figures of two censuses."""
    rows = [("scans", lambda c: c["scans"]),
            ("viewpoints per scan (mean / median)", lambda c: _mm(c["viewpoints_per_scan"])),
            ("candidates per viewpoint (mean / median)", lambda c: _mm(c["candidates_per_viewpoint"])),
            ("edge length m (mean / median)", lambda c: _mm(c["edge_length_m"])),
            ("edges steeper than 15°", lambda c: f"{100 * c['steep_edge_share']:.1f}%"),
            ("words per caption (mean)", lambda c: c["captions"]["words_per_caption"]["mean"]),
            ("regions per view (mean)", lambda c: c["captions"]["regions_per_view"]["mean"]),
            ("distinct captions / views", lambda c: f"{100 * c['captions']['distinct_share']:.1f}%")]
    for split in sorted(set(left["splits"]) | set(right["splits"])):
        rows += [(f"{split}: paths / instructions", _split(split, lambda s: f"{s['paths']} / {s['instructions']}")),
                 (f"{split}: viewpoints per path (mean, range)",
                  _split(split, lambda s: f"{s['viewpoints_per_path']['mean']} ({s['viewpoints_per_path']['min']:.0f}–{s['viewpoints_per_path']['max']:.0f})")),
                 (f"{split}: start–goal m (mean, min)", _split(split, lambda s: f"{s['distance_m']['mean']} ({s['distance_m']['min']})")),
                 (f"{split}: words per instruction (mean)", _split(split, lambda s: s["words_per_instruction"]["mean"]))]
    lines = [f"| figure | {names[0]} | {names[1]} |", "|---|---|---|"]
    for label, get in rows:
        lines.append(f"| {label} | {_safe(get, left)} | {_safe(get, right)} |")
    return "\n".join(lines)


def _mm(s: dict) -> str:
    return f"{s['mean']} / {s['median']}"


def _split(split: str, get):
    return lambda c: get(c["splits"][split]) if split in c["splits"] else "—"


def _safe(get, census: dict) -> str:
    try:
        return str(get(census))
    except (KeyError, ZeroDivisionError):
        return "—"


__all__ = ["caption_error_proxies", "format_side_by_side", "summary", "world_census"]
