"""Sampling R2R-like paths in a house: shortest paths of 4–7 viewpoints, start–goal ≥ 5 m.

As in R2R, a path is the shortest path between its ends (so the shortest-path teacher follows
it exactly); start headings are uniform. Paths are drawn without replacement, spread over as
many different goals as possible.
"""

from __future__ import annotations

import math
import random

import networkx as nx

from core.procgen.houses import House

PATH_VIEWPOINTS = (5, 7)
SHORT_PATH_CHANCE = 0.02  # R2R has a few 4-viewpoint paths
MIN_DISTANCE = 5.0


def house_graph(house: House) -> nx.Graph:
    """The house's navigation graph (nodes = viewpoint indices, weights = 3-D distances)."""
    graph = nx.Graph()
    graph.add_nodes_from(range(len(house.viewpoints)))
    for a, b in house.edges:
        graph.add_edge(a, b, weight=math.dist(house.viewpoints[a].position, house.viewpoints[b].position))
    return graph


def sample_paths(house: House, count: int, rng: random.Random) -> list[tuple[list[str], float, float]]:
    """Up to ``count`` (viewpoint ids, heading, distance) triples with distinct (start, goal)."""
    graph = house_graph(house)
    pool: list[tuple[int, int, list[int], float]] = []
    for source in sorted(graph.nodes):
        lengths, paths = nx.single_source_dijkstra(graph, source, weight="weight")
        for target in sorted(paths):
            nodes, length = paths[target], lengths[target]
            if length < MIN_DISTANCE:
                continue
            if PATH_VIEWPOINTS[0] <= len(nodes) <= PATH_VIEWPOINTS[1] or (len(nodes) == 4 and rng.random() < SHORT_PATH_CHANCE):
                pool.append((source, target, nodes, length))
    rng.shuffle(pool)
    chosen: list[tuple[int, int, list[int], float]] = []
    used: set[tuple[int, int]] = set()
    per_goal: dict[int, int] = {}
    rounds = 0
    while len(chosen) < count:
        rounds += 1
        added = False
        for source, target, nodes, length in pool:
            if len(chosen) >= count:
                break
            if (source, target) in used or per_goal.get(target, 0) >= rounds:
                continue
            chosen.append((source, target, nodes, length))
            used.add((source, target))
            per_goal[target] = per_goal.get(target, 0) + 1
            added = True
        if not added:
            break
    ids = [v.id for v in house.viewpoints]
    return [([ids[n] for n in nodes], round(rng.uniform(0, 2 * math.pi), 3), round(length, 2))
            for _, _, nodes, length in chosen]
