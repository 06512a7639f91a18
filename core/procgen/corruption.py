"""The caption error model: makes true captions "sometimes incorrect" the way BLIP's are on R2R.

Each view is corrupted independently with probability ``rate`` (default `DEFAULT_RATE`). The kind
is drawn from `KIND_WEIGHTS` among those that apply to the view's caption:

* ``room_confusion``: the room type is swapped for a confusable one (kitchen ↔ dining room,
  bedroom ↔ living room, bathroom ↔ laundry room, hallway ↔ living room, …);
* ``dropped_object``: the most salient object is left out;
* ``hallucinated_object``: an object that is not in view is named (one that belongs to another
  room type, like the pianos and people BLIP sees in empty rooms);
* ``vague``: a caption that says nothing useful ("a view of a room").

A corruption always changes the text; every one is returned as a `Corruption` for the ledger.
See docs/world.md for the measurements behind the default rate.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, replace

from core.procgen.captions import CaptionSpec
from core.procgen.objects import CATALOGUE, PRIORS

DEFAULT_RATE = 0.12
KIND_WEIGHTS = {"room_confusion": 0.3, "dropped_object": 0.25, "hallucinated_object": 0.3, "vague": 0.15}
CONFUSABLE = {
    "living room": ("dining room", "bedroom", "office"), "dining room": ("kitchen", "living room"),
    "kitchen": ("dining room", "laundry room"), "bedroom": ("living room", "office"),
    "bathroom": ("laundry room", "kitchen"), "laundry room": ("bathroom", "kitchen"),
    "hallway": ("living room", "bedroom"), "office": ("bedroom", "living room"),
    "closet": ("bathroom", "hallway"), "garage": ("porch", "laundry room"), "porch": ("garage", "living room"),
    "stairs": ("hallway",),
}
VAGUE = ("a view of a room", "a room with white walls", "a blurry photo of a room", "a close up of a white wall",
         "a room that has a lot of furniture in it", "a picture of a house")


@dataclass(frozen=True)
class Corruption:
    """One wrong caption: where, what kind, the true and the corrupted text."""

    viewpoint: str
    view: int
    kind: str
    true_text: str
    corrupted_text: str

    def to_json(self) -> dict:
        return {"viewpoint": self.viewpoint, "view": self.view, "kind": self.kind,
                "true_text": self.true_text, "corrupted_text": self.corrupted_text}


def corrupt(spec: CaptionSpec, visible: set[str], rng: random.Random) -> tuple[str, str] | None:
    """A (kind, corrupted text) for a caption, or None when no kind can change its text.

    ``visible`` holds the object kinds truly in view (a hallucination names none of them).
    """
    true_text = spec.text()
    kinds = [k for k in KIND_WEIGHTS if _applies(k, spec)]
    while kinds:
        kind = rng.choices(kinds, weights=[KIND_WEIGHTS[k] for k in kinds])[0]
        text = _apply(kind, spec, visible, rng)
        if text and text != true_text:
            return kind, text
        kinds.remove(kind)
    return None


def _applies(kind: str, spec: CaptionSpec) -> bool:
    if kind == "room_confusion":
        return "{room}" in spec.pattern and spec.room in CONFUSABLE
    if kind == "dropped_object":
        return bool(spec.objects)
    return True


def _apply(kind: str, spec: CaptionSpec, visible: set[str], rng: random.Random) -> str | None:
    if kind == "room_confusion":
        return replace(spec, room=rng.choice(CONFUSABLE[spec.room])).text()
    if kind == "dropped_object":
        if len(spec.objects) > 1:
            pattern = rng.choice(("a {room} with a {o1}", "a {room} with a {c1} {o1}"))
            return replace(spec, pattern=pattern, objects=spec.objects[1:2], colours=spec.colours[1:2]).text()
        pattern = rng.choice(("a {room} with {wall} walls", "an empty {room}", "an empty {room} with a {finish} floor"))
        return replace(spec, pattern=pattern, objects=(), colours=()).text()
    if kind == "hallucinated_object":
        ghost = _ghost(spec, visible, rng)
        if ghost is None:
            return None
        colour = CATALOGUE[ghost].palette[0]
        if spec.objects:
            return replace(spec, pattern="a {room} with a {o1} and a {o2}", objects=(ghost, spec.objects[0]),
                           colours=(colour, spec.colours[0] if spec.colours else "")).text()
        pattern = rng.choice(("a {room} with a {o1}", "a {c1} {o1} sitting in a {room}"))
        return replace(spec, pattern=pattern, objects=(ghost,), colours=(colour,)).text()
    return rng.choice(VAGUE)


def _ghost(spec: CaptionSpec, visible: set[str], rng: random.Random) -> str | None:
    """An object kind typical of another room type and not in view."""
    others = sorted({name for room, items in PRIORS.items() if room != spec.room for name, _, _ in items
                     if CATALOGUE[name].mount in ("floor", "centre") and name not in visible and name != "rug"})
    return rng.choice(others) if others else None
