"""Databases over the limit on bound parameters (SQLite's stock 32,766, PostgreSQL's 65,535), for
the tests that show a query or a write over a list that grows with the log stays within it:
`stock_limit` gives a SQLite database stock SQLite's limit, `many_corrections` writes that many
edits as raw rows, `MANY` is just over each backend's limit."""

from __future__ import annotations

from datetime import datetime, timezone

from storage.schema import CaptionEditRow

STOCK_SQLITE_LIMIT = 32_766  # Debian builds SQLite with 250,000: the stock default is set on each connection
MANY = {"sqlite": 33_000, "postgresql": 66_000}  # just over each backend's limit


def stock_limit(db) -> None:
    """Give a SQLite database's connections stock SQLite's limit on bound parameters."""
    if db.dialect != "sqlite":
        return
    import sqlite3

    from sqlalchemy import event

    event.listen(db.engine, "connect", lambda connection, _: connection.setlimit(sqlite3.SQLITE_LIMIT_VARIABLE_NUMBER,
                                                                                  STOCK_SQLITE_LIMIT))
    db.engine.dispose()


def many_corrections(db, dataset_id: int, many: int) -> None:
    """``many`` corrections of views at as many made-up viewpoints (each its own chain, so every
    one is in effect), written as raw rows in batches."""
    now = datetime(2026, 1, 1, tzinfo=timezone.utc)
    rows = [{"dataset_id": dataset_id, "scan": "synth01", "viewpoint": f"far{n}", "view": n % 36, "scope": "correction",
             "chain": "correction", "action": "edit", "old_text": "a room", "new_text": f"a room {n}", "author": "bulk",
             "created_at": now, "parent_id": None, "decision_id": None, "origin": None} for n in range(many)]
    for start in range(0, many, 10_000):
        db.write(lambda session, batch=rows[start:start + 10_000]: session.connection().execute(CaptionEditRow.__table__.insert(), batch))
