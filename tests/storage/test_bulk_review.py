"""Submitting a whole set and giving every pending item one verdict (``langnav review --submit
--accept all``, the Corrections tab's buttons) leave the same item rows and review events as
doing it item by item through the public single-item functions, on SQLite and PostgreSQL, and
take sets of more items than a query binds."""

from __future__ import annotations

import json
from datetime import datetime

import pytest
from sqlalchemy import func, select

from storage import add_items, create_set, record_edit, review_item, set_items, set_status, submit_set, undo_edit
from storage.browse import live_edit_ids
from storage.corrections import review_pending
from storage.schema import CorrectionItemRow, CorrectionSetRow, ReviewEventRow, utcnow
from tests.storage.many_rows import MANY, many_corrections, stock_limit


def _edits(db, dataset) -> list[int]:
    """Eight corrections by ann and bob, the seventh undone since."""
    ids = [record_edit(db, dataset, "synth01", "a" if k < 4 else "c", 10 + k, f"a room {k}", scope="correction",
                       author="bob" if k % 3 == 0 else "ann").id for k in range(8)]
    undo_edit(db, ids[6], author="ann")
    return ids


def _prepare(db, name: str, ids: list[int]) -> None:
    """Set ``name`` of ``ids`` in every state, made item by item: drafts (0, 1, 6, 7), one
    accepted with notes (2), one rejected and then withdrawn to draft (3: a reset event), one
    discarded (4), one submitted and pending (5)."""
    create_set(db, name, "ann")
    add_items(db, name, ids)
    for k in (2, 3, 5):
        set_status(db, name, ids[k], "submitted")
    review_item(db, name, ids[2], "accepted", "rev", "fine")
    review_item(db, name, ids[3], "rejected", "rev", "wrong room")
    set_status(db, name, ids[3], "draft")
    set_status(db, name, ids[4], "discarded")


def _state(db, name: str) -> tuple[list[tuple], list[tuple], dict[int, datetime], list[datetime]]:
    """(item rows, review events in id order, edit id → updated_at, the events' times) of set ``name``."""
    with db.read() as session:
        set_id = session.scalar(select(CorrectionSetRow.id).where(CorrectionSetRow.name == name))
        items = session.execute(select(CorrectionItemRow).where(CorrectionItemRow.set_id == set_id)
                                .order_by(CorrectionItemRow.edit_id)).scalars().all()
        rows = [(i.edit_id, i.author, i.status, i.review, i.reviewer, i.notes) for i in items]
        events = session.execute(select(CorrectionItemRow.edit_id, ReviewEventRow).join(
            ReviewEventRow, ReviewEventRow.item_id == CorrectionItemRow.id).where(CorrectionItemRow.set_id == set_id)
            .order_by(ReviewEventRow.id)).all()
        return (rows, [(edit_id, e.review, e.reviewer, e.notes) for edit_id, e in events],
                {i.edit_id: i.updated_at for i in items}, [e.created_at for _, e in events])


def _one_by_one(db, name: str, review: str, reviewer: str, notes: str) -> int:
    """What `review_pending` does, item by item through `review_item`, in edit order."""
    pending = [i.edit.id for i in set_items(db, name, statuses=["submitted"], reviews=["pending"])]
    for edit_id in pending:
        review_item(db, name, edit_id, review, reviewer, notes)
    return len(pending)


def _submit_one_by_one(db, name: str) -> int:
    drafts = [i.edit.id for i in set_items(db, name, statuses=["draft"])]
    for edit_id in drafts:
        set_status(db, name, edit_id, "submitted")
    return len(drafts)


def test_submit_and_review_all_leave_the_rows_and_events_that_item_by_item_does(recorded):
    db, dataset, _ = recorded
    ids = _edits(db, dataset)
    for name in ("bulk", "single"):
        _prepare(db, name, ids)
    _, _, before, _ = _state(db, "bulk")
    started = utcnow()
    assert submit_set(db, "bulk") == 5 == _submit_one_by_one(db, "single")  # 0, 1, 3 (withdrawn), 6 (undone), 7
    for name in ("bulk", "single"):  # a listed rejection first, as `review --reject ID --accept all` gives it
        review_item(db, name, ids[5], "rejected", "cat", "no")
    assert review_pending(db, "bulk", "accepted", "bob") == 5 == _one_by_one(db, "single", "accepted", "bob", "")
    assert review_pending(db, "bulk", "rejected", "bob") == 0
    first = utcnow()
    assert _state(db, "bulk")[:2] == _state(db, "single")[:2]
    for name in ("bulk", "single"):  # again: withdrawn, resubmitted, every pending item rejected with a note
        set_status(db, name, ids[3], "draft")
    assert submit_set(db, "bulk") == 1 == _submit_one_by_one(db, "single")
    assert review_pending(db, "bulk", "rejected", "dan", "second look") == 1
    assert _one_by_one(db, "single", "rejected", "dan", "second look") == 1
    bulk, single = _state(db, "bulk"), _state(db, "single")
    assert bulk[:2] == single[:2]
    a, b = "ann", "bob"
    assert bulk[0] == [(ids[0], b, "submitted", "accepted", b, ""),  # accepted by its own author
                       (ids[1], a, "submitted", "accepted", b, ""),
                       (ids[2], a, "submitted", "accepted", "rev", "fine"),  # an earlier verdict stands
                       (ids[3], b, "submitted", "rejected", "dan", "second look"),
                       (ids[4], a, "discarded", "pending", None, ""),
                       (ids[5], a, "submitted", "rejected", "cat", "no"),
                       (ids[6], b, "submitted", "accepted", b, ""),  # an undone edit's item is reviewed, as before
                       (ids[7], a, "submitted", "accepted", b, "")]
    reset = (ids[3], "pending", None, "reset: item draft")
    assert bulk[1] == [(ids[2], "accepted", "rev", "fine"), (ids[3], "rejected", "rev", "wrong room"), reset,
                       (ids[5], "rejected", "cat", "no")] + [(ids[k], "accepted", b, "") for k in (0, 1, 3, 6, 7)] + [
                       reset, (ids[3], "rejected", "dan", "second look")]
    updated, times = bulk[2], bulk[3]
    assert updated[ids[2]] == before[ids[2]] and updated[ids[4]] == before[ids[4]]  # untouched items keep their time
    assert all(started <= updated[i] <= utcnow() for i in ids if i not in (ids[2], ids[4]))
    assert len({updated[ids[k]] for k in (0, 1, 6, 7)}) == 1  # one verdict, one time (as before)
    assert all(started <= at for at in times[3:]) and all(at <= first for at in times[3:9])


def test_review_all_given_the_count_shown_refuses_when_the_pending_items_changed(recorded):
    """``review_pending(shown=pending_review(...))`` (the Corrections tab's accept all / reject all,
    what was pending review when its table was shown) reviews only when exactly those items are
    pending in its transaction; otherwise a `PendingChangedError` saying how many are pending now
    against shown, and nothing is written (no item, no review event). Without ``shown`` (``langnav
    review --accept all``) it takes whatever is pending, as before."""
    from storage.corrections import PendingChangedError, pending_review, set_size

    db, dataset, _ = recorded
    ids = _edits(db, dataset)
    _prepare(db, "seen", ids)  # 2 (accepted) and 5 (pending) submitted
    assert set_size(db, "seen", ["submitted"], ["pending"]) == 1 and set_size(db, "seen") == 8
    shown = pending_review(db, "seen")
    assert shown.count == 1
    set_status(db, "seen", ids[7], "submitted")  # a teammate's submission after the table was shown
    before = _state(db, "seen")
    for review, notes in (("accepted", ""), ("rejected", "wrong room")):
        try:
            review_pending(db, "seen", review, "bob", notes, shown=shown)
        except PendingChangedError as exc:
            assert str(exc) == (f"set 'seen' has 2 item(s) pending review now, 1 when they were shown; nothing was "
                                f"marked {review}: look at its items again")
            assert (exc.now, exc.shown) == (2, 1)
        else:
            raise AssertionError("not refused")
    assert _state(db, "seen") == before  # nothing written
    assert review_pending(db, "seen", "rejected", "bob", "wrong room", shown=pending_review(db, "seen")) == 2
    assert pending_review(db, "seen").count == 0
    assert review_pending(db, "seen", "accepted", "bob", shown=pending_review(db, "seen")) == 0
    set_status(db, "seen", ids[0], "submitted")
    assert review_pending(db, "seen", "accepted", "bob") == 1  # no count: whatever is pending


def test_review_all_given_what_was_shown_refuses_other_items_as_many(recorded):
    """The hole a count leaves: a teammate accepts the one item shown pending review and submits
    another, so as many are pending as were shown, but not the item shown. Given `pending_review`'s
    value (the count and a digest of the pending items' edit ids) `review_pending` refuses that
    too ("1 when they were shown, but other items"), nothing written; given what is pending now,
    it takes it. The digest is of the ids sorted: the order they are read in, or whether as numbers
    or as text, does not matter."""
    from storage.corrections import PendingChangedError, pending_digest, pending_review

    assert pending_digest([7, 2, 30]) == pending_digest([2, 7, 30]) != pending_digest([2, 7, 31])
    assert pending_digest([1, 23]) != pending_digest([12, 3]) and pending_digest(["30", "7", "2"]) == pending_digest([2, 7, 30])
    db, dataset, _ = recorded
    ids = _edits(db, dataset)
    _prepare(db, "seen", ids)  # 5 alone pending review
    shown = pending_review(db, "seen")
    assert shown.count == 1 and shown == pending_review(db, "seen")
    review_item(db, "seen", ids[5], "accepted", "cat")  # the teammate, after the table was shown
    set_status(db, "seen", ids[7], "submitted")
    assert pending_review(db, "seen").count == 1 and pending_review(db, "seen") != shown
    before = _state(db, "seen")
    for review, notes in (("accepted", ""), ("rejected", "wrong room")):
        with pytest.raises(PendingChangedError) as refused:
            review_pending(db, "seen", review, "bob", notes, shown=shown)
        assert str(refused.value) == (f"set 'seen' has 1 item(s) pending review now, 1 when they were shown, but other "
                                      f"items; nothing was marked {review}: look at its items again")
        assert (refused.value.now, refused.value.shown) == (1, 1)
    assert _state(db, "seen") == before  # nothing written: 7 is still pending, no event
    assert review_pending(db, "seen", "accepted", "bob", shown=pending_review(db, "seen")) == 1
    assert _state(db, "seen")[0][7] == (ids[7], "ann", "submitted", "accepted", "bob", "")


def _set_over_the_bind_limit(db, dataset) -> tuple[int, list[int]]:
    """Draft set "everything" of ``MANY`` + 1 corrections on a database with the backend's stock
    bind limit: (``MANY`` for the backend, the items' edit ids)."""
    many = MANY[db.dialect]
    dataset_id = record_edit(db, dataset, "synth01", "a", 12, "a hallway", scope="correction", author="me").dataset_id
    many_corrections(db, dataset_id, many)
    stock_limit(db)
    create_set(db, "everything", "me")
    listed = live_edit_ids(db)
    assert add_items(db, "everything", listed) == many + 1
    return many, listed


def test_a_set_of_more_items_than_a_query_binds_is_submitted_and_reviewed_whole(recorded):
    db, dataset, _ = recorded
    many, _ = _set_over_the_bind_limit(db, dataset)
    assert submit_set(db, "everything") == many + 1
    assert review_pending(db, "everything", "accepted", "rev", "bulk") == many + 1
    with db.read() as session:
        states = session.execute(select(CorrectionItemRow.status, CorrectionItemRow.review, CorrectionItemRow.reviewer,
                                        CorrectionItemRow.notes, func.count()).group_by(
            CorrectionItemRow.status, CorrectionItemRow.review, CorrectionItemRow.reviewer, CorrectionItemRow.notes)).all()
        events = session.execute(select(ReviewEventRow.review, ReviewEventRow.reviewer, func.count(func.distinct(
            ReviewEventRow.item_id))).group_by(ReviewEventRow.review, ReviewEventRow.reviewer)).all()
    assert [tuple(s) for s in states] == [("submitted", "accepted", "rev", "bulk", many + 1)]
    assert [tuple(e) for e in events] == [("accepted", "rev", many + 1)]


def _url(db) -> str:
    return db.url if db.dialect == "sqlite" else db.engine.url.render_as_string(hide_password=False)


def _listed(flag: str, *edit_ids: int) -> list[str]:
    """``--accept 3 --accept 5``: `langnav review`'s options take one edit id each."""
    return [arg for edit_id in edit_ids for arg in (flag, str(edit_id))]


def test_listed_verdicts_leave_the_rows_and_events_that_item_by_item_does(recorded, capsys):
    """``langnav review --submit --accept IDS --reject IDS`` (an id twice, an id in both lists, an
    earlier verdict replaced, an undone edit's item) against `set_status` and `review_item` id by id."""
    from app.cli import main

    db, dataset, _ = recorded
    ids = _edits(db, dataset)
    for name in ("bulk", "single"):
        _prepare(db, name, ids)
    accept, reject = [ids[k] for k in (5, 0, 2, 6, 0)], [ids[k] for k in (1, 0, 7)]
    assert main(["review", "--db", _url(db), "--set", "bulk", "--submit", "--reviewer", "bob", "--notes", "seen",
                 *_listed("--accept", *accept), *_listed("--reject", *reject), "--json"]) == 0
    assert '"accepted_now": 5' in capsys.readouterr().out
    _submit_one_by_one(db, "single")
    for verdict, listed in (("accepted", accept), ("rejected", reject)):
        for edit_id in listed:
            review_item(db, "single", edit_id, verdict, "bob", "seen")
    bulk = _state(db, "bulk")
    assert bulk[:2] == _state(db, "single")[:2]
    b, seen = "bob", "seen"
    assert [row[3:] for row in bulk[0]] == [("rejected", b, seen), ("rejected", b, seen), ("accepted", b, seen),
                                            ("pending", None, "wrong room"), ("pending", None, ""), ("accepted", b, seen),
                                            ("accepted", b, seen), ("rejected", b, seen)]
    assert bulk[1][3:] == [(i, "accepted", b, seen) for i in accept] + [(i, "rejected", b, seen) for i in reject]


def test_a_listed_id_not_in_the_set_or_not_submitted_refuses_the_whole_command(recorded, capsys):
    """Listed ids were reviewed one transaction each, so an id the set lacks, or a draft, stopped
    the command with the ids before it already reviewed (and --submit done): now nothing is
    written and the error names the first such id."""
    from app.cli import main

    db, dataset, _ = recorded
    ids = _edits(db, dataset)
    _prepare(db, "s", ids)
    unknown = max(ids) + 100
    before = _state(db, "s")
    for argv, message in (
            (_listed("--accept", ids[5], ids[2], unknown, ids[0]), f"correction set 's' has no edit {unknown}"),
            (_listed("--accept", ids[5]) + _listed("--reject", ids[2], ids[0], ids[1]),
             f"edit {ids[0]} in 's' is draft; only submitted items can be reviewed"),
            (["--submit", *_listed("--accept", ids[0]), *_listed("--reject", ids[4])],
             f"edit {ids[4]} in 's' is discarded; only submitted items can be reviewed")):
        assert main(["review", "--db", _url(db), "--set", "s", *argv]) == 2
        assert message in capsys.readouterr().err
        assert _state(db, "s") == before


def test_all_beside_listed_ids_is_refused_not_taken_for_all(recorded, capsys):
    """``--accept all 5`` reviewed every pending item and ignored the 5 without a word (one option
    takes many ids since the set-based review): ``all`` goes alone, and the error names the option."""
    from app.cli import main

    db, dataset, _ = recorded
    ids = _edits(db, dataset)
    _prepare(db, "s", ids)
    before = _state(db, "s")
    for flag in ("--accept", "--reject"):
        assert main(["review", "--db", _url(db), "--set", "s", "--submit", flag, "all", str(ids[0])]) == 2
        assert f"{flag}=" in (err := capsys.readouterr().err) and "'all' goes alone" in err
    assert _state(db, "s") == before


def test_more_listed_ids_than_a_query_binds_are_reviewed_whole(recorded, capsys):
    """``review --accept`` of every item of a set just over the backend's bind limit."""
    from app.cli import main

    db, dataset, _ = recorded
    many, listed = _set_over_the_bind_limit(db, dataset)
    assert submit_set(db, "everything") == many + 1
    assert main(["review", "--db", _url(db), "--set", "everything", "--reviewer", "rev", "--json",
                 "--reject", str(listed[0]), "--accept", *map(str, listed)]) == 0  # argparse: 52 s for 33,000 --accept
    assert f'"accepted_now": {many + 1}' in capsys.readouterr().out
    with db.read() as session:
        states = session.execute(select(CorrectionItemRow.review, func.count()).group_by(CorrectionItemRow.review)).all()
        events = session.execute(select(ReviewEventRow.review, func.count()).group_by(ReviewEventRow.review)).all()
    assert sorted(map(tuple, states)) == [("accepted", many), ("rejected", 1)]  # accepted first, as listed
    assert sorted(map(tuple, events)) == [("accepted", many + 1), ("rejected", 1)]


def test_one_option_takes_many_ids_as_pasted(recorded, capsys):
    """``--accept 3 5 8 --reject 4`` (ids pasted from an export) was "unrecognized arguments: 5
    8" (one id per option; 10,000 repeated options took argparse 7 s to parse); now an option
    takes every id up to the next option, repeated options adding up as before."""
    from app.cli import main

    db, dataset, _ = recorded
    ids = _edits(db, dataset)
    _prepare(db, "s", ids)
    assert main(["review", "--db", _url(db), "--set", "s", "--submit", "--reviewer", "bob", "--accept", str(ids[0]),
                 str(ids[1]), "--reject", str(ids[5]), "--accept", str(ids[7]), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert (result["accepted_now"], result["rejected_now"]) == (3, 1)
    assert [row[3] for row in _state(db, "s")[0]] == ["accepted", "accepted", "accepted", "pending", "pending",
                                                     "rejected", "pending", "accepted"]
