"""Test helper: a correction set whose items are submitted and accepted."""

from __future__ import annotations

from typing import Iterable

from storage import add_items, create_set, review_item, submit_set


def accepted_set(db, name: str, edit_ids: Iterable[int], reviewer: str = "rev") -> None:
    """Correction set ``name`` (by ann) of ``edit_ids``, submitted, every item accepted by ``reviewer``."""
    ids = list(edit_ids)
    create_set(db, name, "ann")
    add_items(db, name, ids)
    submit_set(db, name)
    for edit_id in ids:
        review_item(db, name, edit_id, "accepted", reviewer)
