"""BLIP-style captions from what a view truly sees, plus detector-style ``dense_cap`` regions.

The patterns follow the real LangNav captions of R2R (lower-case, "a living room with a couch and
a table", "a chandelier hanging from a ceiling in a room", "a hallway leading to a bedroom", "a
close up of ...", "a blurry photo of ..."). A caption is first built as a `CaptionSpec` (pattern,
room, objects with their colours, wall colour, floor finish, the room beyond a doorway) so that
the error model (`core.procgen.corruption`) can alter the *content* and re-render it in the same
style.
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
         "counter": "counter top"}
_SALIENCE = {"rug": 0.4, "window": 0.6, "clock": 0.7, "night stand": 0.7, "vase": 0.7, "counter": 0.9}
_FURNISHED = {"living room", "dining room", "bedroom", "office"}
ORDINALS = ("first", "second", "third", "fourth")


@dataclass(frozen=True)
class CaptionSpec:
    """The content of a caption: a pattern with slots ``{room} {o1} {o2} {o3} {c1} {c2} {wall}
    {finish} {other} {level}`` and the values that fill them (``objects`` are object kinds,
    ``colours`` their colour words)."""

    pattern: str
    room: str
    objects: tuple[str, ...] = ()
    colours: tuple[str, ...] = ()
    wall: str = "white"
    finish: str = "wooden"
    other: str = ""
    level: str = ""

    def text(self) -> str:
        """The caption text (lower-case, no trailing punctuation)."""
        nouns = [NOUNS.get(o, o) for o in self.objects] + ["", "", ""]
        colours = list(self.colours) + [CATALOGUE[o].palette[0] for o in self.objects[len(self.colours):]] + ["", ""]
        text = self.pattern.format(
            room=ROOM_WORDS.get(self.room, self.room), o1=nouns[0], o2=nouns[1], o3=nouns[2], c1=colours[0],
            c2=colours[1], wall=self.wall, finish=self.finish, other=ROOM_WORDS.get(self.other, self.other), level=self.level,
        )
        return articles(" ".join(text.split()))


def articles(text: str) -> str:
    """``a`` → ``an`` before a vowel (BLIP writes "an empty room", "an office")."""
    words = text.split(" ")
    for i in range(len(words) - 1):
        if words[i] == "a" and words[i + 1][:1] in "aeio":
            words[i] = "an"
    return " ".join(words)


def salient_objects(view: ViewContent, room: str | None = None) -> list[tuple[str, str]]:
    """(kind, colour) of the objects a captioner would name, most salient first, one per kind
    (only those standing in a room of type ``room`` when given)."""
    ranked = sorted(view.objects, key=lambda o: (-o.share * _SALIENCE.get(o.kind, 1.0), o.id))
    named: dict[str, str] = {}
    for seen in ranked:
        if room is not None and seen.room != room:
            continue
        if seen.share >= 0.01 and seen.kind not in named:
            named[seen.kind] = seen.colour or CATALOGUE[seen.kind].palette[0]
    return list(named.items())


def caption_spec(view: ViewContent, row: int, rng: random.Random, level: str = "") -> CaptionSpec:
    """The true caption of a view (``row`` 0 down, 1 horizon, 2 up); ``level`` names the floor a
    staircase in view leads to (e.g. "up to the second floor")."""
    named = salient_objects(view, view.room)
    if not named and view.beyond and row < 2:
        through = salient_objects(view, view.beyond[0])
        if through:
            return replace(_pick(rng, view, through[:1], [
                (3 if view.room == "hallway" else 0, "a {room} leading to a {other} with a {o1}"),
                (2, "a view of a {other} with a {c1} {o1}"), (2, "an open door leading to a {other} with a {o1}"),
            ]), other=view.beyond[0])
    mounted = [n for n in named if CATALOGUE[n[0]].mount in ("ceiling", "hang")]
    if row == 2 and (mounted or not named or rng.random() < 0.5):
        spec = _up_spec(view, named, rng)
    elif view.stairs and (view.room == "stairs" or rng.random() < 0.5):
        spec = _pick(rng, view, [], [(3 if level else 0, "a stair case leading {level}"), (2, "a stair case with a wooden railing"),
                                     (1, "a view of a stair case in a house"), (1, "a {finish} stair case with a white railing"),
                                     (2 if level else 0, "a set of stairs leading {level}")])
        spec = replace(spec, level=level)
    elif len(named) >= 2:
        spec = _pick(rng, view, named[:3], [
            (3, "a {room} with a {o1} and a {o2}"), (2, "a {room} with a {c1} {o1} and a {o2}"),
            (2 if view.room in _FURNISHED else 0, "a {room} filled with furniture and a {o1}"),
            (2 if len(named) >= 3 else 0, "a {room} with a {o1}, a {o2}, and a {o3}"),
            (1, "a {c1} {o1} sitting next to a {o2} in a {room}"), (1, "a {o1} and a {o2} in a {room}"),
            (1, "a {room} with {wall} walls and a {c1} {o1}"), (1, "a {room} with a {o1} and a {o2} in it"),
            (1, "a {room} with a {c1} {o1} and a {finish} floor"),
        ])
    elif named:
        hang = CATALOGUE[named[0][0]].mount == "hang"
        big = max(o.share for o in view.objects if o.kind == named[0][0]) > 0.35
        spec = _pick(rng, view, named[:1], [
            (3, "a {room} with a {o1}"), (2, "a {room} with a {c1} {o1}"), (1, "a {room} with a {c1} {o1} and {wall} walls"),
            (0 if hang else 2, "a {c1} {o1} sitting in a {room}"), (0 if hang else 1, "a {c1} {o1} in a {room} with {wall} walls"),
            (2 if hang else 0, "a {room} with a {o1} on the wall"), (2 if hang else 0, "a {c1} {o1} on a {wall} wall"),
            (5 if big else 0, "a close up of a {c1} {o1}"),
        ])
    elif view.doorway and view.beyond:
        spec = replace(_pick(rng, view, [], [
            (3 if view.room == "hallway" else 0, "a {room} leading to a {other}"), (2, "a view of a {other} from the {room}"),
            (2, "an open door leading to a {other}"), (1, "a doorway leading into a {other}"),
            (1, "a {room} with a door leading to a {other}"),
        ]), other=view.beyond[0])
    elif view.wall_distance < 1.2:
        spec = _pick(rng, view, [], [(2, "a {wall} wall in a {room}"), (1, "a close up of a {wall} wall"),
                                     (1, "a corner of a {room} with {wall} walls"), (1 if view.doorway else 0, "a white door in a {room}")])
    elif row == 0:
        spec = _pick(rng, view, [], [(3, "a {room} with a {finish} floor"), (1, "a {finish} floor in a {room}"),
                                     (1, "a {room} with {finish} floors and {wall} walls")])
    else:
        spec = _pick(rng, view, [], [
            (3 if view.room == "hallway" else 0, "a long {room} with {wall} walls"), (2, "an empty {room} with {wall} walls"),
            (2, "a {room} with {wall} walls and a {finish} floor"), (1, "an empty {room} with a {finish} floor"),
        ])
    return spec


def _up_spec(view: ViewContent, named: list[tuple[str, str]], rng: random.Random) -> CaptionSpec:
    ceiling = [n for n in named if CATALOGUE[n[0]].mount == "ceiling"]
    if ceiling and ceiling[0][0] == "chandelier":
        return _pick(rng, view, ceiling[:1], [(3, "a chandelier hanging from a ceiling in a {room}"),
                                              (1, "a {c1} chandelier hanging from the ceiling of a {room}"),
                                              (1, "a {room} with a chandelier hanging from the ceiling")])
    if ceiling:
        return _pick(rng, view, ceiling[:1], [(3, "a {room} with a {o1}"), (2, "a {c1} {o1} in a {room}"),
                                              (1, "a {o1} in a {room} with {wall} walls")])
    hanging = [n for n in named if CATALOGUE[n[0]].mount == "hang"]
    if hanging:
        return _pick(rng, view, hanging[:1], [(2, "a {o1} hanging on the wall of a {room}"), (2, "a {room} with a {c1} {o1} on the wall"),
                                              (1, "a {c1} {o1} on a {wall} wall")])
    return _pick(rng, view, [], [(2, "a white ceiling in a {room}"), (1, "a light that is on in a {room}"),
                                 (1, "a {room} with a high ceiling"), (1, "a light fixture on the ceiling of a {room}"),
                                 (1, "the ceiling of a {room} with {wall} walls")])


def _pick(rng: random.Random, view: ViewContent, named, options) -> CaptionSpec:
    """A spec with a pattern drawn by weight, keeping only the objects the pattern names."""
    pattern = rng.choices([p for _, p in options], weights=[w for w, _ in options])[0]
    used = sum(f"{{o{i}}}" in pattern for i in (1, 2, 3))
    named = named[:used]
    return CaptionSpec(pattern, view.room, tuple(k for k, _ in named), tuple(c for _, c in named), view.wall, view.finish)


def dense_regions(view: ViewContent, rng: random.Random, limit: int = 8) -> list[dict[str, str]]:
    """Detector regions for the objects a COCO detector knows: class, box ``"x1 y1 x2 y2"``,
    confidence ``"0.xx"`` (larger, more central objects score higher), a region caption; like
    real detectors, a region is sometimes reported twice with a lower confidence."""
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
        colour = seen.colour or kind.palette[0]
        texts = [f"a blurry photo of a {noun} in a room", f"a {colour} {noun} sitting in a {room}",
                 f"a close up of a {colour} {noun}", f"a {noun} in a {room}"]
        regions.append(_region(kind.coco, seen.box, confidence, articles(rng.choice(texts))))
        if rng.random() < 0.3:
            jx1, jy1, jx2, jy2 = [max(0, min(639 if i % 2 == 0 else 479, v + rng.randint(-12, 12))) for i, v in enumerate(seen.box)]
            jitter = (min(jx1, jx2), min(jy1, jy2), max(jx1, jx2), max(jy1, jy2))
            regions.append(_region(kind.coco, jitter, max(0.3, confidence - rng.uniform(0.15, 0.4)),
                                   articles(rng.choice(texts))))
    return regions


def _region(obj_class: str, box, confidence: float, caption: str) -> dict[str, str]:
    x1, y1, x2, y2 = box
    return {"obj_class": obj_class, "coordinates": f"{x1} {y1} {x2} {y2}", "confidence": f"{confidence:.2f}", "caption": caption}
