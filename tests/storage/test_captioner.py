"""Captioner pairs in an export: captioner.jsonl + images/ (picture, caption before and after)."""

from __future__ import annotations

import json

from PIL import Image, ImageChops

from app.cli import main
from core.world.images import DirectoryImages, open_image_source
from storage import add_items, create_set, record_edit, review_item, submit_set
from storage.export import export_set, verify_manifest

FIXED = "a wooden table with four chairs"


def _accepted(db, dataset, name: str, keys: list[tuple[str, int]]) -> None:
    scan = dataset.scans()[0]
    ids = [record_edit(db, dataset, scan, viewpoint, view, FIXED, scope="correction", author="ann").id for viewpoint, view in keys]
    create_set(db, name, "ann")
    add_items(db, name, ids)
    submit_set(db, name)
    for edit_id in ids:
        review_item(db, name, edit_id, "accepted", "rev")


def _pairs(out):
    return [json.loads(line) for line in (out / "captioner.jsonl").read_text(encoding="utf-8").splitlines()]


def _same_pixels(a: Image.Image, b: Image.Image) -> bool:
    return a.size == b.size and ImageChops.difference(a.convert("RGB"), b.convert("RGB")).getbbox() is None


def test_pairs_without_pictures_and_no_captioner_files_unless_asked(db, synthetic_world, tmp_path):
    dataset = synthetic_world.dataset()
    _accepted(db, dataset, "fix", [("c", 0), ("a", 12)])
    manifest = export_set(db, "fix", tmp_path / "out", captioner=True)
    assert _pairs(tmp_path / "out") == [
        {"scan": "synth01", "viewpoint": "a", "view": 12, "caption_before": "a view 12", "caption_after": FIXED, "image": None},
        {"scan": "synth01", "viewpoint": "c", "view": 0, "caption_before": "c view 0", "caption_after": FIXED, "image": None}]
    assert (manifest["counts"]["captioner_pairs"], manifest["counts"]["captioner_images"]) == (2, 0)
    assert "captioner.jsonl" in manifest["files"] and verify_manifest(tmp_path / "out") == manifest
    assert not (tmp_path / "out" / "images").exists()  # the synthetic world has no pictures
    plain = export_set(db, "fix", tmp_path / "plain")
    assert "captioner.jsonl" not in plain["files"] and not (tmp_path / "plain" / "captioner.jsonl").exists()


def test_pictures_come_from_an_images_directory(db, synthetic_world, tmp_path):
    dataset = synthetic_world.dataset()
    _accepted(db, dataset, "fix", [("a", 12), ("c", 0)])
    (tmp_path / "pics" / "synth01").mkdir(parents=True)
    Image.effect_mandelbrot((64, 48), (-2, -1, 1, 1), 50).convert("RGB").save(tmp_path / "pics" / "synth01" / "a_12.png")
    manifest = export_set(db, "fix", tmp_path / "out", captioner=True, images=DirectoryImages(tmp_path / "pics"))
    a12, c0 = _pairs(tmp_path / "out")
    assert (a12["image"], c0["image"]) == ("images/synth01/a_12.png", None)  # c view 0 has no file: null, not an error
    with Image.open(tmp_path / "out" / a12["image"]) as written:
        assert _same_pixels(written, DirectoryImages(tmp_path / "pics").view_image("synth01", "a", 12))
    assert manifest["counts"]["captioner_images"] == 1 and "images/synth01/a_12.png" in manifest["files"]
    assert verify_manifest(tmp_path / "out") == manifest


def test_a_generated_world_exports_its_rendered_views(db, tmp_path):
    from core.procgen.world import WorldConfig, build_world
    from core.world import Dataset

    dataset = Dataset(build_world(tmp_path / "world", WorldConfig(seed=3, scans=2, train_paths=1, val_seen_paths=1,
                                                                  val_unseen_paths=1)))
    viewpoint = sorted(dataset.graph(dataset.scans()[0]).viewpoints())[0]
    _accepted(db, dataset, "fix", [(viewpoint, 13)])
    export_set(db, "fix", tmp_path / "out", captioner=True)
    (pair,) = _pairs(tmp_path / "out")
    assert pair["caption_before"] == dataset.captions.caption(pair["scan"], viewpoint, 13).global_cap != FIXED
    with Image.open(tmp_path / "out" / pair["image"]) as written:
        assert _same_pixels(written, open_image_source(dataset.root).view_image(pair["scan"], viewpoint, 13))


def test_cli_export_captioner_and_its_bad_input(db, db_url, synthetic_world, tmp_path, capsys):
    dataset = synthetic_world.dataset()
    _accepted(db, dataset, "fix", [("a", 12)])
    (tmp_path / "pics").mkdir()
    assert main(["export", "--db", db_url, "--set", "fix", "--out", str(tmp_path / "out"), "--captioner",
                 "--images-dir", str(tmp_path / "pics")]) == 0
    assert "captioner.jsonl holds 1 corrected view(s), 0 with a picture" in capsys.readouterr().out
    assert main(["export", "--db", db_url, "--set", "fix", "--out", str(tmp_path / "bad"), "--images-dir", str(tmp_path)]) == 2
    assert "--images-dir" in capsys.readouterr().err and not (tmp_path / "bad").exists()
    assert main(["export", "--db", db_url, "--set", "fix", "--out", str(tmp_path / "gone"), "--captioner",
                 "--images-dir", str(tmp_path / "missing")]) == 2
    assert "image directory not found" in capsys.readouterr().err and not (tmp_path / "gone").exists()
