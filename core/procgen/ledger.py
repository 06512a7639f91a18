"""The ground-truth ledger of a generated world: ``ledger/{scan}.json``. Policies never read it.

Per scan it holds the house itself (floor plan, objects, viewpoints: what the renderer draws),
per view the true room type, the objects truly in view and the true caption, every caption
corruption (viewpoint, view, kind, true text, corrupted text) and the events each path's
instructions word. `load_ledger` reads and validates it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.errors import DataError, UnknownIdError
from core.procgen.corruption import Corruption
from core.procgen.houses import House, Viewpoint
from core.procgen.layout import Door, Flight, Plan, Rect, Room
from core.procgen.objects import SceneObject
from core.textfiles import read_json

LEDGER_VERSION = 1


@dataclass(frozen=True)
class ViewTruth:
    """The truth of one view: room type (and room id), object kinds in view, the true caption."""

    room_type: str
    room_id: str
    objects: tuple[str, ...]
    true_caption: str


def ledger_payload(house: House, truths: dict[str, list[ViewTruth]], corruptions: list[Corruption],
                   paths: dict[int, list[dict]]) -> dict[str, Any]:
    """The JSON object written to ``ledger/{scan}.json``."""
    plan = house.plan
    return {
        "version": LEDGER_VERSION,
        "scan": house.scan,
        "plan": {
            "floors": plan.floors,
            "footprint": _rect(plan.footprint),
            "rooms": [{"id": r.id, "kind": r.kind, "floor": r.floor, "rect": _rect(r.rect), "wall": r.wall, "finish": r.finish}
                      for r in plan.rooms],
            "doors": [{"floor": d.floor, "a": d.a, "b": d.b, "segment": [d.x0, d.y0, d.x1, d.y1], "front": d.front}
                      for d in plan.doors],
            "walls": [list(w) for w in plan.walls],
            "flights": [{"floor": f.floor, "room": f.room, "upper_room": f.upper_room, "x": f.x,
                         "y_bottom": f.y_bottom, "y_top": f.y_top, "width": f.width} for f in plan.flights],
        },
        "objects": [{"id": o.id, "kind": o.kind, "floor": o.floor, "room": o.room, "x": o.x, "y": o.y,
                     "size": [o.w, o.d, o.h], "base": o.base, "yaw": o.yaw, "colour": o.colour} for o in house.objects],
        "viewpoints": {
            v.id: {"floor": v.floor, "room": v.room, "x": v.x, "y": v.y, "ground": v.ground, "height": v.height,
                   "role": v.role,
                   "views": [{"room_type": t.room_type, "room_id": t.room_id, "objects": list(t.objects),
                              "true_caption": t.true_caption} for t in truths[v.id]]}
            for v in house.viewpoints
        },
        "corruptions": [c.to_json() for c in corruptions],
        "paths": {str(k): v for k, v in sorted(paths.items())},
    }


def _rect(r: Rect) -> list[float]:
    return [r.x0, r.y0, r.x1, r.y1]


@dataclass(frozen=True)
class Ledger:
    """The loaded ledger of one scan."""

    scan: str
    house: House
    truths: dict[str, tuple[ViewTruth, ...]]
    corruptions: tuple[Corruption, ...]
    paths: dict[int, list[dict]]

    def view(self, viewpoint: str, view: int) -> ViewTruth:
        """The truth of one view."""
        if viewpoint not in self.truths or not 0 <= view < 36:
            raise UnknownIdError(f"scan {self.scan}: no ledger entry for viewpoint {viewpoint!r} view {view}")
        return self.truths[viewpoint][view]

    def corruption(self, viewpoint: str, view: int) -> Corruption | None:
        """The corruption of a view, or None when its caption is true."""
        return self._by_view.get((viewpoint, view))

    @property
    def _by_view(self) -> dict[tuple[str, int], Corruption]:
        cached = self.__dict__.get("_by_view_cache")
        if cached is None:
            cached = {(c.viewpoint, c.view): c for c in self.corruptions}
            object.__setattr__(self, "_by_view_cache", cached)
        return cached


def ledger_path(root: str | Path, scan: str) -> Path:
    return Path(root) / "ledger" / f"{scan}.json"


def has_ledger(root: str | Path) -> bool:
    """Whether a dataset directory carries a ledger (i.e. is a generated world)."""
    return (Path(root) / "ledger").is_dir()


def load_ledger(root: str | Path, scan: str) -> Ledger:
    """Read ``{root}/ledger/{scan}.json``; raises `DataError` naming the file and key on bad content."""
    path = ledger_path(root, scan)
    if not path.is_file():
        raise DataError(path, f"no ledger for scan {scan!r} (only generated worlds have one)")
    data = read_json(path)
    try:
        return _parse(data, scan)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise DataError(path, f"malformed ledger ({type(exc).__name__}: {exc})") from None


def _parse(data: dict, scan: str) -> Ledger:
    if data.get("version") != LEDGER_VERSION:
        raise ValueError(f"version {data.get('version')!r}, expected {LEDGER_VERSION}")
    p = data["plan"]
    plan = Plan(
        int(p["floors"]), Rect(*p["footprint"]),
        tuple(Room(r["id"], r["kind"], int(r["floor"]), Rect(*r["rect"]), r["wall"], r["finish"]) for r in p["rooms"]),
        tuple(Door(int(d["floor"]), d["a"], d["b"], *d["segment"], front=bool(d["front"])) for d in p["doors"]),
        tuple((int(w[0]), *map(float, w[1:])) for w in p["walls"]),
        tuple(Flight(int(f["floor"]), f["room"], f["upper_room"], f["x"], f["y_bottom"], f["y_top"], f["width"])
              for f in p["flights"]),
    )
    objects = tuple(SceneObject(o["id"], o["kind"], int(o["floor"]), o["room"], o["x"], o["y"], *o["size"], o["base"], o["yaw"], o["colour"])
                    for o in data["objects"])
    viewpoints, truths = [], {}
    for vp_id, v in data["viewpoints"].items():
        viewpoints.append(Viewpoint(vp_id, int(v["floor"]), v["room"], v["x"], v["y"], v["ground"], v["height"], v["role"]))
        views = tuple(ViewTruth(t["room_type"], t["room_id"], tuple(t["objects"]), t["true_caption"]) for t in v["views"])
        if len(views) != 36:
            raise ValueError(f"viewpoint {vp_id} has {len(views)} views, expected 36")
        truths[vp_id] = views
    corruptions = tuple(Corruption(c["viewpoint"], int(c["view"]), c["kind"], c["true_text"], c["corrupted_text"])
                        for c in data["corruptions"])
    house = House(data["scan"], plan, tuple(viewpoints), (), objects)
    return Ledger(scan, house, truths, corruptions, {int(k): v for k, v in data["paths"].items()})
