"""Importing exported records (``langnav import``): round trips, idempotence, and damaged files
refused with the line and key named, nothing written."""

from __future__ import annotations

import json

import pytest

from core.errors import DataError
from storage import list_edits, list_runs, open_database, review_histories, set_items
from storage.export import export_set
from storage.ingest import import_records
from tests.storage.curated import records_of as _records


def _comparable(record):
    record = json.loads(json.dumps(record))
    record.pop("record_id")
    if record["decision"]:
        record["decision"].pop("id")
        record["run"].pop("id")
        record["run"]["config_json"] = json.loads(record["run"]["config_json"])
        record["run"]["config_json"].pop("imported_from", None)
    for edit in record["edits"]:
        for key in ("id", "origin", "parent_id"):
            edit.pop(key)
    return record


def test_import_round_trip_is_lossless_and_idempotent(curated, tmp_path, request):
    db, dataset, _, _ = curated
    export_set(db, "fixes", tmp_path / "a", include_pending=True)
    target_url = (request.getfixturevalue("pg_server").create_database() if db.dialect == "postgresql"
                  else f"sqlite:///{tmp_path / 'other.db'}")
    other = open_database(target_url)
    assert import_records(other, tmp_path / "a" / "records.jsonl") == {"records": 3, "edits": 3, "skipped_edits": 0}
    assert import_records(other, tmp_path / "a" / "records.jsonl") == {"records": 3, "edits": 0, "skipped_edits": 3}
    export_set(other, "fixes", tmp_path / "b", include_pending=True)
    assert [_comparable(r) for r in _records(tmp_path / "b")] == [_comparable(r) for r in _records(tmp_path / "a")]
    assert (tmp_path / "b" / "train.jsonl").read_bytes() == (tmp_path / "a" / "train.jsonl").read_bytes()
    assert (tmp_path / "b" / "captions" / "synth01.json").read_bytes() == (tmp_path / "a" / "captions" / "synth01.json").read_bytes()
    history = review_histories(other, "fixes")  # the verdicts the records carry, one event each
    assert sorted((e.review, e.reviewer) for events in history.values() for e in events) == [("accepted", "rev")] * 2
    assert set(history) == {e["id"] for r in _records(tmp_path / "b") if r["review"] == "accepted" for e in r["edits"]}
    other.close()


def test_import_rejects_malformed_records_naming_line_and_key(db, tmp_path):
    path = tmp_path / "records.jsonl"
    path.write_text('{"schema_version": 1}\n', encoding="utf-8")
    with pytest.raises(DataError, match=r"records.jsonl: line 1.record_id: missing key"):
        import_records(db, path)
    path.write_text("not json\n", encoding="utf-8")
    with pytest.raises(DataError, match="line 1: invalid JSON"):
        import_records(db, path)
    path.write_text('{"record_id": "a\tb"}\n', encoding="utf-8")  # json's message ends "... at": the column says where
    with pytest.raises(DataError, match=r"line 1: invalid JSON: Invalid control character at column 17$"):
        import_records(db, path)
    path.write_text('{"record_id": "r", "edits": [{"new_text": "a \\udc00 hall"}]}\n', encoding="utf-8")  # half a pair
    with pytest.raises(DataError, match=r"line 1.edits\[0\].new_text: \\udc00 is a lone UTF-16 surrogate"):
        import_records(db, path)
    path.write_text('{"record_id": "r", "episode": {"ne": 1e400}}\n', encoding="utf-8")  # json reads it as infinity
    with pytest.raises(DataError, match=r"line 1.episode.ne: a number too large for a float"):
        import_records(db, path)


NESTED_DAMAGE = [
    ("a record without its author", lambda r: r.pop("author"), "line 1.author: missing key"),
    ("an edit time that is not ISO", lambda r: r["edits"][0].update(created_at="yesterday"),
     "line 1.edits[0].created_at: Invalid isoformat string: 'yesterday'"),
    ("an unknown item status", lambda r: r["edits"][0].update(status="<b>weird</b>"),
     "line 1.edits[0].status: Input should be 'draft', 'submitted' or 'discarded'"),
    ("an unknown edit scope", lambda r: r["edits"][0].update(scope="both"),
     "line 1.edits[0].scope: Input should be 'correction' or 'probe'"),
    ("a view given as text", lambda r: r["edits"][0].update(view="12"), "line 1.edits[0].view: Input should be a valid integer"),
    ("a step given as a boolean", lambda r: r.update(step=True), "line 1.step: Input should be a valid integer"),
    ("no template revision", lambda r: r.pop("template_revision"), "line 1.template_revision: missing key"),
    ("no teacher action", lambda r: r.pop("teacher_action"), "line 1.teacher_action: missing key"),
    ("a run config that is not JSON", lambda r: r["run"].update(config_json="{"),
     "line 1.run.config_json: not JSON text"),
    ("a run metrics list", lambda r: r["run"].update(metrics_json="[1]"),
     "line 1.run.metrics_json: JSON text of a list, expected an object"),
    ("an episode point without a heading", lambda r: r["episode"]["trajectory"][0].pop("heading"),
     "line 1.episode.trajectory[0].heading: missing key"),
    ("an NE of NaN (pydantic's float takes it, SQLite stores it as NULL)", lambda r: r["episode"].update(ne=float("nan")),
     "line 1.episode.ne: NaN is not a JSON number"),
    ("a heading of -Infinity", lambda r: r["episode"]["trajectory"][0].update(heading=float("-inf")),
     "line 1.episode.trajectory[0].heading: -Infinity is not a JSON number"),
    ("an edit's text holding a NUL character (PostgreSQL cannot store it)", lambda r: r["edits"][0].update(new_text="a\u0000hall"),
     "line 1.edits[0].new_text: holds a NUL character"),
    ("a negative NE", lambda r: r["episode"].update(ne=-0.5),
     "line 1.episode.ne: ne -0.5 is out of range: the scorer gives at least 0 (metres)"),
    ("an SPL above 1", lambda r: r["episode"].update(spl=1.5), "line 1.episode.spl: spl 1.5 is out of range: the scorer gives from 0 to 1"),
    ("an SPL below 0", lambda r: r["episode"].update(spl=-0.1), "line 1.episode.spl: spl -0.1 is out of range"),
    ("an nDTW above 1", lambda r: r["episode"].update(ndtw=1.2), "line 1.episode.ndtw: ndtw 1.2 is out of range"),
    ("an SDTW above 1", lambda r: r["episode"].update(sdtw=2), "line 1.episode.sdtw: sdtw 2.0 is out of range"),
    ("a negative trajectory length", lambda r: r["episode"].update(tl=-3.0), "line 1.episode.tl: tl -3.0 is out of range"),
    ("a negative step count", lambda r: r["episode"].update(n_steps=-1), "line 1.episode.n_steps: Input should be greater than or equal to 0"),
    ("a run's SR above 1", lambda r: r["run"].update(metrics_json=json.dumps({"count": 3, "sr": 1.5})),
     "line 1.run.metrics_json: sr 1.5 is out of range: the scorer gives from 0 to 1"),
    ("a run's SR below 0", lambda r: r["run"].update(metrics_json=json.dumps({"sr": -0.2})), "line 1.run.metrics_json: sr -0.2 is out of range"),
    ("a run's NE given as text", lambda r: r["run"].update(metrics_json=json.dumps({"ne": "4.2"})),
     "line 1.run.metrics_json: ne '4.2' is not a number"),
    ("a decision's details holding NaN (stored, then exported as null)",
     lambda r: r["decision"].update(details_json='{"margin": NaN}'), "line 1.decision.details_json: NaN is not a JSON number"),
    ("a run's count of 1e400 (read as infinity)", lambda r: r["run"].update(metrics_json='{"count": 1e400}'),
     "line 1.run.metrics_json: 1e400 is a number too large for a float"),
    ("a candidate without its caption", lambda r: r["candidates"][0].pop("original_caption"),
     "line 1.candidates[0].original_caption: missing key"),
]


@pytest.mark.parametrize(("damage", "change", "message"), NESTED_DAMAGE, ids=[case[0] for case in NESTED_DAMAGE])
def test_import_names_the_nested_key_of_a_damaged_record_and_writes_nothing(curated, tmp_path, damage, change, message):
    db, dataset, _, _ = curated
    export_set(db, "fixes", tmp_path / "out")
    records = [json.loads(line) for line in (tmp_path / "out" / "records.jsonl").read_text(encoding="utf-8").splitlines()]
    first = next(r for r in records if r.get("decision") is not None)
    change(first)
    path = tmp_path / "damaged.jsonl"
    path.write_text(json.dumps(first) + "\n", encoding="utf-8")
    target = open_database(f"sqlite:///{tmp_path / 'target.db'}")
    with pytest.raises(DataError) as error:
        import_records(target, path, data=dataset)
    assert str(error.value).startswith(f"{path}: ") and message in str(error.value)
    assert list_edits(target) == [] and list_runs(target) == []  # nothing of the file was written
    target.close()


def test_a_bad_caption_on_the_last_line_imports_nothing_and_an_old_logs_capitals_are_kept(curated, tmp_path):
    """Every line's captions are checked before the first record is written (a refusal at line 3
    left lines 1–2 imported); a caption logged before edits had to be matchable (capitals) imports."""
    db, dataset, _, _ = curated
    export_set(db, "fixes", tmp_path / "out", include_pending=True)
    records = [json.loads(line) for line in (tmp_path / "out" / "records.jsonl").read_text(encoding="utf-8").splitlines()]
    assert len(records) == 3
    records[-1]["edits"][0]["new_text"] = "two\nlines"
    path = tmp_path / "damaged.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    target = open_database(f"sqlite:///{tmp_path / 'target.db'}")
    with pytest.raises(DataError, match=r"damaged\.jsonl: line 3\.edits\[0\]: new_text: a caption is one line"):
        import_records(target, path, data=dataset)
    assert list_edits(target) == []
    records[-1]["edits"][0]["new_text"] = "A Staircase Going Up"  # what an older studio let through
    path.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    assert import_records(target, path, data=dataset)["records"] == 3
    assert "A Staircase Going Up" in {e.new_text for e in list_edits(target)}
    records[-1]["edits"][0]["new_text"] = "Stop"  # refused by every version: it would teach Stop for a move
    path.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    with pytest.raises(DataError, match=r"line 3\.edits\[0\]: new_text: 'Stop' reads as the Stop answer"):
        import_records(target, path, data=dataset)
    target.close()


def test_an_export_imported_into_its_own_database_adds_no_copies(curated, tmp_path):
    db, _, _, _ = curated
    export_set(db, "fixes", tmp_path / "out", include_pending=True)
    before, runs = list_edits(db), list_runs(db)
    counts = import_records(db, tmp_path / "out" / "records.jsonl", set_name="again")
    assert counts == {"records": 3, "edits": 0, "skipped_edits": 3}  # they are this database's own edits
    assert list_edits(db) == before and list_runs(db) == runs  # and its own runs: no imported copy
    assert sorted(i.edit.id for i in set_items(db, "again")) == sorted(i.edit.id for i in set_items(db, "fixes")
                                                                       if i.status == "submitted")


def test_an_edited_record_is_refused_not_skipped_as_already_present(curated, tmp_path):
    """An edit's record changed by hand (or two copies of one edit that disagree) is refused,
    naming line and key, before anything is written: skipping it as "already present" lost the change."""
    db, dataset, _, _ = curated
    export_set(db, "fixes", tmp_path / "out", include_pending=True)
    lines = (tmp_path / "out" / "records.jsonl").read_text(encoding="utf-8").splitlines()
    target = open_database(f"sqlite:///{tmp_path / 'target.db'}")
    assert import_records(target, tmp_path / "out" / "records.jsonl")["edits"] == 3
    edited = [json.loads(line) for line in lines]
    edited[1]["edits"][0]["new_text"] = "a hand corrected kitchen"
    path = tmp_path / "edited.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in edited), encoding="utf-8")
    kept = list_edits(target)
    with pytest.raises(DataError, match=r"edited\.jsonl: line 2\.edits\[0\]\.new_text: 'a hand corrected kitchen' differs "
                                        r"from edit \d+ of this database, which it was exported as"):
        import_records(target, path)
    with pytest.raises(DataError, match=r"line 2\.edits\[0\]\.new_text: .* differs from edit \d+ of this database"):
        import_records(db, path)  # into the database it came from: the same refusal
    assert list_edits(target) == kept
    fresh = open_database(f"sqlite:///{tmp_path / 'fresh.db'}")
    path.write_text(lines[0] + "\n" + json.dumps(edited[0] | {"edits": [edited[0]["edits"][0] | {"author": "mallory"}]})
                    + "\n", encoding="utf-8")
    with pytest.raises(DataError, match=r"line 2\.edits\[0\]\.author: 'mallory' differs from the same edit at line 1\.edits\[0\]"):
        import_records(fresh, path)
    assert list_edits(fresh) == []
    from storage.ingest import prepare_import

    with pytest.raises(DataError, match=r"differs from the same edit at line 1"):
        prepare_import(path)  # found in the file alone: before any database is opened
    target.close()
    fresh.close()


def test_a_records_file_cut_short_in_its_export_folder_is_refused(curated, tmp_path):
    db, dataset, _, _ = curated
    out = tmp_path / "out"
    export_set(db, "fixes", out, include_pending=True)
    lines = (out / "records.jsonl").read_text(encoding="utf-8").splitlines(keepends=True)
    (out / "records.jsonl").write_text("".join(lines[:1]), encoding="utf-8")  # cut at a line boundary: it parses
    target = open_database(f"sqlite:///{tmp_path / 'target.db'}")
    with pytest.raises(DataError, match=r"records\.jsonl: differs from what .*manifest\.json lists \(\d+ bytes listed, "
                                        r"\d+ here; sha256 differs\): a cut or altered copy"):
        import_records(target, out / "records.jsonl", data=dataset)
    assert list_edits(target) == []
    alone = tmp_path / "first-record.jsonl"
    alone.write_bytes((out / "records.jsonl").read_bytes())  # out of the folder: imported as it is
    assert import_records(target, alone, data=dataset)["records"] == 1
    target.close()


def test_import_of_a_file_that_is_not_utf8_names_it(db, tmp_path):
    path = tmp_path / "records.jsonl"
    path.write_bytes(b'{"schema_version": 1, "record_id": "caf\xe9"}\n')
    with pytest.raises(DataError, match=r"records.jsonl: not UTF-8 text \(byte 0xe9"):
        import_records(db, path)


def test_an_imported_copy_of_a_run_is_never_the_run_a_launch_reuses(curated, tmp_path, request):
    """`import_records` makes a copy of the exported records' run holding only their episodes
    (``config.imported_from``); `find_run` matches that copy's model anywhere (by digest, or a
    baseline's name), so the studio's launch on the importing database reused the copy — an
    evaluation of one episode instead of the split — rather than evaluating the model."""
    from core.policy import RandomPolicy
    from storage.evaluated import ensure_run, find_run
    from storage.provenance import ModelInfo

    db, dataset, _, _ = curated
    export_set(db, "fixes", tmp_path / "a")
    target_url = (request.getfixturevalue("pg_server").create_database() if db.dialect == "postgresql"
                  else f"sqlite:///{tmp_path / 'other.db'}")
    other = open_database(target_url)
    import_records(other, tmp_path / "a" / "records.jsonl")
    assert find_run(other, dataset, ModelInfo("random"), "val_seen", "greedy", None) is None
    run_id, evaluated = ensure_run(other, dataset, RandomPolicy(3), ModelInfo("random"), "val_seen", "greedy")
    assert evaluated and find_run(other, dataset, ModelInfo("random"), "val_seen", "greedy", None) == run_id
    other.close()


def test_an_imported_decision_keeps_the_record_s_top_level_view(curated, tmp_path, request):
    """A record's top-level ``view`` is the agent's own view index at the decision (the way it
    faced, `storage.record_schema.DecisionRecord`); import stores it as the decision's view — not
    a corrected view (``edits[].view``) nor an offered one (``candidates[].view``). In the curated
    export those are all 12, so the records are given another facing (7) to tell them apart."""
    from storage import episode_steps

    db, _, decision, _ = curated
    export_set(db, "fixes", tmp_path / "a")
    records = _records(tmp_path / "a")
    assert {r["view"] for r in records} == {decision["view"]} == {12}
    (tmp_path / "b").mkdir()  # no manifest beside it: a hand-made records file
    faced = [{**r, "view": 7} for r in records]
    (tmp_path / "b" / "records.jsonl").write_text("".join(json.dumps(r) + "\n" for r in faced), encoding="utf-8")
    assert all(7 not in {e["view"] for e in r["edits"]} | {c["view"] for c in r["candidates"]} for r in faced)
    target_url = (request.getfixturevalue("pg_server").create_database() if db.dialect == "postgresql"
                  else f"sqlite:///{tmp_path / 'other.db'}")
    other = open_database(target_url)
    try:
        import_records(other, tmp_path / "b" / "records.jsonl")
        (run,) = list_runs(other)
        steps = episode_steps(other, run.id, records[0]["instr_id"])  # only the records' decision
        assert [(s["step"], s["viewpoint"], s["view"]) for s in steps] == [(records[0]["step"], records[0]["viewpoint"], 7)]
    finally:
        other.close()



def test_two_imports_of_one_file_racing_on_postgresql_import_it_once_without_an_error(curated, tmp_path, pg_server):
    """Two teammates import one export into a PostgreSQL database (which knows its dataset, model
    and set already) at once: the import whose edit row meets the other's, just committed with the
    same origin, reads the record again and finds it present, instead of stopping with a unique
    violation's traceback; the run is copied once."""
    import threading

    from sqlalchemy import event

    from storage import ModelInfo, create_set
    from storage.provenance import ensure_dataset, ensure_model

    db, dataset, _, _ = curated
    export_set(db, "fixes", tmp_path / "a", include_pending=True)
    path = tmp_path / "a" / "records.jsonl"
    model = next(r["model"] for r in _records(tmp_path / "a") if r["decision"])
    url = pg_server.create_database()
    mine, theirs = open_database(url), open_database(url)
    mine.write(lambda session: (ensure_dataset(session, dataset),
                                ensure_model(session, ModelInfo(model["name"], model["path"], model["adapter"], model["revision"]))))
    create_set(mine, "fixes", "ann")
    results = {}

    def import_theirs_before_my_first_edit_row(connection, cursor, statement, *_):
        if "theirs" not in results and statement.lstrip().upper().startswith("INSERT INTO CAPTION_EDITS"):
            results["theirs"] = None
            thread = threading.Thread(target=lambda: results.update(theirs=import_records(theirs, path)))
            thread.start()
            thread.join(30)  # nothing of this import's blocks theirs: it commits every record first

    event.listen(mine.engine, "before_cursor_execute", import_theirs_before_my_first_edit_row)
    results["mine"] = import_records(mine, path)
    assert results["theirs"] == {"records": 3, "edits": 3, "skipped_edits": 0}
    assert results["mine"] == {"records": 3, "edits": 0, "skipped_edits": 3}
    assert len(list_edits(mine)) == 3
    assert len([run for run in list_runs(mine) if run.config.get("imported_from")]) == 1
    mine.close(), theirs.close()


OVERLONG = [
    ("a record author of 201 characters", lambda r: r.update(author="a" * 201), "line 3.author: String should have at most 200"),
    ("a reviewer of 201 characters", lambda r: r["edits"][0].update(reviewer="r" * 201),
     "line 3.edits[0].reviewer: String should have at most 200"),
    ("a reason of 201 characters", lambda r: r["edits"][0].update(reason="r" * 201),
     "line 3.edits[0].reason: String should have at most 200"),
    ("a set name of 201 characters", lambda r: r.update(set="s" * 201), "line 3.set: String should have at most 200"),
    ("an instr_id of 65 characters", lambda r: r.update(instr_id="1" * 65), "line 3.instr_id: String should have at most 64"),
    ("a model revision of 129 characters", lambda r: r["model"].update(revision="v" * 129),
     "line 3.model.revision: String should have at most 128"),
    ("an edit origin of 101 characters", lambda r: r["edits"][0].update(origin="o" * 101),
     "line 3.edits[0].origin: the edit's origin 'ooo"),
]


@pytest.mark.parametrize(("damage", "change", "message"), OVERLONG, ids=[case[0] for case in OVERLONG])
def test_a_value_longer_than_its_column_is_refused_on_both_backends_before_anything_is_written(
        curated, tmp_path, request, damage, change, message):
    """SQLite stores any length in a varchar(200) and PostgreSQL refuses it: an over-long value on
    the last line imported the lines before it and then failed with PostgreSQL's raw error (or, on
    SQLite, imported it). Both now refuse it, naming the line and key, before the first write."""
    db, dataset, _, _ = curated
    export_set(db, "fixes", tmp_path / "out", include_pending=True)
    records = _records(tmp_path / "out")
    last = max(i for i, r in enumerate(records) if r.get("decision") is not None)
    records.append(records.pop(last))  # the damaged line is the last of three
    change(records[-1])
    path = tmp_path / "damaged.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    target = open_database(request.getfixturevalue("pg_server").create_database() if db.dialect == "postgresql"
                           else f"sqlite:///{tmp_path / 'target.db'}")
    with pytest.raises(DataError) as error:
        import_records(target, path, data=dataset)
    assert str(error.value).startswith(f"{path}: ") and message in str(error.value)
    assert list_edits(target) == [] and list_runs(target) == []
    target.close()


def test_a_model_folder_name_longer_than_its_column_is_stored_shortened_on_both_backends(curated, tmp_path, request):
    """A model's name is its folder's (up to 255 bytes on Linux) and only a label (its path and
    revision identify it): one longer than the 200 characters of ``models.name`` is stored as its
    first 199 and "…" on both backends (PostgreSQL refused the import, SQLite kept it whole)."""
    db, dataset, _, _ = curated
    export_set(db, "fixes", tmp_path / "out", include_pending=True)
    records = _records(tmp_path / "out")
    for record in records:
        if record.get("decision") is not None:
            record["model"]["name"] = "m" * 230
    path = tmp_path / "long.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    target = open_database(request.getfixturevalue("pg_server").create_database() if db.dialect == "postgresql"
                           else f"sqlite:///{tmp_path / 'target.db'}")
    assert import_records(target, path, data=dataset)["records"] == 3
    assert [r.model for r in list_runs(target)] == ["m" * 199 + "…"]
    target.close()


def test_an_import_notes_captions_the_greedy_reading_could_never_match(curated, tmp_path, capsys):
    """An older log may hold what a studio edit now refuses ('</s>', capitals, the text of one of
    the model's special tokens): such a caption imports as logged, and the import says so, naming
    the line, the key and why (a special token's text by the tokenizer of the record's model, when
    its folder is here), where it was imported without a word and trained on by `langnav loop`."""
    from app.cli import main
    from tests import lm_fixtures

    db, dataset, _, _ = curated
    export_set(db, "fixes", tmp_path / "out", include_pending=True)
    records = _records(tmp_path / "out")
    at_decision = next(r for r in records if r["decision"] is not None and r["edit_type"] == "caption_fix")
    elsewhere = next(r for r in records if r["decision"] is None)
    at_decision["edits"][0]["new_text"] = "a dining table <pad> with chairs"
    at_decision["model"] = {**at_decision["model"], "path": str(lm_fixtures.save_trained(tmp_path / "model"))}
    elsewhere["edits"][0]["new_text"] = "a blue sofa </s>"
    path = tmp_path / "old.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    target = f"sqlite:///{tmp_path / 'target.db'}"
    assert main(["import", str(path), "--db", target, "--data", str(dataset.root), "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["unmatchable_captions"] == 2
    first = records.index(at_decision) + 1
    assert (f"note: 2 imported caption(s) can never be chosen by the greedy reading (imported as logged; a studio edit "
            f"refuses such a text), e.g. {path}: line {first}.edits[0].new_text: 'a dining table <pad> with chairs' holds "
            f"'<pad>', the text of a special token of the model's tokenizer") in captured.err
    assert {"a dining table <pad> with chairs", "a blue sofa </s>"} <= {e.new_text for e in list_edits(open_database(target))}


@pytest.mark.parametrize("change, key, problem", [
    (lambda r: {"step": 0}, "step", r"step 0 is not a decision of the record's episode \(1\.\.\d+\)"),
    (lambda r: {"step": r["episode"]["n_steps"] + 1}, "step", "is not a decision of the record's episode"),
    (lambda r: {"instr_id": "99_0"}, "instr_id", r"unknown instr_id '99_0': .*R2R_val_seen.json has no path_id 99"),
    (lambda r: {"instr_id": "1_7"}, "instr_id", "has only 3 instructions"),
    (lambda r: {"split": "val_unseen"}, "instr_id", "unknown split 'val_unseen'"),
    (lambda r: {"scan": "synth02"}, "scan", "'synth02', but 1_1 is in scan synth01"),
    (lambda r: {"view": 36}, "view", "view 36 is out of range 0..35"),
    (lambda r: {"viewpoint": "x"}, "viewpoint", "'x', but the episode's trajectory is at 'a' at step 2"),
])
def test_a_decision_record_the_dataset_does_not_hold_is_refused_before_anything_is_written(curated, tmp_path, change, key, problem):
    """A hand-edited record whose decision is not one of its episode (a step 0 or past the
    episode's decisions, an instr_id or split the dataset lacks, another scan, a view outside
    0..35, a viewpoint the trajectory was not at) was imported as the run's decision: the set's
    export then failed (a step 0 with a KeyError traceback, an unknown instr_id naming the
    annotation file), with the bad decision kept. Now the import refuses it naming the line and
    key, and the database is left as it was."""
    db, _, _, _ = curated
    export_set(db, "fixes", tmp_path / "a")
    records = _records(tmp_path / "a")
    number = next(n for n, r in enumerate(records, start=1) if r["decision"])
    records[number - 1] = {**records[number - 1], **change(records[number - 1])}
    path = tmp_path / "records.jsonl"  # no manifest beside it: a hand-made records file
    path.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    other = open_database(f"sqlite:///{tmp_path / 'other.db'}")
    try:
        with pytest.raises(DataError, match=rf"records.jsonl: line {number}\.{key}: (.*){problem}.*; nothing was imported"):
            import_records(other, path)
        assert list_runs(other) == [] and list_edits(other) == []
    finally:
        other.close()


def test_a_data_copy_that_differs_is_named_where_the_records_dataset_is_refused(curated, tmp_path):
    """``--data`` given with a copy that differs (one caption changed) and the records' own
    dataset gone or changed: the error said "pass --data with an identical copy", as if none had
    been passed, or named only the records' path. It now says the --data folder is no copy either."""
    import shutil

    from core.world import Dataset

    db, dataset, _, _ = curated
    export_set(db, "fixes", tmp_path / "a")
    copy = tmp_path / "copy"
    shutil.copytree(dataset.root, copy)
    captions = json.loads((copy / "captions" / "synth01.json").read_text(encoding="utf-8"))
    captions["a"]["0"]["global_cap"] = "a changed caption"
    (copy / "captions" / "synth01.json").write_text(json.dumps(captions), encoding="utf-8")
    records = _records(tmp_path / "a")
    for root, key, said in ((tmp_path / "gone", "dataset.path", f"dataset {tmp_path / 'gone'} not found; --data"),
                            (copy, "dataset.fingerprint", f"dataset at {copy} differs from the one the records were made on; --data")):
        path = tmp_path / "records.jsonl"
        path.write_text("".join(json.dumps({**r, "dataset": {**r["dataset"], "path": str(root)}}) + "\n" for r in records),
                        encoding="utf-8")
        with pytest.raises(DataError, match=rf"records.jsonl: {key}: ") as raised:
            import_records(db, path, data=Dataset(copy))
        assert said in str(raised.value) and f"--data {copy} is no identical copy either (it holds other files)" in str(raised.value)
        assert "pass --data" not in str(raised.value)
