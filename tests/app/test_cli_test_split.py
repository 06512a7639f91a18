"""A split without goals (R2R's test split: each ``path`` holds only the start, LANGNAV_FORMAT §1)
is rolled out for a leaderboard submission, never scored as if the start were the goal."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from app.commands.studio import choose_split
from core.errors import ConfigError, DataError, NoGoalError
from core.eval.metrics import score_path


def _with_test_split(world, episodes=None):
    """The synthetic world plus ``annotations/R2R_test.json``: val_seen's episodes cut to their start."""
    cut = [{**e, "path": e["path"][:1]} for e in world.EPISODES["val_seen"]]
    for entry in cut:
        entry.pop("distance")
    world.save("annotations/R2R_test.json", episodes if episodes is not None else cut)
    return world


def test_eval_on_a_test_split_writes_trajectories_and_no_metrics(synthetic_world, capsys, tmp_path):
    world = _with_test_split(synthetic_world)
    out = tmp_path / "submission.json"
    argv = ["eval", "--data", str(world.root), "--split", "test", "--policy", "random", "--seed", "1", "--out", str(out)]
    assert main([*argv, "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["metrics"] is None and payload["intervals"] is None and payload["has_goals"] is False
    entries = json.loads(out.read_text(encoding="utf-8"))
    assert [e["instr_id"] for e in entries] == ["1_0", "1_1", "1_2", "2_0", "2_1", "2_2"]
    assert all(e["trajectory"][0][0] == {"1": "e", "2": "b"}[e["instr_id"][0]] for e in entries)
    assert all("teacher_choice" not in s for e in entries for s in e["steps"])  # no goal, no teacher (not "stop")
    assert main([*argv, "--overwrite"]) == 0
    text = capsys.readouterr().out
    assert "no metrics: test has no goals" in text and "leaderboard submission" in text and "SR" not in text


def test_scoring_or_teaching_on_a_split_without_goals_is_refused(synthetic_world, capsys, tmp_path):
    world = _with_test_split(synthetic_world)
    out = tmp_path / "submission.json"
    assert main(["eval", "--data", str(world.root), "--split", "test", "--policy", "random", "--out", str(out)]) == 0
    capsys.readouterr()
    refusals = {
        ("score", "--data", str(world.root), "--split", "test", str(out)): "nothing to score against: split test",
        ("eval", "--data", str(world.root), "--split", "test"):  # the oracle needs one
            "--policy='shortest': a policy that needs no goal on split test",
        ("eval", "--data", str(world.root), "--split", "test", "--policy", "random", "--record",
         "--db", f"sqlite:///{tmp_path / 'studio.db'}"): "--split='test': a split with goals to --record a run",
        ("demos", "--data", str(world.root), "--split", "test", "--out", str(tmp_path / "demos.jsonl")):
            "--split='test': a split with goals: demonstrations follow the teacher to the goal, and "
            f"{world.root / 'annotations' / 'R2R_test.json'} has none",
        ("train", "--data", str(world.root), "--split", "test", "--out", str(tmp_path / "model")):
            "--split='test': a split with goals: demonstrations follow",
    }
    for argv, message in refusals.items():
        assert main(list(argv)) == 2, argv
        assert message in capsys.readouterr().err, argv
    assert not (tmp_path / "studio.db").exists() and not (tmp_path / "demos.jsonl").exists() and not (tmp_path / "model").exists()
    with pytest.raises(NoGoalError, match="holds only the start viewpoint"):
        score_path(world.dataset().graph(world.SCAN), ["e", "a"], ["e"])


def test_the_studio_does_not_open_a_split_without_goals(synthetic_world):
    world = _with_test_split(synthetic_world)
    dataset = world.dataset()
    with pytest.raises(ConfigError, match="--split='test': a split with goals"):
        choose_split(dataset, "test")
    assert choose_split(dataset, None) == "val_seen"  # the last split with goals, not test


def test_a_lone_start_among_full_paths_is_a_truncated_entry(synthetic_world):
    episodes = [dict(e) for e in synthetic_world.EPISODES["val_seen"]]
    episodes[1]["path"] = episodes[1]["path"][:1]
    synthetic_world.save("annotations/R2R_val_seen.json", episodes)
    with pytest.raises(DataError, match=r"R2R_val_seen\.json: \[1\]\.path: the path holds only the start viewpoint while"):
        synthetic_world.dataset().episodes("val_seen")


def test_training_splits_leave_out_a_split_without_goals(synthetic_world):
    """An export with --allow-eval-splits (and the loop) rebuilds demonstrations on every split
    it may: a test split beside them has no teacher and is left out, not an error."""
    from storage.demonstrations import training_splits

    dataset = _with_test_split(synthetic_world).dataset()
    assert dataset.splits() == ["train", "val_seen", "test"]
    assert training_splits(dataset, allow_eval_splits=True) == ["train", "val_seen"]
    assert training_splits(dataset) == ["train"]
