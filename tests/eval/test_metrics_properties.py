"""Properties of the metrics (hypothesis) on random graphs (some viewpoints excluded, some
unreachable) and random walks over them (staying in place, revisits, one viewpoint)."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from core.eval.metrics import aggregate, score_path
from core.world.graph import NavGraph, ViewpointRecord

COORDINATE = st.floats(-10, 10)


@st.composite
def walks(draw):
    """(graph, reference, path): both walks from one start, each move along an edge or in place."""
    n = draw(st.integers(1, 7))
    pairs = st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)).filter(lambda e: e[0] < e[1])
    edges = draw(st.sets(pairs))
    records = []
    for i in range(n):
        x, y, z = draw(COORDINATE), draw(COORDINATE), draw(st.floats(-2, 2))
        records.append(ViewpointRecord(f"v{i}", (1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, z, 0, 0, 0, 1), i == 0 or draw(st.booleans()),
                                       tuple((min(i, j), max(i, j)) in edges for j in range(n)), tuple(j != i for j in range(n)), 1.5))
    graph = NavGraph("s", records)
    start = draw(st.sampled_from(list(graph.viewpoints())))

    def walk(moves):
        path = [start]
        for _ in range(moves):
            path.append(draw(st.sampled_from(graph.neighbours(path[-1]) + [path[-1]])))
        return path

    return graph, walk(draw(st.integers(1, 5))), walk(draw(st.integers(0, 8)))


@settings(max_examples=200, deadline=None)
@given(walks())
def test_metrics_stay_in_range_and_order_on_random_walks(world):
    graph, reference, path = world
    metrics = score_path(graph, path, reference)
    for name in ("sr", "osr", "spl", "ndtw", "sdtw"):
        assert 0.0 <= getattr(metrics, name) <= 1.0, (name, metrics)
    assert metrics.spl <= metrics.sr <= metrics.osr and metrics.sdtw <= min(metrics.sr, metrics.ndtw)
    assert metrics.tl >= 0.0 and metrics.ne >= 0.0
    perfect = score_path(graph, reference, reference)
    assert (perfect.ne, perfect.sr) == (0.0, 1.0) and math.isclose(perfect.ndtw, 1.0)  # SPL: 1 only on a shortest reference
    summary = aggregate([metrics, perfect])
    assert summary["count"] == 2 and math.isclose(summary["sr"], (metrics.sr + 1.0) / 2)
