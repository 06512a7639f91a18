"""The shortest-path teacher (LANGNAV_FORMAT §8): also the metric oracle."""

from __future__ import annotations

from typing import Sequence

from core.world.graph import NavGraph


def teacher_viewpoint(graph: NavGraph, viewpoint: str, goal: str) -> str | None:
    """Next viewpoint on the Dijkstra shortest path to ``goal``, or None (stop) at the goal."""
    if viewpoint == goal:
        return None
    return graph.shortest_path(viewpoint, goal)[1]


def teacher_choice(graph: NavGraph, viewpoint: str, goal: str, candidate_viewpoints: Sequence[str]) -> int | None:
    """Index of the teacher's candidate among ``candidate_viewpoints``, or None for stop."""
    target = teacher_viewpoint(graph, viewpoint, goal)
    return None if target is None else list(candidate_viewpoints).index(target)
