"""World statistics of any dataset in the R2R layout (real R2R or a generated world), so that the
generator can be compared with R2R side by side (docs/benchmarks/world.md)."""

from __future__ import annotations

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


__all__ = ["format_side_by_side", "summary", "world_census"]
