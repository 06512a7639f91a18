"""Who made and who accepted a correction set's items: the export manifest's ``curation``, the
Corrections tab's self-acceptance line and ``langnav export`` / ``review``'s note (`Provenance`)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session

from storage.corrections import _set_row
from storage.database import Database
from storage.schema import CorrectionItemRow, CorrectionSetRow
from storage.undos import undone_among


@dataclass(frozen=True)
class Provenance:
    """Who made and who accepted the items an export of a set takes (submitted, of the reviews
    asked, in effect): items per edit ``authors`` name, per ``reviewers`` name (the verdict in
    effect; an item pending review has none), how many are ``accepted``, and how many of those
    were accepted by their own edit's author (no second pair of eyes: allowed, and said)."""

    authors: dict[str, int]
    reviewers: dict[str, int]
    accepted: int
    accepted_by_own_author: int

    def as_json(self) -> dict[str, Any]:
        """The export manifest's ``curation``: these fields, names in code-point order."""
        return {"authors": dict(sorted(self.authors.items())), "reviewers": dict(sorted(self.reviewers.items())),
                "accepted": self.accepted, "accepted_by_own_author": self.accepted_by_own_author}

    @property
    def label(self) -> str:
        """``3 of 12 accepted items accepted by their own author`` ("" with none accepted)."""
        if not self.accepted:
            return ""
        noun = "item" if self.accepted == 1 else "items"
        return f"{self.accepted_by_own_author} of {self.accepted} accepted {noun} accepted by their own author"

    @property
    def note(self) -> str:
        """``3 of 12 accepted items were accepted by their own author (no second reviewer)``, for
        ``langnav export`` and ``review``; "" when no accepted item was its own author's."""
        if not self.accepted_by_own_author:
            return ""
        noun = "item was" if self.accepted == 1 else "items were"
        return f"{self.accepted_by_own_author} of {self.accepted} accepted {noun} accepted by their own author (no second reviewer)"


def provenance_in(session: Session, name: str, reviews: Sequence[str] = ("accepted",),
                  skip: Iterable[int] = ()) -> Provenance:
    """`Provenance` of set ``name``'s submitted items with a review in ``reviews``, less the
    items of the edits ``skip`` (an export's undone ones), within the caller's transaction."""
    set_row = _set_row(session, name)
    left_out = set(skip)
    rows = [row for row in session.execute(
        select(CorrectionItemRow.edit_id, CorrectionItemRow.author, CorrectionItemRow.review, CorrectionItemRow.reviewer)
        .where(CorrectionItemRow.set_id == set_row.id, CorrectionItemRow.status == "submitted",
               CorrectionItemRow.review.in_(list(reviews)))) if row.edit_id not in left_out]
    authors, reviewers = Counter(row.author for row in rows), Counter(row.reviewer for row in rows if row.reviewer)
    accepted = [row for row in rows if row.review == "accepted"]
    return Provenance(dict(authors), dict(reviewers), len(accepted), sum(row.reviewer == row.author for row in accepted))


def set_provenance(db: Database, name: str) -> Provenance:
    """`Provenance` of the accepted items of set ``name`` still in effect: what its export (with
    or without pending items) says of authors, reviewers and self-acceptance."""
    with db.read() as session:
        accepted = (select(CorrectionItemRow.edit_id).join(CorrectionSetRow)
                    .where(CorrectionSetRow.name == name, CorrectionItemRow.review == "accepted"))
        return provenance_in(session, name, ("accepted",), undone_among(session, accepted))
