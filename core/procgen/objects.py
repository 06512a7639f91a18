"""The object catalogue (what can stand in which room) and seeded placement inside rooms.

Each kind has a size, a mounting (``floor`` against a wall, ``centre`` of the room, ``hang`` on a
wall at eye height, ``ceiling``), the detector class a COCO detector would report for it (or
None when detectors have no such class, as with a fireplace), a colour and the room types it
appears in with their probabilities. Placement is rejection sampling that keeps objects apart
from each other, from doorways and from viewpoints.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from core.procgen.layout import Door, Plan, Rect, Room


@dataclass(frozen=True)
class Kind:
    """One object kind: caption noun, detector class, mounting, size (w, d, h), base height and
    the colour/material words an instance can have (the first is the most common)."""

    name: str
    coco: str | None
    mount: str
    size: tuple[float, float, float]
    base: float
    palette: tuple[str, ...]


K = Kind
CATALOGUE: dict[str, Kind] = {k.name: k for k in (
    K("bed", "bed", "floor", (1.6, 2.0, 0.6), 0.0, ('white', 'blue', 'grey')),
    K("couch", "couch", "floor", (2.0, 0.9, 0.85), 0.0, ('blue', 'grey', 'brown', 'white', 'black', 'red')),
    K("chair", "chair", "floor", (0.55, 0.55, 0.95), 0.0, ('wooden', 'black', 'white', 'blue', 'red')),
    K("dining table", "dining table", "centre", (1.6, 0.9, 0.75), 0.0, ('wooden', 'white', 'black')),
    K("coffee table", "dining table", "centre", (1.0, 0.6, 0.45), 0.0, ('wooden', 'glass', 'black')),
    K("desk", "dining table", "floor", (1.3, 0.65, 0.75), 0.0, ('black', 'wooden', 'white')),
    K("dresser", None, "floor", (1.2, 0.5, 0.9), 0.0, ('wooden', 'white')),
    K("night stand", None, "floor", (0.5, 0.45, 0.6), 0.0, ('wooden', 'white')),
    K("rug", None, "centre", (2.0, 1.5, 0.02), 0.0, ('red', 'blue', 'brown', 'grey')),
    K("potted plant", "potted plant", "floor", (0.5, 0.5, 1.1), 0.0, ('green',)),
    K("toilet", "toilet", "floor", (0.45, 0.7, 0.8), 0.0, ('white',)),
    K("sink", "sink", "floor", (0.8, 0.55, 0.9), 0.0, ('white',)),
    K("bathtub", None, "floor", (1.6, 0.75, 0.6), 0.0, ('white',)),
    K("shower", None, "floor", (0.9, 0.9, 2.1), 0.0, ('glass',)),
    K("refrigerator", "refrigerator", "floor", (0.8, 0.7, 1.8), 0.0, ('stainless steel', 'white', 'black')),
    K("oven", "oven", "floor", (0.75, 0.65, 0.9), 0.0, ('black', 'stainless steel')),
    K("counter", None, "floor", (2.2, 0.65, 0.92), 0.0, ('white', 'wooden', 'marble')),
    K("washer", None, "floor", (0.65, 0.65, 0.9), 0.0, ('white',)),
    K("dryer", None, "floor", (0.65, 0.65, 0.9), 0.0, ('white',)),
    K("piano", None, "floor", (1.5, 0.6, 1.2), 0.0, ('black', 'wooden')),
    K("bookshelf", "book", "floor", (1.0, 0.35, 1.9), 0.0, ('wooden', 'white')),
    K("fireplace", None, "floor", (1.5, 0.5, 1.2), 0.0, ('brick', 'stone')),
    K("tv", "tv", "hang", (1.2, 0.08, 0.7), 1.0, ('black',)),
    K("painting", None, "hang", (0.9, 0.04, 0.7), 1.3, ('framed', 'colorful')),
    K("mirror", None, "hang", (0.8, 0.04, 1.0), 1.1, ('large', 'round')),
    K("window", None, "hang", (1.3, 0.04, 1.2), 0.9, ('large', 'small')),
    K("clock", "clock", "hang", (0.4, 0.05, 0.4), 1.8, ('white', 'black')),
    K("chandelier", None, "ceiling", (0.8, 0.8, 0.6), 2.2, ('gold', 'crystal')),
    K("ceiling fan", None, "ceiling", (1.2, 1.2, 0.3), 2.5, ('white', 'wooden')),
    K("car", "car", "centre", (1.8, 4.2, 1.4), 0.0, ('red', 'blue', 'black', 'white')),
    K("bench", "bench", "floor", (1.4, 0.45, 0.5), 0.0, ('wooden', 'black')),
    K("vase", "vase", "floor", (0.3, 0.3, 0.5), 0.0, ('blue', 'white', 'green')),
)}

#: room type -> [(kind, probability of at least one, max count)]
PRIORS: dict[str, list[tuple[str, float, int]]] = {
    "bedroom": [("bed", 1.0, 1), ("night stand", 0.7, 2), ("dresser", 0.6, 1), ("window", 0.8, 2),
                ("painting", 0.5, 1), ("ceiling fan", 0.5, 1), ("chair", 0.3, 1), ("rug", 0.3, 1), ("tv", 0.25, 1)],
    "living room": [("couch", 1.0, 2), ("coffee table", 0.8, 1), ("tv", 0.6, 1), ("fireplace", 0.5, 1),
                    ("chair", 0.6, 2), ("rug", 0.6, 1), ("painting", 0.6, 2), ("window", 0.8, 2),
                    ("potted plant", 0.5, 1), ("piano", 0.15, 1), ("chandelier", 0.3, 1), ("bookshelf", 0.3, 1)],
    "kitchen": [("counter", 1.0, 2), ("refrigerator", 1.0, 1), ("oven", 0.9, 1), ("sink", 0.9, 1),
                ("window", 0.6, 1), ("chair", 0.3, 2), ("clock", 0.3, 1), ("potted plant", 0.2, 1)],
    "dining room": [("dining table", 1.0, 1), ("chair", 1.0, 4), ("chandelier", 0.8, 1), ("painting", 0.5, 1),
                    ("window", 0.6, 1), ("vase", 0.4, 1), ("potted plant", 0.3, 1)],
    "bathroom": [("toilet", 1.0, 1), ("sink", 1.0, 1), ("mirror", 0.9, 1), ("bathtub", 0.5, 1), ("shower", 0.5, 1)],
    "hallway": [("painting", 0.7, 3), ("mirror", 0.3, 1), ("potted plant", 0.3, 1), ("bench", 0.3, 1), ("clock", 0.2, 1)],
    "office": [("desk", 1.0, 1), ("chair", 1.0, 1), ("bookshelf", 0.8, 2), ("window", 0.7, 1), ("potted plant", 0.3, 1),
               ("painting", 0.3, 1)],
    "laundry room": [("washer", 1.0, 1), ("dryer", 1.0, 1), ("sink", 0.5, 1), ("counter", 0.3, 1)],
    "garage": [("car", 0.9, 1), ("bench", 0.4, 1), ("bookshelf", 0.4, 1)],
    "closet": [("dresser", 0.5, 1), ("mirror", 0.4, 1), ("bookshelf", 0.3, 1)],
    "stairs": [("painting", 0.5, 1), ("window", 0.4, 1), ("potted plant", 0.3, 1)],
    "porch": [("bench", 0.6, 1), ("potted plant", 0.8, 2), ("chair", 0.5, 2)],
}


@dataclass(frozen=True)
class SceneObject:
    """A placed object: centre (x, y), size along its own axes, yaw (radians), base height."""

    id: str
    kind: str
    floor: int
    room: str
    x: float
    y: float
    w: float
    d: float
    h: float
    base: float
    yaw: float
    colour: str = ""

    @property
    def info(self) -> Kind:
        return CATALOGUE[self.kind]

    @property
    def radius(self) -> float:
        """Half the larger horizontal extent (used for angular width and spacing)."""
        return max(self.w, self.d) / 2


def place_objects(rng: random.Random, plan: Plan, keep_clear: list[tuple[int, float, float]]) -> list[SceneObject]:
    """Objects for every room of a plan, sampled from `PRIORS`.

    ``keep_clear`` lists (floor, x, y) points (viewpoints) that floor objects must not cover.
    """
    objects: list[SceneObject] = []
    for room in plan.rooms:
        doors = [d for d in plan.doors if room.id in (d.a, d.b)]
        flights = [f.footprint for f in plan.flights if room.id in (f.room, f.upper_room)]
        placed: list[SceneObject] = []
        for kind_name, chance, most in PRIORS.get(room.kind, []):
            count = 0
            while count < most and rng.random() < (chance if count == 0 else chance * 0.5):
                obj = _try_place(rng, room, CATALOGUE[kind_name], placed, doors, flights, keep_clear, f"{room.id}o{len(placed)}")
                if obj is None:
                    break
                placed.append(obj)
                count += 1
        objects += placed
    return objects


def _try_place(rng, room: Room, kind: Kind, placed, doors, flights, keep_clear, oid) -> SceneObject | None:
    rect = room.rect
    w, d, h = kind.size
    if kind.mount == "floor" and kind.name == "chair" and any(p.kind == "dining table" for p in placed):
        table = next(p for p in placed if p.kind == "dining table")
        return _chair_at_table(rng, room, kind, table, placed, oid)
    for _ in range(30):
        if kind.mount in ("floor", "hang"):
            side = rng.randrange(4)
            along = rng.random()
            x, y, yaw, span = _against_wall(rect, side, along, w, d)
            if span < w + 0.2:
                continue
        elif kind.mount == "centre":
            yaw = 0.0 if (rect.width >= rect.depth) == (w >= d) else math.pi / 2
            ew, ed = (w, d) if yaw == 0.0 else (d, w)
            if rect.width < ew + 1.0 or rect.depth < ed + 1.0:
                return None
            x = rng.uniform(rect.x0 + ew / 2 + 0.5, rect.x1 - ew / 2 - 0.5)
            y = rng.uniform(rect.y0 + ed / 2 + 0.5, rect.y1 - ed / 2 - 0.5)
        else:  # ceiling
            x, y = rect.centre
            x += rng.uniform(-0.5, 0.5)
            y += rng.uniform(-0.5, 0.5)
            yaw = 0.0
        obj = SceneObject(oid, kind.name, room.floor, room.id, round(x, 3), round(y, 3), w, d, h, kind.base, round(yaw, 4),
                          _colour(rng, kind))
        if _fits(obj, placed, doors, flights, keep_clear):
            return obj
    return None


def _against_wall(rect: Rect, side: int, along: float, w: float, d: float):
    """Centre and yaw of an object of width w, depth d backed against side 0..3 (S, E, N, W).
    Yaw is the direction the object faces (into the room), as a heading (0 = +y)."""
    if side == 0:
        return rect.x0 + w / 2 + along * (rect.width - w), rect.y0 + d / 2 + 0.02, 0.0, rect.width
    if side == 2:
        return rect.x0 + w / 2 + along * (rect.width - w), rect.y1 - d / 2 - 0.02, math.pi, rect.width
    if side == 1:
        return rect.x1 - d / 2 - 0.02, rect.y0 + w / 2 + along * (rect.depth - w), 1.5 * math.pi, rect.depth
    return rect.x0 + d / 2 + 0.02, rect.y0 + w / 2 + along * (rect.depth - w), 0.5 * math.pi, rect.depth


def _chair_at_table(rng, room, kind, table, placed, oid):
    slots = [(0.0, -1), (0.0, 1), (-0.35, -1), (0.35, 1), (0.35, -1), (-0.35, 1)]
    taken = sum(1 for p in placed if p.kind == "chair")
    if taken >= len(slots):
        return None
    offset, sign = slots[taken]
    x = table.x + offset * table.w
    y = table.y + sign * (table.d / 2 + 0.35)
    yaw = math.pi if sign > 0 else 0.0
    w, d, h = kind.size
    colour = next((p.colour for p in placed if p.kind == "chair"), None) or _colour(rng, kind)
    return SceneObject(oid, kind.name, room.floor, room.id, round(x, 3), round(y, 3), w, d, h, kind.base, yaw, colour)


def _colour(rng: random.Random, kind: Kind) -> str:
    """A colour word for a new instance: the kind's first (most common) word half the time."""
    return kind.palette[0] if rng.random() < 0.5 else rng.choice(kind.palette)


def footprint(obj: SceneObject) -> Rect:
    """Axis-aligned footprint of an object (its yaw is always a multiple of 90°)."""
    across = abs(math.sin(obj.yaw)) > 0.5
    hw, hd = (obj.d / 2, obj.w / 2) if across else (obj.w / 2, obj.d / 2)
    return Rect(obj.x - hw, obj.y - hd, obj.x + hw, obj.y + hd)


def _fits(obj: SceneObject, placed, doors: list[Door], flights: list[Rect], keep_clear) -> bool:
    box = footprint(obj)
    if obj.info.mount == "ceiling":
        return not any(p.info.mount == "ceiling" for p in placed)
    if obj.info.mount == "hang":
        return all(not _overlap(box, footprint(p), 0.3) for p in placed if p.info.mount == "hang") and all(
            math.dist(obj_centre, d.centre) > 1.2 + obj.w / 2 for d in doors for obj_centre in [(obj.x, obj.y)])
    for p in placed:
        if p.info.mount in ("floor", "centre") and not (obj.kind == "rug" or p.kind == "rug") and _overlap(box, footprint(p), 0.15):
            return False
    for door in doors:
        if math.dist((obj.x, obj.y), door.centre) < 1.0 + obj.radius:
            return False
    if any(_overlap(box, f, 0.3) for f in flights):
        return False
    if obj.kind == "rug":
        return True
    return all(not box_contains(box, x, y, 0.45) for floor, x, y in keep_clear if floor == obj.floor)


def _overlap(a: Rect, b: Rect, gap: float) -> bool:
    return a.x0 < b.x1 + gap and b.x0 < a.x1 + gap and a.y0 < b.y1 + gap and b.y0 < a.y1 + gap


def box_contains(box: Rect, x: float, y: float, margin: float) -> bool:
    """Whether (x, y) lies within ``margin`` of the box."""
    return box.x0 - margin <= x <= box.x1 + margin and box.y0 - margin <= y <= box.y1 + margin
