"""First-person view crops of generated worlds: numpy ray casting on each floor's 2-D plan.

`render_view(house, viewpoint, view)` draws one of the 36 views (30° heading steps, −30°/0°/+30°
elevation, 60° vertical field of view, 4:3) the way the captions were derived (`core.procgen.sight`):
per image column a ray finds the nearest wall (doorway gaps let it through, their lintels are
drawn); rows above and below the wall show ceiling and floor, textured by the room's finish
(boards, tiles, carpet), with staircases as steps and rugs on the floor; objects are sprites
(`core.procgen.sprites`) depth-tested against the walls per column. Elevation is a vertical
shear of the image (the classic ray-caster's look up/down), so vertical edges stay vertical.

`RenderedImages(dataset_root, cache_dir)` is the `core.world.images.ImageSource` of a generated
world: it reads the houses from ``ledger/`` and caches PNG crops and panorama strips on disk.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image

from core.errors import UnknownIdError
from core.procgen.houses import House, Viewpoint
from core.procgen.layout import FLOOR_HEIGHT
from core.procgen.sight import HFOV_HALF, VFOV, SightModel, wall_array
from core.procgen.raster import RAIL_RGB, FloorRaster
from core.procgen.sprites import COLOURS, SHAPES, palette, rgb
from core.world.images import HEADING_BINS, PANORAMA_ROW, check_view, join_strip

RENDER_VERSION = 1
SIZE = (320, 240)
CEILING = 2.7
DOOR_TOP = 2.1
_FAR = 30.0
VISUAL_HEIGHT = {"bed": 1.05}  # drawn with its headboard (the caption geometry uses the mattress)


class Camera:
    """Column headings and row slopes of one view of a viewpoint."""

    def __init__(self, vp: Viewpoint, floor: int, view: int, size: tuple[int, int]):
        width, height = size
        self.width, self.height = width, height
        self.x, self.y = vp.x, vp.y
        self.z = float(np.clip(vp.ground + vp.height - floor * FLOOR_HEIGHT, 0.4, CEILING - 0.25))
        self.heading = math.radians(30.0 * (view % HEADING_BINS))
        pitch = math.radians(30.0 * (view // HEADING_BINS - 1))
        offsets = np.arctan((2 * (np.arange(width) + 0.5) / width - 1) * math.tan(HFOV_HALF))
        self.angles = self.heading + offsets  # (W,) column headings
        self.sin, self.cos = np.sin(self.angles), np.cos(self.angles)
        self.cos_off = np.cos(offsets)
        self.focal = (height / 2) / math.tan(VFOV / 2)
        self.tan_pitch = math.tan(pitch)
        rows = np.arange(height) + 0.5
        self.slopes = self.tan_pitch + (height / 2 - rows) / self.focal  # (H,) tangent of each row's centre

    def row_of(self, slope):
        """Image row coordinate (pixel r spans [r, r + 1)) where a slope (rise / depth) appears."""
        return self.height / 2 - (slope - self.tan_pitch) * self.focal

    def column_of(self, heading: float) -> float:
        rel = (heading - self.heading + math.pi) % (2 * math.pi) - math.pi
        return self.width / 2 * (1 + math.tan(rel) / math.tan(HFOV_HALF)) if abs(rel) < math.pi / 2 else math.inf


def _hits(cam: Camera, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column: distance along the ray to the nearest segment and that segment's index."""
    if not len(segments):
        return np.full(cam.width, _FAR), np.zeros(cam.width, dtype=int)
    dx, dy = np.sin(cam.angles)[:, None], np.cos(cam.angles)[:, None]
    x0, y0, x1, y1 = (segments[:, i][None, :] for i in range(4))
    ex, ey = x1 - x0, y1 - y0
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((x0 - cam.x) * ey - (y0 - cam.y) * ex) / denom
        s = ((x0 - cam.x) * dy - (y0 - cam.y) * dx) / denom
    t = np.where((np.abs(denom) > 1e-9) & (t > 1e-4) & (s >= 0) & (s <= 1), t, np.inf)
    index = t.argmin(axis=1)
    dist = t[np.arange(cam.width), index]
    return np.minimum(dist, _FAR), index


class Renderer:
    """Renders the views of one house (plan arrays prepared once)."""

    def __init__(self, house: House, size: tuple[int, int] = SIZE):
        self.house = house
        self.size = size
        self.sight = SightModel(house)
        self.floors = {}
        for floor in range(house.plan.floors):
            rooms = house.plan.rooms_on(floor)
            doors = [d for d in house.plan.doors if d.floor == floor]
            self.floors[floor] = {
                "walls": wall_array(house, floor),
                "doors": np.array([[d.x0, d.y0, d.x1, d.y1] for d in doors], dtype=np.float64).reshape(-1, 4),
                "raster": FloorRaster(house, floor),
                "wall_rgb": np.array([rgb(r.wall) for r in rooms] + [(120, 120, 120)], dtype=np.float32),
                "objects": [o for o in house.objects if o.floor == floor and o.kind != "rug"] + _railing_posts(house, floor),
            }

    def view(self, vp: Viewpoint, view: int) -> Image.Image:
        """One 4:3 crop (``self.size``) of a viewpoint's view."""
        floor = self.sight.floor_of(vp)
        geo = self.floors[floor]
        cam = Camera(vp, floor, view, self.size)
        wall_dist, wall_index = _hits(cam, geo["walls"])
        perp = wall_dist * cam.cos_off  # (W,) perpendicular depth of the wall per column
        image = np.empty((cam.height, cam.width, 3), dtype=np.float32)
        wall = self._walls(cam, geo, image, wall_dist, wall_index, perp)
        self._floor_and_ceiling(cam, geo, image, ~wall)
        self._lintels(cam, geo, image, wall_dist, perp)
        self._sprites(cam, geo, image, perp)
        return Image.fromarray(np.clip(image, 0, 255).astype(np.uint8), "RGB")

    def _floor_and_ceiling(self, cam: Camera, geo, image: np.ndarray, open_: np.ndarray) -> None:
        """Pixels not covered by a wall are floor (rows looking down) or ceiling (rows looking
        up): looked up in the floor's raster where the pixel's ray meets that plane; fogged."""
        rows, cols = np.nonzero(open_)
        slopes = cam.slopes[rows]
        down = slopes < 0
        with np.errstate(divide="ignore"):
            depth = np.where(down, -cam.z / np.minimum(slopes, -1e-9), (CEILING - cam.z) / np.maximum(slopes, 1e-9))
        depth = np.minimum(depth, _FAR)  # perpendicular depth per pixel
        along = depth / cam.cos_off[cols]
        raster = geo["raster"]
        iy, ix = raster.cells(cam.x + cam.sin[cols] * along, cam.y + cam.cos[cols] * along)
        colour = np.where(down[:, None], raster.floor[iy, ix], raster.ceiling[iy, ix])
        image[rows, cols] = colour * (0.55 + 0.45 / (1.0 + 0.05 * depth))[:, None]

    def _walls(self, cam: Camera, geo, image, wall_dist, wall_index, perp) -> np.ndarray:
        """Paint the walls hit per column (coloured by the room in front, shaded by depth and
        orientation, with a skirting board); returns the (H, W) mask of wall pixels."""
        top = cam.row_of((CEILING - cam.z) / np.maximum(perp, 1e-3))
        bottom = cam.row_of(-cam.z / np.maximum(perp, 1e-3))
        rows = np.arange(cam.height)[:, None] + 0.5
        mask = (rows >= top[None, :]) & (rows < bottom[None, :]) & (wall_dist[None, :] < _FAR)
        hx = cam.x + cam.sin * (wall_dist - 0.05)
        hy = cam.y + cam.cos * (wall_dist - 0.05)
        colour = geo["wall_rgb"][geo["raster"].room_at(hx, hy)]  # (W, 3)
        walls = geo["walls"]
        if len(walls):
            seg = walls[wall_index]
            vertical = np.abs(seg[:, 0] - seg[:, 2]) < 1e-6
            colour = colour * np.where(vertical, 0.86, 1.0)[:, None]
        colour = colour * (0.55 + 0.45 / (1.0 + 0.08 * perp))[:, None]
        rr, cc = np.nonzero(mask)
        skirting = rr + 0.5 >= bottom[cc] - np.maximum(2.0, 0.1 * (bottom[cc] - top[cc]))
        image[rr, cc] = colour[cc] * np.where(skirting, 0.75, 1.0)[:, None]
        return mask

    def _lintels(self, cam: Camera, geo, image, wall_dist, perp) -> None:
        """The wall above a doorway the ray passes through (and its frame)."""
        door_dist, _ = _hits(cam, geo["doors"])
        through = door_dist < wall_dist
        if not through.any():
            return
        dperp = door_dist * cam.cos_off
        top = cam.row_of((CEILING - cam.z) / np.maximum(dperp, 1e-3))
        low = cam.row_of((DOOR_TOP - cam.z) / np.maximum(dperp, 1e-3))
        rows = np.arange(cam.height)[:, None] + 0.5
        mask = through[None, :] & (rows >= top[None, :]) & (rows < low[None, :])
        shade = 0.55 + 0.45 / (1.0 + 0.08 * dperp)
        colour = np.float32([226, 222, 214])[None, :] * shade[:, None]  # (W, 3)
        image[mask] = np.broadcast_to(colour[None], image.shape)[mask]
        edges = through & ~np.roll(through, 1) | through & ~np.roll(through, -1)
        frame = edges[None, :] & (rows >= top[None, :]) & (rows < cam.row_of(-cam.z / np.maximum(dperp, 1e-3))[None, :])
        image[frame] = (110, 80, 56)

    def _sprites(self, cam: Camera, geo, image, perp) -> None:
        items = []
        for obj in geo["objects"]:
            dx, dy = obj.x - cam.x, obj.y - cam.y
            heading = math.atan2(dx, dy)
            rel = (heading - cam.heading + math.pi) % (2 * math.pi) - math.pi
            depth = math.hypot(dx, dy) * math.cos(rel)
            if depth < 0.25 or abs(rel) > HFOV_HALF + 0.6:
                continue
            items.append((depth, obj, heading))
        for depth, obj, heading in sorted(items, key=lambda item: -item[0]):
            self._sprite(cam, image, perp, obj, depth, heading)

    def _sprite(self, cam: Camera, image, perp, obj, depth, heading) -> None:
        centre = cam.column_of(heading)
        if not math.isfinite(centre):
            return
        if isinstance(obj, Post):
            self._post(cam, image, perp, obj, depth, centre)
            return
        if obj.info.mount == "hang":
            depth = depth - 0.03
        half = cam.width / 2 / math.tan(HFOV_HALF) * obj.radius / depth
        if obj.info.mount == "hang":
            half = cam.width / 2 / math.tan(HFOV_HALF) * (obj.w / 2) / depth
        top = float(cam.row_of((obj.base + VISUAL_HEIGHT.get(obj.kind, obj.h) - cam.z) / depth))
        bottom = float(cam.row_of((obj.base - cam.z) / depth))
        x0, x1 = int(max(0, math.floor(centre - half))), int(min(cam.width, math.ceil(centre + half)))
        y0, y1 = int(max(0, math.floor(top))), int(min(cam.height, math.ceil(bottom)))
        if x1 <= x0 or y1 <= y0:
            return
        u = ((np.arange(x0, x1) + 0.5 - (centre - half)) / (2 * half))[None, :]
        v = ((np.arange(y0, y1) + 0.5 - top) / max(bottom - top, 1e-6))[:, None]
        paint = SHAPES[obj.kind](np.broadcast_to(u, (y1 - y0, x1 - x0)), np.broadcast_to(v, (y1 - y0, x1 - x0)))
        visible = (paint >= 0) & (depth < perp[x0:x1] + (0.2 if obj.info.mount == "hang" else 0.0))[None, :]
        if not visible.any():
            return
        colours = palette(obj.kind, obj.colour) * (0.6 + 0.4 / (1.0 + 0.06 * depth))
        region = image[y0:y1, x0:x1]
        region[visible] = colours[paint[visible]]


    @staticmethod
    def _post(cam: Camera, image, perp, post: "Post", depth: float, centre: float) -> None:
        """A staircase railing post: a dark vertical bar, depth-tested per column."""
        half = max(1.0, cam.width / 2 / math.tan(HFOV_HALF) * 0.03 / depth)
        top = float(cam.row_of((post.base + post.h - cam.z) / depth))
        bottom = float(cam.row_of((post.base - cam.z) / depth))
        x0, x1 = int(max(0, centre - half)), int(min(cam.width, centre + half + 1))
        y0, y1 = int(max(0, top)), int(min(cam.height, bottom))
        if x1 > x0 and y1 > y0:
            front = depth < perp[x0:x1]
            image[y0:y1, x0:x1][:, front] = RAIL_RGB


class Post:
    """A railing post of a staircase (drawn by the renderer; not an object of the scene)."""

    kind = "post"

    def __init__(self, x: float, y: float, base: float, h: float = 0.95):
        self.x, self.y, self.base, self.h = x, y, base, h


def _railing_posts(house: House, floor: int) -> list[Post]:
    """Posts every 0.4 m along both sides of each flight, rising with the steps on the flight's
    lower floor and standing around the stairwell on its upper floor."""
    posts = []
    for flight in house.plan.flights:
        if floor not in (flight.floor, flight.floor + 1):
            continue
        box = flight.footprint
        count = max(2, int((box.y1 - box.y0) / 0.4) + 1)
        for k in range(count):
            share = k / (count - 1)
            y = flight.y_bottom + share * (flight.y_top - flight.y_bottom)
            base = share * FLOOR_HEIGHT if floor == flight.floor else 0.0
            for x in (box.x0, box.x1):
                posts.append(Post(x, y, min(base, CEILING - 1.0)))
    return posts


class RenderedImages:
    """The image source of a generated world: renders from ``{dataset_root}/ledger`` and caches
    PNGs under ``cache_dir/v{RENDER_VERSION}/{scan}/`` (no cache when ``cache_dir`` is None)."""

    def __init__(self, dataset_root: str | Path, cache_dir: str | Path | None = None, size: tuple[int, int] = SIZE):
        self.root = Path(dataset_root).expanduser()
        self.cache = Path(cache_dir).expanduser() / f"v{RENDER_VERSION}" if cache_dir is not None else None
        self.size = size
        self._renderers: dict[str, Renderer] = {}

    def __repr__(self) -> str:
        return f"RenderedImages({str(self.root)!r}, cache={str(self.cache) if self.cache else None!r})"

    def renderer(self, scan: str) -> Renderer:
        if scan not in self._renderers:
            from core.procgen.ledger import load_ledger

            self._renderers[scan] = Renderer(load_ledger(self.root, scan).house, self.size)
        return self._renderers[scan]

    def view_image(self, scan: str, viewpoint: str, view: int) -> Image.Image | None:
        check_view(view)
        return self._cached(scan, f"{viewpoint}_{view}", lambda: self._render(scan, viewpoint, view))

    def panorama(self, scan: str, viewpoint: str) -> Image.Image | None:
        def build() -> Image.Image:
            views = [self.view_image(scan, viewpoint, h + HEADING_BINS * PANORAMA_ROW) for h in range(HEADING_BINS)]
            half = [v.resize((v.width // 2, v.height // 2)) for v in views if v is not None]
            return join_strip(half)

        return self._cached(scan, f"{viewpoint}_panorama", build)

    def render_view(self, scan: str, viewpoint: str, view: int) -> Image.Image:
        """A freshly rendered crop of one view (bypasses the disk cache)."""
        check_view(view)
        return self._render(scan, viewpoint, view)

    def _render(self, scan: str, viewpoint: str, view: int) -> Image.Image:
        renderer = self.renderer(scan)
        index = renderer.house.index.get(viewpoint)
        if index is None:
            raise UnknownIdError(f"scan {scan}: unknown viewpoint {viewpoint!r}")
        return renderer.view(renderer.house.viewpoints[index], view)

    def _cached(self, scan: str, name: str, build) -> Image.Image:
        if self.cache is None:
            return build()
        if any(sep in scan + name for sep in ("/", "\\", "..")):
            raise UnknownIdError(f"invalid id {scan!r}/{name!r}")
        path = self.cache / scan / f"{name}.png"
        if path.is_file():
            with Image.open(path) as image:
                return image.convert("RGB")
        image = build()
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_suffix(".tmp")
        image.save(temporary, format="PNG", compress_level=1)
        temporary.replace(path)
        return image


def render_view(house: House, viewpoint: str, view: int, size: tuple[int, int] = SIZE) -> Image.Image:
    """One view crop of a house's viewpoint (no cache)."""
    check_view(view)
    return Renderer(house, size).view(house.viewpoint(viewpoint), view)


__all__ = ["COLOURS", "RENDER_VERSION", "RenderedImages", "Renderer", "render_view"]
