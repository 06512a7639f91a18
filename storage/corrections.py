"""Correction sets: named, curated lists of caption edits with a status and a review per item.

Following Argilla / Label Studio: an item's ``status`` is the author's (draft → submitted, or
discarded; a submitted item can be withdrawn to draft), its ``review`` the reviewer's (pending →
accepted or rejected; only a submitted item can be reviewed). Exports and the accepted-caption
overlay take submitted + accepted items by default. Item rows change state; the edits they point
to never do, and neither do review events: every verdict, and every reset of one when an item
leaves review, is appended (`review_histories`), so a verdict that replaced another reviewer's
keeps the first.
"""

from __future__ import annotations

import hashlib
import unicodedata
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Iterable, NamedTuple, Sequence

from sqlalchemy import Text, cast, func, insert, select, text, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from core.errors import UnknownIdError, shown_value
from storage.database import Database
from storage.edits import EditError, EditEvent, check_name, event_of
from storage.schema import (
    ITEM_STATUSES, REVIEWS, CaptionEditRow, CorrectionItemRow, CorrectionSetRow, DatasetRow, ReviewEventRow, utcnow,
)
from storage.undos import CHUNK, Undo, undone_among

_STATUS_MOVES = {("draft", "submitted"), ("draft", "discarded"), ("submitted", "draft"), ("submitted", "discarded"),
                 ("discarded", "draft")}


@dataclass(frozen=True)
class CorrectionItem:
    """One edit in a set, with its curation state; ``undone_by`` names who undid the edit since
    (None: it was not undone, or was redone): such an item is not in effect, and neither the
    overlay nor an export takes it (`storage.undos`)."""

    set_name: str
    edit: EditEvent
    status: str
    review: str
    reviewer: str | None
    notes: str
    updated_at: datetime
    undone_by: str | None = None

    @property
    def undone(self) -> bool:
        return self.undone_by is not None

    @property
    def review_label(self) -> str:
        """``accepted``, or for an undone item ``accepted (undone since by ann)``."""
        return f"{self.review} (undone since by {self.undone_by})" if self.undone else self.review


@dataclass(frozen=True)
class ReviewEvent:
    """One verdict on an item, or (``reviewer`` None, ``review`` pending) its reset when the item
    went back to draft or was discarded."""

    review: str
    reviewer: str | None
    notes: str
    at: datetime

    @property
    def label(self) -> str:
        """``accepted by bob``, or for a reset ``reset (item draft)``."""
        return f"{self.review} by {self.reviewer}" if self.reviewer else f"reset ({self.notes.removeprefix('reset: ')})"


def verdict_trail(history: Iterable[ReviewEvent]) -> str:
    """An item's verdicts in order: ``rejected by ann → accepted by bob → reset (item draft)``."""
    return " → ".join(event.label for event in history)


@dataclass(frozen=True)
class CorrectionSet:
    id: int
    name: str
    author: str
    notes: str
    created_at: datetime


def _set_row(session: Session, name: str, lock: bool = False) -> CorrectionSetRow:
    """The set called ``name`` (`UnknownIdError` naming the known ones). With ``lock`` (every write
    to a set's items) its row is locked until the transaction ends, so on PostgreSQL two writers of
    one set take turns, each reading what the other committed (SQLite's ``BEGIN IMMEDIATE``
    serialises every writer already)."""
    query = select(CorrectionSetRow).where(CorrectionSetRow.name == name)
    row = session.scalar(query.with_for_update(key_share=True) if lock else query)  # NO KEY UPDATE: items may point at it
    if row is None:
        known = ", ".join(session.scalars(select(CorrectionSetRow.name).order_by(CorrectionSetRow.name).limit(20))) or "none"
        raise UnknownIdError(f"unknown correction set {shown_value(name)} (known: {known})")
    return row


class SetExistsError(EditError):
    """A correction set of that name exists already (`create_set`)."""


def check_new_set_name(session: Session, name: str) -> None:
    """Refuse (`SetExistsError`, naming it by its repr) a new set name whose Unicode NFC form is
    an existing set's under another spelling ("cafe" + U+0301 beside "café": two sets that read
    the same in every list). On PostgreSQL the sets table is locked against other writers of sets
    until the transaction ends, so two such names created at once cannot both pass (item writes
    are not blocked); SQLite's ``BEGIN IMMEDIATE`` serialises writers already. Sets made before
    this check stay as they are."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(text("LOCK TABLE correction_sets IN SHARE ROW EXCLUSIVE MODE"))
    normal = unicodedata.normalize("NFC", name)
    for existing in session.scalars(select(CorrectionSetRow.name)):
        if existing != name and unicodedata.normalize("NFC", existing) == normal:
            raise SetExistsError(f"set name {name!r}: a correction set named {existing!r} already exists, which reads the same "
                                 "(equal in Unicode NFC form); use that set, or choose another name")


def create_set(db: Database, name: str, author: str, notes: str = "") -> CorrectionSet:
    """Create an empty set; `SetExistsError` (an `EditError`) if the name is taken, or differs
    from an existing set's only in Unicode normalisation (`check_new_set_name`), `EditError` for a
    name or author that is no valid name."""
    check_name(name, "set name")
    check_name(author, "author")

    def write(session: Session) -> CorrectionSet:
        if session.scalar(select(CorrectionSetRow.id).where(CorrectionSetRow.name == name)) is not None:
            raise SetExistsError(f"a correction set named {name!r} already exists")
        check_new_set_name(session, name)
        row = CorrectionSetRow(name=name, author=author, notes=notes)
        session.add(row)
        session.flush()
        return CorrectionSet(row.id, row.name, row.author, row.notes, row.created_at)

    try:
        return db.write(write)
    except IntegrityError:
        raise SetExistsError(f"a correction set named {name!r} already exists") from None


def ensure_set(db: Database, name: str, author: str, notes: str = "") -> CorrectionSet:
    """The set called ``name``, created if missing (an invalid name or author is `create_set`'s
    `EditError`, not "unknown set")."""
    check_name(name, "set name")
    check_name(author, "author")

    def write(session: Session) -> CorrectionSet:
        ensure_set_in(session, name, author, notes)
        row = _set_row(session, name)
        return CorrectionSet(row.id, row.name, row.author, row.notes, row.created_at)

    return db.write(write)


def ensure_set_in(session: Session, name: str, author: str, notes: str = "") -> None:
    """`ensure_set` within the caller's write transaction (``name`` and ``author`` checked by the
    caller): the set is inserted in a savepoint, so a set a concurrent writer made first is used;
    a new name that reads as an existing set's is `create_set`'s `SetExistsError`."""
    if session.scalar(select(CorrectionSetRow.id).where(CorrectionSetRow.name == name)) is not None:
        return
    check_new_set_name(session, name)
    if session.scalar(select(CorrectionSetRow.id).where(CorrectionSetRow.name == name)) is not None:
        return  # made by a writer the lock waited for
    try:
        with session.begin_nested():
            session.add(CorrectionSetRow(name=name, author=author, notes=notes))
    except IntegrityError:  # made meanwhile by another writer: it is the set asked for
        _set_row(session, name)


def add_items(db: Database, name: str, edit_ids: Iterable[int], status: str = "draft") -> int:
    """Add edits to a set (edits already in it are left as they are); returns how many were added."""
    check_value("status", status, ITEM_STATUSES)
    ids = list(edit_ids)  # once: a retried write runs again
    return db.write(lambda session: add_items_in(session, name, ids, status))


def add_items_in(session: Session, name: str, edit_ids: Sequence[int], status: str = "draft") -> int:
    """`add_items` within the caller's write transaction (``status`` checked by the caller); the
    ids are looked up `CHUNK` at a time (a set of every edit in effect can hold more than a query binds)."""
    row = _set_row(session, name, lock=True)
    ids = list(dict.fromkeys(edit_ids))
    chunks = [ids[start:start + CHUNK] for start in range(0, len(ids), CHUNK)]
    known = {edit_id: author for chunk in chunks for edit_id, author in session.execute(
        select(CaptionEditRow.id, CaptionEditRow.author).where(CaptionEditRow.id.in_(chunk))).all()}
    missing = [i for i in ids if i not in known]
    if missing:
        raise UnknownIdError(f"unknown caption edit(s) {missing[:10]}")
    present = {edit_id for chunk in chunks for edit_id in session.scalars(select(CorrectionItemRow.edit_id).where(
        CorrectionItemRow.set_id == row.id, CorrectionItemRow.edit_id.in_(chunk)))}
    new = [i for i in ids if i not in present]
    if new:  # one executemany (the ORM's unit of work took 20 s for 70,000 items)
        session.execute(insert(CorrectionItemRow), [{"set_id": row.id, "edit_id": i, "author": known[i], "status": status}
                                                    for i in new])
    return len(new)


def check_value(field: str, value: str, allowed: tuple[str, ...]) -> None:
    """An `EditError` naming ``field`` when ``value`` is not one of ``allowed``."""
    if value not in allowed:
        raise EditError(f"{field} {value!r}: expected one of {', '.join(allowed)}")


def _item(session: Session, name: str, edit_id: int) -> CorrectionItemRow:
    """The item of ``edit_id`` in set ``name``, to change: the set's row is locked (`_set_row`)."""
    set_row = _set_row(session, name, lock=True)
    item = session.scalar(select(CorrectionItemRow).where(CorrectionItemRow.set_id == set_row.id, CorrectionItemRow.edit_id == edit_id))
    if item is None:
        raise UnknownIdError(f"correction set {name!r} has no edit {edit_id}")
    return item


def set_status(db: Database, name: str, edit_id: int, status: str) -> None:
    """Move an item to ``status`` (draft/submitted/discarded); back to draft, or to discarded,
    resets its review to pending (a review event records the reset when it had a verdict)."""
    check_value("status", status, ITEM_STATUSES)
    db.write(lambda session: set_status_in(session, name, edit_id, status))


def set_status_in(session: Session, name: str, edit_id: int, status: str) -> None:
    """`set_status` within the caller's write transaction (``status`` checked by the caller)."""
    item = _item(session, name, edit_id)
    if item.status == status:
        return
    if (item.status, status) not in _STATUS_MOVES:
        raise EditError(f"edit {edit_id} in {name!r} is {item.status}; it cannot become {status}")
    if status != "submitted" and item.review != "pending":
        session.add(ReviewEventRow(item_id=item.id, review="pending", reviewer=None, notes=f"reset: item {status}"))
    if status != "submitted":
        item.review, item.reviewer = "pending", None
    item.status, item.updated_at = status, utcnow()


def submit_set(db: Database, name: str) -> int:
    """Submit every draft item of a set (one ``UPDATE``, one time for all: a set of 33,000 items
    took 14 s row by row); returns how many were submitted."""
    return db.write(lambda session: submit_set_in(session, name))


def submit_set_in(session: Session, name: str) -> int:
    """`submit_set` within the caller's write transaction."""
    set_row = _set_row(session, name, lock=True)
    done = session.execute(update(CorrectionItemRow).where(
        CorrectionItemRow.set_id == set_row.id, CorrectionItemRow.status == "draft")
        .values(status="submitted", updated_at=utcnow()).execution_options(synchronize_session=False))
    return int(done.rowcount)


def review_item(db: Database, name: str, edit_id: int, review: str, reviewer: str, notes: str = "") -> None:
    """Record a reviewer's verdict (accepted/rejected/pending) on a submitted item (`review_items` of one id)."""
    review_items(db, name, review, [edit_id], reviewer, notes)


def review_pending(db: Database, name: str, review: str, reviewer: str, notes: str = "",
                   shown: PendingShown | None = None) -> int:
    """Record ``review`` on every submitted item still pending review, in one transaction (a
    verdict another reviewer gives meanwhile stands: only items pending when it writes are
    reviewed: the set is locked, `_set_row`); returns how many. With ``shown`` (`pending_review`
    when a person looked, e.g. the Corrections tab's table) it reviews them only while exactly
    those items are pending (as many, of the same edit ids), else `PendingChangedError` and nothing
    is written. Set-based: one ``UPDATE ... RETURNING`` of the items (``notes`` replace theirs only
    when given), then their review events in one executemany, in edit order, at the same time as
    the items' ``updated_at``: the rows and events `review_item` item by item leaves, without its
    5-7 s for a set of 33,000 items."""
    check_value("review", review, REVIEWS)
    check_name(reviewer, "reviewer")
    return db.write(lambda session: review_pending_in(session, name, review, reviewer, notes, shown))


class PendingShown(NamedTuple):
    """The items of a set pending review as a person was shown them (`pending_review`): how many,
    and `pending_digest` of their edit ids, so other items as many differ too."""

    count: int
    digest: str


def pending_digest(edit_ids: Iterable[int | str]) -> str:
    """SHA-256 (hex) of ``edit_ids`` in decimal, sorted as text and comma separated: the same for
    the same ids in any order, given as numbers or as their decimal text (what `pending_review`
    reads; sorting the text spares parsing it)."""
    return hashlib.sha256(",".join(sorted(map(str, edit_ids))).encode("ascii")).hexdigest()


def pending_review(db: Database, name: str) -> PendingShown:
    """The submitted items of set ``name`` pending review now, as `review_pending`'s ``shown``
    (`UnknownIdError` for no such set). Their edit ids are read as one comma-separated text
    (``group_concat`` / ``string_agg``, in no promised order: the digest sorts them), not as
    33,000 rows."""
    with db.read() as session:
        joined = (func.group_concat(CorrectionItemRow.edit_id, ",") if db.dialect == "sqlite"
                  else func.string_agg(cast(CorrectionItemRow.edit_id, Text), ","))
        listed = session.scalar(select(joined).where(
            CorrectionItemRow.set_id == _set_row(session, name).id, CorrectionItemRow.status == "submitted",
            CorrectionItemRow.review == "pending"))
    edit_ids = listed.split(",") if listed else []
    return PendingShown(len(edit_ids), pending_digest(edit_ids))


class PendingChangedError(EditError):
    """`review_pending` refused: ``now`` items of set ``name`` are pending review, not the
    ``shown`` (or as many, but other items)."""

    def __init__(self, name: str, review: str, now: int, shown: int):
        other = ", but other items" if now == shown else ""
        super().__init__(f"set {name!r} has {now} item(s) pending review now, {shown} when they were shown{other}; "
                         f"nothing was marked {review}: look at its items again")
        self.now, self.shown = now, shown


def review_pending_in(session: Session, name: str, review: str, reviewer: str, notes: str = "",
                      shown: PendingShown | None = None) -> int:
    """`review_pending` within the caller's write transaction (``review`` and ``reviewer`` checked
    by the caller). ``shown`` is compared with the rows the ``UPDATE`` changed (their count and
    the digest of their edit ids), so an item any writer committed first counts; a refusal raises
    before the events, and the caller's transaction, rolled back, leaves nothing."""
    set_row = _set_row(session, name, lock=True)
    values = _verdict_values(review, reviewer, notes)
    reviewed = sorted(session.execute(update(CorrectionItemRow).where(
        CorrectionItemRow.set_id == set_row.id, CorrectionItemRow.status == "submitted", CorrectionItemRow.review == "pending")
        .values(**values).returning(CorrectionItemRow.id, CorrectionItemRow.edit_id)
        .execution_options(synchronize_session=False)).all(), key=lambda row: row.edit_id)  # exactly the rows it changed
    if shown is not None and shown != PendingShown(len(reviewed), pending_digest(row.edit_id for row in reviewed)):
        raise PendingChangedError(name, review, len(reviewed), shown.count)
    item_ids = [item_id for item_id, _ in reviewed]
    _add_review_events(session, item_ids, review, reviewer, notes, values["updated_at"])
    return len(item_ids)


def review_items(db: Database, name: str, review: str, edit_ids: Iterable[int], reviewer: str, notes: str = "") -> int:
    """Record ``review`` on the items of ``edit_ids`` in one transaction, all or none
    (`review_items_in`); returns how many ids were listed."""
    check_value("review", review, REVIEWS)
    check_name(reviewer, "reviewer")
    ids = list(edit_ids)  # once: a retried write runs again
    return db.write(lambda session: review_items_in(session, name, review, ids, reviewer, notes))


def review_items_in(session: Session, name: str, review: str, edit_ids: Sequence[int], reviewer: str, notes: str = "") -> int:
    """Within the caller's write transaction, what `review_item` id by id leaves (each item's
    verdict, reviewer, ``notes`` when given; one review event per listed id, in listed order),
    or nothing: the first id the set lacks (`UnknownIdError`) or whose item is not submitted
    (`EditError`) refuses them all, named as `review_item` names it. Set-based: the items are read
    and updated `CHUNK` ids at a time (a paste of ids can hold more than a query binds), one time
    for all, and the events are one executemany; returns ``len(edit_ids)``. ``review`` and
    ``reviewer`` are checked by the caller."""
    set_row = _set_row(session, name, lock=True)
    ids = list(dict.fromkeys(edit_ids))
    items: dict[int, tuple[int, str]] = {}
    for start in range(0, len(ids), CHUNK):
        items.update((edit_id, (item_id, status)) for item_id, edit_id, status in session.execute(
            select(CorrectionItemRow.id, CorrectionItemRow.edit_id, CorrectionItemRow.status).where(
                CorrectionItemRow.set_id == set_row.id, CorrectionItemRow.edit_id.in_(ids[start:start + CHUNK]))))
    for edit_id in ids:  # listed order: the first the one-by-one path would stop at
        if edit_id not in items:
            raise UnknownIdError(f"correction set {name!r} has no edit {edit_id}")
        if items[edit_id][1] != "submitted":
            raise EditError(f"edit {edit_id} in {name!r} is {items[edit_id][1]}; only submitted items can be reviewed")
    values = _verdict_values(review, reviewer, notes)
    item_ids = [items[edit_id][0] for edit_id in ids]
    for start in range(0, len(item_ids), CHUNK):
        session.execute(update(CorrectionItemRow).where(CorrectionItemRow.id.in_(item_ids[start:start + CHUNK]))
                        .values(**values).execution_options(synchronize_session=False))
    _add_review_events(session, [items[edit_id][0] for edit_id in edit_ids], review, reviewer, notes, values["updated_at"])
    return len(edit_ids)


def _verdict_values(review: str, reviewer: str, notes: str) -> dict[str, Any]:
    """The item columns a verdict sets, one time for all its items (``notes`` only when given)."""
    return {"review": review, "reviewer": reviewer, "updated_at": utcnow(), **({"notes": notes} if notes else {})}


def _add_review_events(session: Session, item_ids: Sequence[int], review: str, reviewer: str, notes: str, at: datetime) -> None:
    """One review event per item id, in that order, at ``at`` (one executemany)."""
    if item_ids:
        session.execute(insert(ReviewEventRow), [{"item_id": item_id, "review": review, "reviewer": reviewer,
                                                  "notes": notes, "created_at": at} for item_id in item_ids])


def review_histories(db: Database, name: str) -> dict[int, list[ReviewEvent]]:
    """Edit id → the verdicts given on that item of set ``name``, oldest first (items never
    reviewed are absent)."""
    with db.read() as session:
        set_row = _set_row(session, name)
        rows = session.execute(
            select(CorrectionItemRow.edit_id, ReviewEventRow).join(ReviewEventRow, ReviewEventRow.item_id == CorrectionItemRow.id)
            .where(CorrectionItemRow.set_id == set_row.id).order_by(ReviewEventRow.id))
        histories: dict[int, list[ReviewEvent]] = {}
        for edit_id, event in rows:
            histories.setdefault(edit_id, []).append(ReviewEvent(event.review, event.reviewer, event.notes, event.created_at))
        return histories


def set_size(db: Database, name: str, statuses: Iterable[str] | None = None, reviews: Iterable[str] | None = None) -> int:
    """How many items set ``name`` holds (`UnknownIdError` for no such set), optionally of the
    given statuses and reviews only (``["submitted"], ["pending"]``: what `review_pending` takes)."""
    with db.read() as session:
        query = select(func.count()).select_from(CorrectionItemRow).where(CorrectionItemRow.set_id == _set_row(session, name).id)
        for column, values in ((CorrectionItemRow.status, statuses), (CorrectionItemRow.review, reviews)):
            query = query if values is None else query.where(column.in_(list(values)))
        return int(session.scalar(query) or 0)


def set_items(db: Database, name: str, statuses: Iterable[str] | None = None,
              reviews: Iterable[str] | None = None, limit: int | None = None) -> list[CorrectionItem]:
    """Items of a set (optionally filtered by status and review), in edit order; with ``limit``
    the first ``limit`` of them only (what a page shows of a set of tens of thousands)."""
    with db.read() as session:
        set_row = _set_row(session, name)
        query = (select(CorrectionItemRow, CaptionEditRow).join(CaptionEditRow, CorrectionItemRow.edit_id == CaptionEditRow.id)
                 .where(CorrectionItemRow.set_id == set_row.id))
        if statuses is not None:
            query = query.where(CorrectionItemRow.status.in_(list(statuses)))
        if reviews is not None:
            query = query.where(CorrectionItemRow.review.in_(list(reviews)))
        rows = session.execute(query.order_by(CaptionEditRow.id).limit(limit)).all()
        undone = undone_among(session, [edit.id for _, edit in rows]) if rows else {}
        return [_item_of(name, event_of(edit), item, undone) for item, edit in rows]


def memberships(db: Database, edit_ids: Iterable[int]) -> dict[int, list[tuple[str, str, str]]]:
    """Edit id → (set name, status, review) of every set holding that edit, sets in name (code-point) order,
    for the given edits only (one query over the items' ``edit_id`` index, in chunks: a page of
    the edit log costs its own items, not every set's); edits in no set are absent."""
    ids = sorted(set(edit_ids))
    found: dict[int, list[tuple[str, str, str]]] = {}
    with db.read() as session:
        for start in range(0, len(ids), CHUNK):
            rows = session.execute(
                select(CorrectionItemRow.edit_id, CorrectionSetRow.name, CorrectionItemRow.status, CorrectionItemRow.review)
                .join(CorrectionSetRow, CorrectionSetRow.id == CorrectionItemRow.set_id)
                .where(CorrectionItemRow.edit_id.in_(ids[start:start + CHUNK])))
            for edit_id, name, status, review in rows:
                found.setdefault(edit_id, []).append((name, status, review))
    return {edit_id: sorted(sets) for edit_id, sets in found.items()}  # code-point order on every collation


def items_datasets(db: Database, items: Iterable[CorrectionItem]) -> dict[str, str]:
    """{fingerprint: path} of the datasets ``items``' edits were made on (one query)."""
    ids = sorted({item.edit.dataset_id for item in items})
    if not ids:
        return {}
    with db.read() as session:
        rows = session.execute(select(DatasetRow.fingerprint, DatasetRow.path).where(DatasetRow.id.in_(ids))).all()
    return {fingerprint: path for fingerprint, path in rows}


def _item_of(set_name: str, edit: EditEvent, item: Any, undone: dict[int, Undo]) -> CorrectionItem:
    """The `CorrectionItem` of an item row (or a row with its columns), marked if ``undone``."""
    undo = undone.get(edit.id)
    return CorrectionItem(set_name, edit, item.status, item.review, item.reviewer, item.notes, item.updated_at,
                          undo.author if undo else None)


def list_items(db: Database, *, status: str | None = None, review: str | None = None, author: str | None = None,
               limit: int = 100, before_edit_id: int | None = None) -> list[CorrectionItem]:
    """The studio's curation filter: items of every set by status/review/author, newest edit first."""
    items = CorrectionItemRow.__table__.c
    page = select(items.edit_id, items.set_id, items.status, items.review, items.reviewer, items.notes, items.updated_at)
    for column, value in ((items.status, status), (items.review, review), (items.author, author)):
        if value is not None:
            page = page.where(column == value)
    if before_edit_id is not None:
        page = page.where(items.edit_id < before_edit_id)
    page = page.order_by(items.edit_id.desc()).limit(limit).subquery()
    query = (select(page, CorrectionSetRow.__table__.c.name.label("set_name"), *CaptionEditRow.__table__.c)
             .join(CaptionEditRow.__table__, CaptionEditRow.__table__.c.id == page.c.edit_id)
             .join(CorrectionSetRow.__table__, CorrectionSetRow.__table__.c.id == page.c.set_id)
             .order_by(page.c.edit_id.desc()))
    with db.read() as session:
        rows = session.connection().execute(query).all()
        undone = undone_among(session, [r.edit_id for r in rows]) if rows else {}
        return [_item_of(r.set_name, event_of(r), r, undone) for r in rows]
