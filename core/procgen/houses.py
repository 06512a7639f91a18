"""A procedural house: floor plan, viewpoints 1.5–3.5 m apart, the navigation graph, objects.

Viewpoints sit on a jittered grid inside every room, one in every doorway and three on every
staircase flight (bottom, middle, top). Edges join viewpoints of the same room that are close
enough, every doorway viewpoint to the nearest viewpoints on both sides, and the flights to the
stair rooms they leave and reach. Edges never cross a wall: rooms are convex and doorway
viewpoints sit in the wall's gap.
"""

from __future__ import annotations

import hashlib
import math
import random
from dataclasses import dataclass
from functools import cached_property

from core.procgen.layout import FLOOR_HEIGHT, Plan, Rect, make_plan
from core.procgen.objects import SceneObject, place_objects

GRID_STEP = (2.0, 2.6)
ROOM_EDGE_MAX = 3.5
DOOR_LINKS = 3
EDGE_RANGE = (1.0, 3.5)
FLIGHT_MOVES = 3  # a flight is walked in three moves of about 1.5 m (41° up or down)


@dataclass(frozen=True)
class Viewpoint:
    """A panorama location: id, floor, room, plan position, ground level, camera height, role
    (``room``, ``door`` or ``stairs``)."""

    id: str
    floor: int
    room: str
    x: float
    y: float
    ground: float
    height: float
    role: str

    @property
    def position(self) -> tuple[float, float, float]:
        """Camera position (x, y, z) as written into the connectivity pose."""
        return (self.x, self.y, round(self.ground + self.height, 4))


@dataclass(frozen=True)
class House:
    """Everything generated for one scan (ground truth; only parts of it reach the dataset files)."""

    scan: str
    plan: Plan
    viewpoints: tuple[Viewpoint, ...]
    edges: tuple[tuple[int, int], ...]
    objects: tuple[SceneObject, ...]

    def viewpoint(self, vp_id: str) -> Viewpoint:
        return self.viewpoints[self.index[vp_id]]

    @cached_property
    def index(self) -> dict[str, int]:
        return {v.id: i for i, v in enumerate(self.viewpoints)}


def scan_id(seed: int, index: int) -> str:
    """An 11-character scan id (the shape of Matterport ids), derived from seed and index."""
    digest = int(hashlib.sha256(f"langnav-world:{seed}:{index}".encode()).hexdigest(), 16)
    alphabet = "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz"
    chars = []
    for _ in range(11):
        digest, r = divmod(digest, 62)
        chars.append(alphabet[r])
    return "".join(chars)


def viewpoint_id(scan: str, index: int) -> str:
    """A 32-hex-digit viewpoint id derived from the scan and the viewpoint's index."""
    return hashlib.sha256(f"{scan}:vp:{index}".encode()).hexdigest()[:32]


def make_house(seed: int, index: int) -> House:
    """House ``index`` of the world with ``seed`` (1–3 floors)."""
    scan = scan_id(seed, index)
    rng = random.Random(f"house:{seed}:{index}")
    floors = rng.choices((1, 2, 3), weights=(0.3, 0.5, 0.2))[0]
    plan = make_plan(rng, floors)
    points = _viewpoints(rng, plan)
    edges = _edges(plan, points)
    viewpoints = tuple(Viewpoint(viewpoint_id(scan, i), *p) for i, p in enumerate(points))
    clear = [(v.floor, v.x, v.y) for v in viewpoints]
    objects = tuple(place_objects(rng, plan, clear))
    return House(scan, plan, viewpoints, tuple(edges), objects)


def _viewpoints(rng: random.Random, plan: Plan) -> list[tuple]:
    """(floor, room, x, y, ground, height, role) of every viewpoint, rooms first."""
    points: list[tuple] = []
    flight_spots = [(f.floor, f.x, y) for f in plan.flights for y in (f.y_bottom, f.y_top)]
    for room in plan.rooms:
        for x, y in _grid(rng, room.rect, room.kind):
            near_flight = any(fl in (room.floor, room.floor - 1) and math.dist((x, y), (fx, fy)) < 1.3
                              for fl, fx, fy in flight_spots)
            if not near_flight:
                points.append((room.floor, room.id, x, y, room.floor * FLOOR_HEIGHT, _height(rng), "room"))
    for door in plan.doors:
        x, y = door.centre
        points.append((door.floor, door.a, round(x, 3), round(y, 3), door.floor * FLOOR_HEIGHT, _height(rng), "door"))
    for flight in plan.flights:
        base = flight.floor * FLOOR_HEIGHT
        for k in range(FLIGHT_MOVES + 1):
            share = k / FLIGHT_MOVES
            y = flight.y_bottom + share * (flight.y_top - flight.y_bottom)
            top = k == FLIGHT_MOVES
            points.append((flight.floor + top, flight.upper_room if top else flight.room, flight.x, round(y, 3),
                           round(base + share * FLOOR_HEIGHT, 4), _height(rng), "stairs"))
    return points


def _height(rng: random.Random) -> float:
    return round(rng.uniform(1.45, 1.6), 4)


def _grid(rng: random.Random, rect: Rect, kind: str) -> list[tuple[float, float]]:
    """Jittered grid points inside a room, at least 0.7 m from its walls."""
    step = rng.uniform(*GRID_STEP)
    margin = 0.7
    nx = max(1, round((rect.width - 2 * margin) / step) + 1)
    ny = max(1, round((rect.depth - 2 * margin) / step) + 1)
    if kind == "hallway":
        ny = 1
    if kind == "closet":
        nx, ny = 1, 1
    points = []
    for i in range(nx):
        for j in range(ny):
            fx = 0.5 if nx == 1 else i / (nx - 1)
            fy = 0.5 if ny == 1 else j / (ny - 1)
            x = rect.x0 + margin + fx * (rect.width - 2 * margin) + rng.uniform(-0.2, 0.2)
            y = rect.y0 + margin + fy * (rect.depth - 2 * margin) + rng.uniform(-0.2, 0.2)
            points.append((round(x, 3), round(y, 3)))
    return points


def _edges(plan: Plan, points: list[tuple]) -> list[tuple[int, int]]:
    """Undirected edges (i < j), sorted."""
    edges: set[tuple[int, int]] = set()
    rooms = [i for i, p in enumerate(points) if p[6] == "room"]
    by_room: dict[str, list[int]] = {}
    for i in rooms:
        by_room.setdefault(points[i][1], []).append(i)
    for members in by_room.values():
        for a in members:
            for b in members:
                if a < b and _dist(points, a, b) <= ROOM_EDGE_MAX:
                    edges.add((a, b))
        _connect_components(points, members, edges)
    for i, p in enumerate(points):
        if p[6] != "door":
            continue
        door = next(d for d in plan.doors if d.floor == p[0] and abs(d.centre[0] - p[2]) < 1e-3 and abs(d.centre[1] - p[3]) < 1e-3)
        for side in (door.a, door.b):
            near = sorted((_dist(points, i, j), j) for j in by_room.get(side, []))
            for length, j in near[:DOOR_LINKS]:
                if length <= EDGE_RANGE[1] or j == near[0][1]:
                    edges.add(tuple(sorted((i, j))))
    stairs = [i for i, p in enumerate(points) if p[6] == "stairs"]
    for k in range(0, len(stairs), FLIGHT_MOVES + 1):
        flight = stairs[k:k + FLIGHT_MOVES + 1]
        edges.update(zip(flight, flight[1:]))
        for end in (flight[0], flight[-1]):
            room = points[end][1]
            near = sorted((_dist(points, end, j), j) for j in by_room.get(room, []) + _doors_of(points, plan, room))
            for length, j in near[:2]:
                if length <= EDGE_RANGE[1] or j == near[0][1]:
                    edges.add(tuple(sorted((end, j))))
    return sorted(edges)


def _doors_of(points, plan: Plan, room: str) -> list[int]:
    centres = {(round(d.centre[0], 3), round(d.centre[1], 3), d.floor) for d in plan.doors if room in (d.a, d.b)}
    return [i for i, p in enumerate(points) if p[6] == "door" and (p[2], p[3], p[0]) in centres]


def _connect_components(points, members: list[int], edges: set[tuple[int, int]]) -> None:
    """Join a room's viewpoints into one component with the shortest missing links."""
    parent = {m: m for m in members}

    def find(a: int) -> int:
        while parent[a] != a:
            a = parent[a]
        return a

    for a, b in edges:
        if a in parent and b in parent:
            parent[find(a)] = find(b)
    pairs = sorted((_dist(points, a, b), a, b) for a in members for b in members if a < b)
    for _, a, b in pairs:
        if find(a) != find(b):
            parent[find(a)] = find(b)
            edges.add((a, b))


def _dist(points, a: int, b: int) -> float:
    pa, pb = points[a], points[b]
    return math.dist((pa[2], pa[3], pa[4]), (pb[2], pb[3], pb[4]))
