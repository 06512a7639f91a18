"""The navigation graph of one scan (LANGNAV_FORMAT §2), loaded from its connectivity file.

networkx is used inside; callers see viewpoint ids, positions and distances only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import networkx as nx

from core.errors import DataError, UnknownIdError, shown_value
from core.textfiles import read_json
from core.world.views import NeighbourBearing, candidate_order, elevation_of, heading_of

Position = tuple[float, float, float]
_CONNECTIVITY_KEYS = {"image_id", "pose", "included", "unobstructed", "visible", "height"}


@dataclass(frozen=True)
class ViewpointRecord:
    """One validated entry of a connectivity file."""

    image_id: str
    pose: tuple[float, ...]
    included: bool
    unobstructed: tuple[bool, ...]
    visible: tuple[bool, ...]
    height: float

    @property
    def position(self) -> Position:
        """The viewpoint's position ``(pose[3], pose[7], pose[11])`` in metres (z up)."""
        return (self.pose[3], self.pose[7], self.pose[11])


class NavGraph:
    """Undirected navigation graph of one scan with 3-D positions and shortest paths.

    Edges join included viewpoints whose ``unobstructed`` flag is set; weights are Euclidean
    distances. Shortest-path lengths from a source (`distance`) and the path from a to b
    (`shortest_path`) are computed once and cached.
    """

    def __init__(self, scan: str, records: list[ViewpointRecord]):
        self.scan = scan
        self._graph = nx.Graph()
        self._excluded = frozenset(record.image_id for record in records if not record.included)
        self._positions: dict[str, Position] = {}
        self._heights: dict[str, float] = {}
        for record in records:
            if record.included:
                self._graph.add_node(record.image_id)
                self._positions[record.image_id] = record.position
                self._heights[record.image_id] = record.height
        for i, record in enumerate(records):
            if not record.included:
                continue
            for j, open_ in enumerate(record.unobstructed):
                other = records[j]
                if open_ and j > i and other.included:
                    length = math.dist(record.position, other.position)
                    self._graph.add_edge(record.image_id, other.image_id, weight=length)
        self._lengths: dict[str, dict[str, float]] = {}
        self._paths: dict[tuple[str, str], list[str] | None] = {}
        self._candidates: dict[str, list[NeighbourBearing]] = {}

    def __contains__(self, viewpoint: object) -> bool:
        return viewpoint in self._positions

    def __len__(self) -> int:
        return len(self._positions)

    def is_excluded(self, viewpoint: str) -> bool:
        """Whether the connectivity file holds ``viewpoint`` with ``included: false`` (so it is not in the graph)."""
        return viewpoint in self._excluded

    def viewpoints(self) -> Iterator[str]:
        """Included viewpoint ids, in file order."""
        return iter(self._positions)

    def position(self, viewpoint: str) -> Position:
        """Position (x, y, z) of an included viewpoint."""
        self._require(viewpoint)
        return self._positions[viewpoint]

    def camera_height(self, viewpoint: str) -> float:
        """Camera height above the floor at a viewpoint (metres)."""
        self._require(viewpoint)
        return self._heights[viewpoint]

    def neighbours(self, viewpoint: str) -> list[str]:
        """Navigable neighbours of a viewpoint (adjacency order, not candidate order)."""
        self._require(viewpoint)
        return list(self._graph.neighbors(viewpoint))

    def is_edge(self, a: str, b: str) -> bool:
        """Whether a single move goes from ``a`` to ``b``."""
        return self._graph.has_edge(a, b)

    def edge_length(self, a: str, b: str) -> float:
        """Length of the edge a–b (metres); 0 for a == b."""
        if a == b:
            return 0.0
        return float(self._graph.edges[a, b]["weight"])

    def distance(self, a: str, b: str) -> float:
        """Shortest-path length from a to b (metres); ``inf`` if b is unreachable."""
        return self._lengths_from(a).get(b, math.inf)

    def shortest_path(self, a: str, b: str) -> list[str]:
        """Dijkstra shortest path from a to b (both included); raises if unreachable. Cached per
        (a, b), from networkx's search from a stopped at b (the teacher asks from every viewpoint
        it walks through: a search of the whole graph from each mostly went to waste). The search
        visits the same nodes in the same order up to b as the whole search from a, so among
        equally short paths it gives the same one."""
        self._require(a)
        if (a, b) not in self._paths:
            self._paths[a, b] = self._search_to(a, b)
        path = self._paths[a, b]
        if path is None:
            self._require(b)
            raise UnknownIdError(f"scan {self.scan}: viewpoint {b} is unreachable from {a}")
        return list(path)

    def bearings(self, viewpoint: str) -> list[NeighbourBearing]:
        """Neighbours as seen from a viewpoint, in the simulator's candidate order (cached)."""
        if viewpoint not in self._candidates:
            x, y, z = self.position(viewpoint)
            raw = []
            for other in self._graph.neighbors(viewpoint):
                ox, oy, oz = self._positions[other]
                dx, dy, dz = ox - x, oy - y, oz - z
                raw.append(NeighbourBearing(
                    other, heading_of(dx, dy), elevation_of(dx, dy, dz), math.dist((x, y, z), (ox, oy, oz))
                ))
            self._candidates[viewpoint] = candidate_order(raw)
        return list(self._candidates[viewpoint])

    def _lengths_from(self, source: str) -> dict[str, float]:
        """Shortest-path lengths from ``source`` to every viewpoint it reaches (one whole search, no paths built; cached)."""
        self._require(source)
        if source not in self._lengths:
            self._lengths[source] = nx.single_source_dijkstra_path_length(self._graph, source, weight="weight")
        return self._lengths[source]

    def _search_to(self, a: str, b: str) -> list[str] | None:
        """The shortest path from a to b by a search that stops at b; None when b is not reachable."""
        if b not in self._positions:
            return None
        try:
            return nx.single_source_dijkstra(self._graph, a, target=b, weight="weight")[1]
        except nx.NetworkXNoPath:
            return None

    def _require(self, viewpoint: str) -> None:
        if viewpoint not in self._positions:
            raise UnknownIdError(f"scan {self.scan}: unknown or excluded viewpoint {shown_value(viewpoint)}")


def load_connectivity(path: Path, scan: str) -> NavGraph:
    """Load and validate ``connectivity/{scan}_connectivity.json``.

    Raises `DataError` naming the file, the entry and the problem for: unreadable JSON, a
    non-list top level, unknown or missing keys, a pose that is not 16 finite numbers, a camera
    height that is not a finite number of metres at least 0, flag lists
    of the wrong length, duplicate ids and an asymmetric ``unobstructed`` relation.
    """
    entries = read_json(path)
    if not isinstance(entries, list):
        raise DataError(path, f"expected a list of viewpoints, got {type(entries).__name__}")
    if not entries:
        raise DataError(path, "holds no viewpoints (an empty list): a scan's graph needs its viewpoints")
    records = [_record(path, i, entry, len(entries)) for i, entry in enumerate(entries)]
    _check_unique(path, records)
    _check_symmetric(path, records)
    return NavGraph(scan, records)


def _record(path: Path, index: int, entry: Any, count: int) -> ViewpointRecord:
    """Entry ``index`` of a connectivity file of ``count`` entries, checked (`DataError` naming the key)."""
    where = f"[{index}]"
    _check_record_keys(path, where, entry)
    if not isinstance(entry["image_id"], str) or not entry["image_id"]:
        raise DataError(path, "expected a non-empty string", f"{where}.image_id")
    _check_pose(path, where, entry["pose"])
    if not isinstance(entry["included"], bool):
        raise DataError(path, "expected true or false", f"{where}.included")
    for key in ("unobstructed", "visible"):
        flags = entry[key]
        if not (isinstance(flags, list) and len(flags) == count and all(isinstance(f, bool) for f in flags)):
            raise DataError(path, f"expected a list of {count} booleans (one per entry)", f"{where}.{key}")
    _check_height(path, where, entry["height"])
    return ViewpointRecord(
        entry["image_id"], tuple(float(v) for v in entry["pose"]), entry["included"],
        tuple(entry["unobstructed"]), tuple(entry["visible"]), float(entry["height"]),
    )


def _check_record_keys(path: Path, where: str, entry: Any) -> None:
    """The entry is an object with exactly the connectivity keys."""
    if not isinstance(entry, dict):
        raise DataError(path, f"expected an object, got {type(entry).__name__}", where)
    missing = _CONNECTIVITY_KEYS - entry.keys()
    unknown = entry.keys() - _CONNECTIVITY_KEYS
    if missing:
        raise DataError(path, f"missing key(s) {sorted(missing)}", where)
    if unknown:
        raise DataError(path, f"unknown key(s) {sorted(unknown)}", where)


def _check_pose(path: Path, where: str, pose: Any) -> None:
    """The pose is 16 finite numbers (a row-major 4x4 matrix)."""
    got = _pose_problem(pose)
    if got is not None:
        raise DataError(path, f"expected 16 finite numbers (a row-major 4x4 matrix), got {got}", f"{where}.pose")


def _pose_problem(pose: Any) -> str | None:
    """What a pose that is no 16 finite numbers is (its type, its length, or its first value that
    is no finite number and where), None for a good one."""
    if not isinstance(pose, list):
        return type(pose).__name__
    if len(pose) != 16:
        return f"{len(pose)} items"
    bad = next((i for i, v in enumerate(pose) if not is_finite_number(v)), None)
    return None if bad is None else f"{pose[bad]!r} at [{bad}]"


def _check_height(path: Path, where: str, height: Any) -> None:
    """The camera's height is a finite number of metres, 0 or more."""
    if not is_finite_number(height) or height < 0:
        got = repr(height) if isinstance(height, (int, float)) and not isinstance(height, bool) else type(height).__name__
        raise DataError(path, f"expected a finite number of metres, 0 or more (the camera's height above the floor), "
                              f"got {got}", f"{where}.height")


def is_finite_number(value: Any) -> bool:
    """A JSON number that is finite (``true``/``false`` are not numbers here)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_unique(path: Path, records: list[ViewpointRecord]) -> None:
    seen: dict[str, int] = {}
    for i, record in enumerate(records):
        if record.image_id in seen:
            raise DataError(path, f"duplicate viewpoint id (also at [{seen[record.image_id]}])", f"[{i}].image_id")
        seen[record.image_id] = i


def _check_symmetric(path: Path, records: list[ViewpointRecord]) -> None:
    for i, record in enumerate(records):
        for j, flag in enumerate(record.unobstructed):
            if flag != records[j].unobstructed[i]:
                raise DataError(
                    path,
                    f"asymmetric: {record.image_id} -> {records[j].image_id} is {flag} "
                    f"but the reverse is {records[j].unobstructed[i]}",
                    f"[{i}].unobstructed[{j}]",
                )
