"""Blame and sweep results in a real SQLite database (storage/blames.py, revision 0002)."""

from __future__ import annotations

import json

import pytest
from sqlalchemy import inspect

from core.counterfactual import blame_run, parse_rules, sweep_run
from core.errors import DataError, UnknownIdError
from core.eval import run_rollouts, score_rollouts
from storage import (
    ModelInfo, blame_report, blame_reports, check_run_dataset, episode_blame, open_database, record_blame,
    record_run, record_sweep, run_rollouts as stored_rollouts, sweep_reports,
)
from storage.database import current_revision, head_revision
from tests.counterfactual.overlap_decider import OverlapDecider
from tests.counterfactual.world import story_world


@pytest.fixture
def stored(synthetic_world, tmp_path):
    world = story_world(synthetic_world.dataset())
    rollouts = run_rollouts(world.dataset, world.dataset.instructions("val_seen"), OverlapDecider(), captions=world.captions)
    db = open_database(f"sqlite:///{tmp_path / 'studio.db'}")
    metrics, _ = score_rollouts(world.dataset, "val_seen", rollouts)
    run = record_run(db, world.dataset, ModelInfo("overlap"), "val_seen", "score", rollouts, metrics, captions=world.captions)
    yield world, rollouts, db, run
    db.close()


def test_the_revision_is_applied_and_runs_come_back_as_rollouts(stored):
    world, rollouts, db, run = stored
    assert current_revision(db) == head_revision()
    assert {"blame_reports", "episode_blames", "sweep_reports"} <= set(inspect(db.engine).get_table_names())
    back = stored_rollouts(db, run)
    assert [(r.instr_id, r.path, r.trajectory) for r in back] == [(r.instr_id, r.path, r.trajectory) for r in rollouts]
    assert [r.steps for r in back] == [r.steps for r in rollouts]
    assert [r.instr_id for r in stored_rollouts(db, run, failed_only=True)] == ["1_0", "1_1", "1_2"]
    with pytest.raises(UnknownIdError, match="unknown run 99"):
        stored_rollouts(db, 99)


def test_blame_reports_round_trip(stored):
    world, rollouts, db, run = stored
    decider = OverlapDecider()
    report = blame_run(world.dataset, "val_seen", stored_rollouts(db, run), decider, decider, world.truth,
                       parse_rules(["view -> stairs"]), world.captions)
    blames = [json.loads(json.dumps(b.as_dict())) for b in report.blames]
    report_id = record_blame(db, run, report.summary(), blames, {"rules": ["view -> stairs"]})
    stored_report = blame_report(db, report_id)
    assert stored_report.summary == json.loads(json.dumps(report.summary()))
    assert [e["instr_id"] for e in stored_report.episodes] == ["1_0", "1_1", "1_2"]
    assert [r.id for r in blame_reports(db, run)] == [report_id]
    assert episode_blame(db, run, "1_0")["best_edit"]["kind"] == "restore"
    assert episode_blame(db, run, "2_0") is None
    with pytest.raises(UnknownIdError, match="no episode '9_0'"):
        record_blame(db, run, {}, [{**blames[0], "instr_id": "9_0"}])
    assert [r.id for r in blame_reports(db, run)] == [report_id]  # nothing written by the failed call


def test_sweeps_round_trip_and_foreign_datasets_are_refused(stored, r2r_dataset):
    world, rollouts, db, run = stored
    sweep = sweep_run(world.dataset, "val_seen", rollouts, OverlapDecider(), parse_rules(["view -> stairs"]),
                      OverlapDecider(), world.captions).as_dict()
    sweep_id = record_sweep(db, run, sweep["rules"], sweep["slices"], sweep["episodes"])
    (back,) = sweep_reports(db, run)
    assert back.id == sweep_id and back.rules == ("view -> stairs",)
    assert back.slices["all"]["flips"] == sweep["slices"]["all"]["flips"]
    assert check_run_dataset(db, run, world.dataset).split == "val_seen"
    with pytest.raises(DataError, match=f"run {run} was made on another dataset"):
        check_run_dataset(db, run, r2r_dataset)


def test_a_run_on_the_same_folder_whose_files_changed_says_so(stored, synthetic_world):
    """Not "another dataset (the same folder): pass --data the same folder"."""
    _, _, db, run = stored
    episodes = synthetic_world.load("annotations/R2R_train.json")
    episodes[0]["instructions"].append("A fourth instruction.")
    synthetic_world.save("annotations/R2R_train.json", episodes)
    with pytest.raises(DataError, match=f"run {run} was made on {synthetic_world.root} as its files were then: "
                                        "they have changed since"):
        check_run_dataset(db, run, synthetic_world.dataset())


def test_proposing_nothing_creates_no_set(tmp_path, synthetic_world):
    from storage import open_database, propose_fixes
    from storage.browse import set_names

    db = open_database(f"sqlite:///{tmp_path / 'x.db'}")
    try:
        assert propose_fixes(db, synthetic_world.dataset(), [], "empty-proposal", "tester") == []
        assert "empty-proposal" not in set_names(db)
    finally:
        db.close()


def test_a_proposed_fix_is_recorded_at_the_blamed_decision_and_exported_with_its_context(stored, tmp_path):
    """`blame --propose` logs each fix at the decision it was found at, as the studio logs an edit
    made there: the export's record then carries that decision (instruction, step, prompts), and
    the studio's history of that episode lists it, instead of an edit of nowhere."""
    from app.commands.blame import _fixes
    from storage import get_edit, propose_fixes, review_item, submit_set
    from storage.export import export_set
    from storage.runs import decision_id

    world, _, db, run = stored
    decider = OverlapDecider()
    report = blame_run(world.dataset, "val_seen", stored_rollouts(db, run), decider, decider, world.truth,
                       captions=world.captions)
    fixes = _fixes(report.blames)
    assert fixes and fixes[0].instr_id == "1_0"
    (first, *_) = propose_fixes(db, world.dataset, fixes, "proposed", "tester", run_id=run)
    blamed = report.blames[0]
    assert get_edit(db, first).decision_id == decision_id(db, run, "1_0", blamed.step)
    submit_set(db, "proposed")
    review_item(db, "proposed", first, "accepted", "tester")
    export_set(db, "proposed", tmp_path / "export")
    records = [json.loads(line) for line in (tmp_path / "export" / "records.jsonl").read_text().splitlines()]
    (record,) = [r for r in records if first in [e["id"] for e in r["edits"]]]
    assert (record["instr_id"], record["step"]) == ("1_0", blamed.step) and record["prompt_before"]


def test_a_proposal_refused_half_way_logs_none_of_its_fixes(stored):
    """`propose_fixes` finds every fix's decision and checks the set's name before it logs the
    first, and logs them in one transaction: a fix at a step the run lacks (or a set name the log
    cannot hold) logged the fixes before it and left them in no set, for no one to review."""
    from core.errors import UnknownIdError
    from storage import EditError, episode_steps, list_edits, propose_fixes
    from storage.blames import ProposedFix

    world, _, db, run = stored
    scan = world.dataset.episode("val_seen", "1_0")[0].scan
    keys = [(scan, s["viewpoint"], c["view"]) for s in episode_steps(db, run, "1_0") for c in s["candidates"]]
    good = ProposedFix(keys[0], "a staircase going up", "rule", "1_0", 1)
    other = (scan, keys[0][1], (keys[0][2] + 1) % 36)
    with pytest.raises(UnknownIdError, match="no step 99"):
        propose_fixes(db, world.dataset, [good, good._replace(key=other, step=99)], "proposed", "tester", run_id=run)
    with pytest.raises(EditError, match="set name: expected a non-empty name of at most 200 characters"):
        propose_fixes(db, world.dataset, [good], "s" * 201, "tester", run_id=run)
    assert list_edits(db) == []


def test_a_proposal_is_one_transaction_its_fixes_and_their_set_items(stored):
    """`propose_fixes` commits once: the fixes, the new set and its items. It logged the fixes in
    one transaction and made the set and added them in two more, so a proposal interrupted
    between them (Ctrl-C, the server gone) left logged fixes in no set, for no one to review."""
    from sqlalchemy import event
    from storage import episode_steps, list_edits, propose_fixes, set_items
    from storage.blames import ProposedFix

    world, _, db, run = stored
    scan = world.dataset.episode("val_seen", "1_0")[0].scan
    keys = [(scan, s["viewpoint"], c["view"]) for s in episode_steps(db, run, "1_0") for c in s["candidates"]][:2]
    fixes = [ProposedFix(key, f"a staircase going up {i}", "rule", "1_0", 1) for i, key in enumerate(keys)]
    commits: list[int] = []
    event.listen(db.engine, "commit", lambda connection: commits.append(1))
    ids = propose_fixes(db, world.dataset, fixes, "proposed", "tester", run_id=run)
    assert len(commits) == 1
    assert sorted(item.edit.id for item in set_items(db, "proposed")) == sorted(ids) == [e.id for e in list_edits(db)]
    again = propose_fixes(db, world.dataset, [fixes[0]._replace(text="a red door")], "proposed", "tester", run_id=run)
    assert len(commits) == 2 and again and again[0] in [e.id for e in list_edits(db)]


def test_two_failures_fixing_one_view_with_different_texts_are_said_to_disagree(stored):
    """1_0 and 1_2 go wrong at the same view: 1_0's best correction restores its true caption,
    1_2's is a room rewrite ('a hallway'). One proposal holds one correction per view (the first
    failure's), so 1_2's fix is not proposed, and the restored text does not fix 1_2: the merge
    report names the view, both texts, and that; `--propose`'s lines say so rather than only
    "proposed 1 correction edit(s)"."""
    from app.commands.blame import _fixes, merge_lines, proposal_merges, proposal_text
    from storage import get_edit, propose_fixes
    from tests.counterfactual.world import TRUE_TEXT

    world, _, db, run = stored
    decider = OverlapDecider()
    report = blame_run(world.dataset, "val_seen", stored_rollouts(db, run), decider, decider, world.truth,
                       captions=world.captions)
    fixes = _fixes(report.blames)
    assert [(f.instr_id, f.key, f.text) for f in fixes] == [("1_0", world.corrupted_key, TRUE_TEXT),
                                                             ("1_2", world.corrupted_key, "a hallway")]
    ids = propose_fixes(db, world.dataset, fixes, "proposed", "tester", run_id=run)
    assert [get_edit(db, i).new_text for i in ids] == [TRUE_TEXT]  # the first failure's text; 1_2's is not logged
    merges = proposal_merges(fixes, report.blames)
    scan, viewpoint, view = world.corrupted_key
    assert merges == {"fixes": 2, "views": 1, "merged": 1, "conflicts": [
        {"scan": scan, "viewpoint": viewpoint, "view": view, "kept": {"text": TRUE_TEXT, "instr_id": "1_0", "step": 1},
         "dropped": [{"text": "a hallway", "instr_id": "1_2", "step": 1, "kept_text_fixes": False}]}]}
    assert proposal_text("proposed", [get_edit(db, i) for i in ids], 1) == "  proposed 1 correction edit(s) as drafts in set 'proposed'"
    assert merge_lines(merges) == [
        "  2 fix(es) touch 1 view(s): 1 merged into an earlier failure's fix of the same view (one correction per view)",
        f"  view {scan} {viewpoint} {view}: fixes disagree; proposed {TRUE_TEXT!r} (blame 1_0 step 1); not proposed: "
        "'a hallway' (blame 1_2 step 1: the proposed text does not fix that step)"]
    same = proposal_merges(fixes[:1] * 2, report.blames)
    assert (same["merged"], same["conflicts"]) == (1, []) and len(merge_lines(same)) == 1
    assert merge_lines(proposal_merges(fixes[:1], report.blames)) == []
