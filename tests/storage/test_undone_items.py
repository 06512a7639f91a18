"""Items whose edit was undone since: out of effect for the overlay, the export and the review
list (marked, with who undid them), back in effect when the undo is undone in turn."""

from __future__ import annotations

import json

from app.cli import main
from storage import accepted_overlay, record_edit, set_items, set_status, undo_edit
from storage.export import export_set
from tests.storage.sets import accepted_set

VIEW = ("synth01", "a", 12)


def _undone(db, name):
    return {i.edit.id: i.undone_by for i in set_items(db, name)}


def test_an_undone_item_leaves_the_overlay_and_a_redo_brings_it_back(recorded):
    db, dataset, _ = recorded
    first = record_edit(db, dataset, *VIEW, "a staircase", scope="correction", author="ann")
    second = record_edit(db, dataset, *VIEW, "stairs", scope="correction", author="ann", parent_id=first.id)
    accepted_set(db, "s", [second.id])
    assert accepted_overlay(db, dataset).overrides == {VIEW: "stairs"}
    undo = undo_edit(db, second.id, author="me")
    for include_pending in (False, True):
        assert accepted_overlay(db, dataset, include_pending=include_pending).overrides == {}
    assert accepted_overlay(db, dataset, set_names=["s"]).overrides == {}
    assert _undone(db, "s") == {second.id: "me"}
    redo = undo_edit(db, undo.id, author="bob")  # undoing the undo redoes: the item is in effect again
    assert accepted_overlay(db, dataset).overrides == {VIEW: "stairs"} and _undone(db, "s") == {second.id: None}
    undo_edit(db, redo.id, author="cat")  # and out once more
    assert accepted_overlay(db, dataset).overrides == {} and _undone(db, "s") == {second.id: "cat"}


def test_an_earlier_item_of_the_view_applies_again_once_the_later_one_is_undone(recorded):
    db, dataset, _ = recorded
    first = record_edit(db, dataset, *VIEW, "a staircase", scope="correction", author="ann")
    second = record_edit(db, dataset, *VIEW, "stairs", scope="correction", author="ann", parent_id=first.id)
    accepted_set(db, "s", [first.id, second.id])
    undo_edit(db, second.id, author="me")
    assert accepted_overlay(db, dataset).overrides == {VIEW: "a staircase"}
    assert _undone(db, "s") == {first.id: None, second.id: "me"}


def test_an_item_superseded_by_a_later_edit_that_is_no_item_stays_in_effect(recorded):
    db, dataset, _ = recorded
    first = record_edit(db, dataset, *VIEW, "a staircase", scope="correction", author="ann")
    accepted_set(db, "s", [first.id])
    later = record_edit(db, dataset, *VIEW, "stairs", scope="correction", author="bob", parent_id=first.id)
    assert accepted_overlay(db, dataset).overrides == {VIEW: "a staircase"} and _undone(db, "s") == {first.id: None}
    undo_edit(db, later.id, author="bob")  # undoing the later edit leaves the item alone
    assert accepted_overlay(db, dataset).overrides == {VIEW: "a staircase"} and _undone(db, "s") == {first.id: None}


def test_the_export_skips_undone_items_and_says_which(recorded, tmp_path, capsys):
    db, dataset, _ = recorded
    kept = record_edit(db, dataset, "synth01", "c", 0, "a blue sofa", scope="correction", author="ann")
    gone = record_edit(db, dataset, *VIEW, "stairs", scope="correction", author="ann")
    accepted_set(db, "s", [kept.id, gone.id])
    undo_edit(db, gone.id, author="me")
    manifest = export_set(db, "s", tmp_path / "undone")
    assert manifest["counts"]["records"] == 1 and manifest["counts"]["undone_skipped"] == 1
    assert manifest["skipped"] == {"undone": [gone.id]}
    records = (tmp_path / "undone" / "records.jsonl").read_text(encoding="utf-8")
    assert [json.loads(line)["edits"][0]["id"] for line in records.splitlines()] == [kept.id]
    captions = json.loads((tmp_path / "undone" / "captions" / "synth01.json").read_text(encoding="utf-8"))
    assert captions["a"]["12"]["global_cap"] == dataset.captions.caption(*VIEW).global_cap
    set_status(db, "s", gone.id, "discarded")  # the same bytes as an export of the set without the item
    clean = export_set(db, "s", tmp_path / "clean")
    assert clean["skipped"] == {"undone": []} and clean["counts"]["undone_skipped"] == 0
    for name in ("records.jsonl", "train.jsonl", "captions/synth01.json"):
        assert (tmp_path / "undone" / name).read_bytes() == (tmp_path / "clean" / name).read_bytes()
    set_status(db, "s", gone.id, "draft")
    set_status(db, "s", gone.id, "submitted")  # pending review: --include-pending skips it too
    url = db.url if db.dialect == "sqlite" else db.engine.url.render_as_string(hide_password=False)
    assert main(["export", "--db", url, "--set", "s", "--out", str(tmp_path / "pending"), "--include-pending"]) == 0
    assert f"left out: 1 undone since, no longer in effect (edit(s) {gone.id})" in capsys.readouterr().out
    assert main(["export", "--db", url, "--set", "s", "--out", str(tmp_path / "json"), "--include-pending", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["skipped"] == {"undone": [gone.id]}
    assert printed["notes"]["left_out"] == f"left out: 1 undone since, no longer in effect (edit(s) {gone.id})"


def test_review_marks_an_undone_item_and_its_json_says_so(recorded, capsys):
    db, dataset, _ = recorded
    edit = record_edit(db, dataset, *VIEW, "stairs", scope="correction", author="ann")
    accepted_set(db, "s", [edit.id])
    undo = undo_edit(db, edit.id, author="me")
    url = db.url if db.dialect == "sqlite" else db.engine.url.render_as_string(hide_password=False)
    assert main(["review", "--db", url, "--set", "s"]) == 0
    said = capsys.readouterr().out
    assert f"1 item(s) undone since, no longer in effect (edit(s) {edit.id})" in said
    assert "· accepted by rev (undone since by me) ·" in said
    assert main(["review", "--db", url, "--set", "s", "--json"]) == 0
    [item] = json.loads(capsys.readouterr().out)["items"]
    assert (item["undone"], item["undone_by"]) == (True, "me")
    undo_edit(db, undo.id, author="me")  # redone
    assert main(["review", "--db", url, "--set", "s", "--json"]) == 0
    [item] = json.loads(capsys.readouterr().out)["items"]
    assert (item["undone"], item["undone_by"]) == (False, None)


def test_an_undo_put_in_a_set_is_out_of_effect_once_undone_itself(recorded):
    db, dataset, _ = recorded
    first = record_edit(db, dataset, *VIEW, "a staircase", scope="correction", author="ann")
    second = record_edit(db, dataset, *VIEW, "stairs", scope="correction", author="ann", parent_id=first.id)
    back = undo_edit(db, second.id, author="ann")  # the view reads "a staircase" again: that undo is the item
    accepted_set(db, "s", [back.id])
    assert accepted_overlay(db, dataset).overrides == {VIEW: "a staircase"} and _undone(db, "s") == {back.id: None}
    undo_edit(db, back.id, author="bob")  # "stairs" again: the item's undo is taken back
    assert accepted_overlay(db, dataset).overrides == {} and _undone(db, "s") == {back.id: "bob"}


def test_the_index_walk_agrees_with_the_whole_log_rule_on_a_random_log(recorded):
    """`undone_among` (each event's undo children, by index) gives what `undoing` (the rule over
    the whole log in id order) gives, for every event of a random log of edits, undos, redos and
    edits after undos on a few views."""
    import random

    from sqlalchemy import select

    from storage.schema import CaptionEditRow
    from storage.undos import undone_among, undoing

    db, dataset, _ = recorded
    rng = random.Random(7)
    heads = {}
    for n in range(120):
        view = ("synth01", "a", rng.choice((12, 13, 14)))
        head = heads.get(view)
        if head is not None and rng.random() < 0.5:
            heads[view] = undo_edit(db, head.id, author=f"u{n % 3}")
        else:
            heads[view] = record_edit(db, dataset, *view, f"a table {n}", scope="correction", author="ann",
                                      parent_id=head.id if head else None)
    with db.read() as session:
        rows = session.execute(select(CaptionEditRow.id, CaptionEditRow.action, CaptionEditRow.parent_id, CaptionEditRow.author)
                               .order_by(CaptionEditRow.id)).all()
        expected = {event: (row.id, row.author) for event, row in undoing(rows).items()}
        walked = undone_among(session, [row.id for row in rows])
        assert {event: (u.id, u.author) for event, u in walked.items()} == expected
        assert len(expected) > 10  # the log holds undone edits, redone ones and undone undos
        everything = select(CaptionEditRow.__table__.c.id)
        assert undone_among(session, everything) == walked  # a select of ids reads the same
        for row in rows:  # asked about alone (an undo of an undo among them), each event gets the same answer
            assert undone_among(session, [row.id]) == ({row.id: walked[row.id]} if row.id in walked else {})
