"""What one rebuild of Browse's rows after an edit reads (`Studio._rows_of_run`), on a real SQLite
file: each thing once, and only the columns the rows show (on PostgreSQL each statement is a round
trip, so a repeated read or a wide one costs what Browse right after an edit waits for)."""

from __future__ import annotations

from sqlalchemy import event

from app.studio.callbacks import Studio
from app.studio.session import Session


def _statements_of(db, call):
    """(``call()``'s result, the SQL statements it ran, whitespace collapsed)."""
    statements: list[str] = []

    def listener(connection, cursor, statement, *rest):
        statements.append(" ".join(statement.split()))
    event.listen(db.engine, "before_cursor_execute", listener)
    try:
        return call(), statements
    finally:
        event.remove(db.engine, "before_cursor_execute", listener)


def test_a_rebuild_after_an_edit_reads_the_decisions_key_once_and_no_trajectory(studio, studio_config):
    """The run's decisions key (`storage.browse.decisions_key`: what the kept captions and view
    offerings are kept by) is part of `storage.browse.rows_key`, read once per rebuild; the episodes
    are read without their trajectories (Browse shows none); the rows are a fresh studio's."""
    db, run_id = studio_config.database, studio_config.run_id
    studio.episode_rows(run_id)  # rows, captions and offerings kept once, before the edit
    studio.apply_edit(studio.open(Session(), run_id, "1_0"), 0, "a wooden staircase", "probe", "tester")
    rows, statements = _statements_of(db, lambda: studio.episode_rows(run_id))
    assert sum("count(step_decisions.id)" in s for s in statements) == 1, statements
    assert not [s for s in statements if "episode_results.trajectory" in s]
    assert rows == Studio(studio_config).episode_rows(run_id) and any(r.has_edits for r in rows)


def test_browse_calls_count_no_whole_edit_log_once_the_studio_has_read_it(studio, studio_config):
    """Every Browse call computes `storage.browse.rows_key`; the studio keeps the edit log's count
    (`storage.chains.EditCount`), so after its first call a call reads the ids logged since, not
    ``count(*)`` of the whole log (85-180 ms at 1 M edits on PostgreSQL); the rows still follow an
    edit and are a fresh studio's."""
    db, run_id = studio_config.database, studio_config.run_id
    studio.episode_rows(run_id)
    _, statements = _statements_of(db, lambda: studio.episode_rows(run_id))
    assert not [s for s in statements if "count(*)" in s and "FROM caption_edits" in s], statements
    studio.apply_edit(studio.open(Session(), run_id, "1_0"), 0, "a wooden staircase", "probe", "tester")
    rows, statements = _statements_of(db, lambda: studio.episode_rows(run_id))
    assert not [s for s in statements if "count(*)" in s and "FROM caption_edits" in s and "dataset_id" not in s], statements
    assert rows == Studio(studio_config).episode_rows(run_id) and any(r.has_edits for r in rows)
