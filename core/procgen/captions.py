"""BLIP-style captions from what a view truly sees, plus detector-style ``dense_cap`` regions.

The patterns follow the real LangNav captions of R2R (lower-case, "a living room with a couch and
a table", "a chandelier hanging from a ceiling in a room", "a hallway leading to a bedroom", "a
close up of ...", "a blurry photo of ..."). A caption is first built as a `CaptionSpec` (pattern,
room, objects, other room) so that the error model (`core.procgen.corruption`) can alter the
*content* and re-render it in the same style.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, replace

from core.procgen.objects import CATALOGUE
from core.procgen.sight import ViewContent

ROOM_WORDS = {
    "living room": "living room", "kitchen": "kitchen", "dining room": "dining room", "bedroom": "bedroom",
    "bathroom": "bathroom", "hallway": "hallway", "office": "office", "laundry room": "laundry room",
    "garage": "garage", "closet": "walk in closet", "stairs": "stair case", "porch": "porch",
}
NOUNS = {"fireplace": "fire place", "bookshelf": "book shelf", "oven": "stove", "tv": "flat screen tv",
         "counter": "counter top", "refrigerator": "refrigerator"}
FLOOR_WORDS = {"bathroom": "tiled", "kitchen": "tiled", "laundry room": "tiled", "bedroom": "carpeted",
               "garage": "concrete", "porch": "stone", "closet": "carpeted"}
_SALIENCE = {"rug": 0.4, "window": 0.6, "clock": 0.7, "night stand": 0.7, "vase": 0.7, "counter": 0.9}
_FURNISHED = {"living room", "dining room", "bedroom", "office"}
ORDINALS = ("first", "second", "third", "fourth")


@dataclass(frozen=True)
class CaptionSpec:
    """The content of a caption: a pattern with ``{room} {o1} {o2} {a1} {other} {floor} {level}``
    slots and the values that fill them (``objects`` are object kinds)."""

    pattern: str
    room: str
    objects: tuple[str, ...] = ()
    other: str = ""
    level: str = ""

    def text(self) -> str:
        """The caption text (lower-case, no trailing punctuation)."""
        nouns = [NOUNS.get(o, o) for o in self.objects] + ["", ""]
        adjective = CATALOGUE[self.objects[0]].adjective if self.objects else ""
        text = self.pattern.format(
            room=ROOM_WORDS.get(self.room, self.room), o1=nouns[0], o2=nouns[1], a1=adjective,
            other=ROOM_WORDS.get(self.other, self.other), floor=FLOOR_WORDS.get(self.room, "wooden"), level=self.level,
        )
        return _articles(" ".join(text.split()))


def _articles(text: str) -> str:
    """``a`` → ``an`` before a vowel sound (BLIP writes "an empty room", "an office")."""
    words = text.split(" ")
    for i in range(len(words) - 1):
        if words[i] == "a" and words[i + 1][:1] in "aeio":
            words[i] = "an"
    return " ".join(words)


def salient_objects(view: ViewContent) -> list[str]:
    """Object kinds a captioner would name, most salient first (no repeats)."""
    ranked = sorted(view.objects, key=lambda o: (-o.share * _SALIENCE.get(o.kind, 1.0), o.id))
    return list(dict.fromkeys(o.kind for o in ranked if o.share >= 0.01))


def caption_spec(view: ViewContent, row: int, rng: random.Random, level: str = "") -> CaptionSpec:
    """The true caption of a view (``row`` 0 down, 1 horizon, 2 up); ``level`` names the floor a
    staircase in view leads to (e.g. "up to the second floor")."""
    objects = salient_objects(view)
    if row == 2:
        return _up_spec(view, objects, rng)
    if view.stairs and (view.room == "stairs" or rng.random() < 0.5):
        return _stairs_spec(view, rng, level)
    if len(objects) >= 2:
        return _pick(rng, view.room, objects[:2], [
            (3, "a {room} with a {o1} and a {o2}"),
            (2 if view.room in _FURNISHED else 0, "a {room} filled with furniture and a {o1}"),
            (1, "a {o1} and a {o2} in a {room}"),
            (1, "a {a1} {o1} sitting in a {room}"),
        ])
    if objects:
        hang = CATALOGUE[objects[0]].mount == "hang"
        big = view.objects[0].share > 0.35
        return _pick(rng, view.room, objects[:1], [
            (3, "a {room} with a {o1}"), (2, "a {a1} {o1} sitting in a {room}" if not hang else "a {o1} on the wall of a {room}"),
            (2 if hang else 0, "a {room} with a {o1} on the wall"), (5 if big else 0, "a close up of a {a1} {o1}"),
        ])
    if view.doorway and view.beyond:
        spec = _pick(rng, view.room, [], [
            (3 if view.room == "hallway" else 0, "a {room} leading to a {other}"),
            (2, "a view of a {other} from the {room}"), (2, "an open door leading to a {other}"),
        ])
        return replace(spec, other=view.beyond[0])
    if view.wall_distance < 1.2:
        return _pick(rng, view.room, [], [(2, "a white wall in a {room}"), (1, "a close up of a white wall"),
                                           (1, "a white door in a {room}") if view.doorway else (0, "")])
    if row == 0:
        return _pick(rng, view.room, [], [(3, "a {room} with a {floor} floor"), (1, "a {floor} floor in a {room}")])
    return _pick(rng, view.room, [], [
        (3 if view.room == "hallway" else 0, "a long {room} with white walls"),
        (2, "an empty {room} with white walls"), (2, "a {room} with white walls and a {floor} floor"),
    ])


def _up_spec(view: ViewContent, objects: list[str], rng: random.Random) -> CaptionSpec:
    ceiling = [o for o in objects if CATALOGUE[o].mount == "ceiling"]
    if ceiling and ceiling[0] == "chandelier":
        return _pick(rng, view.room, ["chandelier"], [(3, "a chandelier hanging from a ceiling in a {room}"),
                                                       (1, "a {room} with a chandelier hanging from the ceiling")])
    if ceiling:
        return _pick(rng, view.room, ceiling[:1], [(3, "a {room} with a {o1}"), (2, "a {o1} in a {room}")])
    hanging = [o for o in objects if CATALOGUE[o].mount == "hang"]
    if hanging:
        return _pick(rng, view.room, hanging[:1], [(2, "a {o1} hanging on the wall of a {room}"),
                                                    (2, "a {room} with a {o1} on the wall")])
    return _pick(rng, view.room, [], [(2, "a white ceiling in a {room}"), (1, "a light that is on in a {room}"),
                                       (1, "a {room} with a high ceiling")])


def _stairs_spec(view: ViewContent, rng: random.Random, level: str) -> CaptionSpec:
    options = [(2, "a stair case with a wooden railing"), (1, "a view of a stair case in a house")]
    if level:
        options.append((3, "a stair case leading {level}"))
    return replace(_pick(rng, view.room, [], options), level=level)


def _pick(rng: random.Random, room: str, objects, options) -> CaptionSpec:
    weights = [w for w, _ in options]
    pattern = rng.choices([p for _, p in options], weights=weights)[0]
    return CaptionSpec(pattern, room, tuple(objects))


def dense_regions(view: ViewContent, rng: random.Random, limit: int = 6) -> list[dict[str, str]]:
    """Detector regions for the objects a COCO detector knows: class, box ``"x1 y1 x2 y2"``,
    confidence ``"0.xx"`` (larger, more central objects score higher) and a region caption."""
    regions = []
    room = ROOM_WORDS.get(view.room, view.room)
    for seen in view.objects[:limit]:
        kind = CATALOGUE[seen.kind]
        if kind.coco is None:
            continue
        x1, y1, x2, y2 = seen.box
        centre = abs((x1 + x2) / 2 - 320) / 320
        confidence = min(0.97, 0.3 + 1.6 * seen.share ** 0.5 * (1.0 - 0.4 * centre) + rng.uniform(0.0, 0.08))
        noun = NOUNS.get(seen.kind, seen.kind)
        text = rng.choice([f"a blurry photo of a {noun} in a room", f"a {kind.adjective} {noun} sitting in a {room}",
                           f"a close up of a {noun}"])
        regions.append({"obj_class": kind.coco, "coordinates": f"{x1} {y1} {x2} {y2}",
                        "confidence": f"{confidence:.2f}", "caption": _articles(text)})
    return regions
