"""``langnav eval --true-captions``: the generated world with every ledger corruption restored."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from core.counterfactual import true_captions, truth_for
from core.errors import DataError
from storage.browse import run_episodes
from storage.database import open_database
from storage.runs import episode_steps


def test_true_captions_restore_exactly_the_ledger_corruptions(small_dataset):
    truth = truth_for(small_dataset)
    scan = small_dataset.scans()[0]
    overlay = true_captions(small_dataset, [scan])
    corruptions = truth.corruptions(scan)
    assert corruptions and overlay.overrides == {c.key: c.true_text for c in corruptions}
    for c in corruptions:
        assert small_dataset.captions.caption(*c.key).global_cap == c.corrupted_text != c.true_text
        assert overlay.caption(*c.key).global_cap == c.true_text
    assert len(true_captions(small_dataset).overrides) == sum(len(truth.corruptions(s)) for s in small_dataset.scans())


def test_true_captions_need_a_ledger(synthetic_world):
    with pytest.raises(DataError, match="ledger: missing"):
        true_captions(synthetic_world.dataset())


def _shown(url, run, dataset, corrupted):
    """(stored caption, corruption) for every stored candidate view that the ledger marks corrupted."""
    db = open_database(url)
    try:
        return [(c["caption"], corrupted[key]) for e in run_episodes(db, run)
                for s in episode_steps(db, run, e.instr_id)
                for c in s["candidates"]
                if (key := (dataset.episode("val_unseen", e.instr_id)[0].scan, s["viewpoint"], c["view"])) in corrupted]
    finally:
        db.close()


def test_eval_true_captions_runs_and_stores_the_restored_views(small_world, small_dataset, tmp_path, capsys):
    url = f"sqlite:///{tmp_path / 'studio.db'}"
    runs = {}
    for flag in ([], ["--true-captions"]):
        argv = ["eval", "--data", str(small_world), "--split", "val_unseen", "--policy", "random", "--seed", "2",
                "--record", "--db", url, "--json", *flag]
        assert main(argv) == 0
        payload = json.loads(capsys.readouterr().out)
        runs[bool(flag)] = payload
    scans = {e.scan for e in small_dataset.episodes("val_unseen")}
    corrupted = {c.key: c for s in scans for c in truth_for(small_dataset).corruptions(s)}
    assert runs[True]["true_captions"] == len(corrupted) > 0 and runs[False]["true_captions"] is None
    restored = _shown(url, runs[True]["run"], small_dataset, corrupted)
    original = _shown(url, runs[False]["run"], small_dataset, corrupted)
    assert restored and all(caption == c.true_text for caption, c in restored)
    assert original and all(caption == c.corrupted_text for caption, c in original)
    # blame and sweeps read the run's own captions back (app.run_inputs.RunInputs.captions)
    import argparse

    from app.run_inputs import open_run

    db = open_database(url)
    try:
        inputs = {flag: open_run(db, argparse.Namespace(run=runs[flag]["run"], data=None, limit=None)) for flag in runs}
    finally:
        db.close()
    assert inputs[False].captions is None
    assert inputs[True].captions.overrides == {(scan, viewpoint, view): corrupted[(scan, viewpoint, view)].true_text
                                               for scan, viewpoint, view in inputs[True].captions.overrides}
    shown = {key for key in corrupted if any(caption == corrupted[key].true_text for caption, c in restored if c.key == key)}
    assert set(inputs[True].captions.overrides) == shown  # exactly the corrupted views the run showed


def test_eval_true_captions_on_data_without_a_ledger_is_one_error_line(synthetic_world, capsys):
    assert main(["eval", "--data", str(synthetic_world.root), "--true-captions"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "ledger: missing" in err and len(err.splitlines()) == 1
