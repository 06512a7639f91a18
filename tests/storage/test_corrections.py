"""Correction sets (status/review per item) and the caption overlay a policy sees."""

from __future__ import annotations

import hashlib

import pytest

from core.errors import UnknownIdError
from core.eval import run_rollouts
from core.policy import ShortestPathPolicy
from storage import (
    EditError, accepted_overlay, add_items, create_set, decision_counterfactuals, episode_steps, list_items,
    SetExistsError, ensure_set, record_counterfactual, record_edit, review_histories, review_item,
    set_items, set_status, submit_set, undo_edit,
)
from storage.corrections import review_pending


def _edits(db, dataset):
    fix = record_edit(db, dataset, "synth01", "a", 12, "a dining table", scope="correction", author="ann")
    other = record_edit(db, dataset, "synth01", "c", 0, "a blue sofa", scope="correction", author="bob")
    return fix, other


def test_items_move_through_status_and_review(recorded):
    db, dataset, _ = recorded
    fix, other = _edits(db, dataset)
    create_set(db, "kitchen", "ann", notes="wrong rooms")
    assert add_items(db, "kitchen", [fix.id, other.id, fix.id]) == 2
    assert add_items(db, "kitchen", [fix.id]) == 0
    with pytest.raises(EditError, match="only submitted items can be reviewed"):
        review_item(db, "kitchen", fix.id, "accepted", "rev")
    assert submit_set(db, "kitchen") == 2
    review_item(db, "kitchen", fix.id, "accepted", "rev", notes="good")
    review_item(db, "kitchen", other.id, "rejected", "rev")
    items = {i.edit.id: i for i in set_items(db, "kitchen")}
    assert (items[fix.id].status, items[fix.id].review, items[fix.id].reviewer, items[fix.id].notes) == ("submitted", "accepted", "rev", "good")
    assert items[other.id].review == "rejected"
    set_status(db, "kitchen", other.id, "draft")  # withdrawn: its review resets
    assert {i.edit.id: i.review for i in set_items(db, "kitchen")}[other.id] == "pending"
    set_status(db, "kitchen", other.id, "discarded")
    with pytest.raises(EditError, match="cannot become submitted"):
        set_status(db, "kitchen", other.id, "submitted")
    assert [i.edit.id for i in list_items(db, status="submitted", review="accepted", author="ann")] == [fix.id]
    assert list_items(db, status="submitted", author="bob") == []


def test_bad_set_operations_are_clear_errors(recorded):
    db, dataset, _ = recorded
    fix, _ = _edits(db, dataset)
    create_set(db, "one", "ann")
    with pytest.raises(EditError, match="already exists"):
        create_set(db, "one", "bob")
    with pytest.raises(UnknownIdError, match="unknown correction set 'two' \\(known: one\\)"):
        add_items(db, "two", [fix.id])
    with pytest.raises(UnknownIdError, match="unknown caption edit"):
        add_items(db, "one", [fix.id, 4242])
    with pytest.raises(EditError, match="status 'done'"):
        add_items(db, "one", [fix.id], status="done")
    with pytest.raises(UnknownIdError, match="has no edit"):
        set_status(db, "one", fix.id, "submitted")
    with pytest.raises(SetExistsError):
        create_set(db, "one", "bob")
    assert ensure_set(db, "one", "bob").author == "ann"  # the existing set
    for name, author in (("", "ann"), ("x" * 500, "ann"), ("three", "")):
        with pytest.raises(EditError, match="expected a non-empty name") as raised:  # was "unknown correction set"
            ensure_set(db, name, author)
        assert not isinstance(raised.value, UnknownIdError)


def test_reviewing_every_pending_item_is_one_transaction(recorded):
    """`review_pending` gives its verdict to the items pending when it writes, in one
    transaction (it read them first and then wrote one transaction per item, so a verdict given
    meanwhile by someone else was overwritten); an earlier verdict stands."""
    from sqlalchemy import event

    db, dataset, _ = recorded
    edits = [record_edit(db, dataset, "synth01", "a", 12 + k, f"a table {k}", scope="correction", author="ann")
             for k in range(3)]
    create_set(db, "many", "ann")
    add_items(db, "many", [e.id for e in edits])
    submit_set(db, "many")
    review_item(db, "many", edits[0].id, "rejected", "bob")
    commits = []

    def count(connection):
        commits.append(connection)

    event.listen(db.engine, "commit", count)
    try:
        assert review_pending(db, "many", "accepted", "carol") == 2
    finally:
        event.remove(db.engine, "commit", count)
    assert len(commits) == 1
    reviews = {i.edit.id: (i.review, i.reviewer) for i in set_items(db, "many")}
    assert reviews == {edits[0].id: ("rejected", "bob"), edits[1].id: ("accepted", "carol"), edits[2].id: ("accepted", "carol")}
    assert review_pending(db, "many", "accepted", "carol") == 0
    with pytest.raises(EditError, match="review 'maybe'"):
        review_pending(db, "many", "maybe", "carol")


def test_every_verdict_is_kept_as_an_event_and_a_reset_is_one_too(recorded):
    db, dataset, _ = recorded
    fix, other = _edits(db, dataset)
    create_set(db, "s", "ann")
    add_items(db, "s", [fix.id, other.id])
    submit_set(db, "s")
    assert review_histories(db, "s") == {}
    review_item(db, "s", fix.id, "rejected", "ann", "wrong room")
    review_item(db, "s", fix.id, "accepted", "bob")  # replaces ann's verdict in effect, not in the history
    set_status(db, "s", fix.id, "draft")
    set_status(db, "s", other.id, "draft")  # never reviewed: nothing to reset
    history = review_histories(db, "s")
    assert [(e.review, e.reviewer, e.notes) for e in history[fix.id]] == [
        ("rejected", "ann", "wrong room"), ("accepted", "bob", ""), ("pending", None, "reset: item draft")]
    assert other.id not in history
    times = [e.at for e in history[fix.id]]
    assert times == sorted(times) and all(t.tzinfo is not None for t in times)
    item = [i for i in set_items(db, "s") if i.edit.id == fix.id][0]
    assert (item.review, item.reviewer) == ("pending", None)  # the item holds the verdict in effect


def test_overlay_has_accepted_corrections_only_and_never_touches_the_files(recorded, synthetic_world):
    db, dataset, run_id = recorded
    caption_file = synthetic_world.root / synthetic_world.captions_file
    before = hashlib.sha256(caption_file.read_bytes()).hexdigest()
    fix, other = _edits(db, dataset)
    create_set(db, "s", "ann")
    add_items(db, "s", [fix.id, other.id])
    assert accepted_overlay(db, dataset).overrides == {}  # drafts are not seen
    assert accepted_overlay(db, dataset, include_pending=True).overrides == {}  # a draft's review is pending too
    submit_set(db, "s")
    assert accepted_overlay(db, dataset).overrides == {}  # submitted but pending
    assert set(accepted_overlay(db, dataset, include_pending=True).overrides) == {("synth01", "a", 12), ("synth01", "c", 0)}
    review_item(db, "s", fix.id, "accepted", "rev")
    review_item(db, "s", other.id, "rejected", "rev")
    overlay = accepted_overlay(db, dataset)
    assert overlay.overrides == {("synth01", "a", 12): "a dining table"}
    assert overlay.caption("synth01", "a", 12).global_cap == "a dining table"
    assert overlay.caption("synth01", "a", 12).dense_cap == dataset.captions.caption("synth01", "a", 12).dense_cap
    assert overlay.caption("synth01", "c", 0).global_cap == "c view 0"
    # a later accepted edit of the same view wins
    newer = record_edit(db, dataset, "synth01", "a", 12, "a dining table with chairs", scope="correction", author="ann", parent_id=fix.id)
    add_items(db, "s", [newer.id], status="submitted")
    review_item(db, "s", newer.id, "accepted", "rev")
    assert accepted_overlay(db, dataset).overrides[("synth01", "a", 12)] == "a dining table with chairs"
    set_status(db, "s", newer.id, "discarded")  # an accepted item discarded: no longer seen, pending or not
    assert [(i.review, i.reviewer) for i in set_items(db, "s") if i.edit.id == newer.id] == [("pending", None)]
    for include_pending in (False, True):
        assert accepted_overlay(db, dataset, include_pending=include_pending).overrides[("synth01", "a", 12)] == "a dining table"
    set_status(db, "s", newer.id, "draft")
    set_status(db, "s", newer.id, "submitted")  # back through review: its verdict was reset
    assert accepted_overlay(db, dataset).overrides[("synth01", "a", 12)] == "a dining table"
    review_item(db, "s", newer.id, "accepted", "rev")
    # probes of one decision layer on top, for that re-run only
    decision = episode_steps(db, run_id, "1_1")[1]
    probe = record_edit(db, dataset, "synth01", "a", 14, "stairs going up", scope="probe", author="ann", decision_id=decision["id"])
    assert accepted_overlay(db, dataset).caption("synth01", "a", 14).global_cap == "a hallway with a door"
    probed = accepted_overlay(db, dataset, probe_decision=decision["id"])
    assert probed.caption("synth01", "a", 14).global_cap == probe.new_text
    assert probed.caption("synth01", "a", 12).global_cap == "a dining table with chairs"
    # the policy sees the overlay through core's simulator
    rollouts = run_rollouts(dataset, [dataset.episode("val_seen", "1_0")], ShortestPathPolicy(dataset), captions=overlay)
    assert rollouts[0].steps
    assert hashlib.sha256(caption_file.read_bytes()).hexdigest() == before


def test_counterfactual_results_keep_the_edit_set_and_flip(recorded):
    db, dataset, run_id = recorded
    decision = episode_steps(db, run_id, "1_1")[1]
    probe = record_edit(db, dataset, "synth01", "a", 14, "stairs", scope="probe", author="ann", decision_id=decision["id"])
    other = 0 if decision["choice"] != 0 else 1
    after = {"choice": other, "scores": [{"probability": 0.1}] * len(decision["candidates"]) + [{"probability": 0.6}]}
    cf = record_counterfactual(db, decision["id"], [probe.id], after, trajectory=[["a", 0.0, 0.0]], metrics={"sr": 1.0})
    [stored] = decision_counterfactuals(db, decision["id"])
    assert (stored.id, stored.edit_ids, stored.choice, stored.flipped) == (cf, (probe.id,), other, True)
    assert stored.probabilities[-1] == 0.6 and stored.metrics == {"sr": 1.0}
    with pytest.raises(UnknownIdError):
        record_counterfactual(db, decision["id"], [999999], after)


def test_proposed_fixes_go_into_a_new_or_an_existing_set_in_their_one_transaction(recorded):
    """`propose_fixes` makes the set (or finds it) inside the transaction that logs the fixes, on
    both backends: a new set holds the fixes as drafts, an existing one gains the next ones."""
    from storage import propose_fixes

    db, dataset, _ = recorded
    first = propose_fixes(db, dataset, [(("synth01", "a", 12), "a dining table", "rule")], "proposed", "ann")
    create_set(db, "mine", "bob")
    second = propose_fixes(db, dataset, [(("synth01", "c", 0), "a blue sofa", "rule")], "mine", "ann")
    third = propose_fixes(db, dataset, [(("synth01", "c", 1), "a red door", "rule")], "proposed", "ann")
    assert [(i.edit.id, i.status) for i in set_items(db, "proposed")] == [(first[0], "draft"), (third[0], "draft")]
    assert [i.edit.id for i in set_items(db, "mine")] == second


def test_a_decision_s_probe_undone_back_to_its_start_lays_no_text_on_the_overlay(recorded):
    """A probe chain an undo took back to its start holds no probe (`storage.edits.holds_a_probe`):
    the overlay of that decision's probes gives the view what it reads without them (its accepted
    correction, else its base caption), where it gave the text the first probe replaced, here a
    correction no one accepted."""
    db, dataset, run_id = recorded
    decision = episode_steps(db, run_id, "1_1")[1]
    base = dataset.captions.caption("synth01", "a", 14).global_cap
    unreviewed = record_edit(db, dataset, "synth01", "a", 14, "a blue door", scope="correction", author="ann")
    probe = record_edit(db, dataset, "synth01", "a", 14, "stairs going up", scope="probe", author="ann", decision_id=decision["id"])
    assert accepted_overlay(db, dataset, probe_decision=decision["id"]).caption("synth01", "a", 14).global_cap == "stairs going up"
    undo_edit(db, probe.id, author="ann")
    assert accepted_overlay(db, dataset, probe_decision=decision["id"]).caption("synth01", "a", 14).global_cap == base
    assert unreviewed.new_text not in accepted_overlay(db, dataset, probe_decision=decision["id"]).overrides.values()
