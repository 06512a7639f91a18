"""A dataset's caption chains folded from its edit log, kept between calls: the first fold reads
the whole log, later ones only the events appended since (what the studio's Browse needs after
each edit, where reading 100,000 events again took over a second). Read-only; depends on the
schema only.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from storage.schema import CaptionEditRow
from storage.undos import CHUNK

ChainKey = tuple[str, str, int, str]  # (scan, viewpoint, view, chain): a view's corrections, or its probes at one decision
EVENT_COLUMNS = (CaptionEditRow.id, CaptionEditRow.scan, CaptionEditRow.viewpoint, CaptionEditRow.view, CaptionEditRow.chain,
                 CaptionEditRow.action, CaptionEditRow.old_text, CaptionEditRow.new_text, CaptionEditRow.decision_id)


@dataclass
class ChainFold:
    """The events of one dataset's log folded in id order: each chain's first old text, per
    (chain, text) the decision of the newest edit that wrote it, and ``effect``, the chains in
    effect so far (`in_effect`); ``count`` events folded, the newest of id ``newest``."""

    first_old: dict[ChainKey, str] = field(default_factory=dict)
    wrote: dict[tuple[ChainKey, str], int | None] = field(default_factory=dict)
    effect: dict[ChainKey, tuple[str, int | None]] = field(default_factory=dict)
    count: int = 0
    newest: int = 0

    def add(self, rows) -> None:
        """Fold ``rows`` (`EVENT_COLUMNS`, ids ascending and above `newest`)."""
        for event_id, scan, viewpoint, view, chain, action, old, new, decision_id in rows:
            key = (scan, viewpoint, view, chain)
            self.first_old.setdefault(key, old)
            if action == "edit":
                self.wrote[(key, new)] = decision_id
            if new != self.first_old[key]:
                self.effect[key] = (new, self.wrote.get((key, new)))
            else:
                self.effect.pop(key, None)
            self.count += 1
            self.newest = event_id

    def in_effect(self) -> dict[ChainKey, tuple[str, int | None]]:
        """The chains whose latest text is not their first old text, each with that text and the
        decision of the newest edit that wrote it (None: made outside a decision); a copy."""
        return dict(self.effect)


class ChainLog:
    """Caption chains in effect per dataset of one database, brought up to date on each call.

    The edit log only grows (an edit, an undo or an import appends; no event is updated or
    deleted), so a call folds the events above the newest one folded. An event that turns up
    below it (PostgreSQL hands out ids before commit, so a transaction can commit a lower id
    after a higher one was read) shows as a count that does not add up, and the fold starts
    over from the whole log: the answer is always the whole log's fold in id order. Safe to
    share between threads (one fold at a time)."""

    def __init__(self):
        self._folds: dict[int, ChainFold] = {}
        self._lock = threading.Lock()

    def in_effect(self, session: Session, dataset_id: int) -> dict[ChainKey, tuple[str, int | None]]:
        """`ChainFold.in_effect` of the dataset's whole edit log as ``session`` reads it."""
        with self._lock:
            fold = self._folds.get(dataset_id, ChainFold())
            fold = _brought_up_to_date(session, dataset_id, fold)
            self._folds[dataset_id] = fold
            return fold.in_effect()


def _brought_up_to_date(session: Session, dataset_id: int, fold: ChainFold) -> ChainFold:
    """``fold`` with the dataset's events above its newest added, or a fresh fold of the whole
    log when the log holds events at or below that id that ``fold`` has not seen."""
    mine = CaptionEditRow.dataset_id == dataset_id
    rows = session.execute(select(*EVENT_COLUMNS).where(mine, CaptionEditRow.id > fold.newest).order_by(CaptionEditRow.id)).all()
    bound = rows[-1][0] if rows else fold.newest
    total = session.scalar(select(func.count()).select_from(CaptionEditRow).where(mine, CaptionEditRow.id <= bound))
    if total != fold.count + len(rows):  # an event committed late below the newest folded: fold it all again
        fold = ChainFold()
        rows = session.execute(select(*EVENT_COLUMNS).where(mine, CaptionEditRow.id <= bound).order_by(CaptionEditRow.id)).all()
    fold.add(rows)
    return fold


class EditCount:
    """(how many events the edit log holds, the newest one's id), kept between calls: a call reads
    only the ids above the newest seen and the ids below it that were missing. An id turns up
    below the newest only where it was missing: PostgreSQL hands ids out before commit (a
    transaction commits a lower id after a higher one was read), a rolled-back id stays
    missing, and the log only grows. So the answer is the whole log's
    ``count(*)`` and ``max(id)`` as the reads saw them. The first call counts the log, and reads
    its ids only when some are missing. A log with more than `MAX_GAPS` missing ids is counted
    (``count(*)``) on every call instead. Safe to share between threads."""

    MAX_GAPS = 5_000

    def __init__(self):
        self.count = self.newest = 0
        self._started = False
        self._gaps: set[int] | None = set()  # None: too many, counted each time
        self._lock = threading.Lock()

    def key(self, session: Session) -> tuple[int, int]:
        """(count, newest id) of the whole edit log as ``session`` reads it."""
        with self._lock:
            if self._gaps is not None:
                self._update(session)
            if self._gaps is None:
                return (int(session.scalar(select(func.count()).select_from(CaptionEditRow)) or 0),
                        int(session.scalar(select(func.max(CaptionEditRow.id))) or 0))
            return self.count, self.newest

    def _update(self, session: Session) -> None:
        if not self._started:  # the first call: ids 1 to the newest, all present, need no read of them
            self._started = True
            count = int(session.scalar(select(func.count()).select_from(CaptionEditRow)) or 0)
            newest = int(session.scalar(select(func.max(CaptionEditRow.id))) or 0)
            if count == newest:
                self.count = self.newest = newest
        ids = session.scalars(select(CaptionEditRow.id).where(CaptionEditRow.id > self.newest).order_by(CaptionEditRow.id)).all()
        gaps = sorted(self._gaps)
        found = [i for start in range(0, len(gaps), CHUNK) for i in session.scalars(
            select(CaptionEditRow.id).where(CaptionEditRow.id.in_(gaps[start:start + CHUNK])))]
        top = ids[-1] if ids else self.newest
        if len(self._gaps) + (top - self.newest - len(ids)) > self.MAX_GAPS:
            self._gaps = None
            return
        present = set(ids)
        self._gaps.difference_update(found)
        self._gaps.update(i for i in range(self.newest + 1, top) if i not in present)
        self.count += len(ids) + len(found)
        self.newest = top
