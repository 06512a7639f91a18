"""Caption edits: an append-only event log with parent links.

An edit replaces the global caption of one view (scan, viewpoint, view) in one of two scopes:

* ``probe``: this decision only (a counterfactual probe; ``decision_id`` required);
* ``correction``: this view everywhere (a caption correction; ``decision_id`` optional: the
  decision it was made from).

Events of one view and scope form a *chain*: the first has no parent, every later one names the
event it follows (the chain's head when the author loaded it). An edit whose parent is no longer
the head is rejected with `StaleEditError`, so two people editing the same view never overwrite
each other silently. Rows are never updated: an undo is a new event (``action='undo'``) that
restores the undone event's old text. Texts are stored verbatim (unicode and HTML untouched;
escaping is the UI's job).

Caption rules (`check_caption`): not empty or blank, at most `MAX_CAPTION_CHARS` characters
(500: real BLIP captions are under 100, dense object lists under 400; caption files hold the
same limit, `core.world.captions`, so a view's own caption can always be edited back), one line (a line break
would end the model's answer early, LANGNAV_FORMAT §7), no NUL characters (PostgreSQL cannot
store them), no bidirectional controls, and nothing that reads as Stop; a new edit
(``matchable``) must also be a caption the greedy reading can match (no capitals, surrounding
spaces or ``</s>``: §7; none of the loaded model's special tokens' texts, ``specials``, which the
studio passes) and hold none of the ``⟨U+202E⟩`` marks the studio shows for controls.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any, Callable, Sequence

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from core.errors import DataError, LangNavError, UnknownIdError, shown_value
from core.prompting.answers import reads_as_stop, unmatchable
from core.textfiles import bidi_controls_in, revealed_controls_in
from core.world.captions import CAPTION_CONTROL, MAX_CAPTION_CHARS
from core.world.dataset import Dataset
from core.world.views import VIEWS_PER_VIEWPOINT
from storage.database import Database
from storage.provenance import ensure_dataset, find_dataset, fingerprints
from storage.schema import (
    CORRECTION_CHAIN, SCOPES, CaptionEditRow, EpisodeResultRow, RunRow, StepDecisionRow, chain_name,
)

MAX_NAME_CHARS = 200
UNDO_REASON = "undo"  # the reason of an edit that takes back another (`record_undo_edit`), which no other edit may give


class EditError(LangNavError):
    """An edit that cannot be recorded (bad text, unknown view, wrong scope…)."""


class StaleEditError(EditError):
    """An edit whose parent is no longer the latest event of its view: reload and retry."""


@dataclass(frozen=True)
class EditEvent:
    """One stored caption-edit event (see the module docstring)."""

    id: int
    scan: str
    viewpoint: str
    view: int
    scope: str
    action: str
    old_text: str
    new_text: str
    author: str
    reason: str | None
    created_at: datetime
    parent_id: int | None
    decision_id: int | None
    dataset_id: int
    origin: str | None = None

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.scan, self.viewpoint, self.view)

    @property
    def chain(self) -> str:
        """The chain the event belongs to (`storage.schema.chain_name`)."""
        return chain_name(self.scope, self.decision_id)


def event_of(row: Any) -> EditEvent:
    """The event of a `CaptionEditRow` (or of a Core row with the same column names)."""
    return EditEvent(row.id, row.scan, row.viewpoint, row.view, row.scope, row.action, row.old_text, row.new_text,
                     row.author, row.reason, row.created_at, row.parent_id, row.decision_id, row.dataset_id, row.origin)


def check_caption(text: Any, field: str = "caption", matchable: bool = True, specials: Sequence[str] = ()) -> str:
    """``text`` unchanged if it is a valid caption, else an `EditError` saying why. With
    ``matchable`` (new edits) it must also be one the greedy reading can match
    (`core.prompting.answers.unmatchable`, with ``specials``: the loaded model's special tokens'
    texts, `core.policy.tokens.special_texts`); an import of what an older log holds (whose studio let
    capitals and spaces through) is only refused a caption that reads as Stop, as it always was."""
    if not isinstance(text, str):
        raise EditError(f"{field}: expected text, got {type(text).__name__}")
    if not text.strip():
        raise EditError(f"{field}: a caption cannot be empty")
    if len(text) > MAX_CAPTION_CHARS:
        raise EditError(f"{field}: {len(text)} characters is over the limit of {MAX_CAPTION_CHARS}")
    if "\n" in text or "\r" in text:
        raise EditError(f"{field}: a caption is one line (the model's answer ends at a line break)")
    if "\x00" in text:
        raise EditError(f"{field}: contains a NUL character")
    control = CAPTION_CONTROL.search(text)
    if control:  # as a caption file may not hold one (`core.world.captions`): an export of it would not load
        raise EditError(f"{field}: contains the control character U+{ord(control.group()):04X}")
    lone = next((c for c in text if "\ud800" <= c <= "\udfff"), None)
    if lone:  # a browser's JSON (or a script) can carry one; no UTF-8 database or file can store it
        raise EditError(f"{field}: contains half of a UTF-16 surrogate pair ({ascii(lone)[1:-1]}), which is not text")
    controls = bidi_controls_in(text)
    if controls:
        raise EditError(f"{field}: contains an invisible bidirectional control ({', '.join(controls)}) that reorders "
                        "the text around it")
    marks = revealed_controls_in(text) if matchable else []
    if marks:  # the studio prefills a caption with its controls shown so; "has capital letters" misled
        raise EditError(f"{field}: {text!r} holds {', '.join(marks)}, the mark the studio shows in place of an invisible "
                        "bidirectional control of the caption it replaces: delete the mark (a caption cannot hold such a control)")
    reason = unmatchable(text, specials if matchable else ()) if matchable or reads_as_stop(text) else None
    if reason:
        raise EditError(f"{field}: {text!r} {reason}")
    return text


def check_name(text: Any, field: str) -> str:
    """``text`` when it is a non-empty name of at most `MAX_NAME_CHARS` characters; else an
    `EditError` naming ``field`` (a long value cut, `shown_value`)."""
    if not isinstance(text, str) or not text.strip() or len(text) > MAX_NAME_CHARS:
        raise EditError(f"{field}: expected a non-empty name of at most {MAX_NAME_CHARS} characters, got {shown_value(text)}")
    return text


def check_view(dataset: Dataset, scan: str, viewpoint: str, view: int) -> str:
    """The base caption of a view; `UnknownIdError` for an unknown scan, viewpoint or view."""
    if not isinstance(view, int) or isinstance(view, bool) or not 0 <= view < VIEWS_PER_VIEWPOINT:
        raise UnknownIdError(f"view {view!r} is out of range 0..{VIEWS_PER_VIEWPOINT - 1}")
    try:
        graph = dataset.graph(scan)
    except DataError:
        raise UnknownIdError(f"unknown scan {scan!r} in {dataset.root}") from None
    if viewpoint not in graph:
        raise UnknownIdError(f"scan {scan}: unknown viewpoint {viewpoint!r}")
    return dataset.captions.caption(scan, viewpoint, view).global_cap


def chain_head(session: Session, dataset_id: int, scan: str, viewpoint: str, view: int, chain: str) -> CaptionEditRow | None:
    """The latest event of one chain (None when the view was never edited in it)."""
    return session.scalar(select(CaptionEditRow).where(
        CaptionEditRow.dataset_id == dataset_id, CaptionEditRow.scan == scan, CaptionEditRow.viewpoint == viewpoint,
        CaptionEditRow.view == view, CaptionEditRow.chain == chain).order_by(CaptionEditRow.id.desc()).limit(1))


def _check_decision(session: Session, dataset_id: int, decision_id: int, scan: str, viewpoint: str, view: int) -> None:
    found = session.execute(
        select(StepDecisionRow, EpisodeResultRow.scan, RunRow.dataset_id)
        .join(EpisodeResultRow, StepDecisionRow.episode_id == EpisodeResultRow.id)
        .join(RunRow, EpisodeResultRow.run_id == RunRow.id).where(StepDecisionRow.id == decision_id)).first()
    if found is None:
        raise UnknownIdError(f"unknown step decision {decision_id}")
    decision, decision_scan, decision_dataset = found
    if decision_dataset != dataset_id or decision_scan != scan or decision.viewpoint != viewpoint:
        raise EditError(f"decision {decision_id} was taken at {decision_scan}/{decision.viewpoint}, not {scan}/{viewpoint}")
    views = sorted({c["view"] for c in decision.candidates})
    if view not in views:
        raise EditError(f"view {view} is not a candidate's view at decision {decision_id} (views {views})")


def _current_text(session: Session, dataset_id: int, scan: str, viewpoint: str, view: int, base: str) -> str:
    head = chain_head(session, dataset_id, scan, viewpoint, view, CORRECTION_CHAIN)
    return head.new_text if head is not None else base


@dataclass(frozen=True)
class NewEdit:
    """One edit of a `record_edits` batch: `record_edit`'s arguments but the author."""

    scan: str
    viewpoint: str
    view: int
    new_text: str
    scope: str
    parent_id: int | None = None
    reason: str | None = None
    decision_id: int | None = None

    @property
    def chain_key(self) -> tuple[str, str, str, int]:
        return (chain_name(self.scope, self.decision_id), self.scan, self.viewpoint, self.view)


def record_edit(db: Database, dataset: Dataset, scan: str, viewpoint: str, view: int, new_text: str, *,
                scope: str, author: str, parent_id: int | None = None, reason: str | None = None,
                decision_id: int | None = None) -> EditEvent:
    """Append an edit event and return it.

    ``parent_id`` must be the current head of the view's chain (None for its first edit); the old
    text is the head's new text (or, for a first edit and a probe chain an undo took back to its
    start, which holds no probe, the current corrected caption, else the base caption). Raises `EditError` (bad text, scope or decision), `UnknownIdError` (unknown
    scan/viewpoint/view/decision) and `StaleEditError` (parent is not the head).
    """
    edit = NewEdit(scan, viewpoint, view, new_text, scope, parent_id, reason, decision_id)
    return record_edits(db, dataset, [edit], author=author)[0]


def record_edits(db: Database, dataset: Dataset, edits: Sequence[NewEdit], *, author: str) -> list[EditEvent]:
    """Append several edit events in one transaction, all or none (a blame fix that edits two
    views): each is checked as `record_edit` checks it, and one refused (a stale parent: a
    teammate edited that view meanwhile) leaves none of the others logged. Two edits of one chain
    in a batch are an `EditError` (the second's parent would be the first)."""
    write, where = edits_writer(dataset, edits, author=author)
    return appending(db, write, where)


def record_undo_edit(db: Database, dataset: Dataset, scan: str, viewpoint: str, view: int, text: str, *,
                     scope: str, author: str, parent_id: int | None, decision_id: int | None = None) -> EditEvent:
    """Append an edit back to ``text`` that takes back an edit which is not its chain's head (the
    studio's undo when a later undo sits on top; `undo_edit` undoes a head), checked as
    `record_edit` checks an edit and logged with the reason `UNDO_REASON`, which only such an edit
    has: `EditInEffect.holds_a_probe` reads a probe chain one takes back to its start as holding none."""
    edit = NewEdit(scan, viewpoint, view, text, scope, parent_id, UNDO_REASON, decision_id)
    write, where = edits_writer(dataset, [edit], author=author, undoing=True)
    return appending(db, write, where)[0]


def edits_writer(dataset: Dataset, edits: Sequence[NewEdit], *, author: str, undoing: bool = False
                 ) -> tuple[Callable[[Session], list[EditEvent]], str]:
    """`record_edits`' checks, done now, and its write, to run in a caller's transaction with more
    writes (`propose_fixes`: the fixes and their set's items, all or none): ``(write, where)``,
    ``write(session)`` appending the events and ``where`` naming the views for a stale-edit error.
    The reason `UNDO_REASON` is refused unless ``undoing`` (`record_undo_edit`)."""
    check_name(author, "author")
    bases = [_checked_edit(dataset, edit, undoing) for edit in edits]
    keys = [edit.chain_key for edit in edits]
    twice = next((key for i, key in enumerate(keys) if key in keys[:i]), None)
    if twice is not None:
        raise EditError(f"{twice[1]}/{twice[2]} view {twice[3]}: edited twice in one batch of edits")
    fingerprints(dataset)  # hash the files before taking the write lock

    def write(session: Session) -> list[EditEvent]:
        dataset_id = ensure_dataset(session, dataset).id
        return [_append_edit(session, dataset_id, edit, base, author) for edit, base in zip(edits, bases)]

    return write, ", ".join(f"{e.scan}/{e.viewpoint} view {e.view}" for e in edits)


def _checked_edit(dataset: Dataset, edit: NewEdit, undoing: bool = False) -> str:
    """The base caption of the edit's view, once its scope, text and reason are checked (the
    reason `UNDO_REASON` only when ``undoing``)."""
    if edit.scope not in SCOPES:
        raise EditError(f"scope {edit.scope!r}: expected one of {', '.join(SCOPES)}")
    if edit.scope == "probe" and edit.decision_id is None:
        raise EditError("a probe edit applies to one decision: decision_id is required")
    check_caption(edit.new_text, f"{edit.scan}/{edit.viewpoint} view {edit.view}: new caption")  # a batch names the view
    if edit.reason is not None:
        check_name(edit.reason, "reason")
        if edit.reason == UNDO_REASON and not undoing:  # else a probe it takes back to its start reads as none
            raise EditError(f"reason: {UNDO_REASON!r} is the mark of an undo the studio logs (an edit back to its "
                            "chain's start with it holds no probe): give another reason")
    return check_view(dataset, edit.scan, edit.viewpoint, edit.view)


def _append_edit(session: Session, dataset_id: int, edit: NewEdit, base: str, author: str) -> EditEvent:
    """Add one checked edit's row to the session's transaction (`StaleEditError` for a stale parent)."""
    scan, viewpoint, view, chain = edit.scan, edit.viewpoint, edit.view, edit.chain_key[0]
    if edit.decision_id is not None:
        _check_decision(session, dataset_id, edit.decision_id, scan, viewpoint, view)
    head = chain_head(session, dataset_id, scan, viewpoint, view, chain)
    _check_parent(head, edit.parent_id, scan, viewpoint, view)
    held = head is not None and not _probe_taken_back(session, head)
    old = head.new_text if held else _current_text(session, dataset_id, scan, viewpoint, view, base)
    if old == edit.new_text:
        raise EditError(f"{scan}/{viewpoint} view {view}: the new caption equals the current one; nothing to record")
    row = CaptionEditRow(dataset_id=dataset_id, scan=scan, viewpoint=viewpoint, view=view, scope=edit.scope, chain=chain,
                         action="edit", old_text=old, new_text=edit.new_text, author=author, reason=edit.reason,
                         parent_id=edit.parent_id, decision_id=edit.decision_id)
    session.add(row)
    session.flush()
    return event_of(row)


def holds_a_probe(event: EditEvent, start: str) -> bool:
    """Whether ``event``, the head of a chain whose first event replaced ``start``, is a probe in
    effect: a probe chain whose head is an undo (an undo event, or an edit logged as one: reason
    `UNDO_REASON`, which only `record_undo_edit`, and the studio's undo before it, writes) back to
    its ``start`` holds none (that text was the view's corrected caption then, which a later
    correction or its undo may have replaced), while a probe made to read that text again is one."""
    undone = event.action == "undo" or event.reason == UNDO_REASON
    return event.scope == "probe" and not (undone and event.new_text == start)


def _probe_taken_back(session: Session, head: CaptionEditRow) -> bool:
    """Whether ``head`` is a probe chain's undo back to the text its first event replaced, so the
    chain holds no probe (`EditInEffect.holds_a_probe`) and the view reads its corrected caption:
    what a new probe there replaces, as for a chain's first edit."""
    if head.scope != "probe":
        return False
    start = session.scalar(select(CaptionEditRow.old_text).where(
        CaptionEditRow.dataset_id == head.dataset_id, CaptionEditRow.scan == head.scan,
        CaptionEditRow.viewpoint == head.viewpoint, CaptionEditRow.view == head.view,
        CaptionEditRow.chain == head.chain).order_by(CaptionEditRow.id).limit(1))
    return not holds_a_probe(event_of(head), start)


def probe_taken_back(db: Database, edit_id: int) -> bool:
    """Whether the event ``edit_id`` (its chain's head) took a probe chain back to its start, so
    that the chain holds no probe (`holds_a_probe`): the studio's undo then restores no probe."""
    with db.read() as session:
        row = session.get(CaptionEditRow, edit_id)
        if row is None:
            raise UnknownIdError(f"unknown caption edit {edit_id}")
        return _probe_taken_back(session, row)


def undo_edit(db: Database, edit_id: int, *, author: str, reason: str | None = "undo") -> EditEvent:
    """Append an event that undoes ``edit_id`` (which must be its chain's head): the view's text
    goes back to the undone event's old text. Undoing an undo redoes."""
    check_name(author, "author")

    def write(session: Session) -> EditEvent:
        target = session.get(CaptionEditRow, edit_id)
        if target is None:
            raise UnknownIdError(f"unknown caption edit {edit_id}")
        head = chain_head(session, target.dataset_id, target.scan, target.viewpoint, target.view, target.chain)
        _check_parent(head, edit_id, target.scan, target.viewpoint, target.view)
        row = CaptionEditRow(dataset_id=target.dataset_id, scan=target.scan, viewpoint=target.viewpoint, view=target.view,
                             scope=target.scope, chain=target.chain, action="undo", old_text=target.new_text,
                             new_text=target.old_text, author=author, reason=reason, parent_id=edit_id,
                             decision_id=target.decision_id)
        session.add(row)
        session.flush()
        return event_of(row)

    with db.read() as session:
        target = session.get(CaptionEditRow, edit_id)
        where = (target.scan, target.viewpoint, target.view) if target else ("?", "?", -1)
    return appending(db, write, f"{where[0]}/{where[1]} view {where[2]}")


def _check_parent(head: CaptionEditRow | None, parent_id: int | None, scan: str, viewpoint: str, view: int) -> None:
    head_id = head.id if head is not None else None
    if parent_id != head_id:
        latest = f"its latest edit is {head.id} by {head.author}" if head is not None else "it has no edits yet"
        raise StaleEditError(f"{scan}/{viewpoint} view {view}: parent edit {parent_id} is stale ({latest}); reload and edit again")


def appending(db: Database, write: Any, where: str) -> Any:
    """``db.write(write)``; a concurrent append to a chain of the views ``where`` names is a `StaleEditError`."""
    try:
        return db.write(write)
    except IntegrityError as exc:  # a concurrent writer appended to the same chain first
        if "caption_edits" in str(exc.orig):
            raise StaleEditError(f"{where}: another edit was recorded at the same time; reload and edit again") from None
        raise


def get_edit(db: Database, edit_id: int) -> EditEvent:
    with db.read() as session:
        row = session.get(CaptionEditRow, edit_id)
        if row is None:
            raise UnknownIdError(f"unknown caption edit {edit_id}")
        return event_of(row)


def view_history(db: Database, dataset: Dataset, scan: str, viewpoint: str, view: int,
                 scope: str = "correction", decision_id: int | None = None) -> list[EditEvent]:
    """Every event of one view's chain, oldest first (the head is the last)."""
    chain = chain_name(scope, decision_id)
    with db.read() as session:
        row = find_dataset(session, dataset)
        if row is None:
            return []
        rows = session.scalars(select(CaptionEditRow).where(
            CaptionEditRow.dataset_id == row.id, CaptionEditRow.scan == scan, CaptionEditRow.viewpoint == viewpoint,
            CaptionEditRow.view == view, CaptionEditRow.chain == chain).order_by(CaptionEditRow.id)).all()
        return [event_of(r) for r in rows]


def list_edits(db: Database, *, author: str | None = None, scope: str | None = None, limit: int = 100,
               before_id: int | None = None) -> list[EditEvent]:
    """One page of edit events, newest first (``before_id`` = the last id of the previous page)."""
    edits = CaptionEditRow.__table__.c
    query = select(*edits)
    if author is not None:
        query = query.where(edits.author == author)
    if scope is not None:
        query = query.where(edits.scope == scope)
    if before_id is not None:
        query = query.where(edits.id < before_id)
    with db.read() as session:
        return [event_of(r) for r in session.connection().execute(query.order_by(edits.id.desc()).limit(limit))]
