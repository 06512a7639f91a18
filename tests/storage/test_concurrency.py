"""Concurrent writers and a killed writer on one SQLite file (real processes, real files), and
writers of one correction set racing on PostgreSQL."""

from __future__ import annotations

import multiprocessing
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from sqlalchemy import func, select

from storage import open_database
from storage.schema import CaptionEditRow
from tests.storage.writers import write_many

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_four_processes_500_edits_each_all_rows_present(tmp_path, synthetic_world):
    url = f"sqlite:///{tmp_path / 'studio.db'}"
    open_database(url).close()  # schema in place before the writers race
    context = multiprocessing.get_context("spawn")
    with context.Pool(4) as pool:
        results = pool.starmap(write_many, [(url, str(synthetic_world.root), w, 500) for w in range(4)])
    ids = [i for worker in results for i in worker]
    assert len(ids) == len(set(ids)) == 2000  # every call returned its own committed event (no error surfaced)
    db = open_database(url)
    with db.read() as session:
        assert session.scalar(select(func.count()).select_from(CaptionEditRow)) == 2000
        per_author = dict(session.execute(select(CaptionEditRow.author, func.count()).group_by(CaptionEditRow.author)).all())
        assert per_author == {f"worker-{w}": 500 for w in range(4)}
        # every chain is a line: each worker's view has 500/36 edits linked parent to child
        rows = session.execute(select(CaptionEditRow.id, CaptionEditRow.parent_id, CaptionEditRow.new_text)
                               .where(CaptionEditRow.viewpoint == "b", CaptionEditRow.view == 0).order_by(CaptionEditRow.id)).all()
    assert [r.parent_id for r in rows] == [None] + [r.id for r in rows[:-1]]
    assert rows[-1].new_text == f"worker 1 edit {36 * (len(rows) - 1)}"


def test_writer_killed_mid_transaction_loses_nothing_committed(tmp_path, synthetic_world):
    url = f"sqlite:///{tmp_path / 'studio.db'}"
    open_database(url).close()
    child = subprocess.Popen([sys.executable, "-m", "tests.storage.writers", "hold", url, str(synthetic_world.root), "25"],
                             cwd=REPO, stdout=subprocess.PIPE, text=True)
    committed = []
    try:
        for line in child.stdout:
            if line.strip() == "HOLDING":
                break
            committed.append(int(line))
        assert len(committed) == 25
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == -signal.SIGKILL
    db = open_database(url)
    with db.engine.connect() as connection:
        assert connection.exec_driver_sql("PRAGMA integrity_check").scalar() == "ok"
    with db.read() as session:
        stored = session.scalars(select(CaptionEditRow.id).order_by(CaptionEditRow.id)).all()
        texts = session.scalars(select(CaptionEditRow.new_text)).all()
    assert stored == committed
    assert "uncommitted" not in texts
    from storage import record_edit

    event = record_edit(db, synthetic_world.dataset(), "synth01", "e", 0, "after the crash", scope="correction",
                        author="next", parent_id=committed[-1])  # the killed writer's lock is gone
    assert event.old_text == "committed 24"


def test_two_first_writers_of_one_dataset_row_both_succeed_on_postgresql(pg_server, synthetic_world):
    """Forced race: right after this writer's SELECT finds no dataset row, another connection
    inserts and commits it; the INSERT then meets a unique violation, which must come back as
    the other writer's row, not end the transaction (two first `import`s crashed so)."""
    from sqlalchemy import event, select

    from storage.provenance import ensure_dataset, fingerprints
    from storage.schema import DatasetRow

    dataset = synthetic_world.dataset()
    fingerprint, captions = fingerprints(dataset)
    url = pg_server.create_database()
    mine, other = open_database(url), open_database(url)
    raced = []

    def insert_theirs_after_my_select(connection, cursor, statement, *_):
        if not raced and statement.lstrip().upper().startswith("SELECT") and "FROM datasets" in statement:
            raced.append(True)
            other.write(lambda session: session.add(DatasetRow(path="/elsewhere", kind="real", fingerprint=fingerprint,
                                                               captions_fingerprint=captions)))

    event.listen(mine.engine, "after_cursor_execute", insert_theirs_after_my_select)
    row_id = mine.write(lambda session: ensure_dataset(session, dataset).id)
    assert raced
    with mine.read() as session:
        rows = [(r.id, r.path) for r in session.scalars(select(DatasetRow))]
    assert rows == [(row_id, str(dataset.root.resolve()))]  # their row, its path updated to this copy
    mine.close(), other.close()


def _race_after_select(mine, table: str, theirs) -> list:
    """Run ``theirs()`` in another thread right after ``mine``'s first SELECT from ``table``,
    giving it half a second to finish before ``mine`` goes on; returns [the thread] once it ran."""
    import threading

    from sqlalchemy import event

    started: list = []

    def run_theirs(connection, cursor, statement, *_):
        if not started and statement.lstrip().upper().startswith("SELECT") and f"FROM {table}" in statement:
            started.append(threading.Thread(target=theirs))
            started[0].start()
            started[0].join(0.5)  # without a lock it commits now, between this writer's read and its write

    event.listen(mine.engine, "after_cursor_execute", run_theirs)
    return started


def _one_edit_set(url, dataset, name, submitted):
    from storage import add_items, create_set, record_edit, submit_set

    db = open_database(url)
    edit = record_edit(db, dataset, "synth01", "a", 12, "a dining table", scope="correction", author="ann")
    create_set(db, name, "ann")
    if submitted:
        add_items(db, name, [edit.id])
        submit_set(db, name)
    return db, edit.id


def test_a_verdict_racing_a_withdrawal_on_postgresql_never_leaves_a_draft_accepted(pg_server, synthetic_world):
    """Bob withdraws an item to draft while Ann's accept of it is between its read and its write:
    the set's writes are serialised (its row locked), so the accept lands first and the withdrawal
    resets it, instead of a draft item holding an accept (which a resubmit would export unreviewed)."""
    from storage import review_histories, review_item, set_items, set_status, submit_set
    from storage.corrections import verdict_trail

    url = pg_server.create_database()
    ann, edit_id = _one_edit_set(url, synthetic_world.dataset(), "race", submitted=True)
    bob = open_database(url)
    raced = _race_after_select(ann, "correction_items", lambda: set_status(bob, "race", edit_id, "draft"))
    review_item(ann, "race", edit_id, "accepted", "ann")
    raced[0].join(30)
    item = set_items(ann, "race")[0]
    assert (item.status, item.review, item.reviewer) == ("draft", "pending", None)
    assert verdict_trail(review_histories(ann, "race")[edit_id]) == "accepted by ann → reset (item draft)"
    submit_set(bob, "race")
    assert set_items(ann, "race")[0].review == "pending"  # resubmitted, it waits for a review again
    ann.close(), bob.close()


def test_two_adds_of_one_edit_racing_on_postgresql_add_it_once_without_an_error(pg_server, synthetic_world):
    """Ann and Bob build one set from the same edit at once: one adds it, the other finds it there
    (a unique violation reached the studio as a crash)."""
    from storage import add_items, set_items

    url = pg_server.create_database()
    ann, edit_id = _one_edit_set(url, synthetic_world.dataset(), "race", submitted=False)
    bob = open_database(url)
    added = []
    raced = _race_after_select(ann, "correction_items", lambda: added.append(add_items(bob, "race", [edit_id])))
    added.append(add_items(ann, "race", [edit_id]))
    raced[0].join(30)
    assert sorted(added) == [0, 1]
    assert [item.edit.id for item in set_items(ann, "race")] == [edit_id]
    ann.close(), bob.close()


def _wait_for_a_lock_wait(url: str, seconds: float = 20.0) -> bool:
    """True once a backend of ``url``'s database waits on a lock (PostgreSQL's ``pg_stat_activity``)."""
    import time

    from sqlalchemy import text

    watch = open_database(url, migrate=False)
    try:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            with watch.read() as session:
                if session.scalar(text("SELECT count(*) FROM pg_stat_activity WHERE wait_event_type = 'Lock' "
                                       "AND datname = current_database()")):
                    return True
            time.sleep(0.02)
        return False
    finally:
        watch.close()


def test_an_import_racing_an_add_of_its_edit_to_its_set_on_postgresql_adds_it_once_without_an_error(
        pg_server, synthetic_world, tmp_path):
    """Bob adds an edit to a set while an import (``langnav import --set``) has inserted that
    edit's item and not committed: the import locks the set's row as every writer of its items
    does (`storage.corrections._set_row`), so Bob's add waits for the import's commit and finds
    the item there, instead of meeting its uncommitted row in the unique index and failing with
    the driver's unique violation once the import commits."""
    import threading

    from sqlalchemy import event

    from storage import add_items, create_set, set_items, submit_set
    from storage.export import export_set
    from storage.ingest import import_records

    url = pg_server.create_database()
    ann, edit_id = _one_edit_set(url, synthetic_world.dataset(), "source", submitted=True)
    export_set(ann, "source", tmp_path / "out", include_pending=True)
    create_set(ann, "race", "bob")
    bob = open_database(url)
    outcome: list = []

    def bobs_add() -> None:
        try:
            outcome.append(add_items(bob, "race", [edit_id]))
        except Exception as exc:  # noqa: BLE001 (what Bob's page would have shown)
            outcome.append(exc)

    theirs = threading.Thread(target=bobs_add)

    def bob_adds_before_the_import_commits(connection, cursor, statement, *_):
        if not theirs.is_alive() and not outcome and statement.lstrip().upper().startswith("INSERT INTO CORRECTION_ITEMS"):
            theirs.start()
            assert _wait_for_a_lock_wait(url)  # Bob's add waits on this transaction (the set's row, or the item)

    event.listen(ann.engine, "after_cursor_execute", bob_adds_before_the_import_commits)
    assert import_records(ann, tmp_path / "out" / "records.jsonl", set_name="race")["records"] == 1
    theirs.join(30)
    assert outcome == [0]
    assert [item.edit.id for item in set_items(ann, "race")] == [edit_id]
    submit_set(bob, "race")
    ann.close(), bob.close()
