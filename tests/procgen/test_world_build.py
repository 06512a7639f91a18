"""The built world: R2R layout read by the real loader, determinism, splits, the shortest-path
round trip through ``langnav eval``, the manifest, and refusing to overwrite other worlds."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main
from core.errors import ConfigError, LangNavError
from core.procgen.world import GENERATOR_VERSION, WorldConfig, build_world, ensure_default_world, read_manifest
from core.world import Dataset
from core.world.views import VIEWS_PER_VIEWPOINT
from tests.procgen.conftest import SMALL


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_gives_identical_bytes(small_world, tmp_path):
    again = build_world(tmp_path / "again", SMALL)
    first, second = _tree(small_world), _tree(again)
    assert sorted(first) == sorted(second)
    assert all(first[name] == second[name] for name in first), [n for n in first if first[n] != second[n]]


def test_other_seed_gives_another_world(small_world, tmp_path):
    other = build_world(tmp_path / "other", WorldConfig(seed=2, scans=3, train_paths=2, val_seen_paths=1, val_unseen_paths=2))
    assert set(Dataset(other).scans()).isdisjoint(Dataset(small_world).scans())


def test_layout_loads_with_the_real_loader(small_dataset, small_world):
    assert sorted(p.name for p in small_world.iterdir()) == ["annotations", "captions", "connectivity", "ledger", "world.json"]
    assert small_dataset.splits() == ["train", "val_seen", "val_unseen"]
    scans = small_dataset.scans()
    assert len(scans) == 3 and all(len(s) == 11 for s in scans)
    for scan in scans:
        graph = small_dataset.graph(scan)
        captions = small_dataset.captions.scan(scan)
        assert set(captions) == set(graph.viewpoints())
        for views in captions.values():
            assert len(views) == VIEWS_PER_VIEWPOINT
            for view in views:
                assert view.global_cap and view.global_cap == view.global_cap.lower()
                for obj in view.dense_cap:
                    x1, y1, x2, y2 = obj.box
                    assert 0 <= x1 <= x2 <= 639 and 0 <= y1 <= y2 <= 479
                    assert 0.3 <= float(obj.confidence) <= 0.97 and len(obj.confidence) == 4


def test_connectivity_entries_have_real_poses(small_world, small_dataset):
    scan = small_dataset.scans()[0]
    entries = json.loads((small_world / "connectivity" / f"{scan}_connectivity.json").read_text())
    for entry in entries:
        pose = entry["pose"]
        rotation = [pose[0:3], pose[4:7], pose[8:11]]
        for i in range(3):
            for j in range(3):
                dot = sum(rotation[i][k] * rotation[j][k] for k in range(3))
                assert dot == pytest.approx(1.0 if i == j else 0.0, abs=1e-5)
        assert pose[12:] == [0.0, 0.0, 0.0, 1.0]
        assert entry["included"] is True and 1.4 < entry["height"] < 1.7
        assert sum(entry["unobstructed"]) >= 1
        assert all(v for u, v in zip(entry["unobstructed"], entry["visible"]) if u)


def test_splits_and_unseen_houses(small_dataset):
    train = small_dataset.episodes("train")
    seen = small_dataset.episodes("val_seen")
    unseen = small_dataset.episodes("val_unseen")
    assert {e.scan for e in unseen}.isdisjoint({e.scan for e in train})
    assert {e.scan for e in seen} <= {e.scan for e in train}
    ends = lambda episodes: {(e.start, e.goal) for e in episodes}  # noqa: E731
    assert ends(train).isdisjoint(ends(seen))
    for episode in train + seen + unseen:
        graph = small_dataset.graph(episode.scan)
        assert 4 <= len(episode.path) <= 7 and len(episode.instructions) == 3
        assert list(episode.path) == graph.shortest_path(episode.start, episode.goal)
        assert graph.distance(episode.start, episode.goal) >= 5.0
        assert episode.distance == pytest.approx(graph.distance(episode.start, episode.goal), abs=0.01)


def test_shortest_policy_round_trip_through_the_cli(small_world, capsys):
    for split in ("val_unseen", "val_seen"):
        assert main(["eval", "--data", str(small_world), "--split", split, "--policy", "shortest", "--json"]) == 0
        metrics = json.loads(capsys.readouterr().out)["metrics"]
        assert metrics["sr"] == 1.0 and metrics["spl"] == 1.0 and metrics["count"] > 0


def test_manifest_records_generator_config_and_counts(small_world, small_dataset):
    manifest = read_manifest(small_world)
    assert manifest["version"] == GENERATOR_VERSION and manifest["seed"] == SMALL.seed
    assert manifest["config"] == SMALL.to_json()
    assert manifest["scans"] == small_dataset.scans()
    assert manifest["splits"] == {s: len(small_dataset.episodes(s)) for s in ("train", "val_seen", "val_unseen")}


def test_existing_other_world_is_never_silently_overwritten(small_world, tmp_path):
    target = tmp_path / "w"
    tiny = WorldConfig(seed=5, scans=2, train_paths=1, val_seen_paths=1, val_unseen_paths=1)
    build_world(target, tiny)
    before = _tree(target)
    with pytest.raises(LangNavError, match=r"already holds a different generated world.*--force"):
        build_world(target, WorldConfig(seed=6, scans=2, train_paths=1, val_seen_paths=1, val_unseen_paths=1))
    assert _tree(target) == before
    build_world(target, tiny)  # the same world again is fine
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    for force in (False, True):  # building replaces the folder whole: --force replaces only a world
        with pytest.raises(LangNavError, match=f"{foreign} already holds other files \\(notes.txt\\), not a generated world"):
            build_world(foreign, tiny, force=force)
        assert (foreign / "notes.txt").read_text() == "mine"
    build_world(target, WorldConfig(seed=6, scans=2, train_paths=1, val_seen_paths=1, val_unseen_paths=1), force=True)
    assert read_manifest(target)["config"]["seed"] == 6  # a different world is replaced with --force
    (foreign / "world.json").write_text("{}")  # a world.json beside other files (e.g. a home directory's .ssh)
    (foreign / ".ssh").mkdir()
    with pytest.raises(LangNavError, match=f"{foreign} holds a world.json but also other files \\(.ssh, notes.txt\\)"):
        build_world(foreign, tiny, force=True)
    assert (foreign / "notes.txt").read_text() == "mine" and (foreign / ".ssh").is_dir()


def test_a_folder_whose_world_json_is_not_ours_is_not_replaced_even_with_force(tmp_path, capsys):
    """A world.json that is not JSON, or not this generator's, does not show the folder is a
    world we built: ``--force`` replaced it whole all the same."""
    tiny = WorldConfig(seed=5, scans=2, train_paths=1, val_seen_paths=1, val_unseen_paths=1)
    for text, problem in (("{not json", "not valid JSON (Expecting property name enclosed in double quotes)"),
                          ("[1, 2]", "not a JSON object"), ('{"generator": "mine"}', "generator is 'mine', not 'langnav-procgen'")):
        out = tmp_path / "w"
        (out / "captions").mkdir(parents=True, exist_ok=True)
        (out / "world.json").write_text(text, encoding="utf-8")
        before = _tree(out)
        for force in (False, True):
            with pytest.raises(LangNavError) as caught:
                build_world(out, tiny, force=force)
            assert str(caught.value).startswith(f"{out / 'world.json'}: {problem}, so {out} is not known to be a generated world")
            assert _tree(out) == before and (out / "captions").is_dir()
    assert main(["world", "build", "--out", str(out), "--scans", "2", "--force"]) == 2
    assert capsys.readouterr().err.startswith(f"error: {out / 'world.json'}: generator is 'mine'")
    assert _tree(out) == before


def test_cli_refuses_and_validates(tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["world", "build", "--out", str(out), "--scans", "2", "--seed", "9", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["out"] == str(out) and payload["splits"]["val_unseen"] > 0 and payload["reused"] is False
    stamp = (out / "world.json").stat().st_mtime_ns
    assert main(["world", "build", "--out", str(out), "--scans", "2", "--seed", "9", "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["reused"] is True and again["fingerprint"] == payload["fingerprint"]
    assert (out / "world.json").stat().st_mtime_ns == stamp
    assert main(["world", "build", "--out", str(out), "--scans", "2", "--seed", "10"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and str(out) in err and "--force" in err
    for flag, value, expected in (("--scans", "1", "--scans=1"), ("--scans", "many", "--scans='many'"),
                                  ("--seed", "-3", "--seed=-3"), ("--caption-error-rate", "1.5", "--caption-error-rate=1.5"),
                                  ("--caption-error-rate", "nan", "--caption-error-rate=nan")):
        assert main(["world", "build", "--out", str(tmp_path / "bad"), flag, value]) == 2
        assert capsys.readouterr().err.startswith(f"error: {expected}")
    assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize("field, value", [("scans", 1), ("scans", 401), ("scans", 2.5), ("seed", -1), ("seed", True),
                                          ("caption_error_rate", -0.1), ("caption_error_rate", "0.1"), ("train_paths", 0)])
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ConfigError) as info:
        WorldConfig(**{field: value})
    assert info.value.field == field


def test_ensure_default_world_reuses_and_protects(tmp_path, monkeypatch):
    import core.procgen.world as world

    tiny = WorldConfig(seed=4, scans=2, train_paths=1, val_seen_paths=1, val_unseen_paths=1)
    monkeypatch.setattr(world, "WorldConfig", lambda: tiny)
    calls = []
    root = ensure_default_world(tmp_path / "default", progress=lambda done, total: calls.append((done, total)))
    assert calls == [(1, 2), (2, 2)] and read_manifest(root)["default"] is True
    stamp = (root / "world.json").stat().st_mtime_ns
    assert ensure_default_world(root) == root and (root / "world.json").stat().st_mtime_ns == stamp
    custom = build_world(tmp_path / "custom", WorldConfig(seed=8, scans=2, train_paths=1, val_seen_paths=1, val_unseen_paths=1))
    with pytest.raises(LangNavError) as refused:  # the studio has no --force: the message says what does
        ensure_default_world(custom)
    assert (f"{custom} holds a generated world that is not the default one (seed 8, 2 scans;" in str(refused.value)
            and f"open it with --data {custom}, or replace it with the default world by `langnav world build --force`"
            in str(refused.value))
    assert read_manifest(custom)["seed"] == 8


def test_world_build_without_out_is_the_embedded_default_world_and_only_that(tmp_path, capsys, monkeypatch):
    """`--out` was required, even for the default world, and a default world built by hand at the
    embedded world's place was marked not-default (so the studio, which reuses it, would refuse it
    once outdated instead of rebuilding it). Without `--out` other settings are refused, nothing
    written; settings of one's own at that place, named with `--out`, are not the default world."""
    from app.commands.world import is_default_world

    monkeypatch.setenv("LANGNAV_HOME", str(tmp_path / "home"))
    place = (tmp_path / "home" / "world").resolve()
    assert main(["world", "build", "--scans", "2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --out DIR is needed for a world of other settings than the default") and str(place) in err
    assert not place.exists()
    assert main(["world", "build", "--out", str(place), "--scans", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["out"] == str(place) and read_manifest(place)["default"] is False
    assert is_default_world(place, WorldConfig()) and not is_default_world(tmp_path / "elsewhere", WorldConfig())


@pytest.mark.slow
def test_world_build_builds_the_default_world_the_studio_opens(tmp_path, capsys, monkeypatch):
    """`langnav world build` alone builds the embedded world (README: the studio opens it) under
    $LANGNAV_HOME, marked as the default world, and `ensure_default_world` takes it as it is."""
    monkeypatch.setenv("LANGNAV_HOME", str(tmp_path / "home"))
    place = (tmp_path / "home" / "world").resolve()
    assert main(["world", "build", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["out"] == str(place) and payload["reused"] is False
    manifest = read_manifest(place)
    assert manifest["default"] is True and manifest["config"] == WorldConfig().to_json()
    stamp = (place / "world.json").stat().st_mtime_ns
    assert ensure_default_world(place) == place and (place / "world.json").stat().st_mtime_ns == stamp
    assert main(["world", "build", "--out", str(place), "--json"]) == 0 and json.loads(capsys.readouterr().out)["reused"]
