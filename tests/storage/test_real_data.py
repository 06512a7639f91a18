"""Storage on the real R2R files: a run, a caption fix, and an export whose demonstrations equal
core's teacher prompts on the exported caption files (read through symlinks; nothing is copied
into the repository)."""

from __future__ import annotations

import json
import os

import pytest

from core.eval import run_rollouts, score_rollouts
from core.policy import ShortestPathPolicy
from core.prompting.teacher_prompts import teacher_prompt
from core.world import Dataset
from storage import ModelInfo, add_items, create_set, episode_steps, open_database, record_edit, record_run, review_item
from storage.export import export_set

pytestmark = pytest.mark.real_data


def _world_with_captions(tmp_path, root, scan, caption_file):
    world = tmp_path / "corrected"
    (world / "captions").mkdir(parents=True)
    for folder in ("connectivity", "annotations"):
        os.symlink(root / folder, world / folder)
    for path in (root / "captions").glob("*.json"):
        os.symlink(caption_file if path.stem == scan else path, world / "captions" / path.name)
    return Dataset(world)


def test_real_export_matches_teacher_prompts(r2r_dataset, tmp_path):
    db = open_database(f"sqlite:///{tmp_path / 'studio.db'}")
    instructions = r2r_dataset.instructions("val_seen")[:3]
    rollouts = run_rollouts(r2r_dataset, instructions, ShortestPathPolicy(r2r_dataset))
    metrics, _ = score_rollouts(r2r_dataset, "val_seen", rollouts)
    run_id = record_run(db, r2r_dataset, ModelInfo("shortest"), "val_seen", "greedy", rollouts, metrics)
    first = rollouts[0]
    step = episode_steps(db, run_id, first.instr_id)[0]
    view = step["candidates"][0]["view"]
    edit = record_edit(db, r2r_dataset, first.scan, step["viewpoint"], view, "a hallway with a red rug 🙂",
                       scope="correction", author="ann", decision_id=step["id"])
    create_set(db, "real", "ann")
    add_items(db, "real", [edit.id], status="submitted")
    review_item(db, "real", edit.id, "accepted", "rev")
    manifest = export_set(db, "real", tmp_path / "out", allow_eval_splits=True)
    assert manifest["counts"]["records"] == 1 and manifest["counts"]["train_examples"] > 0
    [record] = [json.loads(line) for line in (tmp_path / "out" / "records.jsonl").read_text(encoding="utf-8").splitlines()]
    assert record["prompt_before_matches_run"] and "a hallway with a red rug 🙂" in record["prompt_after"]
    corrected = _world_with_captions(tmp_path, r2r_dataset.root, first.scan, tmp_path / "out" / "captions" / f"{first.scan}.json")
    train = [json.loads(line) for line in (tmp_path / "out" / "train.jsonl").read_text(encoding="utf-8").splitlines()]
    assert first.instr_id in {r["instr_id"] for r in train if r["split"] == "val_seen"}
    for record in train[:40]:
        assert (record["prompt"], record["answer"]) == teacher_prompt(corrected, record["split"], record["instr_id"], record["step"])
    db.close()
