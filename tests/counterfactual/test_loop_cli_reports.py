"""What ``langnav loop`` says of what it compared: the held-out warning (which of the compared
paths the adapter was trained on, and the disjoint split) and a comparison that covers only part of
the split (an imported run). A generated world, a tiny real LM saved as a checkpoint directory, its
runs stored in a real SQLite file."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from app.commands.loop import summary_text as loop_text
from core.world import Dataset
from storage import open_database, run_source
from tests.counterfactual.conftest import accepted_set, imported_run

pytest.importorskip("torch")


def test_the_held_out_warning_points_at_the_disjoint_split_when_one_was_given():
    from app.commands.loop import loop_warnings

    result = {"trained_paths_on": {"val_unseen": 2, "val_seen": 0}, "train_steps": 50}
    assert loop_warnings(result, "val_unseen", None) == [
        "warning: the adapter was trained on 2 path(s) of val_unseen, the split compared on: its gains there are not "
        "held-out results (compare on another split with --disjoint-split)"]
    assert loop_warnings(result, "val_unseen", "val_seen")[0].endswith(
        "not held-out results (the val_seen comparison (--disjoint-split) is the held-out one)")
    touched = {"trained_paths_on": {"val_unseen": 2, "val_seen": 1}, "train_steps": 50}
    assert loop_warnings(touched, "val_unseen", "val_seen")[1].endswith(
        "(choose a --disjoint-split whose paths the corrections do not touch)")


def test_the_held_out_warning_counts_only_the_compared_paths_the_adapter_was_trained_on(setup, capsys, tmp_path):
    """Found running loop --disjoint-split train --limit 5 on real R2R: the adapter was trained on 7
    train paths, none of them among the 5 instructions compared (2 other paths), yet the loop warned
    "trained on 7 path(s) of train, the split compared on: its gains there are not held-out results"
    and stored the arm as "adapter trained on 7 of its paths" (the run held 2). It counted every
    trained path of the split; now it counts those of the instructions the arm evaluated."""
    import shutil

    from core.prompting.template import PromptOptions
    from core.world.simulator import Simulator
    from storage import record_edit
    from core.prompting.teacher_prompts import teacher_walk

    url = f"sqlite:///{tmp_path / 'studio.db'}"
    shutil.copy(setup["root"] / "studio.db", tmp_path / "studio.db")
    dataset = Dataset(setup["root"] / "world")
    assert main(["eval", "--data", str(dataset.root), "--split", "val_unseen", "--policy", "lm", "--model",
                 str(setup["root"] / "model"), "--decode", "score", "--limit", "3", "--record", "--db", url, "--json"]) == 0
    run = str(json.loads(capsys.readouterr().out)["run"])
    first = dataset.instructions("val_unseen")[0][0]  # run A: its 3 instructions, one path
    simulator = Simulator(dataset)
    scan, viewpoint, view = next((e.scan, v, p.candidate.view) for e in dataset.episodes("val_unseen")
                                 for panorama, _, v in teacher_walk(simulator, e, PromptOptions()) if v not in first.path
                                 for p in panorama.candidates)
    db = open_database(url)
    try:  # a view offered where run A's teacher path never stands
        edit = record_edit(db, dataset, scan, viewpoint, view, "a red kitchen with a stove", scope="correction", author="ann")
        accepted_set(db, "fix", [edit.id])
    finally:
        db.close()
    out = tmp_path / "loop"
    assert main(["loop", "--set", "fix", "--run", run, "--out", str(out), "--db", url, "--epochs", "1",
                 "--allow-eval-splits", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    trained = {json.loads(line)["instr_id"].rpartition("_")[0]
               for line in (out / "export" / "train.jsonl").read_text().splitlines()
               if json.loads(line)["split"] == "val_unseen"}
    assert trained and str(first.path_id) not in trained
    assert result["trained_paths_on"]["val_unseen"] == 0  # it was len(trained)
    assert not any(w.startswith("warning: the adapter was trained on")
                   for w in loop_text(result, "val_unseen", None).splitlines())
    db = open_database(url)
    try:
        assert "trained_on_split" not in run_source(db, result["run_b"]).config
    finally:
        db.close()


def test_the_loop_on_an_imported_run_says_how_many_episodes_of_the_split_it_compares(setup, capsys, tmp_path):
    """An imported run keeps only its records' episodes (`storage.ingest`): the loop re-evaluated
    and compared that one episode of val_unseen's and printed its SR lines as if of the split. It
    now says, and `--json` holds, how many of the split's episodes the comparisons cover."""
    target, imported, _ = imported_run(setup, tmp_path, capsys)
    dataset = Dataset(setup["root"] / "world")
    out, total = tmp_path / "loop", len(dataset.instructions("val_unseen"))
    assert main(["loop", "--set", "fix", "--run", str(imported), "--out", str(out), "--db", target, "--epochs", "1",
                 "--allow-eval-splits", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert (result["episodes_compared"], result["split_episodes"], result["run_a_imported"]) == (1, total, True)
    assert result["same_split"]["shared"] == 1
    assert (f"  (every val_unseen comparison covers run {imported}'s 1 of the {total} episodes of val_unseen: an imported "
            "run keeps only its records' episodes; not a result on the whole split)") in loop_text(result, "val_unseen", None).splitlines()
    whole = {**result, "episodes_compared": total, "run_a_imported": False}
    assert "not a result on the whole split" not in loop_text(whole, "val_unseen", None)
