"""The files of one generated scan: connectivity, captions (with the error model applied) and
ledger; also words the instructions of the scan's episodes.

Random streams are separate and string-seeded per house, viewpoint and view, so that the true
captions do not depend on the error rate, and raising the rate only adds corruptions (a view is
corrupted when its own uniform draw falls below the rate).
"""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np

from core.procgen.captions import ORDINALS, caption_spec, dense_regions
from core.procgen.corruption import Corruption, corrupt
from core.procgen.houses import House, Viewpoint
from core.procgen.instructions import instructions_for
from core.procgen.ledger import ViewTruth, ledger_payload
from core.procgen.sight import SightModel, segment_blocked, wall_array

VISIBLE_RANGE = 10.0


def scan_files(house: House, seed: int, error_rate: float, episodes: list[dict]) -> dict[str, Any]:
    """``{"connectivity": [...], "captions": {...}, "ledger": {...}}`` for one house; fills the
    ``instructions`` of each episode dict (which must belong to this house) in place."""
    sight = SightModel(house)
    captions: dict[str, dict[str, dict]] = {}
    truths: dict[str, list[ViewTruth]] = {}
    corruptions: list[Corruption] = []
    for vp in house.viewpoints:
        views = sight.viewpoint_views(vp)
        rng = random.Random(f"captions:{seed}:{house.scan}:{vp.id}")
        level = _stairs_level(house, vp, sight.floor_of(vp))
        captions[vp.id], truths[vp.id] = {}, []
        for index, content in enumerate(views):
            spec = caption_spec(content, index // 12, rng, level)
            true_text = spec.text()
            text = true_text
            draw = random.Random(f"errors:{seed}:{house.scan}:{vp.id}:{index}")
            if draw.random() < error_rate:
                result = corrupt(spec, {o.kind for o in content.objects}, draw)
                if result:
                    kind, text = result
                    corruptions.append(Corruption(vp.id, index, kind, true_text, text))
            captions[vp.id][str(index)] = {"global_cap": text, "dense_cap": dense_regions(content, rng)}
            truths[vp.id].append(ViewTruth(content.room, content.room_id, tuple(dict.fromkeys(o.kind for o in content.objects)), true_text))
    paths = {}
    for episode in episodes:
        rng = random.Random(f"instructions:{seed}:{episode['path_id']}")
        texts, events = instructions_for(house, episode["path"], episode["heading"], rng)
        episode["instructions"] = texts
        paths[episode["path_id"]] = [e.to_json() for e in events]
    return {"connectivity": connectivity(house), "captions": captions,
            "ledger": ledger_payload(house, truths, corruptions, paths)}


def _stairs_level(house: House, vp: Viewpoint, floor: int) -> str:
    """How a staircase seen from here is described: "up to the second floor" etc."""
    if floor < house.plan.floors - 1 and vp.ground < (floor + 1) * 3.0 - 0.1:
        return f"up to the {ORDINALS[floor + 1]} floor"
    if floor > 0:
        return f"down to the {ORDINALS[floor - 1]} floor"
    return ""


def connectivity(house: House) -> list[dict]:
    """The connectivity entries (LANGNAV_FORMAT §2): pose with a yaw rotation, all included,
    ``unobstructed`` = graph edges, ``visible`` = same floor, in range and not behind a wall."""
    count = len(house.viewpoints)
    adjacent = [[False] * count for _ in range(count)]
    for a, b in house.edges:
        adjacent[a][b] = adjacent[b][a] = True
    visible = _visibility(house)
    entries = []
    for i, vp in enumerate(house.viewpoints):
        yaw = (int(vp.id[:8], 16) % 3600) / 3600 * 2 * math.pi
        c, s = round(math.cos(yaw), 6), round(math.sin(yaw), 6)
        x, y, z = vp.position
        pose = [c, -s, 0.0, x, s, c, 0.0, y, 0.0, 0.0, 1.0, z, 0.0, 0.0, 0.0, 1.0]
        entries.append({"image_id": vp.id, "pose": pose, "included": True, "unobstructed": adjacent[i],
                        "visible": [bool(v) for v in visible[i]], "height": vp.height})
    return entries


def _visibility(house: House) -> np.ndarray:
    count = len(house.viewpoints)
    visible = np.zeros((count, count), dtype=bool)
    points = np.array([[v.x, v.y] for v in house.viewpoints]).reshape(-1, 2)
    floors = np.array([v.floor for v in house.viewpoints])
    walls = {f: wall_array(house, f) for f in range(house.plan.floors)}
    for i, vp in enumerate(house.viewpoints):
        near = np.hypot(points[:, 0] - vp.x, points[:, 1] - vp.y) < VISIBLE_RANGE
        same = floors == vp.floor
        blocked = segment_blocked((vp.x, vp.y), points, walls[vp.floor])
        visible[i] = near & same & ~blocked
        visible[i, i] = False
    for a, b in house.edges:
        visible[a, b] = visible[b, a] = True
    return visible
