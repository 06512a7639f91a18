"""Blame in a small generated world, scored against its ledger (read back independently)."""

from __future__ import annotations

import json

import pytest

from core.counterfactual import blame_run, candidate_edits, redecide, step_contexts, truth_for
from core.counterfactual.edits import restore_edits
from core.eval import run_rollouts
from core.procgen.world import WorldConfig, build_world
from core.world import Dataset
from tests.counterfactual.overlap_decider import OverlapDecider


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("world") / "w"
    # seed 3: among its blamed failures, six have a culprit (a corruption whose restoration fixes the step)
    build_world(root, WorldConfig(seed=3, scans=2, train_paths=2, val_seen_paths=1, val_unseen_paths=6, caption_error_rate=0.3))
    return Dataset(root)


def raw_corruptions(dataset: Dataset) -> dict[tuple[str, str, int], dict]:
    """Every corruption of the world, read straight from the ledger files."""
    found = {}
    for path in sorted((dataset.root / "ledger").glob("*.json")):
        data = json.loads(path.read_text(encoding="utf-8"))
        for c in data["corruptions"]:
            found[(data["scan"], c["viewpoint"], int(c["view"]))] = c
    return found


def test_ledger_truth_matches_the_files(world, r2r_dataset):
    truth = truth_for(world)
    raw = raw_corruptions(world)
    assert raw, "a 30% error rate must corrupt some captions"
    for key, c in list(raw.items())[:50]:
        found = truth.corruption(key)
        assert (found.kind, found.true_text, found.corrupted_text) == (c["kind"], c["true_text"], c["corrupted_text"])
        assert world.captions.caption(*key).global_cap == c["corrupted_text"]  # what the agent sees
    assert truth_for(r2r_dataset) is None


def test_restore_edits_are_exactly_the_corrupted_views(world):
    truth, raw = truth_for(world), raw_corruptions(world)
    decider = OverlapDecider()
    rollouts = run_rollouts(world, world.instructions("val_unseen")[:6], decider)
    checked = 0
    for r in rollouts:
        episode, k = world.episode("val_unseen", r.instr_id)
        for context in step_contexts(world, episode, k, r):
            expected = {key: raw[key]["true_text"] for key in context.view_keys() if key in raw}
            edits = restore_edits(context, truth)
            assert {e.keys()[0]: e.overrides[0][1] for e in edits} == expected
            assert all(e.uses_truth for e in edits)
            assert not any(e.uses_truth for e in candidate_edits(context, None))
            checked += len(expected)
    assert checked > 0


def test_blame_precision_and_recall_against_the_ledger(world):
    raw = raw_corruptions(world)
    decider = OverlapDecider()
    rollouts = run_rollouts(world, world.instructions("val_unseen"), decider)
    report = blame_run(world, "val_unseen", rollouts, decider, decider, truth_for(world))
    blamed = [(b, set(b.blamed)) for b in report.blames]
    corrupted = [{k for k in b.context.view_keys() if k in raw} for b in report.blames]
    hits = sum(len(keys & c) for (_, keys), c in zip(blamed, corrupted))
    ledger = report.summary()["ledger"]
    assert ledger["hits"] == hits
    assert ledger["corrupted_views"] == sum(len(c) for c in corrupted)
    assert ledger["precision"] == pytest.approx(hits / sum(len(k) for _, k in blamed))
    views = sum(len(b.context.view_keys()) for b in report.blames)
    assert ledger["base_rate"] == pytest.approx(sum(len(c) for c in corrupted) / views)
    if ledger["corrupted_views"]:
        assert ledger["recall"] == pytest.approx(hits / ledger["corrupted_views"])
    by_basis = ledger["by_basis"]
    assert set(by_basis) == {b.blame_basis for b in report.blames}
    assert sum(v["hits"] for v in by_basis.values()) == hits
    assert sum(v["blamed_views"] for v in by_basis.values()) == sum(len(k) for _, k in blamed)
    # culprits, re-derived by restoring each corrupted caption of the step alone
    culprits = [{k for k in c if redecide(decider, b.context, {k: raw[k]["true_text"]}).after.choice
                 == b.context.teacher_choice} for b, c in zip(report.blames, corrupted)]
    assert [set(b.culprits) for b in report.blames] == culprits
    scores = ledger["culprits"]
    assert scores["views"] == sum(map(len, culprits)) and scores["steps"] == sum(map(bool, culprits))
    assert scores["hits"] == sum(len(keys & c) for (_, keys), c in zip(blamed, culprits))
    assert scores["views"] > 0 and scores["recall"] == pytest.approx(scores["hits"] / scores["views"])
    assert 0 < scores["base_rate"] <= 1
    # a restore fix is only ever proposed where the ledger has a corruption
    for b in report.blames:
        for o in b.search.outcomes:
            if o.edit.kind == "restore":
                assert all(key in raw for key in o.edit.keys())


def test_the_benchmark_places_every_view_of_the_blamed_steps_by_corruption_kind_and_role(world):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from bench_counterfactual import corruption_roles

    raw = raw_corruptions(world)
    decider = OverlapDecider()
    rollouts = run_rollouts(world, world.instructions("val_unseen"), decider)
    report = blame_run(world, "val_unseen", rollouts, decider, None, truth_for(world))
    rows = corruption_roles(report.blames, truth_for(world))
    influences = [i for b in report.blames for i in b.occlusion.influences]
    assert sum(r["views"] for r in rows.values()) == len(influences)
    assert sum(r["views"] for kind, r in rows.items() if kind != "clean") == sum(i.key in raw for i in influences)
    assert "clean" in rows and len(rows) > 1  # this world shows corrupted captions at first wrong steps
    for kind, row in rows.items():
        assert row["chosen"] + row["teacher"] + row["other"] == row["views"]
        if kind != "clean":
            assert row["views"] == sum(i.key in raw and raw[i.key]["kind"] == kind for i in influences)
    chosen = sum(i.candidates and b.context.recorded_choice in i.candidates for b in report.blames for i in b.occlusion.influences)
    assert sum(r["chosen"] for r in rows.values()) == chosen


def test_the_benchmark_restores_every_corrupted_caption_of_each_first_wrong_step(world):
    import sys
    from pathlib import Path

    from core.world.captions import CaptionOverlay

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from bench_counterfactual import restore_all

    raw = raw_corruptions(world)
    decider = OverlapDecider()
    rollouts = {r.instr_id: r for r in run_rollouts(world, world.instructions("val_unseen"), decider)}
    report = blame_run(world, "val_unseen", list(rollouts.values()), decider, None, truth_for(world))
    counts = restore_all(report.blames, truth_for(world), decider)
    expected = {"steps": 0, "changed": 0, "teacher": 0, "steps_on_path": 0, "teacher_on_path": 0}
    for b in report.blames:  # independently: the step rebuilt from the raw ledger's true texts, then decided
        keys = [k for k in b.context.view_keys() if k in raw]
        if not keys:
            continue
        episode, k = world.episode("val_unseen", b.instr_id)
        overlay = CaptionOverlay(world.captions, {key: raw[key]["true_text"] for key in keys})
        fixed = step_contexts(world, episode, k, rollouts[b.instr_id], [b.step], overlay)[0]
        after = decider.decide(fixed.prompt, fixed.panorama).choice
        roles = {b.context.view_key(i) for i in (b.context.recorded_choice, b.context.teacher_choice) if i is not None}
        expected["steps"] += 1
        expected["changed"] += after != decider.decide(b.context.prompt, b.context.panorama).choice
        expected["teacher"] += after == b.context.teacher_choice
        expected["steps_on_path"] += bool(roles & set(keys))
        expected["teacher_on_path"] += bool(roles & set(keys)) and after == b.context.teacher_choice
    assert expected["steps"] > 0 and expected["changed"] > 0 and {k: counts[k] for k in expected} == expected
    assert counts["teacher_share"] == pytest.approx(expected["teacher"] / expected["steps"])
