"""What each of a viewpoint's 36 views actually sees: the room of the visible area, the objects in
the field of view and range (with their boxes in a 640x480 frame), doorways and stairs.

The camera follows the 36-view convention (``core.world.views``): 30° heading steps, elevations
−30°/0°/+30°, a 60° vertical field of view and a 4:3 frame (so about 75° horizontally). Walls
block sight; doorway gaps do not. Computed with numpy, once per viewpoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.procgen.houses import House, Viewpoint
from core.procgen.layout import FLOOR_HEIGHT

FRAME_W, FRAME_H = 640, 480
VFOV = math.radians(60.0)
FOCAL = (FRAME_H / 2) / math.tan(VFOV / 2)
HFOV_HALF = math.atan((FRAME_W / 2) / FOCAL)
MAX_RANGE = 9.0
_RAY_STEP_DEG = 5
_SAMPLE_STEP = 0.25


@dataclass(frozen=True)
class SeenObject:
    """An object as one view sees it: its id and kind, distance (m), box in 640x480 pixels and the
    share of the frame it covers."""

    id: str
    kind: str
    distance: float
    box: tuple[int, int, int, int]
    share: float
    colour: str = ""
    room: str = ""


@dataclass(frozen=True)
class ViewContent:
    """The truth of one view: the room type most of the visible area belongs to (and its room id),
    other room types seen through doorways, the objects seen (largest share first), whether a
    doorway or a staircase is in view, and the distance to the wall straight ahead."""

    room: str
    room_id: str
    beyond: tuple[str, ...]
    objects: tuple[SeenObject, ...]
    doorway: bool
    stairs: bool
    wall_distance: float
    wall: str = "white"
    finish: str = "wooden"


def wall_array(house: House, floor: int) -> np.ndarray:
    """Wall segments of one floor as an (n, 4) array ``x0 y0 x1 y1``."""
    walls = [w[1:] for w in house.plan.walls if w[0] == floor]
    return np.array(walls, dtype=np.float64).reshape(-1, 4)


def ray_hits(origin: tuple[float, float], headings: np.ndarray, walls: np.ndarray, max_range: float = MAX_RANGE) -> np.ndarray:
    """Distance along each heading (0 = +y, clockwise) to the first wall, capped at ``max_range``."""
    ox, oy = origin
    dx, dy = np.sin(headings)[:, None], np.cos(headings)[:, None]
    x0, y0, x1, y1 = (walls[:, i][None, :] for i in range(4))
    ex, ey = x1 - x0, y1 - y0
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((x0 - ox) * ey - (y0 - oy) * ex) / denom
        s = ((x0 - ox) * dy - (y0 - oy) * dx) / denom
    hit = (np.abs(denom) > 1e-9) & (t > 1e-6) & (s >= 0) & (s <= 1)
    t = np.where(hit, t, np.inf)
    return np.minimum(t.min(axis=1) if t.shape[1] else np.full(len(headings), np.inf), max_range)


def segment_blocked(origin: tuple[float, float], targets: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """For each target point (n, 2), whether the segment from ``origin`` crosses a wall."""
    if not len(walls) or not len(targets):
        return np.zeros(len(targets), dtype=bool)
    ox, oy = origin
    dx, dy = (targets[:, 0] - ox)[:, None], (targets[:, 1] - oy)[:, None]
    x0, y0, x1, y1 = (walls[:, i][None, :] for i in range(4))
    ex, ey = x1 - x0, y1 - y0
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((x0 - ox) * ey - (y0 - oy) * ex) / denom
        s = ((x0 - ox) * dy - (y0 - oy) * dx) / denom
    crossing = (np.abs(denom) > 1e-9) & (t > 1e-6) & (t < 1 - 1e-3) & (s >= 0) & (s <= 1)
    return crossing.any(axis=1)


class SightModel:
    """Per-house cache of wall arrays and room lookups; `viewpoint_views` gives 36 `ViewContent`."""

    def __init__(self, house: House):
        self.house = house
        self._walls = {f: wall_array(house, f) for f in range(house.plan.floors)}
        self._rooms = {f: house.plan.rooms_on(f) for f in range(house.plan.floors)}
        self._room_boxes = {f: np.array([[r.rect.x0, r.rect.y0, r.rect.x1, r.rect.y1] for r in rooms])
                            for f, rooms in self._rooms.items()}

    def floor_of(self, vp: Viewpoint) -> int:
        """The floor whose geometry surrounds a viewpoint (a mid-flight viewpoint: the lower one)."""
        return min(int(vp.ground // FLOOR_HEIGHT + 1e-6), self.house.plan.floors - 1)

    def viewpoint_views(self, vp: Viewpoint) -> list[ViewContent]:
        """The 36 views of a viewpoint, index = heading bin + 12 * row."""
        floor = self.floor_of(vp)
        walls = self._walls[floor]
        headings = np.radians(np.arange(0, 360, _RAY_STEP_DEG, dtype=np.float64))
        hits = ray_hits((vp.x, vp.y), headings, walls)
        room_weights = self._room_weights(vp, floor, headings, hits)
        objects = self._visible_objects(vp, floor, walls)
        doors = self._door_bearings(vp, floor, walls)
        flights = self._flight_bearings(vp, floor, walls)
        cam_z = vp.ground + vp.height - floor * FLOOR_HEIGHT
        rooms = self._rooms[floor]
        per_bin = [self._heading_facts(hbin, headings, hits, room_weights, rooms, objects, doors, flights) for hbin in range(12)]
        views = []
        for row in range(3):
            elevation = math.radians(30.0 * (row - 1))
            for hbin, (main, beyond, candidates, doorway, stairs, ahead) in enumerate(per_bin):
                centre = math.radians(30.0 * hbin)
                seen = tuple(sorted((o for o in (_project(obj, centre, elevation, cam_z) for obj in candidates) if o),
                                    key=lambda o: (-o.share, o.id)))
                views.append(ViewContent(main.kind, main.id, beyond, seen, doorway and row < 2, stairs and row < 2,
                                         ahead, main.wall, main.finish))
        return views  # built row by row: index = heading bin + 12 * row

    @staticmethod
    def _heading_facts(hbin, headings, hits, room_weights, rooms, objects, doors, flights):
        """What does not depend on the elevation row: main room, rooms beyond, objects within
        the horizontal field of view, doorway / stairs in view, wall distance ahead."""
        centre = math.radians(30.0 * hbin)
        rel = np.abs((headings - centre + math.pi) % (2 * math.pi) - math.pi)
        weights = room_weights[rel <= HFOV_HALF].sum(axis=0)
        order = np.argsort(-weights, kind="stable")
        main = rooms[int(order[0])]
        total = weights.sum()
        beyond = tuple(dict.fromkeys(rooms[int(i)].kind for i in order[1:]
                                     if weights[i] > 0.12 * total and rooms[int(i)].kind != main.kind))
        candidates = [item for item in objects if abs(_wrap(item[2] - centre)) <= HFOV_HALF + math.atan2(item[0].radius, item[1])]
        doorway = any(abs(_wrap(b - centre)) < HFOV_HALF * 0.8 for b in doors)
        stairs = any(abs(_wrap(b - centre)) < HFOV_HALF for b in flights)
        return main, beyond, candidates, doorway, stairs, round(float(hits[(hbin * 30) // _RAY_STEP_DEG]), 2)

    def _room_weights(self, vp, floor, headings, hits) -> np.ndarray:
        """(rays, rooms): how many samples along each ray fall in each room of the floor."""
        steps = np.arange(_SAMPLE_STEP, MAX_RANGE, _SAMPLE_STEP)
        dist = steps[None, :]
        valid = dist < hits[:, None]
        xs = vp.x + np.sin(headings)[:, None] * dist
        ys = vp.y + np.cos(headings)[:, None] * dist
        boxes = self._room_boxes[floor]
        inside = ((xs[..., None] >= boxes[:, 0]) & (xs[..., None] <= boxes[:, 2])
                  & (ys[..., None] >= boxes[:, 1]) & (ys[..., None] <= boxes[:, 3]))
        first = inside & (np.cumsum(inside, axis=2) == 1)
        return (first & valid[..., None]).sum(axis=1).astype(np.float64)

    def _visible_objects(self, vp, floor, walls):
        objs = [o for o in self.house.objects if o.floor == floor]
        if not objs:
            return []
        centres = np.array([[o.x, o.y] for o in objs])
        dist = np.hypot(centres[:, 0] - vp.x, centres[:, 1] - vp.y)
        blocked = segment_blocked((vp.x, vp.y), centres, walls)
        keep = (~blocked) & (dist < MAX_RANGE) & (dist > 0.2)
        kinds = {r.id: r.kind for r in self._rooms[floor]}
        return [(o, float(dist[i]), math.atan2(o.x - vp.x, o.y - vp.y) % (2 * math.pi), kinds.get(o.room, ""))
                for i, o in enumerate(objs) if keep[i]]

    def _door_bearings(self, vp, floor, walls) -> list[float]:
        doors = [d for d in self.house.plan.doors if d.floor == floor]
        out = []
        for d in doors:
            cx, cy = d.centre
            dist = math.hypot(cx - vp.x, cy - vp.y)
            if 0.6 < dist < 6.0 and not segment_blocked((vp.x, vp.y), np.array([[cx, cy]]), walls)[0]:
                out.append(math.atan2(cx - vp.x, cy - vp.y) % (2 * math.pi))
        return out

    def _flight_bearings(self, vp, floor, walls) -> list[float]:
        """Bearings of the visible parts of staircases (bottom, middle, top) within 6 m."""
        out = []
        for f in self.house.plan.flights:
            if floor in (f.floor, f.floor + 1):
                for y in (f.y_bottom, (f.y_bottom + f.y_top) / 2, f.y_top):
                    dist = math.hypot(f.x - vp.x, y - vp.y)
                    if 0.5 < dist < 6.0 and not segment_blocked((vp.x, vp.y), np.array([[f.x, y]]), walls)[0]:
                        out.append(math.atan2(f.x - vp.x, y - vp.y) % (2 * math.pi))
        return out


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _project(item, centre: float, elevation: float, cam_z: float) -> SeenObject | None:
    """The object's box in a 640x480 view looking at (centre heading, elevation), or None."""
    obj, dist, bearing, room_kind = item
    rel = _wrap(bearing - centre)
    half = math.atan2(obj.radius, dist)
    if abs(rel) - half > HFOV_HALF:
        return None
    lo = math.atan2(obj.base - cam_z, dist) - elevation
    hi = math.atan2(obj.base + max(obj.h, 0.05) - cam_z, dist) - elevation
    if obj.kind == "rug":
        near = max(dist - obj.radius, 0.3)
        lo, hi = math.atan2(-cam_z, near) - elevation, math.atan2(-cam_z, dist + obj.radius) - elevation
    if hi < -VFOV / 2 or lo > VFOV / 2:
        return None
    x1 = FRAME_W / 2 + FOCAL * math.tan(max(rel - half, -HFOV_HALF))
    x2 = FRAME_W / 2 + FOCAL * math.tan(min(rel + half, HFOV_HALF))
    y1 = FRAME_H / 2 - FOCAL * math.tan(min(hi, VFOV / 2))
    y2 = FRAME_H / 2 - FOCAL * math.tan(max(lo, -VFOV / 2))
    box = (max(0, int(x1)), max(0, int(y1)), min(FRAME_W - 1, int(x2)), min(FRAME_H - 1, int(y2)))
    share = (box[2] - box[0]) * (box[3] - box[1]) / (FRAME_W * FRAME_H)
    if share < 0.004:
        return None
    return SeenObject(obj.id, obj.kind, round(dist, 2), box, round(share, 4), obj.colour, room_kind)
