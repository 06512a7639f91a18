"""Queries over lists that grow with the edit log (edit ids, corrected viewpoints) stay within
the database's limit on bound parameters: SQLite's ``SQLITE_MAX_VARIABLE_NUMBER`` (32,766 since
3.32), PostgreSQL's protocol 65,535. An ``IN`` list of one parameter per value failed with "too
many SQL variables" once a log held more; they are chunked (`storage.undos.CHUNK`) or joined."""

from __future__ import annotations

from datetime import datetime, timezone

from sqlalchemy import select, update

from storage import add_items, ensure_set, record_edit
from storage.browse import edit_marks, live_edit_ids, probes_among
from storage.corrections import Provenance, set_provenance
from storage.schema import CaptionEditRow, CorrectionItemRow, EpisodeResultRow, RunRow, StepDecisionRow

STOCK_SQLITE_LIMIT = 32_766  # Debian builds SQLite with 250,000: the stock default is set on each connection
MANY = {"sqlite": 33_000, "postgresql": 66_000}  # just over each backend's limit


def _stock_limit(db) -> None:
    """Give a SQLite database's connections stock SQLite's limit on bound parameters."""
    if db.dialect != "sqlite":
        return
    import sqlite3

    from sqlalchemy import event

    event.listen(db.engine, "connect", lambda connection, _: connection.setlimit(sqlite3.SQLITE_LIMIT_VARIABLE_NUMBER,
                                                                                  STOCK_SQLITE_LIMIT))
    db.engine.dispose()


def _many_corrections(db, dataset_id: int, many: int) -> None:
    """``many`` corrections of views at as many made-up viewpoints (each its own chain, so every
    one is in effect), written as raw rows in batches."""
    now = datetime(2026, 1, 1, tzinfo=timezone.utc)
    rows = [{"dataset_id": dataset_id, "scan": "synth01", "viewpoint": f"far{n}", "view": n % 36, "scope": "correction",
             "chain": "correction", "action": "edit", "old_text": "a room", "new_text": f"a room {n}", "author": "bulk",
             "created_at": now, "parent_id": None, "decision_id": None, "origin": None} for n in range(many)]
    for start in range(0, many, 10_000):
        db.write(lambda session, batch=rows[start:start + 10_000]: session.connection().execute(CaptionEditRow.__table__.insert(), batch))


def test_edit_marks_sets_and_probe_counts_take_more_ids_than_bound_parameters(recorded):
    db, dataset, run_id = recorded
    with db.read() as session:
        dataset_id = session.scalar(select(RunRow.dataset_id).where(RunRow.id == run_id))
        instr_id, viewpoint, candidates = session.execute(
            select(EpisodeResultRow.instr_id, StepDecisionRow.viewpoint, StepDecisionRow.candidates)
            .join(StepDecisionRow, StepDecisionRow.episode_id == EpisodeResultRow.id)
            .where(EpisodeResultRow.run_id == run_id).order_by(StepDecisionRow.id)).first()
    real = record_edit(db, dataset, "synth01", viewpoint, int(candidates[0]["view"]), "a hallway with a rug",
                       scope="correction", author="me")
    many = MANY[db.dialect]
    _many_corrections(db, dataset_id, many)
    _stock_limit(db)
    ids = live_edit_ids(db)
    assert len(ids) == many + 1
    assert instr_id in edit_marks(db, run_id).corrected  # the corrected viewpoints read without a view map
    assert probes_among(db, ids) == 0
    ensure_set(db, "everything", "me")
    assert add_items(db, "everything", ids) == many + 1
    assert add_items(db, "everything", ids) == 0  # all present already
    db.write(lambda session: session.execute(update(CorrectionItemRow).values(  # as review --accept all leaves them, faster
        status="submitted", review="accepted", reviewer="me")))
    assert set_provenance(db, "everything") == Provenance({"bulk": many, "me": 1}, {"me": many + 1}, many + 1, 1)
    assert real.id in ids
