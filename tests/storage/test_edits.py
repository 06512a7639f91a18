"""The append-only caption-edit log: chains, stale parents, undo, scopes, bad input, verbatim text."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from core.errors import UnknownIdError
from storage import (
    MAX_CAPTION_CHARS, EditError, NewEdit, StaleEditError, decision_id, edits_in_effect, episode_edits, episode_steps, get_edit,
    list_edits, record_edit, record_edits, undo_edit, view_history,
)
from storage.schema import CaptionEditRow


def _first_decision(db, run_id):
    from storage import episode_steps

    return episode_steps(db, run_id, "1_1")[1]  # step 2 of 1_1: at viewpoint a, four candidates


def test_edits_chain_through_parents_and_old_text_follows(recorded):
    db, dataset, _ = recorded
    first = record_edit(db, dataset, "synth01", "a", 12, "a wooden table by a window", scope="correction", author="ann")
    assert (first.old_text, first.parent_id, first.action) == ("a view 12", None, "edit")
    second = record_edit(db, dataset, "synth01", "a", 12, "a table", scope="correction", author="bob", parent_id=first.id)
    assert second.old_text == "a wooden table by a window" and second.parent_id == first.id
    assert [e.id for e in view_history(db, dataset, "synth01", "a", 12)] == [first.id, second.id]


def test_a_stale_parent_is_rejected_with_the_latest_edit_named(recorded):
    db, dataset, _ = recorded
    first = record_edit(db, dataset, "synth01", "a", 12, "one", scope="correction", author="ann")
    record_edit(db, dataset, "synth01", "a", 12, "two", scope="correction", author="bob", parent_id=first.id)
    with pytest.raises(StaleEditError, match=r"parent edit \d+ is stale \(its latest edit is \d+ by bob\)"):
        record_edit(db, dataset, "synth01", "a", 12, "three", scope="correction", author="cat", parent_id=first.id)
    with pytest.raises(StaleEditError, match="stale"):
        record_edit(db, dataset, "synth01", "a", 12, "root again", scope="correction", author="cat")


def test_a_batch_of_edits_is_logged_all_or_none(recorded):
    """`record_edits` writes its edits in one transaction: a stale parent of the last one (a
    teammate edited that view meanwhile) leaves the ones before it unlogged, on both backends."""
    db, dataset, _ = recorded
    teammate = record_edit(db, dataset, "synth01", "a", 14, "a red door", scope="correction", author="bob")
    batch = [NewEdit("synth01", "a", 12, "a wooden table", "correction"), NewEdit("synth01", "a", 14, "a staircase", "correction")]
    with pytest.raises(StaleEditError, match=r"a view 14: parent edit None is stale \(its latest edit is \d+ by bob\)"):
        record_edits(db, dataset, batch, author="ann")
    assert list_edits(db) == [teammate]
    with pytest.raises(EditError, match="a view 12: edited twice in one batch"):
        record_edits(db, dataset, [batch[0], batch[0]], author="ann")
    done = record_edits(db, dataset, [batch[0], NewEdit("synth01", "a", 14, "a staircase", "correction", teammate.id)],
                        author="ann")
    assert [(e.view, e.old_text, e.parent_id) for e in done] == [(12, "a view 12", None), (14, "a red door", teammate.id)]


def test_undo_is_a_new_event_and_rows_are_never_rewritten(recorded):
    db, dataset, _ = recorded
    first = record_edit(db, dataset, "synth01", "a", 12, "one", scope="correction", author="ann")
    second = record_edit(db, dataset, "synth01", "a", 12, "two", scope="correction", author="ann", parent_id=first.id)
    undo = undo_edit(db, second.id, author="ann")
    assert (undo.action, undo.parent_id, undo.old_text, undo.new_text) == ("undo", second.id, "two", "one")
    assert get_edit(db, first.id) == first and get_edit(db, second.id) == second
    redo = undo_edit(db, undo.id, author="ann")
    assert redo.new_text == "two"
    with pytest.raises(StaleEditError):
        undo_edit(db, first.id, author="ann")  # not the head any more
    with pytest.raises(UnknownIdError):
        undo_edit(db, 99999, author="ann")


def test_probe_edits_belong_to_one_decision_and_need_it(recorded):
    db, dataset, run_id = recorded
    decision = _first_decision(db, run_id)
    assert decision["viewpoint"] == "a"
    probe = record_edit(db, dataset, "synth01", "a", 14, "a staircase", scope="probe", author="ann", decision_id=decision["id"])
    assert probe.scope == "probe" and probe.decision_id == decision["id"]
    # a correction of the same view is another chain (no parent needed)
    fix = record_edit(db, dataset, "synth01", "a", 14, "a corridor", scope="correction", author="ann")
    assert fix.parent_id is None
    with pytest.raises(EditError, match="decision_id is required"):
        record_edit(db, dataset, "synth01", "a", 14, "x", scope="probe", author="ann")
    with pytest.raises(EditError, match="not a candidate's view"):
        record_edit(db, dataset, "synth01", "a", 3, "x", scope="probe", author="ann", decision_id=decision["id"])
    with pytest.raises(EditError, match="was taken at synth01/a"):
        record_edit(db, dataset, "synth01", "b", 14, "x", scope="probe", author="ann", decision_id=decision["id"])
    with pytest.raises(UnknownIdError, match="unknown step decision"):
        record_edit(db, dataset, "synth01", "a", 14, "x", scope="probe", author="ann", decision_id=424242)
    assert [e.id for e in episode_edits(db, run_id, "1_1")] == [probe.id]
    # a first probe of a view corrected elsewhere starts from the correction in effect, and undoes to it
    corrected = record_edit(db, dataset, "synth01", "a", 12, "a dining room", scope="correction", author="bob")
    first_probe = record_edit(db, dataset, "synth01", "a", 12, "a sofa", scope="probe", author="ann", decision_id=decision["id"])
    assert (first_probe.old_text, first_probe.parent_id) == (corrected.new_text, None)
    assert undo_edit(db, first_probe.id, author="ann").new_text == "a dining room"


@pytest.mark.parametrize("text, problem", [
    ("", "cannot be empty"), ("   ", "cannot be empty"), ("x" * (MAX_CAPTION_CHARS + 1), "over the limit of 500"),
    ("two\nlines", "one line"), ("two\rlines", "one line"), ("nul\x00", "NUL"), (None, "expected text"),
    ("a hall\x1b[2J", r"the control character U\+001B"),
    ("a \udc00 hall", r"half of a UTF-16 surrogate pair \(\\udc00\)"),  # a browser's JSON can carry one
    ("\u202ea kitchen", r"invisible bidirectional control \(U\+202E\)"),
    ("a door ⟨U+202E⟩ylno⟨U+202C⟩ hall", r"holds ⟨U\+202E⟩, ⟨U\+202C⟩, the mark the studio shows in place of an invisible"),
    ("Stop", "reads as the Stop answer"), (" stop ", "reads as the Stop answer"),
    ("A Kitchen", "has capital letters: the model's answer is lower-cased before it is matched"),
    ("a kitchen ", "starts or ends with a space"), ("a kitchen</s>", "contains '</s>'"),
])
def test_bad_caption_text_is_refused(recorded, text, problem):
    db, dataset, _ = recorded
    with pytest.raises(EditError, match=problem):
        record_edit(db, dataset, "synth01", "a", 12, text, scope="correction", author="ann")


def test_a_bad_caption_in_a_batch_names_its_view(recorded):
    """A batch (blame --propose, import, the studio's apply-fix) refusing one caption names the
    view it was for, as its other errors do; nothing of the batch is logged."""
    db, dataset, _ = recorded
    long = "x" * (MAX_CAPTION_CHARS + 1)
    batch = [NewEdit("synth01", "a", 12, "a wooden table", "correction"), NewEdit("synth01", "a", 14, long, "correction")]
    with pytest.raises(EditError, match=r"^synth01/a view 14: new caption: 501 characters is over the limit of 500$"):
        record_edits(db, dataset, batch, author="ann")
    with pytest.raises(EditError, match=r"^synth01/a view 12: new caption: a caption is one line"):
        record_edits(db, dataset, [NewEdit("synth01", "a", 12, "two\nlines", "correction")], author="ann")
    assert list_edits(db) == []


def test_unknown_scan_viewpoint_view_scope_and_no_change_are_refused(recorded):
    db, dataset, _ = recorded
    with pytest.raises(UnknownIdError, match="unknown scan 'nope'"):
        record_edit(db, dataset, "nope", "a", 12, "x", scope="correction", author="ann")
    with pytest.raises(UnknownIdError, match="unknown viewpoint 'zz'"):
        record_edit(db, dataset, "synth01", "zz", 12, "x", scope="correction", author="ann")
    with pytest.raises(UnknownIdError, match="out of range"):
        record_edit(db, dataset, "synth01", "a", 36, "x", scope="correction", author="ann")
    with pytest.raises(EditError, match="scope 'everywhere'"):
        record_edit(db, dataset, "synth01", "a", 12, "x", scope="everywhere", author="ann")
    with pytest.raises(EditError, match="equals the current one"):
        record_edit(db, dataset, "synth01", "a", 12, "a view 12", scope="correction", author="ann")
    with pytest.raises(EditError, match="author"):
        record_edit(db, dataset, "synth01", "a", 12, "x", scope="correction", author=" ")


def test_unicode_and_html_are_kept_verbatim(recorded):
    db, dataset, _ = recorded
    text = "<script>alert('x')</script> a café — 台所 🙂 &amp; \"quotes\""
    event = record_edit(db, dataset, "synth01", "a", 12, text, scope="correction", author="Zoë <z@x>")
    assert get_edit(db, event.id).new_text == text and get_edit(db, event.id).author == "Zoë <z@x>"
    longest = "é" * MAX_CAPTION_CHARS
    assert record_edit(db, dataset, "synth01", "a", 13, longest, scope="correction", author="ann").new_text == longest


def test_list_edits_pages_newest_first_by_author(recorded):
    db, dataset, _ = recorded
    ids = [record_edit(db, dataset, "synth01", "b", v, f"b {v}", scope="correction", author="ann" if v % 2 else "bob").id
           for v in range(6)]
    assert [e.id for e in list_edits(db, author="ann")] == [ids[5], ids[3], ids[1]]
    page = list_edits(db, limit=2)
    assert [e.id for e in page] == ids[:-3:-1]
    assert [e.id for e in list_edits(db, limit=2, before_id=page[-1].id)] == [ids[3], ids[2]]


def test_concurrent_children_of_one_parent_cannot_both_land(recorded):
    """The unique-parent index is the last line of defence: a second child of the same parent is
    refused even when it bypasses the head check (as a racing writer would)."""
    db, dataset, _ = recorded
    first = record_edit(db, dataset, "synth01", "a", 12, "one", scope="correction", author="ann")
    record_edit(db, dataset, "synth01", "a", 12, "two", scope="correction", author="ann", parent_id=first.id)
    from sqlalchemy.exc import IntegrityError

    def racing(session):
        row = session.get(CaptionEditRow, first.id)
        session.add(CaptionEditRow(dataset_id=row.dataset_id, scan="synth01", viewpoint="a", view=12, scope="correction",
                                   chain="correction", action="edit", old_text="one", new_text="racer", author="x",
                                   parent_id=first.id))
        session.flush()

    with pytest.raises(IntegrityError):
        db.write(racing)
    with db.read() as session:
        assert session.scalar(select(CaptionEditRow.id).where(CaptionEditRow.new_text == "racer")) is None


def test_decision_id_names_the_unknown_part(recorded):
    db, _, run_id = recorded
    assert decision_id(db, run_id, "1_1", 2) > 0
    with pytest.raises(UnknownIdError, match="no episode '9_9'"):
        decision_id(db, run_id, "9_9", 1)
    with pytest.raises(UnknownIdError, match="no step 40"):
        decision_id(db, run_id, "1_1", 40)
    with pytest.raises(UnknownIdError, match="unknown run 77"):
        decision_id(db, 77, "1_1", 1)


def test_edits_in_effect_are_the_chain_heads_on_the_episodes_views(recorded):
    db, dataset, run_id = recorded
    steps = episode_steps(db, run_id, "1_1")
    offered = {(s["viewpoint"], c["view"]): s["step"] for s in reversed(steps) for c in s["candidates"]}
    decision = _first_decision(db, run_id)
    views = [c["view"] for c in decision["candidates"]]
    fix = record_edit(db, dataset, "synth01", "a", views[1], "a corridor", scope="correction", author="ann")
    better = record_edit(db, dataset, "synth01", "a", views[1], "a long corridor", scope="correction", author="bob",
                         parent_id=fix.id)
    probe = record_edit(db, dataset, "synth01", "a", views[0], "a staircase", scope="probe", author="ann",
                        decision_id=decision["id"])
    undone = record_edit(db, dataset, "synth01", "a", views[2], "a lamp", scope="correction", author="ann")
    back = undo_edit(db, undone.id, author="ann")
    elsewhere = next(v for v in range(36) if ("a", v) not in offered)
    record_edit(db, dataset, "synth01", "a", elsewhere, "not offered", scope="correction", author="ann")
    found = {e.event.id: e.step for e in edits_in_effect(db, run_id, "1_1")}
    assert found == {better.id: offered[("a", views[1])], probe.id: decision["step"], back.id: offered[("a", views[2])]}
    assert [e.event.id for e in edits_in_effect(db, run_id, "1_1")] == sorted(found)


def test_an_episode_s_history_is_every_edit_of_its_views_with_where_each_was_made(recorded):
    """`episode_history`: the corrections of every view the episode's steps offer, made at no
    decision, at its own or at another run's decision, and its own decisions' probes; not a view it
    never offers, nor a probe of another decision."""
    from core.eval import run_rollouts, score_rollouts
    from core.policy import RandomPolicy
    from storage import ModelInfo, record_run
    from storage.episode_edits import episode_history

    db, dataset, run_id = recorded
    decision = _first_decision(db, run_id)
    views = [c["view"] for c in decision["candidates"]]
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen"), RandomPolicy(3))
    other_run = record_run(db, dataset, ModelInfo("random", revision="again"), "val_seen", "greedy", rollouts,
                           score_rollouts(dataset, "val_seen", rollouts)[0])
    elsewhere_decision = decision_id(db, other_run, "1_1", 2)
    outside = record_edit(db, dataset, "synth01", "a", views[1], "a corridor", scope="correction", author="ann")
    probe = record_edit(db, dataset, "synth01", "a", views[0], "a staircase", scope="probe", author="ann",
                        decision_id=decision["id"])
    there = record_edit(db, dataset, "synth01", "a", views[1], "a long corridor", scope="correction", author="bob",
                        parent_id=outside.id, decision_id=elsewhere_decision)
    record_edit(db, dataset, "synth01", "a", views[0], "a kitchen", scope="probe", author="bob", decision_id=elsewhere_decision)
    offered = {(s["viewpoint"], c["view"]) for s in episode_steps(db, run_id, "1_1") for c in s["candidates"]}
    record_edit(db, dataset, "synth01", "a", next(v for v in range(36) if ("a", v) not in offered), "not offered",
                scope="correction", author="ann")
    assert [(e.event.id, e.made_at) for e in episode_history(db, run_id, "1_1")] == [
        (outside.id, ""), (probe.id, f"step {decision['step']}"), (there.id, f"1_1 step 2 (run {other_run})")]


def test_a_reason_typed_undo_cannot_make_a_probe_read_as_none(recorded):
    """A probe chain whose head is an edit with reason ``undo`` back to its start holds no probe
    (`EditInEffect.holds_a_probe`: the studio's undo of an edit that is not its chain's head logs
    one). A probe made to read that start again, once the correction it was then was undone, is a
    probe, and was read as none when its author typed ``undo`` as its reason: that reason is now
    refused, and only `record_undo_edit` logs it."""
    from storage.edits import UNDO_REASON, record_undo_edit

    db, dataset, run_id = recorded
    decision = _first_decision(db, run_id)
    view, at = decision["candidates"][0]["view"], {"scope": "probe", "author": "ann", "decision_id": decision["id"]}
    fix = record_edit(db, dataset, "synth01", "a", view, "a red door", scope="correction", author="bob")
    probe = record_edit(db, dataset, "synth01", "a", view, "a wooden staircase", parent_id=None, **at)
    undo_edit(db, fix.id, author="bob")  # the probe chain's start, "a red door", is no view's text any more
    with pytest.raises(EditError, match=r"reason: 'undo' is the mark of an undo"):
        record_edit(db, dataset, "synth01", "a", view, "a red door", parent_id=probe.id, reason="undo", **at)
    again = record_edit(db, dataset, "synth01", "a", view, "a red door", parent_id=probe.id, reason="Undo", **at)
    assert [e.holds_a_probe for e in edits_in_effect(db, run_id, "1_1") if e.event.id == again.id] == [True]
    later = record_edit(db, dataset, "synth01", "a", view, "a staircase", parent_id=again.id, **at)
    back = record_undo_edit(db, dataset, "synth01", "a", view, "a red door", parent_id=later.id, **at)
    assert (back.action, back.reason) == ("edit", UNDO_REASON)
    assert [e.holds_a_probe for e in edits_in_effect(db, run_id, "1_1") if e.event.id == back.id] == [False]
