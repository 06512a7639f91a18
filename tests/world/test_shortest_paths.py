"""`NavGraph.shortest_path` searches from a and stops at b, `distance` searches from a without
building paths: among equally short paths the first gives the one networkx's whole search from a
gives (what the teacher followed before), and the second its lengths to the last bit, on graphs
full of ties, with excluded and unreachable viewpoints."""

from __future__ import annotations

import math

import networkx as nx
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.errors import UnknownIdError
from core.world.graph import NavGraph, ViewpointRecord


@st.composite
def lattices(draw):
    """Viewpoint records on a small integer lattice (many paths of equal length), random edges
    among them, some viewpoints excluded."""
    n = draw(st.integers(2, 9))
    spots = draw(st.lists(st.tuples(st.integers(0, 2), st.integers(0, 2)), min_size=n, max_size=n, unique=True))
    pairs = st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)).filter(lambda e: e[0] < e[1])
    edges = draw(st.sets(pairs, max_size=3 * n))
    return [ViewpointRecord(f"v{i}", (1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, 0, 0, 0, 0, 1), i == 0 or draw(st.integers(0, 5)) > 0,
                            tuple((min(i, j), max(i, j)) in edges for j in range(n)), tuple(j != i for j in range(n)), 1.5)
            for i, (x, y) in enumerate(spots)]


def _path_or_error(graph: NavGraph, a: str, b: str) -> list[str] | str:
    try:
        return graph.shortest_path(a, b)
    except UnknownIdError as error:
        return str(error)


@settings(max_examples=300, deadline=None)
@given(lattices())
def test_paths_and_lengths_are_the_whole_searchs(records):
    graph = NavGraph("s", records)
    viewpoints = list(graph.viewpoints())
    for a in viewpoints:
        lengths, paths = nx.single_source_dijkstra(graph._graph, a, weight="weight")  # noqa: SLF001
        for b in viewpoints:
            expected = paths[b] if b in paths else f"scan s: viewpoint {b} is unreachable from {a}"
            assert _path_or_error(graph, a, b) == expected, (a, b)
            assert _path_or_error(graph, a, b) == expected  # its cached answer too
            assert graph.distance(a, b) == lengths.get(b, math.inf)


def test_unknown_and_unreachable_viewpoints_are_clear_errors():
    box = (1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1)
    records = [ViewpointRecord("a", box, True, (False, True, False, False), (False, True, True, True), 1.5),
               ViewpointRecord("b", box, True, (True, False, False, False), (True, False, True, True), 1.5),
               ViewpointRecord("c", box, True, (False, False, False, False), (True, True, False, True), 1.5),
               ViewpointRecord("x", box, False, (False, False, False, False), (True, True, True, False), 1.5)]
    graph = NavGraph("s", records)
    assert graph.shortest_path("a", "b") == ["a", "b"] and graph.shortest_path("a", "a") == ["a"]
    with pytest.raises(UnknownIdError, match="viewpoint c is unreachable from a"):
        graph.shortest_path("a", "c")
    for a, b in (("a", "x"), ("x", "a"), ("a", "nowhere")):
        with pytest.raises(UnknownIdError, match="unknown or excluded viewpoint"):
            graph.shortest_path(a, b)
