"""Corrections tab callbacks: the log with set membership, building a set, review, export zip."""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

import pytest

from app.studio.callbacks import Studio
from app.studio.curation import Curation, parse_ids
from app.studio.session import EditError, Session
from core.errors import UnknownIdError
from tests.studio.conftest import HOSTILE


def _edited(studio_config, texts):
    studio = Studio(studio_config)
    session = studio.open(Session(), studio_config.run_id, "1_0")
    for text in texts:
        studio.apply_edit(session, 0, text, "correction", "tester")
    return studio, session


def test_build_set_review_and_export(studio_config):
    studio, session = _edited(studio_config, ["a flight of stairs", "a flight of wooden stairs"])
    studio.undo(session, "tester")  # the second edit is taken back: only the first is in effect
    curation = Curation(studio_config)
    name, added, _ = curation.build_set("fixes", "", "tester")
    assert (name, added) == ("fixes", 1)
    items = curation.items("fixes")
    assert [(row[1], row[2], row[8]) for row in items] == [("draft", "pending", "a flight of stairs")]
    log = curation.log_table()
    assert [row[2] for row in log] == ["undo", "edit", "edit"]  # newest first
    assert log[-1][8] == "fixes: draft/pending" and log[0][8] == ""
    assert curation.submit("fixes") == 1
    curation.update_item("fixes", items[0][0], None, "accepted", "reviewer")
    assert curation.items("fixes")[0][1:5] == ["submitted", "accepted", "reviewer", ""]
    curation.update_item("fixes", items[0][0], None, "rejected", "second reviewer")
    assert curation.items("fixes")[0][1:5] == ["submitted", "rejected", "second reviewer", "accepted by reviewer"]
    curation.update_item("fixes", items[0][0], None, "accepted", "reviewer")
    assert curation.items("fixes")[0][4] == "accepted by reviewer → rejected by second reviewer"
    archive, manifest = curation.export("fixes", False)
    with zipfile.ZipFile(archive) as bundle:
        names = set(bundle.namelist())
        assert {"records.jsonl", "train.jsonl", "manifest.json"} <= names
        assert "captions/synth01.json" in names
        captions = json.loads(bundle.read("captions/synth01.json"))
        assert captions["e"]["12"]["global_cap"] == "a flight of stairs"
        pairs = [json.loads(line) for line in bundle.read("captioner.jsonl").decode().splitlines()]
        assert [(p["viewpoint"], p["view"], p["caption_before"], p["caption_after"]) for p in pairs] == [
            ("e", 12, HOSTILE, "a flight of stairs")]  # the captioner's (hostile) text, kept verbatim
        records = [json.loads(line) for line in bundle.read("records.jsonl").decode().splitlines()]
    assert manifest["counts"]["records"] == len(records) == 1
    assert manifest["set"] == "fixes"
    assert [p.name for p in Path(studio_config.export_dir).iterdir()] == [Path(archive).name]  # the zip only
    summary = curation.export_summary("fixes", manifest, False)
    assert summary.startswith("<p>exported 1 record(s), ") and "of <b>fixes</b>" in summary
    assert "left out" not in summary  # the one item was accepted
    assert "terms (e.g. Matterport3D&#x27;s, for R2R) apply" in summary  # a dataset without world.json: not ours to share


def test_curation_user_errors(studio_config):
    curation = Curation(studio_config)
    with pytest.raises(EditError, match="no edits"):  # storage's EditError, re-used by the studio
        curation.build_set("empty", "", "tester")
    with pytest.raises(EditError, match="not one"):
        parse_ids("3, x")
    assert parse_ids("3, 5 7") == [3, 5, 7]
    with pytest.raises(UnknownIdError, match="unknown caption edit"):
        curation.build_set("bogus", "12345", "tester")
    with pytest.raises(EditError, match="choose a correction set"):
        curation.export(None, False)
    _edited(studio_config, ["a flight of stairs"])
    curation.build_set("fixes", "", "tester")
    with pytest.raises(EditError, match="only submitted"):
        curation.update_item("fixes", curation.items("fixes")[0][0], None, "accepted", "reviewer")
    assert curation.show_set("fixes") == (curation.items("fixes"), "")
    rows, note = curation.show_set("<b>fixe</b>")  # typed into the set box: no set of that name, not an error
    assert rows == [] and "no correction set is named <b>&lt;b&gt;fixe&lt;/b&gt;</b>" in note


def test_every_edit_in_effect_is_the_newest_of_each_chain_and_accept_all_keeps_rejections(studio_config):
    studio, session = _edited(studio_config, ["a flight of stairs", "a flight of wooden stairs"])  # the second supersedes
    studio.apply_edit(studio.goto(session, 1), 0, "a staircase", "probe", "tester")
    studio.undo(session, "tester")  # the probe taken back: its chain reads the original text again
    other = studio.open(Session(), studio_config.run_id, "2_0")
    studio.apply_edit(other, 0, "a red door", "correction", "tester")
    curation = Curation(studio_config)
    name, added, probes = curation.build_set("fixes", "", "tester")
    assert sorted(row[8] for row in curation.items("fixes")) == ["a flight of wooden stairs", "a red door"]
    assert curation.build_note("fixes", added, probes) == "<p>added 2 edit(s) to <b>fixes</b></p>"  # no probe among them
    studio.apply_edit(studio.open(Session(), studio_config.run_id, "1_1"), 0, "a caption to probe", "probe", "tester")
    _, more, probes = curation.build_set("more", "", "tester")
    assert "(1 of the edits it took are probes: they test one decision" in curation.build_note("more", more, probes)
    curation.submit("fixes")
    rejected = next(row[0] for row in curation.items("fixes") if row[8] == "a red door")
    curation.update_item("fixes", rejected, None, "rejected", "reviewer")
    assert curation.accept_pending("fixes", "reviewer", curation.pending_shown("fixes")) == 1
    reviews = {row[8]: row[2] for row in curation.items("fixes")}
    assert reviews == {"a flight of wooden stairs": "accepted", "a red door": "rejected"}  # the rejection stands


def test_a_zip_that_cannot_be_finished_leaves_no_zip_behind(tmp_path):
    """The studio's export zip is written under a partial name and renamed when whole: a failure
    (here the final name is taken by a folder; a full disk alike) is an error naming it, and no
    zip that opens cleanly with files missing is left."""
    from app.studio.curation import zip_folder
    from storage.records import ExportError

    folder = tmp_path / "fixes-1"
    (folder / "captions").mkdir(parents=True)
    (folder / "manifest.json").write_text("{}", encoding="utf-8")
    (folder / "captions" / "scan.json").write_text("{}", encoding="utf-8")
    archive = zip_folder(folder)
    assert sorted(zipfile.ZipFile(archive).namelist()) == ["captions/", "captions/scan.json", "manifest.json"]
    blocked = tmp_path / "fixes-2"
    shutil.copytree(folder, blocked)
    (tmp_path / "fixes-2.zip").mkdir()
    with pytest.raises(ExportError, match=r"fixes-2\.zip: the export could not be zipped \(.*\); nothing was kept"):
        zip_folder(blocked)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fixes-1", "fixes-1.zip", "fixes-2", "fixes-2.zip"]


def test_an_item_undone_since_is_marked_and_not_exported(studio_config):
    studio, session = _edited(studio_config, ["a flight of stairs"])
    curation = Curation(studio_config)
    curation.build_set("fixes", "", "tester")
    curation.submit("fixes")
    [row] = curation.items("fixes")
    curation.update_item("fixes", row[0], None, "accepted", "reviewer")
    studio.undo(session, "tester")
    assert curation.items("fixes")[0][1:4] == ["submitted", "accepted (undone since by tester)", "reviewer"]
    _, manifest = curation.export("fixes", False)
    assert manifest["skipped"] == {"undone": [row[0]]} and manifest["counts"]["records"] == 0
    assert f"1 undone since, no longer in effect (edit(s) {row[0]})" in curation.export_summary("fixes", manifest, False)


def test_the_log_names_every_set_of_an_edit_in_name_order(studio_config):
    """The "in sets" cell lists each set holding the edit (status/review there), sets by name,
    and says nothing of edits in no set."""
    studio, _ = _edited(studio_config, ["a flight of stairs", "a flight of wooden stairs"])
    curation = Curation(studio_config)
    newest, older = [row[0] for row in curation.log_table()]
    curation.build_set("z-set", f"{older}, {newest}", "tester")
    curation.build_set("a-set", str(older), "tester")
    curation.submit("a-set")
    cells = {row[0]: row[8] for row in curation.log_table()}
    assert cells == {older: "a-set: submitted/pending; z-set: draft/pending", newest: "z-set: draft/pending"}
    assert curation.log_table(limit=1)[0][8] == "z-set: draft/pending"


def test_a_large_set_shows_its_first_items_and_says_how_many_it_holds(studio_config):
    """The items table holds a set's first `items_shown` items (in edit order), not all of them
    (12,000 rows kept the page loading for 20 s); the status line says how many the set holds,
    and submit takes every item."""
    _edited(studio_config, ["a flight of stairs", "a flight of wooden stairs", "a flight of stone stairs"])
    curation = Curation(studio_config)
    curation.items_shown = 2
    ids = sorted(row[0] for row in curation.log_table())
    curation.build_set("big", ", ".join(map(str, ids)), "tester")
    rows, note = curation.show_set("big")
    assert [row[0] for row in rows] == ids[:2] == [row[0] for row in curation.items("big")]
    assert note == "<p>showing the first 2 of the 3 items of <b>big</b> (in edit order); submit, accept all, reject all and export take every item</p>"
    assert curation.submit("big") == 3
    curation.items_shown = 3
    assert curation.show_set("big") == (curation.items("big"), "") and len(curation.items("big")) == 3


def test_the_set_says_how_many_items_their_own_author_accepted(studio_config):
    _edited(studio_config, ["a flight of stairs", "a <b>lamp</b>"])
    curation = Curation(studio_config)
    curation.build_set("<i>mine</i>", ", ".join(str(row[0]) for row in curation.log_table()), "tester")
    assert curation.provenance_line("<i>mine</i>") == "" == curation.provenance_line("no such set") == curation.provenance_line(None)
    curation.submit("<i>mine</i>")
    first, second = [row[0] for row in curation.items("<i>mine</i>")]
    curation.update_item("<i>mine</i>", first, None, "accepted", "tester")  # the edits' own author: allowed
    assert curation.provenance_line("<i>mine</i>") == "<p>1 of 1 accepted item accepted by their own author</p>"
    curation.update_item("<i>mine</i>", second, None, "accepted", "<b>rev</b>")
    assert curation.provenance_line("<i>mine</i>") == "<p>1 of 2 accepted items accepted by their own author</p>"
    assert curation.export("<i>mine</i>", False)[1]["curation"] == {
        "authors": {"tester": 2}, "reviewers": {"<b>rev</b>": 1, "tester": 1}, "accepted": 2, "accepted_by_own_author": 1}


def test_reject_all_needs_a_note_and_rejects_only_what_is_pending_with_it(studio_config):
    """"reject all pending review": refused without a note (nothing written); with one, every
    submitted item pending review is rejected, the note recorded on the item and its review
    event (as ``langnav review --reject all --notes``), an accepted item and a draft left as they
    are; the reviewer may be the edits' own author (the CLI and storage allow self-rejection)."""
    from storage.corrections import review_histories, set_items

    _edited(studio_config, ["a flight of stairs", "a lamp", "a red door", "a blue door"])
    curation = Curation(studio_config)
    first, second, third, fourth = sorted(row[0] for row in curation.log_table())
    curation.build_set("<i>bad</i>", f"{first}, {second}, {third}", "tester")
    curation.submit("<i>bad</i>")
    curation.build_set("<i>bad</i>", str(fourth), "tester")  # added after the submit: a draft
    curation.update_item("<i>bad</i>", first, None, "accepted", "other")
    for note in ("", "   ", None):
        with pytest.raises(EditError, match="reject all pending review of '<i>bad</i>': write a rejection note first"):
            curation.reject_pending("<i>bad</i>", "tester", note, curation.pending_shown("<i>bad</i>"))
    with pytest.raises(EditError, match="choose a correction set"):
        curation.reject_pending(None, "tester", "wrong room", None)
    assert {row[0]: row[2] for row in curation.items("<i>bad</i>")} == {
        first: "accepted", second: "pending", third: "pending", fourth: "pending"}  # nothing written
    assert curation.reject_pending("<i>bad</i>", "tester", "  the wrong room  ", curation.pending_shown("<i>bad</i>")) == 2
    assert {row[0]: tuple(row[1:4]) for row in curation.items("<i>bad</i>")} == {
        first: ("submitted", "accepted", "other"), second: ("submitted", "rejected", "tester"),
        third: ("submitted", "rejected", "tester"), fourth: ("draft", "pending", "")}
    assert {i.edit.id: i.notes for i in set_items(studio_config.database, "<i>bad</i>", reviews=["rejected"])} == {
        second: "the wrong room", third: "the wrong room"}
    histories = review_histories(studio_config.database, "<i>bad</i>")
    for edit in (second, third):
        assert [(e.review, e.reviewer, e.notes) for e in histories[edit]] == [("rejected", "tester", "the wrong room")]
    assert curation.provenance_line("<i>bad</i>") == "<p>0 of 1 accepted item accepted by their own author</p>"
    assert curation.reject_note("<i>bad</i>", 2) == "<p>rejected 2 item(s) of <b>&lt;i&gt;bad&lt;/i&gt;</b> pending review, with your note</p>"
    none_pending = curation.pending_shown("<i>bad</i>")
    assert none_pending[1].count == 0
    assert curation.reject_pending("<i>bad</i>", "tester", "again", none_pending) == 0  # none pending: nothing written
    assert curation.reject_note("<i>bad</i>", 0) == "<p>no item of <b>&lt;i&gt;bad&lt;/i&gt;</b> is pending review: nothing rejected</p>"
    assert len(review_histories(studio_config.database, "<i>bad</i>")[second]) == 1


def test_an_item_update_refused_in_part_writes_nothing(studio_config):
    """"update item" writes the status and the review in one transaction: a review the item cannot
    take (a review applies to submitted items only; a reviewer that is no name) refuses the whole
    update, the status left as it was, with a message naming the problem; a status and a review
    that go together (submit and accept a draft) are written together."""
    from storage.corrections import review_histories

    _edited(studio_config, ["a flight of stairs", "a lamp"])
    curation = Curation(studio_config)
    first, second = sorted(row[0] for row in curation.log_table())
    curation.build_set("fixes", f"{first}, {second}", "tester")
    curation.submit("fixes")
    with pytest.raises(EditError, match=f"edit {first} in 'fixes': a review applies only to submitted items; "
                                        "status draft with review accepted"):
        curation.update_item("fixes", first, "draft", "accepted", "reviewer")
    with pytest.raises(EditError, match="reviewer: expected a non-empty name"):
        curation.update_item("fixes", second, "discarded", "rejected", "  ")
    with pytest.raises(EditError, match=f"update edit {first} in 'fixes': choose a status or a review to give it"):
        curation.update_item("fixes", first, None, None, "reviewer")  # it said "updated edit N", writing nothing
    assert {row[0]: tuple(row[1:4]) for row in curation.items("fixes")} == {
        first: ("submitted", "pending", ""), second: ("submitted", "pending", "")}  # neither status was written
    curation.update_item("fixes", first, "draft", None, "reviewer")
    curation.update_item("fixes", first, "submitted", "accepted", "reviewer")
    assert curation.items("fixes")[0][1:4] == ["submitted", "accepted", "reviewer"]
    assert [e.review for e in review_histories(studio_config.database, "fixes")[first]] == ["accepted"]


def test_accept_all_and_reject_all_take_only_as_many_pending_items_as_were_shown(studio_config):
    """The tab remembers how many items were pending review when it showed a set's table
    (`Curation.pending_shown`); accept all / reject all pass it, and when a second writer (a
    teammate's studio on the same database) submitted an item in between, the click is refused,
    saying how many are pending now against shown, nothing written; shown again, it takes them.
    A click with no table of that set shown is refused too."""
    from storage.corrections import PendingChangedError, add_items, review_histories, submit_set
    from storage.database import open_database

    _edited(studio_config, ["a flight of stairs", "a lamp", "a red door"])
    curation = Curation(studio_config)
    first, second, third = sorted(row[0] for row in curation.log_table())
    curation.build_set("fixes", f"{first}, {second}", "tester")
    curation.submit("fixes")
    shown = curation.pending_shown("fixes")
    assert (shown[0], shown[1].count) == ("fixes", 2) and curation.pending_shown(None) is None
    teammate = open_database(studio_config.database.url)
    try:
        add_items(teammate, "fixes", [third])
        submit_set(teammate, "fixes")
    finally:
        teammate.close()
    for click in (lambda: curation.accept_pending("fixes", "reviewer", shown),
                  lambda: curation.reject_pending("fixes", "reviewer", "wrong room", shown)):
        with pytest.raises(PendingChangedError, match=r"set 'fixes' has 3 item\(s\) pending review now, 2 when they were "
                                                      r"shown; nothing was marked (accepted|rejected): look at its items again"):
            click()
    for stale in (None, ("other", shown[1])):
        with pytest.raises(EditError, match="accept all pending review of 'fixes': its items are not shown yet"):
            curation.accept_pending("fixes", "reviewer", stale)
    assert {row[0]: row[2] for row in curation.items("fixes")} == dict.fromkeys((first, second, third), "pending")
    assert review_histories(studio_config.database, "fixes") == {}  # nothing written
    assert curation.pending_shown("fixes")[1].count == 3
    assert curation.reject_pending("fixes", "reviewer", "wrong room", curation.pending_shown("fixes")) == 3


def test_accept_all_and_reject_all_refuse_other_pending_items_as_many_as_were_shown(studio_config):
    """What the tab remembers is which items were pending review, not only how many: a teammate
    (a second Database on the same SQLite file) accepting the one item shown pending and
    submitting another leaves one pending, as shown, but accept all / reject all are refused
    ("1 when they were shown, but other items"), nothing written; shown again, the click takes
    the item now pending, and only it."""
    from storage.corrections import PendingChangedError, review_histories, review_item, set_status
    from storage.database import open_database

    _edited(studio_config, ["a flight of stairs", "a lamp"])
    curation = Curation(studio_config)
    first, second = sorted(row[0] for row in curation.log_table())
    curation.build_set("fixes", f"{first}, {second}", "tester")
    curation.update_item("fixes", first, "submitted", None, "tester")  # first pending review, second a draft
    shown = curation.pending_shown("fixes")
    teammate = open_database(studio_config.database.url)
    try:
        review_item(teammate, "fixes", first, "accepted", "teammate")
        set_status(teammate, "fixes", second, "submitted")
    finally:
        teammate.close()
    for click in (lambda: curation.accept_pending("fixes", "reviewer", shown),
                  lambda: curation.reject_pending("fixes", "reviewer", "wrong room", shown)):
        with pytest.raises(PendingChangedError, match=r"set 'fixes' has 1 item\(s\) pending review now, 1 when they were "
                                                      r"shown, but other items; nothing was marked (accepted|rejected): "
                                                      r"look at its items again"):
            click()
    assert {row[0]: tuple(row[1:4]) for row in curation.items("fixes")} == {
        first: ("submitted", "accepted", "teammate"), second: ("submitted", "pending", "")}  # nothing written
    assert curation.pending_shown("fixes")[1].count == shown[1].count == 1
    assert [e.reviewer for e in review_histories(studio_config.database, "fixes")[first]] == ["teammate"]
    assert second not in review_histories(studio_config.database, "fixes")
    assert curation.accept_pending("fixes", "reviewer", curation.pending_shown("fixes")) == 1
    assert {row[0]: tuple(row[2:4]) for row in curation.items("fixes")} == {
        first: ("accepted", "teammate"), second: ("accepted", "reviewer")}
