"""An export's manifest says who made and who accepted its items (``curation``: authors and
reviewers, items per name, and how many were accepted by their own author), on SQLite and
PostgreSQL; self-acceptance is allowed, only said. The records and demonstrations are as before."""

from __future__ import annotations

from storage import add_items, create_set, record_edit, review_item, submit_set, undo_edit
from storage.set_provenance import set_provenance
from storage.export import export_set, verify_manifest


def test_the_manifest_names_authors_reviewers_and_self_accepted_items(curated, tmp_path):
    db, _, _, edits = curated  # ann's fix and bob's probe accepted by rev; cat's fix pending; a draft
    review_item(db, "fixes", edits["probe"].id, "accepted", "bob")  # bob accepts his own probe
    manifest = export_set(db, "fixes", tmp_path / "accepted")
    assert manifest["curation"] == {"authors": {"ann": 1, "bob": 1}, "reviewers": {"bob": 1, "rev": 1}, "accepted": 2,
                                    "accepted_by_own_author": 1}
    assert verify_manifest(tmp_path / "accepted")["curation"] == manifest["curation"]  # written so in manifest.json
    assert set(manifest) >= {"schema_version", "kind", "set", "filters", "counts", "skipped", "files", "versions"}
    assert set_provenance(db, "fixes").label == "1 of 2 accepted items accepted by their own author"
    pending = export_set(db, "fixes", tmp_path / "pending", include_pending=True)["curation"]
    assert pending == {"authors": {"ann": 1, "bob": 1, "cat": 1}, "reviewers": {"bob": 1, "rev": 1}, "accepted": 2,
                       "accepted_by_own_author": 1}  # an item pending review has an author, no reviewer yet


def test_an_undone_item_is_counted_neither_in_the_manifest_nor_in_the_sets_line(recorded, tmp_path):
    db, dataset, _ = recorded
    mine = record_edit(db, dataset, "synth01", "a", 12, "a dining table", scope="correction", author="ann")
    other = record_edit(db, dataset, "synth01", "c", 0, "a blue sofa", scope="correction", author="cat")
    create_set(db, "own", "ann")
    add_items(db, "own", [mine.id, other.id])
    submit_set(db, "own")
    review_item(db, "own", mine.id, "accepted", "ann")
    review_item(db, "own", other.id, "accepted", "cat")
    assert set_provenance(db, "own").label == "2 of 2 accepted items accepted by their own author"
    undo_edit(db, other.id, author="cat")
    manifest = export_set(db, "own", tmp_path / "out")
    assert manifest["skipped"]["undone"] == [other.id]
    assert manifest["curation"] == {"authors": {"ann": 1}, "reviewers": {"ann": 1}, "accepted": 1, "accepted_by_own_author": 1}
    assert set_provenance(db, "own").label == "1 of 1 accepted item accepted by their own author"


def test_a_set_without_reviews_exports_with_no_reviewers(recorded, tmp_path):
    db, dataset, _ = recorded
    edit = record_edit(db, dataset, "synth01", "a", 12, "a dining table", scope="correction", author="ann")
    create_set(db, "unreviewed", "ann")
    add_items(db, "unreviewed", [edit.id])
    submit_set(db, "unreviewed")
    assert export_set(db, "unreviewed", tmp_path / "none")["curation"] == {
        "authors": {}, "reviewers": {}, "accepted": 0, "accepted_by_own_author": 0}
    assert export_set(db, "unreviewed", tmp_path / "pending", include_pending=True)["curation"] == {
        "authors": {"ann": 1}, "reviewers": {}, "accepted": 0, "accepted_by_own_author": 0}
    assert set_provenance(db, "unreviewed").label == ""


def test_export_and_review_say_when_accepted_items_were_accepted_by_their_own_author(curated, tmp_path, capsys):
    """The manifest's ``curation`` and the Corrections tab said so, but ``langnav export``'s text
    and ``langnav review``'s listing did not: each now prints one note line, and none when every
    accepted item had a second reviewer."""
    import json

    from app.cli import main

    db, _, _, edits = curated  # ann's fix and bob's probe accepted by rev
    url = db.url if db.dialect == "sqlite" else db.engine.url.render_as_string(hide_password=False)
    assert main(["export", "--db", url, "--set", "fixes", "--out", str(tmp_path / "reviewed")]) == 0
    assert main(["review", "--db", url, "--set", "fixes"]) == 0
    assert "own author" not in capsys.readouterr().out
    review_item(db, "fixes", edits["probe"].id, "accepted", "bob")  # bob accepts his own probe
    note = "note: 1 of 2 accepted items were accepted by their own author (no second reviewer)"
    assert main(["export", "--db", url, "--set", "fixes", "--out", str(tmp_path / "own")]) == 0
    assert note in capsys.readouterr().out.splitlines()
    assert main(["export", "--db", url, "--set", "fixes", "--out", str(tmp_path / "json"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["notes"]["self_accepted"] == note.removeprefix("note: ")
    assert main(["review", "--db", url, "--set", "fixes"]) == 0
    assert f"  {note}" in capsys.readouterr().out.splitlines()
    assert main(["review", "--db", url, "--set", "fixes", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["curation"]["accepted_by_own_author"] == 1
