"""Top-down map data of a scan: viewpoints and edges in the x–y plane, split into floors.

The studio draws this map with the reference path, the predicted path and re-rollouts on top;
this module only computes plain data (no plotting library), so it is testable and reusable.

Floors: a viewpoint's floor height is its camera position's z minus its camera height. Heights
are sorted and split wherever two consecutive heights differ by more than ``FLOOR_GAP`` metres;
each run is one floor, numbered 0 (lowest) upwards. Stair viewpoints between floors fall in
whichever run they are close to (or form a small one of their own).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from core.world.graph import NavGraph

FLOOR_GAP = 1.0  # metres between floor heights that start a new floor


@dataclass(frozen=True)
class MapNode:
    """One viewpoint on the map: id, position (metres) and floor number."""

    viewpoint: str
    x: float
    y: float
    z: float
    floor: int


@dataclass(frozen=True)
class Floor:
    """One floor: its number and the range of floor heights it spans (metres)."""

    index: int
    low: float
    high: float

    @property
    def label(self) -> str:
        low = round(self.low, 1) or 0.0  # a floor a few cm below zero reads 0.0 m, not -0.0 m
        return f"floor {self.index} ({low:.1f} m)"


@dataclass(frozen=True)
class TopDownMap:
    """A scan's map: nodes by viewpoint id, undirected edges (each once), floors low to high."""

    scan: str
    nodes: dict[str, MapNode]
    edges: tuple[tuple[str, str], ...]
    floors: tuple[Floor, ...]

    def path_points(self, path: Sequence[str]) -> list[MapNode]:
        """The nodes of a viewpoint path, consecutive repeats merged (turning in place)."""
        points: list[MapNode] = []
        for viewpoint in path:
            node = self.nodes[viewpoint]
            if not points or points[-1].viewpoint != viewpoint:
                points.append(node)
        return points

    def floor_of(self, viewpoint: str) -> int:
        return self.nodes[viewpoint].floor


def floor_heights(graph: NavGraph) -> dict[str, float]:
    """Floor height (camera z minus camera height) of every viewpoint."""
    return {v: graph.position(v)[2] - graph.camera_height(v) for v in graph.viewpoints()}


def split_floors(heights: dict[str, float], gap: float = FLOOR_GAP) -> tuple[dict[str, int], tuple[Floor, ...]]:
    """Floor number of each viewpoint, and the floors, by splitting sorted heights at gaps."""
    ordered = sorted(heights.items(), key=lambda item: item[1])
    assignment: dict[str, int] = {}
    floors: list[Floor] = []
    low = previous = None
    for viewpoint, height in ordered:
        if previous is None or height - previous > gap:
            if previous is not None:
                floors.append(Floor(len(floors), low, previous))  # type: ignore[arg-type]
            low = height
        assignment[viewpoint] = len(floors)
        previous = height
    if previous is not None:
        floors.append(Floor(len(floors), low, previous))  # type: ignore[arg-type]
    return assignment, tuple(floors)


def topdown_map(graph: NavGraph, gap: float = FLOOR_GAP) -> TopDownMap:
    """The map of one scan's navigation graph."""
    assignment, floors = split_floors(floor_heights(graph), gap)
    nodes = {}
    for viewpoint in graph.viewpoints():
        x, y, z = graph.position(viewpoint)
        nodes[viewpoint] = MapNode(viewpoint, x, y, z, assignment[viewpoint])
    edges = []
    for viewpoint in nodes:
        for other in graph.neighbours(viewpoint):
            if viewpoint < other:
                edges.append((viewpoint, other))
    return TopDownMap(graph.scan, nodes, tuple(sorted(edges)), floors)
