"""Official R2R metrics (LANGNAV_FORMAT §9) as small pure functions over a `NavGraph`.

Sources: NE, SR, OSR, TL from Anderson et al., "Vision-and-Language Navigation", CVPR 2018;
SPL from Anderson et al., "On Evaluation of Embodied Navigation Agents", 2018;
nDTW and SDTW from Ilharco et al., "General Evaluation for Instruction Conditioned Navigation
using Dynamic Time Warping", 2019. All distances are shortest-path lengths on the graph.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Iterable, Sequence

from core.errors import NoGoalError
from core.world.graph import NavGraph

SUCCESS_DISTANCE = 3.0
METRIC_NAMES = ("ne", "sr", "osr", "spl", "tl", "ndtw", "sdtw")


def navigation_error(graph: NavGraph, final: str, goal: str) -> float:
    """NE: shortest-path distance from the final viewpoint to the goal (metres)."""
    return graph.distance(final, goal)


def is_success(error: float, threshold: float = SUCCESS_DISTANCE) -> bool:
    """SR's criterion: strictly closer than the threshold (3.0 m)."""
    return error < threshold


def oracle_success(graph: NavGraph, path: Sequence[str], goal: str, threshold: float = SUCCESS_DISTANCE) -> bool:
    """OSR's criterion: some visited viewpoint lies strictly within the threshold of the goal."""
    return min(graph.distance(v, goal) for v in path) < threshold


def trajectory_length(graph: NavGraph, path: Sequence[str]) -> float:
    """TL: sum of the distances between consecutive trajectory entries (repeats add 0)."""
    return sum(graph.distance(a, b) for a, b in zip(path, path[1:]))


def spl(success: bool, shortest: float, length: float) -> float:
    """SPL term ``S · ℓ / max(p, ℓ)`` for one episode (1.0 for a successful zero-length task)."""
    if not success:
        return 0.0
    longest = max(length, shortest)
    return 1.0 if longest == 0 else shortest / longest


def dtw(graph: NavGraph, path: Sequence[str], reference: Sequence[str]) -> float:
    """Dynamic-time-warping cost between two viewpoint sequences with graph distances."""
    n, m = len(path), len(reference)
    cost = [[math.inf] * (m + 1) for _ in range(n + 1)]
    cost[0][0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            step = graph.distance(path[i - 1], reference[j - 1])
            cost[i][j] = step + min(cost[i - 1][j], cost[i][j - 1], cost[i - 1][j - 1])
    return cost[n][m]


def ndtw(graph: NavGraph, path: Sequence[str], reference: Sequence[str], threshold: float = SUCCESS_DISTANCE) -> float:
    """nDTW = exp(−DTW(path, reference) / (|reference| · threshold)); consecutive repeats in
    ``path`` (turning in place) are merged first, as they are not moves."""
    return math.exp(-dtw(graph, dedupe(path), reference) / (len(reference) * threshold))


def dedupe(path: Sequence[str]) -> list[str]:
    """Consecutive duplicates removed."""
    return [v for i, v in enumerate(path) if i == 0 or v != path[i - 1]]


@dataclass(frozen=True)
class EpisodeMetrics:
    """All metrics of one trajectory against its reference path."""

    ne: float
    sr: float
    osr: float
    spl: float
    tl: float
    ndtw: float
    sdtw: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def score_path(graph: NavGraph, path: Sequence[str], reference: Sequence[str]) -> EpisodeMetrics:
    """Metrics of a visited viewpoint sequence ``path`` against the reference path; a reference
    of the start alone (no goal: R2R's test split) is a `NoGoalError`, not a perfect score."""
    if len(reference) < 2:
        raise NoGoalError(f"the reference path {list(reference)} holds only the start viewpoint: no goal to score against "
                          "(LANGNAV_FORMAT §1: test has no goals)")
    goal = reference[-1]
    error = navigation_error(graph, path[-1], goal)
    success = is_success(error)
    length = trajectory_length(graph, path)
    fidelity = ndtw(graph, path, reference)
    return EpisodeMetrics(
        ne=error, sr=float(success), osr=float(oracle_success(graph, path, goal)),
        spl=spl(success, graph.distance(reference[0], goal), length), tl=length,
        ndtw=fidelity, sdtw=fidelity if success else 0.0,
    )


def aggregate(metrics: Iterable[EpisodeMetrics]) -> dict[str, float]:
    """Means of every metric plus ``count``; an empty input gives count 0 and no means."""
    items = list(metrics)
    summary: dict[str, float] = {"count": len(items)}
    for name in METRIC_NAMES:
        if items:
            summary[name] = sum(getattr(m, name) for m in items) / len(items)
    return summary
