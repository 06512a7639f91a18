"""Rehearsal records for a finetune on corrections: `replay_demonstrations` and the export's replay.jsonl."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from core.errors import ConfigError
from core.prompting.teacher_prompts import teacher_prompt
from storage import add_items, create_set, record_edit, review_item, submit_set
from storage.demonstrations import replay_demonstrations
from storage.export import export_set, verify_manifest
from tests.conftest import SyntheticWorld

FIXED = "a corrected doorway"
TRAIN_IDS = {"3_0", "3_1", "3_2"}  # the synthetic world's train split: path a -> f, three instructions


def test_replay_draws_teacher_steps_of_the_training_split_through_the_corrections(synthetic_world):
    dataset = synthetic_world.dataset()
    records = list(replay_demonstrations(dataset, {("synth01", "a", 12): FIXED}, 100))
    assert {r["split"] for r in records} == {"train"} and {r["instr_id"] for r in records} == TRAIN_IDS
    assert len(records) == 6  # two teacher steps (to f, then stop) per instruction
    plain = list(replay_demonstrations(dataset, {}, 100))
    for corrected, original in zip(records, plain, strict=True):
        assert (original["prompt"], original["answer"]) == teacher_prompt(dataset, "train", original["instr_id"], original["step"])
        assert corrected["prompt"] == original["prompt"].replace("a view 12", FIXED) != original["prompt"]
    assert all(r.keys() == {"instr_id", "step", "prompt", "answer", "scan", "split"} for r in records)


def test_replay_stops_at_the_count_follows_its_seed_and_skips_the_excluded(synthetic_world):
    dataset = synthetic_world.dataset()
    full = list(replay_demonstrations(dataset, {}, 100, seed=0))
    assert list(replay_demonstrations(dataset, {}, 3, seed=0)) == full[:3]
    assert list(replay_demonstrations(dataset, {}, 0)) == []
    orders = {tuple(dict.fromkeys(r["instr_id"] for r in replay_demonstrations(dataset, {}, 100, seed=s))) for s in range(6)}
    assert len(orders) > 1  # the seed picks the instructions' order
    assert {r["instr_id"] for r in replay_demonstrations(dataset, {}, 100, exclude={"3_0", "3_2"})} == {"3_1"}


def test_replay_rejects_a_negative_count_and_a_dataset_without_a_training_split(synthetic_world):
    dataset = synthetic_world.dataset()
    with pytest.raises(ConfigError, match="replay"):
        list(replay_demonstrations(dataset, {}, -1))
    (synthetic_world.root / "annotations" / "R2R_train.json").unlink()
    with pytest.raises(ConfigError, match="training split"):
        list(replay_demonstrations(synthetic_world.dataset(), {}, 5))


def _accepted_set(db, dataset, name: str, viewpoint: str, view: int) -> None:
    edit = record_edit(db, dataset, "synth01", viewpoint, view, FIXED, scope="correction", author="ann")
    create_set(db, name, "ann")
    add_items(db, name, [edit.id])
    submit_set(db, name)
    review_item(db, name, edit.id, "accepted", "rev")


def test_export_writes_replay_jsonl_beside_train_jsonl_without_repeating_it(recorded, tmp_path):
    db, dataset, _ = recorded
    _accepted_set(db, dataset, "at-c", "c", 0)  # seen only standing at c: no train path shows it
    manifest = export_set(db, "at-c", tmp_path / "c", replay=10, replay_seed=3)
    assert manifest["counts"]["train_examples"] == 0 and manifest["counts"]["replay_examples"] == 6
    assert manifest["filters"]["replay"] == {"requested": 10, "seed": 3, "splits": ["train"]}
    assert "replay.jsonl" in manifest["files"] and verify_manifest(tmp_path / "c") == manifest
    lines = (tmp_path / "c" / "replay.jsonl").read_text(encoding="utf-8").splitlines()
    assert [json.loads(line) for line in lines] == list(replay_demonstrations(dataset, {("synth01", "c", 0): FIXED}, 10, seed=3))

    _accepted_set(db, dataset, "at-a", "a", 12)  # every train instruction sees it: all of them are in train.jsonl
    manifest = export_set(db, "at-a", tmp_path / "a", replay=10)
    assert manifest["counts"]["train_examples"] == 6 and manifest["counts"]["replay_examples"] == 0
    assert (tmp_path / "a" / "replay.jsonl").read_text(encoding="utf-8") == ""
    plain = export_set(db, "at-a", tmp_path / "plain")
    assert "replay.jsonl" not in plain["files"] and not (tmp_path / "plain" / "replay.jsonl").exists()


def test_cli_export_reports_how_many_replay_records_it_wrote(recorded, db_url, tmp_path, capsys):
    db, dataset, _ = recorded
    _accepted_set(db, dataset, "at-c", "c", 0)
    argv = ["export", "--db", db_url, "--set", "at-c", "--out", str(tmp_path / "out"), "--replay", "8"]
    assert main(argv) == 0
    assert "replay.jsonl holds 6 of 8 replay record(s) asked" in capsys.readouterr().out
    assert main(["export", "--db", db_url, "--set", "at-c", "--out", str(tmp_path / "neg"), "--replay", "-2"]) == 2
    err = capsys.readouterr().err
    assert "replay" in err and "0 or more" in err
    assert not (tmp_path / "neg").exists()  # refused before anything was written


class _NoTrainWorld(SyntheticWorld):
    EPISODES = {"val_seen": SyntheticWorld.EPISODES["val_seen"]}


def test_export_without_a_training_split_writes_no_replay_and_says_so(db, tmp_path):
    dataset = _NoTrainWorld(tmp_path / "r2r").write().dataset()
    _accepted_set(db, dataset, "at-c", "c", 0)
    manifest = export_set(db, "at-c", tmp_path / "out", replay=5)
    assert manifest["counts"]["replay_examples"] == 0 and manifest["filters"]["replay"]["splits"] == []
    assert "replay.jsonl" not in manifest["files"]


def test_cli_export_says_when_there_is_no_training_split_to_replay(db_url, tmp_path, capsys):
    from storage import open_database

    dataset = _NoTrainWorld(tmp_path / "r2r").write().dataset()
    db = open_database(db_url)
    try:
        _accepted_set(db, dataset, "at-c", "c", 0)
    finally:
        db.close()
    assert main(["export", "--db", db_url, "--set", "at-c", "--out", str(tmp_path / "out"), "--replay", "8"]) == 0
    assert "no replay records: the dataset has no training split to replay from (asked 8)" in capsys.readouterr().out
