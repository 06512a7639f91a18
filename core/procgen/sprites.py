"""Objects drawn as recognisable flat shapes (sprites) for the view renderer.

Each kind has a shape function of normalised sprite coordinates ``u`` (0 left → 1 right) and
``v`` (0 top → 1 bottom) returning a paint index per pixel (−1 = transparent) into a small list
of colours derived from the instance's colour word: a bed is a mattress with pillows and a
headboard, a couch has a backrest, arms and cushions, a toilet a tank and a bowl, a staircase
is drawn by the renderer itself. numpy only.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

COLOURS = {
    "white": (236, 234, 228), "beige": (222, 205, 170), "grey": (150, 152, 158), "blue": (86, 118, 178),
    "yellow": (232, 212, 120), "brick": (158, 72, 52), "green": (64, 140, 70), "wooden": (146, 98, 58),
    "black": (38, 38, 42), "red": (176, 46, 46), "brown": (112, 76, 48), "glass": (176, 208, 224),
    "stainless steel": (186, 192, 198), "marble": (226, 224, 218), "gold": (222, 180, 64), "crystal": (216, 228, 240),
    "colorful": (200, 110, 70), "framed": (176, 136, 78), "large": (200, 214, 224), "small": (200, 214, 224),
    "round": (200, 214, 224), "stone": (150, 144, 134), "concrete": (132, 132, 134), "tiled": (214, 216, 220),
    "carpeted": (156, 124, 104),
}
DARK = (30, 28, 28)
WOOD = COLOURS["wooden"]
SKY = (150, 196, 236)


def rgb(word: str, default: tuple[int, int, int] = (200, 200, 200)) -> tuple[int, int, int]:
    """RGB of a colour / material word."""
    return COLOURS.get(word, default)


def _shade(colour, factor: float) -> tuple[int, int, int]:
    return tuple(int(max(0, min(255, c * factor))) for c in colour)  # type: ignore[return-value]


Shape = Callable[[np.ndarray, np.ndarray], np.ndarray]


def _paint(*layers: tuple[np.ndarray, int]) -> np.ndarray:
    """Later layers paint over earlier ones; returns an int array (−1 where nothing painted)."""
    out = np.full(layers[0][0].shape, -1, dtype=np.int8)
    for mask, index in layers:
        out[mask] = index
    return out


def _bed(u, v):
    """Seen from its foot: wooden headboard, two white pillows, the cover with a white sheet fold,
    a wooden footboard."""
    headboard = (v < 0.5) & (u > 0.04) & (u < 0.96) & (v > 0.02 + 0.06 * np.abs(u - 0.5) * 2)
    pillows = (((u - 0.28) / 0.19) ** 2 + ((v - 0.36) / 0.09) ** 2 < 1) | (((u - 0.72) / 0.19) ** 2 + ((v - 0.36) / 0.09) ** 2 < 1)
    cover = (v >= 0.44) & (v < 0.86)
    fold = (v >= 0.44) & (v < 0.52)
    footboard = (v >= 0.86) & (v < 0.95)
    legs = (v >= 0.95) & ((u < 0.06) | (u > 0.94))
    return _paint((headboard, 2), (cover, 0), (fold, 4), (pillows, 1), (footboard, 2), (legs, 3))


def _couch(u, v):
    """Seen from the front: a backrest, two tall arms, seat cushions split in three, short legs."""
    back = (v > 0.05) & (v < 0.5) & (u > 0.1) & (u < 0.9)
    arms = (v > 0.32) & (v < 0.9) & ((u <= 0.14) | (u >= 0.86))
    seat = (v >= 0.5) & (v < 0.9) & (u > 0.12) & (u < 0.88)
    seams = seat & ((np.abs(u - 0.38) < 0.008) | (np.abs(u - 0.62) < 0.008))
    legs = (v >= 0.9) & ((np.abs(u - 0.08) < 0.03) | (np.abs(u - 0.92) < 0.03))
    return _paint((back, 0), (seat, 1), (arms, 2), (seams, 3), (legs, 3))


def _chair(u, v):
    return _paint(((v < 0.48) & (u > 0.15) & (u < 0.85) & ~((v > 0.1) & (v < 0.4) & (u > 0.3) & (u < 0.7)), 0),
                  ((v >= 0.48) & (v < 0.6) & (u > 0.08) & (u < 0.92), 1),
                  ((v >= 0.6) & ((np.abs(u - 0.14) < 0.05) | (np.abs(u - 0.86) < 0.05)), 3))


def _table(u, v):
    return _paint(((v < 0.14), 0), ((v >= 0.14) & (v < 0.2), 1),
                  ((v >= 0.2) & ((np.abs(u - 0.07) < 0.035) | (np.abs(u - 0.93) < 0.035)), 3))


def _cabinet(u, v):
    lines = (np.abs(v - 0.36) < 0.02) | (np.abs(v - 0.68) < 0.02)
    knobs = (np.abs(u - 0.5) < 0.04) & ((np.abs(v - 0.2) < 0.03) | (np.abs(v - 0.52) < 0.03) | (np.abs(v - 0.84) < 0.03))
    return _paint((v >= 0.0, 0), (lines, 2), (knobs, 3))


def _counter(u, v):
    return _paint((v >= 0.0, 0), (v < 0.1, 1), ((v > 0.14) & (np.abs(((u * 4) % 1) - 0.5) > 0.46), 2),
                  ((v > 0.2) & (v < 0.26) & (np.abs(((u * 4) % 1) - 0.5) < 0.08), 3))


def _bookshelf(u, v):
    shelf = np.abs(((v * 5) % 1) - 0.0) < 0.07
    books = ((u * 14).astype(int) % 3)
    return _paint((v >= 0.0, 0), (~shelf & (u > 0.06) & (u < 0.94), 4), ((~shelf) & (u > 0.06) & (u < 0.94) & (books == 1), 1),
                  ((~shelf) & (u > 0.06) & (u < 0.94) & (books == 2), 2))


def _plant(u, v):
    leaves = ((u - 0.5) / 0.45) ** 2 + ((v - 0.38) / 0.38) ** 2 < 1
    pot = (v > 0.68) & (np.abs(u - 0.5) < 0.22 - 0.08 * (v - 0.68) / 0.32)
    return _paint((leaves, 0), ((leaves & (np.abs(((u + v) * 6) % 1 - 0.5) < 0.12)), 1), (pot, 3))


def _toilet(u, v):
    tank = (v < 0.4) & (u > 0.22) & (u < 0.78)
    bowl = (v >= 0.38) & (((u - 0.5) / 0.42) ** 2 + ((v - 0.55) / 0.45) ** 2 < 1) & (v < 0.8)
    base = (v >= 0.78) & (np.abs(u - 0.5) < 0.18)
    return _paint((tank, 0), (bowl, 0), (base, 0), ((v >= 0.38) & (v < 0.44) & (u > 0.1) & (u < 0.9), 2))


def _sink(u, v):
    return _paint(((v < 0.25), 0), ((v < 0.12) & (np.abs(u - 0.5) < 0.3), 2), ((v >= 0.25) & (np.abs(u - 0.5) < 0.22), 1),
                  ((v < 0.1) & (np.abs(u - 0.5) < 0.03), 3))


def _bathtub(u, v):
    return _paint(((v > 0.15), 0), ((v > 0.15) & (v < 0.3), 1), ((v > 0.9) & ((u < 0.08) | (u > 0.92)), 3))


def _shower(u, v):
    frame = (u < 0.04) | (u > 0.96) | (v < 0.03)
    return _paint((v >= 0, 0), (frame, 3), ((np.abs(u - 0.7) < 0.05) & (v < 0.25), 3))


def _fridge(u, v):
    return _paint((v >= 0, 0), (np.abs(v - 0.36) < 0.012, 2), ((np.abs(u - 0.12) < 0.025) & (((v > 0.1) & (v < 0.3)) | ((v > 0.42) & (v < 0.7))), 3))


def _oven(u, v):
    window = (u > 0.15) & (u < 0.85) & (v > 0.3) & (v < 0.8)
    knobs = (v < 0.15) & (np.abs(((u * 6) % 1) - 0.5) < 0.15)
    return _paint((v >= 0, 0), (window, 2), (knobs, 1))


def _washer(u, v):
    door = ((u - 0.5) / 0.34) ** 2 + ((v - 0.58) / 0.3) ** 2 < 1
    inner = ((u - 0.5) / 0.24) ** 2 + ((v - 0.58) / 0.21) ** 2 < 1
    return _paint((v >= 0, 0), (v < 0.16, 1), (door, 3), (inner, 2))


def _piano(u, v):
    keys = (v > 0.42) & (v < 0.56)
    black_keys = keys & (v < 0.5) & (np.abs(((u * 24) % 1) - 0.5) < 0.18)
    return _paint((v >= 0, 0), (keys, 1), (black_keys, 3), ((v > 0.56) & (u > 0.12) & (u < 0.88), 2))


def _fireplace(u, v):
    opening = (u > 0.25) & (u < 0.75) & (v > 0.35)
    fire = opening & (v > 0.6) & (np.abs(u - 0.5) < 0.18 * (v - 0.55) / 0.45 + 0.02)
    return _paint((v >= 0, 0), (v < 0.1, 1), (opening, 3), (fire, 2))


def _screen(u, v):
    return _paint((v >= 0, 3), ((u > 0.04) & (u < 0.96) & (v > 0.06) & (v < 0.94), 2))


def _painting(u, v):
    inner = (u > 0.1) & (u < 0.9) & (v > 0.1) & (v < 0.9)
    hill = inner & (v > 0.55 + 0.15 * np.sin(u * 7))
    sun = inner & (((u - 0.7) / 0.1) ** 2 + ((v - 0.3) / 0.12) ** 2 < 1)
    return _paint((v >= 0, 3), (inner, 1), (hill, 2), (sun, 0))


def _mirror(u, v):
    inner = (u > 0.07) & (u < 0.93) & (v > 0.05) & (v < 0.95)
    glare = inner & (np.abs((u - v) - 0.1) < 0.06)
    return _paint((v >= 0, 2), (inner, 1), (glare, 0))


def _window(u, v):
    panes = (u > 0.06) & (u < 0.94) & (v > 0.06) & (v < 0.94) & (np.abs(u - 0.5) > 0.03) & (np.abs(v - 0.5) > 0.03)
    return _paint((v >= 0, 0), (panes, 5))


def _clock(u, v):
    face = ((u - 0.5) / 0.5) ** 2 + ((v - 0.5) / 0.5) ** 2 < 1
    rim = face & (((u - 0.5) / 0.42) ** 2 + ((v - 0.5) / 0.42) ** 2 >= 1)
    hands = face & (((np.abs(u - 0.5) < 0.04) & (v < 0.5) & (v > 0.18)) | ((np.abs(v - 0.5) < 0.04) & (u > 0.5) & (u < 0.75)))
    return _paint((face, 0), (rim, 3), (hands, 3))


def _chandelier(u, v):
    stem = (np.abs(u - 0.5) < 0.03) & (v < 0.45)
    body = (v >= 0.4) & (v < 0.75) & (np.abs(u - 0.5) < 0.5 * (v - 0.3) / 0.45)
    bulbs = (v >= 0.72) & (v < 0.9) & (np.abs(((u * 5) % 1) - 0.5) < 0.2)
    return _paint((stem, 3), (body, 0), (bulbs, 5))


def _fan(u, v):
    blades = (np.abs(v - 0.7) < 0.07) & ((u < 0.42) | (u > 0.58))
    hub = (np.abs(u - 0.5) < 0.1) & (v > 0.5) & (v < 0.85)
    return _paint(((np.abs(u - 0.5) < 0.03) & (v < 0.6), 3), (blades, 0), (hub, 1))


def _car(u, v):
    body = (v > 0.45) & (v < 0.88)
    cabin = (v > 0.1) & (v <= 0.5) & (u > 0.2 + 0.1 * (0.5 - v) / 0.4) & (u < 0.8 - 0.1 * (0.5 - v) / 0.4)
    glass = cabin & (v > 0.16) & (np.abs(u - 0.5) > 0.02)
    wheels = (((u - 0.22) / 0.1) ** 2 + ((v - 0.88) / 0.12) ** 2 < 1) | (((u - 0.78) / 0.1) ** 2 + ((v - 0.88) / 0.12) ** 2 < 1)
    return _paint((body, 0), (cabin, 0), (glass, 5), (wheels, 3))


def _bench(u, v):
    return _paint(((v > 0.35) & (v < 0.55), 0), ((v >= 0.55) & ((np.abs(u - 0.1) < 0.04) | (np.abs(u - 0.9) < 0.04)), 3))


def _vase(u, v):
    body = ((u - 0.5) / (0.35 + 0.1 * np.sin(v * 3))) ** 2 + ((v - 0.6) / 0.42) ** 2 < 1
    return _paint((body, 0), (body & (np.abs(v - 0.45) < 0.04), 1))


SHAPES: dict[str, Shape] = {
    "bed": _bed, "couch": _couch, "chair": _chair, "dining table": _table, "coffee table": _table, "desk": _table,
    "dresser": _cabinet, "night stand": _cabinet, "potted plant": _plant, "toilet": _toilet, "sink": _sink,
    "bathtub": _bathtub, "shower": _shower, "refrigerator": _fridge, "oven": _oven, "counter": _counter,
    "washer": _washer, "dryer": _washer, "piano": _piano, "bookshelf": _bookshelf, "fireplace": _fireplace,
    "tv": _screen, "painting": _painting, "mirror": _mirror, "window": _window, "clock": _clock,
    "chandelier": _chandelier, "ceiling fan": _fan, "car": _car, "bench": _bench, "vase": _vase,
}


def palette(kind: str, colour: str) -> np.ndarray:
    """The six paint colours of a sprite: main, accent, detail, dark, extra, glass/sky."""
    main = rgb(colour, (200, 200, 200))
    if kind == "bed":
        return np.array([main if colour != "white" else (214, 206, 190), (250, 250, 248), WOOD, DARK, (244, 242, 236), SKY],
                        dtype=np.float32)
    if kind == "couch":
        return np.array([_shade(main, 0.8), main, _shade(main, 0.62), DARK, main, SKY], dtype=np.float32)
    if kind == "potted plant":
        return np.array([COLOURS["green"], (40, 100, 48), DARK, (150, 90, 60), main, SKY], dtype=np.float32)
    if kind == "bookshelf":
        return np.array([_shade(main, 0.8), (170, 50, 50), (60, 90, 160), DARK, (220, 200, 150), SKY], dtype=np.float32)
    if kind in ("tv",):
        return np.array([main, main, (30, 44, 70), (18, 18, 20), main, SKY], dtype=np.float32)
    if kind == "painting":
        return np.array([(240, 200, 80), (120, 170, 210), (90, 140, 70), rgb("framed"), main, SKY], dtype=np.float32)
    if kind == "mirror":
        return np.array([(245, 248, 250), (196, 214, 226), (170, 170, 176), DARK, main, SKY], dtype=np.float32)
    if kind == "window":
        return np.array([(244, 244, 240), main, main, DARK, main, SKY], dtype=np.float32)
    if kind == "fireplace":
        return np.array([main, (220, 220, 214), (250, 150, 40), (24, 20, 20), main, SKY], dtype=np.float32)
    if kind == "chandelier":
        return np.array([main, main, main, (90, 80, 60), main, (255, 244, 200)], dtype=np.float32)
    if kind == "car":
        return np.array([main, main, main, (20, 20, 22), main, (120, 150, 180)], dtype=np.float32)
    return np.array([main, _shade(main, 1.12), _shade(main, 0.7), DARK, main, SKY], dtype=np.float32)
