"""Floor plans of procedural houses: rooms, doorways, walls and staircases on a 2-D grid per floor.

A house has 1–3 floors stacked ``FLOOR_HEIGHT`` apart with the same footprint. Each floor is a
hallway strip across the footprint with rooms on both sides (the classic corridor house), every
room opening onto the hallway through a doorway and some neighbouring rooms opening onto each
other. On houses with several floors, the first slot of the south side is a stair room on every
floor, with one flight per pair of floors; the ground floor may have a porch at the hallway's
east end (the front door). Everything is a plain value derived from a seeded `random.Random`.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

FLOOR_HEIGHT = 3.0
DOOR_WIDTH = (0.9, 1.2)
_EPS = 1e-6


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle ``[x0, x1] × [y0, y1]`` (metres)."""

    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def depth(self) -> float:
        return self.y1 - self.y0

    @property
    def centre(self) -> tuple[float, float]:
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        return self.x0 + margin <= x <= self.x1 - margin and self.y0 + margin <= y <= self.y1 - margin

    def edges(self) -> list[tuple[float, float, float, float]]:
        """The four sides as segments (south, east, north, west)."""
        return [(self.x0, self.y0, self.x1, self.y0), (self.x1, self.y0, self.x1, self.y1),
                (self.x1, self.y1, self.x0, self.y1), (self.x0, self.y1, self.x0, self.y0)]


@dataclass(frozen=True)
class Room:
    """A typed room on one floor (``id`` like ``"f1r3"``)."""

    id: str
    kind: str
    floor: int
    rect: Rect
    wall: str = "white"
    finish: str = "wooden"


WALL_COLOURS = {"bathroom": ("white", "blue", "grey"), "kitchen": ("white", "yellow", "grey"),
                "bedroom": ("white", "beige", "blue", "grey"), "porch": ("brick",), "garage": ("grey", "white")}
FINISHES = {"bathroom": ("tiled",), "laundry room": ("tiled",), "kitchen": ("tiled", "wooden", "marble"),
            "bedroom": ("carpeted", "wooden"), "living room": ("wooden", "carpeted", "marble"), "dining room": ("wooden", "marble"),
            "hallway": ("wooden", "tiled", "carpeted"), "office": ("wooden", "carpeted"), "garage": ("concrete",),
            "porch": ("stone",), "stairs": ("wooden", "carpeted"), "closet": ("carpeted", "wooden")}


def finished(rng: random.Random, room: Room) -> Room:
    """The room with a wall colour and a floor finish drawn for its type (white walls half the time)."""
    walls = WALL_COLOURS.get(room.kind, ("white", "beige", "grey"))
    wall = walls[0] if rng.random() < 0.5 else rng.choice(walls)
    return Room(room.id, room.kind, room.floor, room.rect, wall, rng.choice(FINISHES.get(room.kind, ("wooden",))))


@dataclass(frozen=True)
class Door:
    """A doorway between rooms ``a`` and ``b``: a gap ``(x0, y0)–(x1, y1)`` in their shared wall."""

    floor: int
    a: str
    b: str
    x0: float
    y0: float
    x1: float
    y1: float
    front: bool = False

    @property
    def centre(self) -> tuple[float, float]:
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)


@dataclass(frozen=True)
class Flight:
    """A straight staircase from ``floor`` to ``floor + 1`` inside stair room ``room`` (and its twin
    above). It rises from ``(x, y_bottom)`` to ``(x, y_top)``; ``width`` across."""

    floor: int
    room: str
    upper_room: str
    x: float
    y_bottom: float
    y_top: float
    width: float = 1.1

    @property
    def footprint(self) -> Rect:
        lo, hi = sorted((self.y_bottom, self.y_top))
        return Rect(self.x - self.width / 2, lo, self.x + self.width / 2, hi)


@dataclass(frozen=True)
class Plan:
    """The floor plans of one house (rooms, doors, wall segments per floor, flights)."""

    floors: int
    footprint: Rect
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    walls: tuple[tuple[int, float, float, float, float], ...]  # (floor, x0, y0, x1, y1)
    flights: tuple[Flight, ...]

    def room(self, room_id: str) -> Room:
        return next(r for r in self.rooms if r.id == room_id)

    def rooms_on(self, floor: int) -> list[Room]:
        return [r for r in self.rooms if r.floor == floor]

    def room_at(self, floor: int, x: float, y: float) -> Room | None:
        """The room of a floor containing a point (first match; shared edges go to either)."""
        return next((r for r in self.rooms if r.floor == floor and r.rect.contains(x, y)), None)


GROUND_SMALL = ("bathroom", "laundry room", "closet")
GROUND_LARGE = ("living room", "kitchen", "dining room", "office")
UPPER_SMALL = ("bathroom", "closet")
UPPER_LARGE = ("bedroom", "bedroom", "office", "bedroom")


def make_plan(rng: random.Random, floors: int) -> Plan:
    """A house of ``floors`` floors (1–3) sampled from ``rng``."""
    width = round(rng.uniform(12.5, 17.5), 2)
    hall_y0 = round(rng.uniform(4.4, 5.0), 2)
    hall_y1 = round(hall_y0 + rng.uniform(1.6, 2.0), 2)
    depth = round(hall_y1 + rng.uniform(4.2, 5.0), 2)
    footprint = Rect(0.0, 0.0, width, depth)
    stair_width = round(rng.uniform(3.4, 3.9), 2) if floors > 1 else 0.0
    south_cuts = _cuts(rng, stair_width, width)
    north_cuts = _cuts(rng, 0.0, width)
    rooms: list[Room] = []
    doors: list[Door] = []
    for floor in range(floors):
        floor_rooms, floor_doors = _floor(rng, floor, floors, footprint, hall_y0, hall_y1, stair_width, south_cuts, north_cuts)
        rooms += floor_rooms
        doors += floor_doors
    flights = _flights(rooms, floors, hall_y0)
    walls = tuple(w for floor in range(floors) for w in _walls([r for r in rooms if r.floor == floor], doors, floor))
    return Plan(floors, footprint, tuple(rooms), tuple(doors), walls, tuple(flights))


def _cuts(rng: random.Random, start: float, end: float) -> list[float]:
    """x positions splitting ``[start, end]`` into room widths of 3–5.5 m."""
    cuts = [start]
    while end - cuts[-1] > 8.5:
        cuts.append(round(cuts[-1] + rng.uniform(3.0, 5.5), 2))
    rest = end - cuts[-1]
    if rest > 5.5:
        cuts.append(round(cuts[-1] + rest * rng.uniform(0.4, 0.6), 2))
    return cuts + [end]


def _floor(rng, floor, floors, footprint, hall_y0, hall_y1, stair_width, south_cuts, north_cuts):
    hall = Room(f"f{floor}r0", "hallway", floor, Rect(0.0, hall_y0, footprint.x1, hall_y1))
    rooms = [hall]
    slots = []
    if stair_width:
        rooms.append(Room(f"f{floor}r1", "stairs", floor, Rect(0.0, 0.0, stair_width, hall_y0)))
    slots += [("s", Rect(a, 0.0, b, hall_y0)) for a, b in zip(south_cuts, south_cuts[1:]) if a >= stair_width - _EPS]
    slots += [("n", Rect(a, hall_y1, b, footprint.y1)) for a, b in zip(north_cuts, north_cuts[1:])]
    kinds = _room_kinds(rng, [rect for _, rect in slots], floor)
    for (side, rect), kind in zip(slots, kinds):
        rooms.append(Room(f"f{floor}r{len(rooms)}", kind, floor, rect))
    doors = [_door(rng, floor, hall, room) for room in rooms[1:]]
    for left, right in zip(rooms[1:], rooms[2:]):
        shared = abs(left.rect.x1 - right.rect.x0) < _EPS and abs(left.rect.y0 - right.rect.y0) < _EPS
        if shared and "stairs" not in (left.kind, right.kind) and rng.random() < _side_door_chance(left.kind, right.kind):
            doors.append(_side_door(rng, floor, left, right))
    if floor == 0 and rng.random() < 0.7:
        porch = Room(f"f0r{len(rooms)}", "porch", 0, Rect(footprint.x1, hall_y0 - 1.0, footprint.x1 + rng.uniform(2.2, 3.0), hall_y1 + 1.0))
        rooms.append(porch)
        mid = (hall_y0 + hall_y1) / 2
        doors.append(Door(0, hall.id, porch.id, footprint.x1, mid - 0.55, footprint.x1, mid + 0.55, front=True))
    return [finished(rng, room) for room in rooms], doors


def _room_kinds(rng: random.Random, rects: list[Rect], floor: int) -> list[str]:
    """Room types for slots by size: small slots get small rooms, the ground floor gets the
    living room, kitchen and dining room first (and maybe a garage at the end)."""
    order = sorted(range(len(rects)), key=lambda i: (-rects[i].width * rects[i].depth, i))
    large = list(GROUND_LARGE if floor == 0 else UPPER_LARGE)
    if floor == 0:
        large = large[:3] + rng.sample(["office", "bedroom", "garage"], 2) + ["office"]
    else:
        large = rng.sample(large, len(large)) if rng.random() < 0.5 else large
    small = list(GROUND_SMALL if floor == 0 else UPPER_SMALL)
    rng.shuffle(small)
    kinds = [""] * len(rects)
    for i in order:
        is_small = rects[i].width < 3.6
        pool = small if is_small and small else large
        kinds[i] = pool.pop(0) if pool else rng.choice(["bedroom", "office", "closet"])
    return kinds


def _side_door_chance(a: str, b: str) -> float:
    pair = {a, b}
    if pair in ({"kitchen", "dining room"}, {"living room", "dining room"}, {"living room", "kitchen"}):
        return 0.9
    if pair in ({"bedroom", "bathroom"}, {"bedroom", "closet"}, {"kitchen", "laundry room"}, {"garage", "laundry room"}):
        return 0.6
    return 0.15


def _door(rng: random.Random, floor: int, hall: Room, room: Room) -> Door:
    """A doorway from a side room onto the hallway, on their shared wall."""
    width = rng.uniform(*DOOR_WIDTH) if room.kind != "garage" else 1.6
    lo, hi = room.rect.x0 + 0.4, room.rect.x1 - 0.4 - width
    x = round(rng.uniform(lo, max(lo, hi)), 2)
    y = hall.rect.y0 if room.rect.y1 <= hall.rect.y0 + _EPS else hall.rect.y1
    return Door(floor, hall.id, room.id, x, y, round(x + width, 2), y)


def _side_door(rng: random.Random, floor: int, left: Room, right: Room) -> Door:
    width = rng.uniform(*DOOR_WIDTH)
    lo, hi = left.rect.y0 + 0.5, left.rect.y1 - 0.5 - width
    y = round(rng.uniform(lo, max(lo, hi)), 2)
    return Door(floor, left.id, right.id, left.rect.x1, y, left.rect.x1, round(y + width, 2))


def _flights(rooms: list[Room], floors: int, hall_y0: float) -> list[Flight]:
    """One flight per pair of floors, alternating between the two halves of the stair room."""
    flights = []
    for floor in range(floors - 1):
        lower = next(r for r in rooms if r.floor == floor and r.kind == "stairs")
        upper = next(r for r in rooms if r.floor == floor + 1 and r.kind == "stairs")
        x = lower.rect.x0 + lower.rect.width * (0.3 if floor % 2 == 0 else 0.7)
        flights.append(Flight(floor, lower.id, upper.id, round(x, 2), round(hall_y0 - 0.75, 2), round(hall_y0 - 4.05, 2)))
    return flights


def _walls(rooms: list[Room], doors: list[Door], floor: int) -> list[tuple[int, float, float, float, float]]:
    """Every room side minus the doorway gaps on it; shared sides appear once."""
    seen: set[tuple[float, float, float, float]] = set()
    walls = []
    gaps = [d for d in doors if d.floor == floor]
    for room in rooms:
        for x0, y0, x1, y1 in room.rect.edges():
            for seg in _minus_gaps((x0, y0, x1, y1), gaps):
                key = _canonical(seg)
                if key not in seen and _length(seg) > 0.05:
                    seen.add(key)
                    walls.append((floor, *key))
    return walls


def _minus_gaps(seg, gaps):
    """A wall segment with every collinear, overlapping doorway removed (pieces in order)."""
    x0, y0, x1, y1 = seg
    horizontal = abs(y0 - y1) < _EPS
    lo, hi = sorted((x0, x1)) if horizontal else sorted((y0, y1))
    fixed = y0 if horizontal else x0
    cuts = []
    for door in gaps:
        if horizontal and abs(door.y0 - door.y1) < _EPS and abs(door.y0 - fixed) < _EPS:
            cuts.append(tuple(sorted((door.x0, door.x1))))
        elif not horizontal and abs(door.x0 - door.x1) < _EPS and abs(door.x0 - fixed) < _EPS:
            cuts.append(tuple(sorted((door.y0, door.y1))))
    pieces, start = [], lo
    for a, b in sorted(cuts):
        if b <= start or a >= hi:
            continue
        if a > start:
            pieces.append((start, a))
        start = max(start, b)
    if start < hi:
        pieces.append((start, hi))
    if horizontal:
        return [(a, fixed, b, fixed) for a, b in pieces]
    return [(fixed, a, fixed, b) for a, b in pieces]


def _canonical(seg):
    x0, y0, x1, y1 = (round(v, 4) for v in seg)
    return (x0, y0, x1, y1) if (x0, y0) <= (x1, y1) else (x1, y1, x0, y0)


def _length(seg) -> float:
    return ((seg[2] - seg[0]) ** 2 + (seg[3] - seg[1]) ** 2) ** 0.5
