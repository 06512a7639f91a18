"""A floor of a house rasterised once for the renderer: room index, floor colour (finish texture,
rugs, staircase steps) and ceiling colour (white indoors, sky over the porch) per 3 cm cell.

Looking a pixel's floor point up in these grids is one numpy gather, which is what keeps a
320x240 crop within the renderer's time budget.
"""

from __future__ import annotations

import math

import numpy as np

from core.procgen.houses import House
from core.procgen.sprites import SKY, rgb

RESOLUTION = 0.03
OUTSIDE_FLOOR = (84, 96, 76)  # grass beyond the house
CEILING_RGB = (246, 246, 244)
STEP_DEPTH = 0.28
STEP_RGB = ((200, 164, 116), (118, 84, 54))
RAIL_RGB = (60, 44, 32)


class FloorRaster:
    """Grids of one floor; `lookup` maps world points to (room index, floor rgb, ceiling rgb)."""

    def __init__(self, house: House, floor: int):
        rooms = house.plan.rooms_on(floor)
        x0 = min(r.rect.x0 for r in rooms) - 1.0
        y0 = min(r.rect.y0 for r in rooms) - 1.0
        x1 = max(r.rect.x1 for r in rooms) + 1.0
        y1 = max(r.rect.y1 for r in rooms) + 1.0
        self.origin = (x0, y0)
        self.shape = (int(math.ceil((y1 - y0) / RESOLUTION)), int(math.ceil((x1 - x0) / RESOLUTION)))
        ny, nx = self.shape
        xs = x0 + (np.arange(nx) + 0.5) * RESOLUTION
        ys = y0 + (np.arange(ny) + 0.5) * RESOLUTION
        gx, gy = np.meshgrid(xs, ys)
        self.rooms = np.full(self.shape, len(rooms), dtype=np.int16)
        self.floor = np.empty(self.shape + (3,), dtype=np.float32)
        self.floor[:] = OUTSIDE_FLOOR
        self.ceiling = np.empty(self.shape + (3,), dtype=np.float32)
        self.ceiling[:] = SKY
        for index, room in enumerate(rooms):
            cells = (gx >= room.rect.x0) & (gx <= room.rect.x1) & (gy >= room.rect.y0) & (gy <= room.rect.y1)
            self.rooms[cells] = index
            self.floor[cells] = np.float32(rgb(room.finish)) * _texture(room.finish, gx[cells], gy[cells])[:, None]
            if room.kind != "porch":
                self.ceiling[cells] = CEILING_RGB
        for rug in (o for o in house.objects if o.floor == floor and o.kind == "rug"):
            _paint_rug(self.floor, gx, gy, rug)
        for flight in house.plan.flights:
            if floor in (flight.floor, flight.floor + 1):
                _paint_steps(self.floor, gx, gy, flight.footprint)

    def cells(self, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grid indices (row, column) of world points, clipped to the grid."""
        ix = np.clip(((xs - self.origin[0]) / RESOLUTION).astype(np.int32), 0, self.shape[1] - 1)
        iy = np.clip(((ys - self.origin[1]) / RESOLUTION).astype(np.int32), 0, self.shape[0] - 1)
        return iy, ix

    def room_at(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Room index (into ``plan.rooms_on(floor)``; ``len`` = outside) of each point."""
        iy, ix = self.cells(xs, ys)
        return self.rooms[iy, ix]


def _texture(finish: str, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Brightness pattern of a floor finish: boards, tiles (checker), carpet (flat)."""
    if finish == "wooden":
        return np.where((np.floor(xs * 5) % 2) == 0, 1.0, 0.88).astype(np.float32)
    if finish in ("tiled", "marble", "stone"):
        checker = (np.floor(xs * 2.5) + np.floor(ys * 2.5)) % 2
        return np.where(checker == 0, 1.0, 0.8).astype(np.float32)
    if finish == "concrete":
        return np.where((np.floor(xs * 0.5) + np.floor(ys * 0.5)) % 2 == 0, 1.0, 0.94).astype(np.float32)
    return np.ones(xs.shape, dtype=np.float32)


def _paint_rug(floor: np.ndarray, gx, gy, rug) -> None:
    half_w, half_d = (rug.w / 2, rug.d / 2) if abs(math.sin(rug.yaw)) < 0.5 else (rug.d / 2, rug.w / 2)
    inside = (np.abs(gx - rug.x) < half_w) & (np.abs(gy - rug.y) < half_d)
    border = inside & ((np.abs(gx - rug.x) > half_w - 0.12) | (np.abs(gy - rug.y) > half_d - 0.12))
    colour = np.float32(rgb(rug.colour))
    floor[inside] = colour
    floor[border] = colour * 0.6


def _paint_steps(floor: np.ndarray, gx, gy, box) -> None:
    inside = (gx >= box.x0) & (gx <= box.x1) & (gy >= box.y0) & (gy <= box.y1)
    step = (np.floor((gy - box.y0) / STEP_DEPTH) % 2).astype(int)
    floor[inside & (step == 0)] = STEP_RGB[0]
    floor[inside & (step == 1)] = STEP_RGB[1]
    rails = ((np.abs(gx - box.x0) < 0.05) | (np.abs(gx - box.x1) < 0.05)) & (gy >= box.y0) & (gy <= box.y1)
    floor[rails] = RAIL_RGB
