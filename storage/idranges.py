"""Selecting rows by a list of ids: one ``BETWEEN`` range where the ids are dense, else ``IN``.

A range is far cheaper to compile and run than an ``IN`` list of thousands of ids; it may also
match ids outside the list, so callers keep only the rows whose id is in it (`among` says which
ids those are).
"""

from __future__ import annotations

from typing import Any, Collection

from sqlalchemy import false


def among(column: Any, ids: Collection[int]) -> Any:
    """A condition on ``column`` matching every id of ``ids`` (and, for a dense range, possibly
    ids between them: filter the rows by membership); matches nothing for no ids."""
    if not ids:
        return false()
    low, high = min(ids), max(ids)
    if 2 * len(ids) >= high - low + 1:
        return column.between(low, high)
    return column.in_(list(ids))
