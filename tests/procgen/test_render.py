"""The view renderer: what the captions say is visible is drawn, crops of different things differ
clearly (a small classifier tells beds, couches, staircases and hallways apart on unseen
houses), rendering is deterministic, and the disk cache and panorama strips work."""

from __future__ import annotations

import dataclasses
import random
from collections import Counter

import numpy as np
import pytest

from core.errors import UnknownIdError
from core.procgen.houses import make_house
from core.procgen.ledger import load_ledger
from core.procgen.render import SIZE, Renderer, RenderedImages, render_view
from core.procgen.sight import SightModel


def _examples(seed: int, houses: int) -> dict[str, list]:
    """(renderer, viewpoint, view) of clear examples of each class, chosen from the sight truth."""
    found: dict[str, list] = {"bed": [], "couch": [], "stairs": [], "hallway": []}
    for index in range(houses):
        house = make_house(seed, index)
        sight, renderer = SightModel(house), Renderer(house)
        for vp in house.viewpoints:
            for view, seen in enumerate(sight.viewpoint_views(vp)):
                row, top = view // 12, (seen.objects[0] if seen.objects else None)
                if row == 0 and top and top.kind in ("bed", "couch") and top.share > 0.1:
                    found[top.kind].append((renderer, vp, view))
                elif row == 0 and seen.room == "stairs" and seen.stairs and vp.role == "room" and seen.wall_distance > 2:
                    found["stairs"].append((renderer, vp, view))
                elif row == 1 and seen.room == "hallway" and seen.wall_distance > 5 and all(o.share < 0.02 for o in seen.objects):
                    found["hallway"].append((renderer, vp, view))
    return found


def _features(image) -> np.ndarray:
    """Orientation histograms of gradients on a 3x3 grid plus a coarse colour histogram."""
    a = np.asarray(image.resize((64, 48)), dtype=np.float32) / 255
    g = a.mean(axis=2)
    gx, gy = np.zeros_like(g), np.zeros_like(g)
    gx[:, 1:-1], gy[1:-1] = g[:, 2:] - g[:, :-2], g[2:] - g[:-2]
    magnitude, bins = np.hypot(gx, gy), ((np.arctan2(gy, gx) % np.pi) / np.pi * 6).astype(int) % 6
    cells = [np.bincount(bins[r * 16:(r + 1) * 16, c * 21:(c + 1) * 21].ravel(),
                         weights=magnitude[r * 16:(r + 1) * 16, c * 21:(c + 1) * 21].ravel(), minlength=6)
             for r in range(3) for c in range(3)]
    hog = np.concatenate(cells)
    colours = np.histogramdd(a.reshape(-1, 3), bins=(4, 4, 4), range=[(0, 1)] * 3)[0].ravel() / (64 * 48)
    return np.concatenate([hog / (np.linalg.norm(hog) + 1e-6), colours])


@pytest.mark.slow
def test_beds_couches_stairs_and_hallways_look_different():
    rng = random.Random(0)
    train, test = _examples(1, 10), _examples(2, 8)
    assert all(len(v) >= 10 for v in train.values()) and all(len(v) >= 10 for v in test.values())
    known = [(label, _features(r.view(vp, view))) for label, items in train.items()
             for r, vp, view in rng.sample(items, 20 if len(items) >= 20 else len(items))]
    right, per_class = 0, Counter()
    trials = [(label, item) for label, items in test.items() for item in rng.sample(items, 12)]
    for label, (r, vp, view) in trials:
        f = _features(r.view(vp, view))
        nearest = sorted((float(np.linalg.norm(f - g)), name) for name, g in known)[:3]
        guess = Counter(name for _, name in nearest).most_common(1)[0][0]
        right += guess == label
        per_class[label] += guess == label
    assert right / len(trials) >= 0.75, per_class
    assert min(per_class.values()) >= 6, per_class  # at least half of each class


def test_a_visible_object_is_drawn_where_the_caption_geometry_puts_it():
    house = make_house(1, 0)
    sight = SightModel(house)
    vp, view, seen = next((vp, view, s.objects[0]) for vp in house.viewpoints
                          for view, s in enumerate(sight.viewpoint_views(vp)) if s.objects and s.objects[0].share > 0.15)
    full = np.asarray(Renderer(house).view(vp, view), dtype=np.int16)
    empty_house = dataclasses.replace(house, objects=tuple(o for o in house.objects if o.id != seen.id))
    empty = np.asarray(Renderer(empty_house).view(vp, view), dtype=np.int16)
    changed = np.abs(full - empty).sum(axis=2) > 30
    x1, y1, x2, y2 = (v // 2 for v in seen.box)  # the box is in 640x480; crops are 320x240
    inside = changed[y1:y2 + 1, x1:x2 + 1].mean()
    outside = (changed.sum() - changed[y1:y2 + 1, x1:x2 + 1].sum()) / max(1, changed.size - changed[y1:y2 + 1, x1:x2 + 1].size)
    assert inside > 0.3 and outside < 0.05, (seen, inside, outside)


def test_rendering_is_deterministic_and_views_differ():
    house = make_house(3, 1)
    vp = house.viewpoints[0].id
    a, b = render_view(house, vp, 13), render_view(house, vp, 13)
    assert a.size == SIZE and a.mode == "RGB" and a.tobytes() == b.tobytes()
    others = {render_view(house, vp, v).tobytes() for v in (1, 13, 25, 19)}
    assert len(others) == 4
    with pytest.raises(UnknownIdError):
        render_view(house, vp, 36)


def test_rendered_images_cache_and_panorama(small_world, small_dataset, tmp_path):
    scan = small_dataset.scans()[0]
    vp = next(iter(small_dataset.graph(scan).viewpoints()))
    source = RenderedImages(small_world, tmp_path / "cache")
    first = source.view_image(scan, vp, 14)
    cached = next((tmp_path / "cache").rglob(f"{vp}_14.png"))
    stamp = cached.stat().st_mtime_ns
    again = RenderedImages(small_world, tmp_path / "cache").view_image(scan, vp, 14)
    assert again.tobytes() == first.tobytes() and cached.stat().st_mtime_ns == stamp
    house = load_ledger(small_world, scan).house
    assert render_view(house, vp, 14).tobytes() == first.tobytes()
    strip = source.panorama(scan, vp)
    assert strip.size == (12 * SIZE[0] // 2, SIZE[1] // 2)
    half = (SIZE[0] // 2, SIZE[1] // 2)
    for tile, view in ((0, 12), (3, 15), (11, 23)):  # the horizon row, heading order
        expected = np.asarray(source.view_image(scan, vp, view).resize(half))
        assert np.array_equal(np.asarray(strip)[:, tile * half[0]:(tile + 1) * half[0]], expected)
    assert RenderedImages(small_world).view_image(scan, vp, 14).tobytes() == first.tobytes()  # no cache
    assert source.render_view(scan, vp, 14).tobytes() == first.tobytes()
    with pytest.raises(UnknownIdError):
        source.view_image(scan, "nope", 3)
    with pytest.raises(UnknownIdError):
        source.view_image(scan, vp, -1)


def test_world_render_cli(small_world, small_dataset, tmp_path, monkeypatch, capsys):
    from PIL import Image

    from app.cli import main

    monkeypatch.setenv("LANGNAV_HOME", str(tmp_path / "home"))
    episode = small_dataset.episodes("val_unseen")[0]
    crop, strip = tmp_path / "crop.png", tmp_path / "strip.png"
    assert main(["world", "render", "--data", str(small_world), "--split", "val_unseen",
                 "--instr-id", episode.instr_id(0), "--view", "13", "--out", str(crop)]) == 0
    expected = RenderedImages(small_world).view_image(episode.scan, episode.start, 13)
    assert Image.open(crop).convert("RGB").tobytes() == expected.tobytes()
    assert list((tmp_path / "home" / "cache" / "views").rglob("*.png"))  # cached under LANGNAV_HOME
    assert main(["world", "render", "--data", str(small_world), "--scan", episode.scan, "--viewpoint", episode.start,
                 "--out", str(strip), "--json"]) == 0
    assert '"size": [1920, 120]' in capsys.readouterr().out
    jpeg = tmp_path / "crop.jpg"  # the file's format follows its name
    assert main(["world", "render", "--data", str(small_world), "--scan", episode.scan, "--viewpoint", episode.start,
                 "--view", "13", "--out", str(jpeg)]) == 0
    assert Image.open(jpeg).format == "JPEG" and Image.open(crop).format == "PNG"
    assert main(["world", "render", "--data", str(small_world), "--scan", episode.scan, "--viewpoint", episode.start,
                 "--view", "13", "--out", str(tmp_path / "crop.txt")]) == 2
    assert "a picture file ending in .png, .jpg, .jpeg, .webp" in capsys.readouterr().err
    for extra, message in ((["--view", "36"], "--view=36"), (["--view", "x"], "--view='x'"), ([], "--scan/--viewpoint")):
        base = ["world", "render", "--data", str(small_world), "--out", str(tmp_path / "bad.png")]
        where = ["--scan", episode.scan, "--viewpoint", episode.start] if extra else []
        assert main(base + where + extra) == 2
        assert message in capsys.readouterr().err
    pictures = tmp_path / "pictures" / episode.scan
    pictures.mkdir(parents=True)
    expected.save(pictures / f"{episode.start}_13.png")  # one view only
    with_pictures = ["world", "render", "--data", str(small_world), "--scan", episode.scan, "--viewpoint", episode.start,
                     "--images-dir", str(tmp_path / "pictures"), "--out", str(tmp_path / "bad.png")]
    assert main([*with_pictures, "--view", "13"]) == 0
    (tmp_path / "bad.png").unlink()
    assert main([*with_pictures, "--view", "14"]) == 2
    assert f"pictures has no {episode.scan}/{episode.start}_14 with .jpg, .jpeg, .png, .webp, .tif or .tiff (in any case)" in capsys.readouterr().err
    assert main(with_pictures) == 2
    assert f"lacks some of the strip's views {episode.scan}/{episode.start}_12..23 (.jpg|jpeg|png|webp|tif|tiff)" in capsys.readouterr().err
    assert not (tmp_path / "bad.png").exists()
