"""Exports of correction sets (records, demonstrations, caption files, manifest); importing
them back is tested in ``test_import.py``."""

from __future__ import annotations

import json
import shutil

import datasets
import pytest
from sqlalchemy import select, update

from app.cli import main
from core.errors import DataError
from core.prompting.teacher_prompts import teacher_prompt
from core.world import Dataset
from storage import (
    add_items, create_set, episode_steps, list_edits, open_database, record_counterfactual, record_edit, review_item,
    set_items, submit_set,
)
from storage.export import ExportError, confined, export_set, verify_manifest
from storage.ingest import import_records
from storage.schema import CaptionEditRow, StepDecisionRow
from tests.storage.curated import FIX_TEXT, records_of as _records

def test_export_writes_records_demonstrations_captions_and_manifest(curated, tmp_path):
    db, dataset, decision, edits = curated
    out = tmp_path / "export"
    manifest = export_set(db, "fixes", out)
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == [
        "captions/synth01.json", "manifest.json", "records.jsonl", "train.jsonl"]
    assert manifest["counts"]["records"] == 2 and manifest["counts"]["by_edit_type"] == {"caption_fix": 1, "counterfactual_probe": 1}
    assert manifest["counts"]["by_review"] == {"accepted": 2} and manifest["counts"]["by_split"] == {"val_seen": 2}
    assert verify_manifest(out) == json.loads((out / "manifest.json").read_text())
    fix, probe = _records(out)
    assert (fix["edit_type"], fix["instr_id"], fix["step"], fix["viewpoint"], fix["split"]) == ("caption_fix", "1_1", 2, "a", "val_seen")
    # the top-level view is the way the agent faced at the decision (as documented), not the corrected view
    assert fix["view"] == probe["view"] == decision["view"] == 12  # at a the agent faces view 12 (b and f's)
    assert [e["view"] for e in probe["edits"]] == [14]  # the probe's edited view is c's: another key
    assert fix["instruction"] == "Go up." and fix["author"] == "ann" and fix["edits"][0]["reason"] == "wrong room"
    edited = [c for c in fix["candidates"] if c["edited"]]
    assert [c["viewpoint"] for c in edited] == ["b", "f"] and all(c["edited_caption"] == FIX_TEXT for c in edited)
    assert all(c["original_caption"] == "a view 12" for c in edited)
    assert FIX_TEXT in fix["prompt_after"] and FIX_TEXT not in fix["prompt_before"] and fix["prompt_before_matches_run"]
    assert (fix["choice_after"], fix["flipped"]) == (edits["flipped_to"], edits["flipped_to"] != decision["choice"])
    assert fix["probabilities_after"][-1] == 0.6 and fix["rerollout"]["trajectory"][1]["viewpoint"] == "c"
    assert fix["teacher_action"]["choice"] == decision["teacher_choice"]
    assert fix["model"]["name"] == "random" and fix["template_revision"].startswith("langnav-") and fix["captioner_revision"]
    # a probe changes this decision's panorama only; its history is the original
    assert probe["prompt_after"].count("stairs going up") == 1 and probe["flipped"] is None
    assert probe["prompt_after"].split("Step 2:")[0] == probe["prompt_before"].split("Step 2:")[0]
    # the corrected caption file is the base file with only the accepted fix swapped in
    base = json.loads((dataset.root / "captions" / "synth01.json").read_text())
    corrected = json.loads((out / "captions" / "synth01.json").read_text(encoding="utf-8"))
    base["a"]["12"]["global_cap"] = FIX_TEXT
    assert corrected == base


def test_decision_details_are_exported_as_sorted_compact_json(curated, tmp_path):
    db, _, decision, _ = curated
    details = {"scores": [{"probability": 0.75, "caption": "a café <b>hall</b>"}], "greedy_text": "Stop", "a": {"z": 1, "b": None}}
    db.write(lambda session: session.execute(update(StepDecisionRow).where(StepDecisionRow.id == decision["id"]).values(details=details)))
    export_set(db, "fixes", tmp_path / "export")
    for record in _records(tmp_path / "export"):
        text = record["decision"]["details_json"]
        assert json.loads(text) == details and text == json.dumps(details, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def test_datasets_library_reads_records_and_train(curated, tmp_path):
    db, _, _, _ = curated
    out = tmp_path / "export"
    export_set(db, "fixes", out)
    records = datasets.load_dataset("json", data_files=str(out / "records.jsonl"), split="train")
    train = datasets.load_dataset("json", data_files=str(out / "train.jsonl"), split="train")
    assert records.num_rows == 2 and records[0]["candidates"][0]["edited_caption"]
    assert set(train.column_names) == {"instr_id", "step", "prompt", "answer", "scan", "split"} and train.num_rows > 0


def test_train_jsonl_equals_teacher_prompts_on_the_corrected_caption_files(curated, tmp_path):
    db, dataset, _, _ = curated
    out = tmp_path / "export"
    export_set(db, "fixes", out)
    train = [json.loads(line) for line in (out / "train.jsonl").read_text(encoding="utf-8").splitlines()]
    assert {r["split"] for r in train} == {"train"}  # eval splits stay out by default
    assert {r["instr_id"] for r in train} == {"3_0", "3_1", "3_2"}  # path a -> f sees view 12 of a
    copy = tmp_path / "corrected-world"
    shutil.copytree(dataset.root, copy)
    shutil.copy(out / "captions" / "synth01.json", copy / "captions" / "synth01.json")
    corrected = Dataset(copy)
    for record in train:
        assert (record["prompt"], record["answer"]) == teacher_prompt(corrected, record["split"], record["instr_id"], record["step"])
    assert any(FIX_TEXT in r["prompt"] for r in train)
    wider = export_set(db, "fixes", tmp_path / "wider", allow_eval_splits=True)
    assert wider["filters"]["train_splits"] == ["train", "val_seen"]
    assert wider["counts"]["train_examples"] > len(train)


def test_verify_manifest_names_a_changed_or_missing_file(curated, tmp_path):
    db, _, _, _ = curated
    out = tmp_path / "export"
    export_set(db, "fixes", out)
    train = out / "train.jsonl"
    whole = train.read_bytes()
    train.write_bytes(whole[:-2] + bytes([whole[-2] ^ 1]) + whole[-1:])  # one bit, same size
    with pytest.raises(DataError, match=r"manifest\.json: files\.train\.jsonl: file missing or its sha256 differs"):
        verify_manifest(out)
    train.write_bytes(whole)
    (out / "captions" / "synth01.json").unlink()
    with pytest.raises(DataError, match=r"files\.captions/synth01\.json"):
        verify_manifest(out)


def test_pending_items_only_with_include_pending(curated, tmp_path):
    db, _, _, edits = curated
    manifest = export_set(db, "fixes", tmp_path / "p", include_pending=True)
    assert manifest["counts"]["records"] == 3 and manifest["counts"]["by_review"] == {"accepted": 2, "pending": 1}
    pending = [r for r in _records(tmp_path / "p") if r["review"] == "pending"][0]
    assert pending["edits"][0]["id"] == edits["pending"].id and pending["instr_id"] is None and pending["candidates"] == []
    assert edits["draft"].id not in [e["id"] for r in _records(tmp_path / "p") for e in r["edits"]]


def test_export_paths_stay_inside_the_chosen_directory(curated, tmp_path):
    db, _, _, edits = curated
    with pytest.raises(ExportError, match="outside the export directory"):
        confined(tmp_path, "../escape.json")
    with pytest.raises(ExportError, match="outside"):
        confined(tmp_path, "/etc/passwd")

    def smuggle(session):  # a scan name from an untrusted database
        row = session.get(CaptionEditRow, edits["fix"].id)
        session.add(CaptionEditRow(dataset_id=row.dataset_id, scan="../../escape", viewpoint="a", view=1, scope="correction",
                                   chain="correction", action="edit", old_text="x", new_text="y", author="mallory"))
        session.flush()
        return session.scalar(select(CaptionEditRow.id).where(CaptionEditRow.author == "mallory"))

    bad = db.write(smuggle)
    create_set(db, "evil", "mallory")
    add_items(db, "evil", [bad], status="submitted")
    review_item(db, "evil", bad, "accepted", "rev")
    with pytest.raises(ExportError, match="outside the export directory"):
        export_set(db, "evil", tmp_path / "evil")
    assert not (tmp_path / "escape.json").exists() and not (tmp_path.parent / "escape.json").exists()


def test_export_refuses_to_mix_with_an_existing_export(curated, tmp_path):
    db, _, _, _ = curated
    export_set(db, "fixes", tmp_path / "x")
    with pytest.raises(ExportError, match="already holds"):
        export_set(db, "fixes", tmp_path / "x")
    assert export_set(db, "fixes", tmp_path / "x", overwrite=True)["counts"]["records"] == 2
    (tmp_path / "x" / "notes.txt").write_text("mine")
    export_set(db, "fixes", tmp_path / "x", overwrite=True, replay=3, captioner=True)
    assert (tmp_path / "x" / "replay.jsonl").exists() and (tmp_path / "x" / "captioner.jsonl").exists()
    manifest = export_set(db, "fixes", tmp_path / "x", overwrite=True)  # a plainer export leaves no stale file behind
    assert not (tmp_path / "x" / "replay.jsonl").exists() and not (tmp_path / "x" / "captioner.jsonl").exists()
    assert verify_manifest(tmp_path / "x") == manifest and (tmp_path / "x" / "notes.txt").read_text() == "mine"


class UnreadablePictures:
    """An image source whose pictures cannot be read (a damaged images directory)."""

    def view_image(self, scan, viewpoint, view):
        raise DataError(f"images/{scan}/{viewpoint}_{view}.jpg", "cannot identify image file")


def _files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_a_failed_export_loses_nothing_even_when_asked_to_overwrite(curated, tmp_path):
    db, _, _, _ = curated
    out = tmp_path / "x"
    export_set(db, "fixes", out)
    (out / "notes.txt").write_text("mine")
    before = _files(out)
    with pytest.raises(DataError, match="cannot identify image file"):  # fails after records and demonstrations
        export_set(db, "fixes", out, overwrite=True, captioner=True, images=UnreadablePictures())
    assert _files(out) == before and sorted(p.name for p in out.iterdir()) == sorted({*before} - {"captions/synth01.json"} | {"captions"})
    verify_manifest(out)  # the earlier export is whole
    fresh = tmp_path / "new" / "y"
    with pytest.raises(DataError, match="cannot identify image file"):
        export_set(db, "fixes", fresh, captioner=True, images=UnreadablePictures())
    assert not fresh.exists()  # a directory the failed export made goes again


class UnwritablePictures:
    """Pictures PNG cannot hold (CMYK): saving one is an operating-system-level error, like a full disk."""

    def view_image(self, scan, viewpoint, view):
        from PIL import Image

        return Image.new("CMYK", (4, 4))


def test_an_export_that_cannot_be_written_is_an_export_error_and_keeps_the_earlier_one(curated, tmp_path):
    db, _, _, _ = curated
    out = tmp_path / "x"
    export_set(db, "fixes", out)
    before = _files(out)
    with pytest.raises(ExportError, match=r"x: the export could not be written .*\(cannot write mode CMYK as PNG\); "
                                          r"nothing was kept, and the earlier export there is as it was"):
        export_set(db, "fixes", out, overwrite=True, captioner=True, images=UnwritablePictures())
    assert _files(out) == before and not any(p.name.startswith(".export-partial-") for p in out.iterdir())


def test_cli_export_and_import(curated, tmp_path, capsys):
    db, dataset, _, _ = curated
    url = db.url if db.dialect == "sqlite" else db.engine.url.render_as_string(hide_password=False)
    assert main(["export", "--db", url, "--set", "fixes", "--out", str(tmp_path / "cli"), "--json"]) == 0
    manifest = json.loads(capsys.readouterr().out)
    assert manifest["counts"]["records"] == 2 and (tmp_path / "cli" / "records.jsonl").is_file()
    notes = manifest.pop("notes")  # --json is the manifest written, plus the text output's notes
    assert manifest == json.loads((tmp_path / "cli" / "manifest.json").read_text()) and "no_training" not in notes
    assert notes["left_out"].startswith("left out: 1 draft(s) not submitted")
    target = f"sqlite:///{tmp_path / 'imported.db'}"
    assert main(["import", str(tmp_path / "cli"), "--db", target, "--set", "copied", "--data", str(dataset.root)]) == 0
    assert "imported 2 record(s)" in capsys.readouterr().out
    assert main(["export", "--db", url, "--set", "nope", "--out", str(tmp_path / "none")]) == 2
    assert capsys.readouterr().err == "error: unknown correction set 'nope' (known: fixes)\n"  # no progress bar first
    assert main(["export", "--db", url, "--set", "fixes", "--out", str(tmp_path / "cli")]) == 2  # an export is there
    assert capsys.readouterr().err.startswith(f"error: {tmp_path / 'cli'}: already holds records.jsonl")  # no bar first
    moved = [json.loads(line) for line in (tmp_path / "cli" / "records.jsonl").read_text(encoding="utf-8").splitlines()]
    for record in moved:  # records whose dataset is neither at their path nor given with --data
        record["dataset"] = {**record["dataset"], "path": str(tmp_path / "gone"), "fingerprint": "0" * 64}
    (tmp_path / "moved.jsonl").write_text("".join(json.dumps(r) + "\n" for r in moved), encoding="utf-8")
    assert main(["import", str(tmp_path / "moved.jsonl"), "--db", f"sqlite:///{tmp_path / 'new.db'}"]) == 2
    assert "gone not found; pass --data with an identical copy" in capsys.readouterr().err
    assert not (tmp_path / "new.db").exists()  # refused before a database was made
    unknown_view = [json.loads(line) for line in (tmp_path / "cli" / "records.jsonl").read_text(encoding="utf-8").splitlines()]
    unknown_view[-1]["edits"][0]["view"] = 99
    (tmp_path / "view99.jsonl").write_text("".join(json.dumps(r) + "\n" for r in unknown_view), encoding="utf-8")
    (tmp_path / "empty.jsonl").write_text("\n", encoding="utf-8")
    for name, said in (("view99.jsonl", f"line {len(unknown_view)}.edits[0]: view 99 is out of range 0..35; nothing was imported"),
                       ("empty.jsonl", "empty.jsonl: no records (an empty file): nothing to import")):
        assert main(["import", str(tmp_path / name), "--db", f"sqlite:///{tmp_path / 'new.db'}", "--data", str(dataset.root)]) == 2
        assert said in capsys.readouterr().err
        assert not (tmp_path / "new.db").exists()  # no empty database left behind either


def test_an_export_says_first_how_many_records_it_will_write(curated, tmp_path, capsys):
    """`langnav export` drew a bar of records without a total ("2it"): a count of the selection
    (one per decision and scope, one per edit on no decision) gives it one."""
    db, dataset, decision, _ = curated
    again = record_edit(db, dataset, "synth01", "a", 18, "a hallway", scope="correction", author="ann", decision_id=decision["id"])
    loose = [record_edit(db, dataset, "synth01", "c", view, f"view {view}", scope="correction", author="cat") for view in (2, 3)]
    add_items(db, "fixes", [again.id, *(e.id for e in loose)])
    submit_set(db, "fixes")  # the curated draft too: pending
    for edit in (again, loose[0]):
        review_item(db, "fixes", edit.id, "accepted", "rev")
    for pending, name in ((False, "accepted"), (True, "pending")):
        totals = []
        manifest = export_set(db, "fixes", tmp_path / name, include_pending=pending, on_total=totals.append)
        assert totals == [manifest["counts"]["records"]] == [[3], [6]][pending], name
    url = db.url if db.dialect == "sqlite" else db.engine.url.render_as_string(hide_password=False)
    assert main(["export", "--db", url, "--set", "fixes", "--out", str(tmp_path / "cli")]) == 0
    assert "| 3/3 [" in capsys.readouterr().err


def test_export_lays_prompts_out_as_the_sets_runs_did_and_refuses_a_mix(recorded, tmp_path):
    from core.eval import run_rollouts, score_rollouts
    from core.policy import RandomPolicy
    from core.prompting.template import PromptOptions
    from storage.provenance import ModelInfo
    from storage.runs import record_run

    db, dataset, plain_run = recorded
    objects = PromptOptions(object_details=True)
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), RandomPolicy(3), options=objects)
    detail_run = record_run(db, dataset, ModelInfo("random"), "val_seen", "greedy", rollouts,
                            score_rollouts(dataset, "val_seen", rollouts)[0], options=objects)

    def accepted_set(name, run_id, text):
        decision = episode_steps(db, run_id, "1_1")[1]  # at a: view 12 carries detected objects
        edit = record_edit(db, dataset, "synth01", "a", 14, text, scope="probe", author="ann", decision_id=decision["id"])
        create_set(db, name, "ann")
        add_items(db, name, [edit.id])
        submit_set(db, name)
        review_item(db, name, edit.id, "accepted", "rev")
        return edit.id

    accepted_set("details", detail_run, "stairs going up")
    export_set(db, "details", tmp_path / "details")
    (record,) = _records(tmp_path / "details")
    assert "\nDetails:\n" in record["prompt_before"] and record["prompt_before_matches_run"]
    mixed = accepted_set("mixed", plain_run, "a hallway")
    edit = record_edit(db, dataset, "synth01", "a", 18, "a door", scope="probe", author="ann",
                       decision_id=episode_steps(db, detail_run, "1_1")[1]["id"])
    assert mixed != edit.id
    add_items(db, "mixed", [edit.id])
    submit_set(db, "mixed")
    review_item(db, "mixed", edit.id, "accepted", "rev")
    with pytest.raises(ExportError, match=f"runs {plain_run} with object details off; runs {detail_run} with object details on"):
        export_set(db, "mixed", tmp_path / "mixed")
    assert not (tmp_path / "mixed").exists()


def test_cli_export_says_what_it_left_out_and_review_curates_without_the_studio(curated, tmp_path, capsys):
    db, _, _, edits = curated
    url = db.url if db.dialect == "sqlite" else db.engine.url.render_as_string(hide_password=False)
    assert main(["export", "--db", url, "--set", "fixes", "--out", str(tmp_path / "first")]) == 0
    said = capsys.readouterr().out
    assert "exported 2 record(s)" in said
    assert "left out: 1 draft(s) not submitted" in said and "1 submitted item(s) awaiting review" in said
    draft, pending = str(edits["draft"].id), str(edits["pending"].id)
    assert main(["review", "--db", url, "--set", "fixes", "--accept", "all"]) == 0  # the draft is not reviewable yet
    assert "1 draft(s) cannot be reviewed until submitted: pass --submit" in capsys.readouterr().out
    assert main(["review", "--db", url, "--set", "fixes", "--accept", draft]) == 2  # a draft cannot be reviewed yet
    assert "only submitted items can be reviewed" in capsys.readouterr().err
    assert main(["review", "--db", url, "--set", "fixes", "--accept", "x1"]) == 2
    assert "--accept=['x1']: edit ids" in capsys.readouterr().err
    assert main(["review", "--db", url, "--set", "fixes", "--submit", "--accept", "all", "--reject", pending,
                 "--reviewer", "dora", "--json"]) == 0  # the listed rejection first, then every other pending item
    result = json.loads(capsys.readouterr().out)
    assert (result["submitted_now"], result["accepted_now"], result["rejected_now"]) == (1, 1, 1)
    states = {i.edit.id: (i.status, i.review, i.reviewer) for i in set_items(db, "fixes")}
    assert states[edits["draft"].id] == ("submitted", "accepted", "dora")
    assert states[edits["pending"].id] == ("submitted", "rejected", "dora")
    assert main(["export", "--db", url, "--set", "fixes", "--out", str(tmp_path / "second")]) == 0
    said = capsys.readouterr().out
    assert "exported 3 record(s)" in said and "left out: 1 rejected" in said
    assert main(["review", "--db", url, "--set", "fixes"]) == 0  # no change: the list
    listing = capsys.readouterr().out.splitlines()
    assert listing[0] == "set 'fixes': 4 item(s) (3 submitted/accepted, 1 submitted/rejected); this call changed nothing"
    assert len(listing) == 6 and sum(" · rejected by dora · " in line for line in listing) == 1  # who reviewed
    assert f"  edit {pending} verdicts: accepted by langnav-review → rejected by dora" in listing  # the first 'all' took it
    assert main(["review", "--db", url, "--set", "fixes", "--accept", pending, "--reviewer", "eve"]) == 0
    said = capsys.readouterr().out
    assert f"note: edit {pending} was rejected by dora; now accepted by eve" in said
    assert f"edit {pending} verdicts: accepted by langnav-review → rejected by dora → accepted by eve" in said  # all kept
    assert main(["review", "--db", url, "--set", "fixes", "--json"]) == 0
    [item] = [i for i in json.loads(capsys.readouterr().out)["items"] if i["edit"] == int(pending)]
    assert [(v["review"], v["reviewer"]) for v in item["history"]] == [("accepted", "langnav-review"), ("rejected", "dora"),
                                                                       ("accepted", "eve")]


def test_an_export_clears_the_staging_left_by_a_killed_export_but_not_a_live_ones(curated, tmp_path):
    import os
    import socket
    import subprocess

    db, _, _, _ = curated
    out = tmp_path / "x"
    out.mkdir()
    child = subprocess.Popen(["true"])
    child.wait()  # a finished, reaped child: no process has its pid now
    dead_pid = child.pid
    host = socket.gethostname()
    killed = out / f".export-partial-{host}-{dead_pid}-abc123"
    live = out / f".export-partial-{host}-{os.getpid()}-def456"
    elsewhere = out / f".export-partial-other-machine-{dead_pid}-ghi789"
    for stage in (killed, live, elsewhere):
        (stage / "captions").mkdir(parents=True)
    export_set(db, "fixes", out)
    assert not killed.exists() and live.exists() and elsewhere.exists()
    verify_manifest(out)


def test_an_export_without_training_examples_says_why(curated, tmp_path):
    """Corrections on an evaluation split's houses give no training path to correct (the studio's
    default run is val_unseen): the line says so and names the option, instead of a bare 0."""
    from app.export_notes import no_training_text

    db, _, _, _ = curated
    manifest = export_set(db, "fixes", tmp_path / "a")
    assert manifest["counts"]["train_examples"] > 0 and no_training_text(manifest, "--allow-eval-splits") == ""
    unseen = {**manifest, "counts": {**manifest["counts"], "train_examples": 0, "by_split": {"val_unseen": 2}}}
    assert no_training_text(unseen, "--allow-eval-splits") == (
        "; no training example: no path of the training split(s) (train) passes a corrected view (the records are on "
        "val_unseen); --allow-eval-splits also takes the evaluation splits' paths")
    proposed = {**unseen, "counts": {**unseen["counts"], "by_split": {"None": 5}}}  # blame --propose: no step, no split
    assert "passes a corrected view; --allow-eval-splits" in no_training_text(proposed, "--allow-eval-splits")
    wider = {**unseen, "filters": {**unseen["filters"], "allow_eval_splits": True}}
    assert no_training_text(wider, "--allow-eval-splits") == ""


def test_review_lists_each_item_s_reason(curated, capsys):
    """blame --propose asks to check the items whose reason ends "(unverified)" before accepting
    them, but `review`'s listing showed no reason (only --json did); each line now ends with it."""
    db, _, _, edits = curated
    url = db.url if db.dialect == "sqlite" else db.engine.url.render_as_string(hide_password=False)
    assert main(["review", "--db", url, "--set", "fixes"]) == 0
    lines = {line.split(" · ")[0].split()[-1]: line for line in capsys.readouterr().out.splitlines() if line.startswith("  edit ")}
    assert lines[str(edits["fix"].id)].endswith(" -> 'a dining table <b>with</b> chairs — café' · reason: wrong room")
    assert "reason:" not in lines[str(edits["probe"].id)]


def test_an_export_of_probes_only_says_a_probe_teaches_nothing(curated, tmp_path):
    """A set of probes only (the studio's default scope) exported, or looped, with no training
    example "because no path of the training split passes a corrected view; --allow-eval-splits
    also takes ...": that option changed nothing and the line still blamed the paths. Now it says
    the records are probes, whatever the splits."""
    from app.export_notes import no_training_text
    from storage import add_items, create_set, review_item, submit_set

    db, _, _, edits = curated
    create_set(db, "probes", "ann")
    add_items(db, "probes", [edits["probe"].id])
    submit_set(db, "probes")
    review_item(db, "probes", edits["probe"].id, "accepted", "rev")
    for wider in (False, True):
        manifest = export_set(db, "probes", tmp_path / str(wider), allow_eval_splits=wider)
        assert manifest["counts"]["records"] == 1 and manifest["counts"]["train_examples"] == 0
        assert no_training_text(manifest, "--allow-eval-splits") == (
            "; no training example: its records are probes only: a probe changes one decision's panorama, not the "
            "view's caption, so no demonstration is read through it; train on corrections (an edit with scope "
            "'correction', or `langnav blame --propose`)")


@pytest.mark.parametrize("db_url", ["sqlite"], indirect=True)  # a file backup is SQLite's
def test_an_export_restores_edits_into_a_backup_of_its_own_database_made_before_them(curated, tmp_path):
    """A backup keeps the database's identity; the edits made after it come back from an export."""
    import sqlite3

    db, dataset, _, _ = curated
    backup = tmp_path / "backup.db"
    with sqlite3.connect(str(db.url.removeprefix("sqlite:///"))) as source, sqlite3.connect(str(backup)) as copy:
        source.backup(copy)
    later = record_edit(db, dataset, "synth01", "c", 2, "a reading lamp", scope="correction", author="ann")
    add_items(db, "fixes", [later.id], status="submitted")
    review_item(db, "fixes", later.id, "accepted", "rev")
    export_set(db, "fixes", tmp_path / "out")
    restored = open_database(f"sqlite:///{backup}")
    assert restored.instance_id == db.instance_id
    assert import_records(restored, tmp_path / "out" / "records.jsonl")["edits"] == 1  # the later edit, not the others
    assert "a reading lamp" in {e.new_text for e in list_edits(restored)}
    restored.close()


def test_a_record_shows_the_sets_fixes_and_takes_its_after_from_a_re_run_within_them(curated, tmp_path):
    """The probe record's prompt shows the set's fix beside its probe, and its "after" is the
    re-run that applied both; the fix record's "after" is not a re-run that also applied that
    probe or an edit outside the set (``after_edit_ids`` says which re-run it is)."""
    db, dataset, decision, edits = curated
    fix, probe = edits["fix"], edits["probe"]
    outside = record_edit(db, dataset, "synth01", "a", 18, "a red door", scope="correction", author="dan", decision_id=decision["id"])
    scores = {"scores": [{"probability": 0.2}] * 5}
    record_counterfactual(db, decision["id"], [fix.id, outside.id], {"choice": 1, **scores})
    record_counterfactual(db, decision["id"], [fix.id, probe.id], {"choice": 3, **scores})
    export_set(db, "fixes", tmp_path / "out")
    records = {r["edit_type"]: r for r in _records(tmp_path / "out")}
    fixed, probed = records["caption_fix"], records["counterfactual_probe"]
    assert (fixed["after_edit_ids"], fixed["choice_after"]) == ([fix.id], edits["flipped_to"])
    assert (probed["after_edit_ids"], probed["choice_after"]) == (sorted([fix.id, probe.id]), 3)
    panorama = probed["prompt_after"].rsplit("Step 2:", 1)[1]
    assert FIX_TEXT in panorama and "stairs going up" in panorama and "a red door" not in probed["prompt_after"]
    assert "stairs going up" not in fixed["prompt_after"]
    assert {c["edited_caption"] for c in probed["candidates"]} >= {FIX_TEXT, "stairs going up"}


def test_a_re_edited_view_takes_its_after_from_the_re_run_of_the_newest_edit(curated, tmp_path):
    """A record holding an edit and its re-edit of the same view shows the re-edit's text, and its
    "after" is a re-run of the re-edit alone: the studio applies (and logs) only the newest edit
    of a view, so demanding the superseded one too left every such record without an "after"."""
    db, dataset, decision, edits = curated
    fix = edits["fix"]
    again = record_edit(db, dataset, "synth01", "a", 12, "a kitchen counter", scope="correction", author="ann",
                        decision_id=decision["id"], parent_id=fix.id)
    record_counterfactual(db, decision["id"], [again.id], {"choice": 3, "scores": [{"probability": 0.2}] * 5})
    create_set(db, "again", "ann")
    add_items(db, "again", [fix.id, again.id])
    submit_set(db, "again")
    for edit in (fix, again):
        review_item(db, "again", edit.id, "accepted", "rev")
    export_set(db, "again", tmp_path / "out")
    [record] = _records(tmp_path / "out")
    assert (record["after_edit_ids"], record["choice_after"]) == ([again.id], 3)
    assert "a kitchen counter" in record["prompt_after"] and FIX_TEXT not in record["prompt_after"]
