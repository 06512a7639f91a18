"""Opening databases: migrations on open, schema = models, SQLite settings, bad URLs."""

from __future__ import annotations

from datetime import datetime, timedelta, timezone
from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from hypothesis import given, settings
from hypothesis import strategies as st
from sqlalchemy import inspect, select

import storage  # noqa: F401  (registers every model module's tables)
from core.errors import ConfigError
from storage import ModelInfo, StorageError, open_database
from storage.database import current_revision, default_url, head_revision
from storage.schema import Base, RunRow, unprocessed, utc_iso


def test_open_applies_every_named_revision(db):
    assert head_revision() and current_revision(db) == head_revision()
    tables = set(inspect(db.engine).get_table_names())
    assert {"datasets", "models", "runs", "episode_results", "step_decisions", "caption_edits",
            "counterfactual_results", "counterfactual_edits", "correction_sets", "correction_items",
            "alembic_version"} <= tables


def test_migrated_schema_matches_the_models(db):
    with db.engine.connect() as connection:
        diff = compare_metadata(MigrationContext.configure(connection, opts={"compare_type": False}), Base.metadata)
    assert diff == []


def test_reopen_is_a_no_op_and_keeps_the_instance_id(db_url):
    first = open_database(db_url)
    instance = first.instance_id
    first.close()
    again = open_database(db_url)
    assert again.instance_id == instance and len(instance) == 32
    again.close()


def test_sqlite_runs_wal_with_foreign_keys_and_busy_timeout(tmp_path):
    db = open_database(f"sqlite:///{tmp_path / 'x.db'}")
    with db.engine.connect() as connection:
        assert connection.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert connection.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert connection.exec_driver_sql("PRAGMA busy_timeout").scalar() >= 5000
        assert connection.exec_driver_sql("PRAGMA synchronous").scalar() == 2  # FULL
    db.close()


def test_default_database_lives_under_langnav_home(tmp_path, monkeypatch):
    monkeypatch.setenv("LANGNAV_HOME", str(tmp_path / "home"))
    assert default_url() == f"sqlite:///{tmp_path / 'home' / 'studio.db'}"
    db = open_database()
    assert (tmp_path / "home" / "studio.db").is_file()
    db.close()


def test_a_malformed_url_names_the_argument_not_a_cli_flag(tmp_path):
    """A library call names its ``url`` argument (the CLI names ``--db``: tests/app/test_cli_record.py);
    a plain file path is answered with the URL to give instead."""
    with pytest.raises(ConfigError, match=r"^database URL 'not a url': a SQLAlchemy database URL, e\.g\. sqlite:////abs") as caught:
        open_database("not a url")
    assert "--db" not in str(caught.value) and caught.value.value == "not a url"
    plain = str(tmp_path / "x.db")
    with pytest.raises(ConfigError, match=f"^database URL '{plain}': a SQLAlchemy URL, not a file path; give sqlite:///{plain}$"):
        open_database(plain)
    assert not (tmp_path / "x.db").exists()



@pytest.mark.parametrize("url, shown", [
    ("postgresql+psycopg://team:p@ss:wo/rd@db.example:5432/langnav", "postgresql+psycopg://team:***@db.example:5432/langnav"),
    ("postgresql+psycopg://team:s3cret@db.example:port/langnav", "postgresql+psycopg://team:***@db.example:port/langnav"),
    ("postgresql+psycopg//team:s3cret@db.example/langnav", "postgresql+psycopg//team:***@db.example/langnav"),
])
def test_a_url_that_does_not_parse_is_a_config_error_that_hides_its_password(url, shown):
    """A password holding '@', ':' or '/' unescaped, or a port that is no number, made
    SQLAlchemy raise a ValueError (a traceback quoting a piece of the password); a URL with no
    '://' was echoed whole, password included, and answered as if it were a file path."""
    with pytest.raises(ConfigError) as caught:
        open_database(url)
    message = str(caught.value)
    assert message.startswith(f"database URL {shown!r}: ") and caught.value.value == shown
    assert not [secret for secret in ("s3cret", "p@ss", "ss:wo", "wo/rd") if secret in message]
    assert "percent-encode" in message and "not a file path" not in message

def test_a_database_is_a_context_manager_that_closes_it(tmp_path):
    closed = []
    with open_database(f"sqlite:///{tmp_path / 'ctx.db'}") as db:
        db.engine.dispose = lambda: closed.append(True)  # what close() does: the engine's pool released
        assert db.instance_id
    assert closed == [True]


def test_an_unreachable_database_is_a_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(StorageError, match="cannot open"):
        open_database(f"sqlite:///{blocker}/inside/studio.db")
    with pytest.raises(StorageError, match=r"its folder .*/typo/dir does not exist \(create it first, or check the path\)"):
        open_database(f"sqlite:///{tmp_path / 'typo' / 'dir' / 'studio.db'}")
    assert not (tmp_path / "typo").exists()  # nothing made on the way


def test_a_postgresql_server_that_never_answers_is_an_error_after_the_connect_timeout(monkeypatch):
    """A server behind a firewall that drops packets: the connection opens at the TCP level (here a
    socket that listens and never speaks) and libpq waited for its answer for ever, so every
    command hung. Now it gives up after `CONNECT_TIMEOUT_S` with one line naming the database."""
    import socket
    import threading

    import storage.database

    pytest.importorskip("psycopg")
    monkeypatch.setattr(storage.database, "CONNECT_TIMEOUT_S", 2)
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)  # the kernel completes each handshake; nothing ever replies
        url = f"postgresql+psycopg://who:secret@127.0.0.1:{silent.getsockname()[1]}/db"
        outcome: list = []

        def connect() -> None:
            try:
                open_database(url)
            except StorageError as exc:
                outcome.append(str(exc))

        worker = threading.Thread(target=connect, daemon=True)
        worker.start()
        worker.join(timeout=30)
        assert not worker.is_alive(), "still connecting after 30 s"
    assert outcome and outcome[0].startswith("postgresql+psycopg://who:***@127.0.0.1:") and "cannot open" in outcome[0]


def test_a_file_that_is_not_a_database_is_a_clear_error_and_stays_as_it_was(tmp_path):
    path = tmp_path / "notes.db"
    path.write_text("my notes, not a database\n" * 100, encoding="utf-8")
    with pytest.raises(StorageError, match=r"notes\.db: cannot open the database \(file is not a database\)"):
        open_database(f"sqlite:///{path}")
    assert path.read_text(encoding="utf-8") == "my notes, not a database\n" * 100


def test_another_applications_database_is_refused_and_left_alone(db_url):
    from sqlalchemy import create_engine, inspect

    engine = create_engine(db_url)
    with engine.begin() as connection:
        connection.exec_driver_sql("CREATE TABLE notes (t TEXT)")
        connection.exec_driver_sql("INSERT INTO notes VALUES ('mine')")
    engine.dispose()
    file = Path(db_url.removeprefix("sqlite:///")) if db_url.startswith("sqlite") else None
    before = file.read_bytes() if file else None
    with pytest.raises(StorageError, match=r"holds tables that are not LangNav Studio's \(notes\) and no langnav schema "
                                           r"revision; it was left as it was"):
        open_database(db_url)
    assert inspect(engine).get_table_names() == ["notes"]
    engine.dispose()
    if file:  # byte for byte: not even switched to WAL (that rewrites the header)
        assert file.read_bytes() == before and not Path(f"{file}-wal").exists()


def test_a_database_whose_schema_revision_row_is_gone_says_so_and_keeps_its_rows(recorded):
    """An empty alembic_version table (its row deleted by hand, a half-done stamp) is named as
    such, not as another application's tables, and nothing is changed."""
    from storage import list_runs

    db, _, run_id = recorded
    with db.engine.execution_options(langnav_write=True).begin() as connection:
        connection.exec_driver_sql("DELETE FROM alembic_version")
    with pytest.raises(StorageError, match=r"its alembic_version table holds no schema revision \(tables: alembic_version, "
                                           r".*\); it was left as it was: .* stamp REVISION"):
        open_database(db.url)
    untouched = open_database(db.url, migrate=False)
    assert [run.id for run in list_runs(untouched)] == [run_id]
    untouched.close()


def test_a_database_with_a_newer_schema_is_refused_and_left_alone(db_url):
    database = open_database(db_url)
    with database.engine.begin() as connection:
        connection.exec_driver_sql("UPDATE alembic_version SET version_num = '0099_from_the_future'")
    database.close()
    with pytest.raises(StorageError, match=r"schema revision '0099_from_the_future' is newer than this langnav knows "
                                           r"\(newest here: '.+'\); upgrade langnav"):
        open_database(db_url)
    untouched = open_database(db_url, migrate=False)
    with untouched.engine.connect() as connection:
        assert connection.exec_driver_sql("SELECT version_num FROM alembic_version").scalar() == "0099_from_the_future"
    untouched.close()


def _downgrade_then_upgrade(db, revision: str) -> None:
    """Take ``db`` back to ``revision`` (its rows kept), then up to the head again."""
    from alembic import command

    from storage.database import alembic_config, upgrade

    config = alembic_config(db)
    with db.engine.execution_options(langnav_write=True).begin() as connection:
        config.attributes["connection"] = connection
        command.downgrade(config, revision)
    assert current_revision(db) == revision
    upgrade(db)
    assert current_revision(db) == head_revision()


def test_upgrading_a_populated_database_backfills_item_authors(recorded):
    """0003 copies each item's edit author; run it over rows written at revision 0002."""
    from sqlalchemy import text

    from storage import add_items, create_set, record_edit

    db, dataset, _ = recorded
    edit = record_edit(db, dataset, "synth01", "a", 12, "a table", scope="correction", author="ann")
    create_set(db, "s", "ann")
    add_items(db, "s", [edit.id])
    _downgrade_then_upgrade(db, "0002_blame_and_sweep_results")
    with db.engine.connect() as connection:
        assert connection.execute(text("SELECT author FROM correction_items")).scalar() == "ann"


def test_upgrading_a_populated_database_keeps_its_verdicts_as_review_events(recorded):
    """0004 turns each item's verdict in effect into one review event; pending items get none."""
    from storage import add_items, create_set, record_edit, review_histories, review_item, submit_set

    db, dataset, _ = recorded
    edits = [record_edit(db, dataset, "synth01", "a", view, f"a table {view}", scope="correction", author="ann")
             for view in (12, 14)]
    create_set(db, "s", "ann")
    add_items(db, "s", [e.id for e in edits])
    submit_set(db, "s")
    review_item(db, "s", edits[0].id, "rejected", "bob", "wrong room")
    _downgrade_then_upgrade(db, "0003_item_author")
    [event] = review_histories(db, "s")[edits[0].id]
    assert (event.review, event.reviewer, event.notes) == ("rejected", "bob", "wrong room")
    assert edits[1].id not in review_histories(db, "s")


def test_upgrading_a_populated_database_makes_room_for_weights_digests(recorded):
    """0005 widens ``models.revision`` for a ``sha256:`` weights digest (71 characters; PostgreSQL
    refused it at 64) and keeps the stored models; going back below it while such a revision is
    stored is refused, naming the column, and leaves the database at 0005."""
    from alembic import command

    from core.eval import run_rollouts, score_rollouts
    from core.policy import RandomPolicy
    from storage import record_run
    from storage.database import alembic_config
    from storage.schema import ModelRow

    db, dataset, run_id = recorded
    _downgrade_then_upgrade(db, "0004_review_events")
    digest = "sha256:" + "0123456789abcdef" * 4
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen")[:1], RandomPolicy(0))
    record_run(db, dataset, ModelInfo("lm", "/m", "", digest), "val_seen", "greedy", rollouts, score_rollouts(dataset, "val_seen", rollouts)[0])
    with db.read() as session:
        assert sorted(session.scalars(select(ModelRow.revision))) == ["", digest]
    if db.engine.dialect.name == "sqlite":
        return  # SQLite stores any VARCHAR length: nothing to refuse
    config = alembic_config(db)
    with pytest.raises(RuntimeError, match=r"models\.revision: 1 model row\(s\) have a revision longer than 64"):
        with db.engine.execution_options(langnav_write=True).begin() as connection:
            config.attributes["connection"] = connection
            command.downgrade(config, "0004_review_events")
    assert current_revision(db) == head_revision()


@pytest.mark.parametrize("db_url", ["postgresql"], indirect=True)  # SQLite stores any VARCHAR length: 0005 refuses nothing there
def test_a_refused_downgrade_below_weights_digests_says_what_to_delete_for_it_to_work(recorded):
    """Doing what 0005's refusal says (PostgreSQL) lets the downgrade through: deleting only the
    runs leaves their model rows, whose digest revisions 0004 cannot hold, so the refusal names
    the model rows and the statements that delete them with their runs; other rows are kept."""
    from alembic import command
    from sqlalchemy import text

    from core.eval import run_rollouts, score_rollouts
    from core.policy import RandomPolicy
    from storage import record_run
    from storage.database import alembic_config

    db, dataset, run_id = recorded
    rollouts = run_rollouts(dataset, dataset.instructions("val_seen")[:1], RandomPolicy(0))
    record_run(db, dataset, ModelInfo("lm", "/m", "", "sha256:" + "ab" * 32), "val_seen", "greedy", rollouts,
               score_rollouts(dataset, "val_seen", rollouts)[0])

    def downgrade() -> None:
        config = alembic_config(db)
        with db.engine.execution_options(langnav_write=True).begin() as connection:
            config.attributes["connection"] = connection
            command.downgrade(config, "0004_review_events")

    with pytest.raises(RuntimeError) as refused:
        downgrade()
    statements = str(refused.value).split("first: ", 1)[1]
    with db.engine.execution_options(langnav_write=True).begin() as connection:
        for statement in statements.split("; "):
            connection.execute(text(statement))
    downgrade()
    assert current_revision(db) == "0004_review_events"
    with db.read() as session:
        assert [r.id for r in session.scalars(select(RunRow))] == [run_id]


@settings(max_examples=300, deadline=None)
@given(st.datetimes(min_value=datetime(1970, 1, 1), max_value=datetime(2200, 1, 1)), st.integers(-12, 14))
def test_utc_iso_equals_the_processed_timestamps_text(moment, offset_hours):
    stored = moment.strftime("%Y-%m-%d %H:%M:%S.%f")  # how SQLite stores a UtcDateTime
    assert utc_iso(stored) == moment.replace(tzinfo=timezone.utc).isoformat()
    aware = moment.replace(tzinfo=timezone(timedelta(hours=offset_hours)))  # what a PostgreSQL driver returns
    assert utc_iso(aware) == aware.astimezone(timezone.utc).isoformat()
    assert utc_iso(None) is None


def test_a_timestamp_read_unprocessed_gives_the_same_text(recorded):
    db, _, run_id = recorded
    column = RunRow.__table__.c.created_at
    with db.read() as session:
        processed = session.execute(select(column).where(RunRow.id == run_id)).scalar_one()
        raw = session.execute(select(unprocessed(column)).where(RunRow.id == run_id)).scalar_one()
    assert processed.tzinfo is not None and utc_iso(raw) == processed.isoformat()


def test_a_write_after_the_file_was_removed_or_replaced_is_refused(tmp_path):
    """Writes would go into the unlinked file and vanish with the process: refused, naming the database."""
    path = tmp_path / "studio.db"
    database = open_database(f"sqlite:///{path}")
    database.check_writable()
    for suffix in ("", "-wal", "-shm"):
        (tmp_path / f"studio.db{suffix}").unlink(missing_ok=True)
    with pytest.raises(StorageError, match=r"studio\.db: the database file was removed or replaced while open; nothing was saved"):
        database.check_writable()
    open_database(f"sqlite:///{path}").close()  # another database made at the same path: still not this one's file
    with pytest.raises(StorageError, match="removed or replaced"):
        database.check_writable()
    database.close()


def test_a_database_that_cannot_be_written_is_one_line_naming_it(tmp_path):
    from sqlalchemy import event

    path = tmp_path / "studio.db"
    database = open_database(f"sqlite:///{path}")
    event.listen(database.engine, "connect", lambda connection, _: connection.execute("PRAGMA query_only = ON"))
    database.engine.dispose()  # new connections: read-only, as a chmod 444 file or a read-only role would be
    with pytest.raises(StorageError) as error:
        database.check_writable()
    message = str(error.value)
    assert message.startswith(f"sqlite:///{path}: cannot write to the database (") and "nothing was saved" in message
    assert "\n" not in message and "UPDATE" not in message  # no SQL statement, no parameters
    database.close()



def test_a_read_once_the_server_is_gone_is_one_line_naming_the_database(pg_server):
    """A studio or command whose PostgreSQL went away after it opened the database (a restart, a
    dropped database) reads no more: that is a `StorageError` naming the database, as a failed
    write is, not psycopg's OperationalError with SQLAlchemy's background link (the studio showed
    it raw, without saying which database)."""
    import psycopg

    from storage.edits import list_edits

    url = pg_server.create_database()
    database = open_database(url)
    with psycopg.connect(pg_server.admin_url, autocommit=True) as admin:
        admin.execute(f'DROP DATABASE "{database.engine.url.database}" WITH (FORCE)')
    with pytest.raises(StorageError) as error:
        list_edits(database)
    message = str(error.value)
    assert message.startswith(f"{database.url}: cannot read the database (") and "does not exist" in message
    assert "\n" not in message and "sqlalche.me" not in message
    database.close()


def test_a_read_only_postgresql_role_browses_and_its_writes_are_one_line(pg_server, synthetic_world):
    """A teammate given a login that may only SELECT (a read-only role) opens the database; a
    write is the one-line `StorageError` `check_writable` promises (the studio then warns that
    edits will be refused), not psycopg's InsufficientPrivilege traceback."""
    import os

    from sqlalchemy.engine import make_url

    from storage import list_edits, record_edit

    url, role = pg_server.create_database(), f"langnav_reader_{os.getpid()}"
    owner = open_database(url)
    with owner.engine.begin() as connection:
        connection.exec_driver_sql(f"CREATE ROLE {role} LOGIN PASSWORD 'reader'")
        connection.exec_driver_sql(f"GRANT SELECT ON ALL TABLES IN SCHEMA public TO {role}")
    reader = open_database(make_url(url).set(username=role, password="reader").render_as_string(hide_password=False))
    try:
        assert list_edits(reader) == []
        with pytest.raises(StorageError, match=r": cannot write to the database \(permission denied for table storage_meta\); "
                                               r"nothing was saved$"):
            reader.check_writable()
        with pytest.raises(StorageError, match=r"cannot write to the database \(permission denied for table \w+\)"):
            record_edit(reader, synthetic_world.dataset(), "synth01", "a", 12, "a dining table", scope="correction",
                        author="ann")
    finally:
        reader.close()
        with owner.engine.begin() as connection:
            connection.exec_driver_sql(f"DROP OWNED BY {role}")
            connection.exec_driver_sql(f"DROP ROLE {role}")
        owner.close()

def test_a_sqlite_uri_opens_read_only_and_its_writes_are_one_line(tmp_path):
    """``sqlite:///file:PATH?mode=ro&uri=true`` (SQLite's own read-only form) is a database path
    like any other: its folder is checked as the file's, and a write names the database."""
    path = tmp_path / "studio.db"
    open_database(f"sqlite:///{path}").close()
    url = f"sqlite:///file:{path}?mode=ro&uri=true"
    database = open_database(url, migrate=False, must_exist=True)
    with pytest.raises(StorageError, match=r"cannot write to the database \(attempt to write a readonly database\)"):
        database.check_writable()
    database.close()
    with pytest.raises(StorageError, match=r"no database there \(.*typo\.db does not exist"):
        open_database(f"sqlite:///file:{tmp_path / 'typo.db'}?mode=ro&uri=true", must_exist=True)


def test_the_alembic_command_line_works_on_the_database_its_x_url_names(tmp_path, monkeypatch):
    """storage/migrations/alembic.ini documents ``-x url=...``; it must reach that database, not
    a scratch.db made in the working directory."""
    from alembic.config import main as alembic_main

    target = tmp_path / "target.db"
    open_database(f"sqlite:///{target}").close()
    workdir = tmp_path / "cwd"
    workdir.mkdir()
    monkeypatch.chdir(workdir)
    ini = str(Path(storage.__file__).parent / "migrations" / "alembic.ini")
    alembic_main(argv=["-c", ini, "-x", f"url=sqlite:///{target}", "downgrade", "0003_item_author"])
    assert not (workdir / "scratch.db").exists()
    database = open_database(f"sqlite:///{target}", migrate=False)
    assert current_revision(database) == "0003_item_author"
    database.close()
    alembic_main(argv=["-c", ini, "-x", f"url=sqlite:///{target}", "upgrade", "head"])
    database = open_database(f"sqlite:///{target}", migrate=False)
    assert current_revision(database) == head_revision()
    database.close()


def test_upgrading_a_populated_database_gives_earlier_sweeps_an_empty_config(recorded):
    """0006 adds ``sweep_reports.config`` (how a sweep re-decided): a sweep stored before it keeps
    its rows and reads back with ``{}``; one stored after keeps what it was given."""
    from storage import record_sweep, sweep_reports

    db, _, run_id = recorded
    earlier = record_sweep(db, run_id, ["drop-details"], {"all": {"episodes": 1}}, [{"instr_id": "x"}])
    _downgrade_then_upgrade(db, "0005_model_revision_digest")
    later = record_sweep(db, run_id, ["truncate"], {"all": {"episodes": 2}}, [], {"model": "/m", "dtype": "bfloat16"})
    stored = {s.id: s for s in sweep_reports(db, run_id)}
    assert stored[earlier].config == {} and stored[earlier].rules == ("drop-details",)
    assert stored[earlier].episodes == ({"instr_id": "x"},)
    assert stored[later].config == {"model": "/m", "dtype": "bfloat16"}


def test_a_database_at_0006_opened_again_gets_the_edit_logs_dataset_index_and_keeps_its_events(recorded):
    """0007 adds ``ix_caption_edits_dataset_id`` (dataset, id: what `storage.chains.ChainLog`
    counts a dataset's events by); going back to 0006 drops it and keeps the events, and `open_database` on that
    database (what every command does) upgrades it to the head with the index and the same events."""
    from alembic import command

    from storage import record_edit
    from storage.browse import rows_key
    from storage.database import alembic_config

    db, dataset, run_id = recorded
    edit = record_edit(db, dataset, "synth01", "a", 12, "a wooden table", scope="correction", author="ann")
    key = rows_key(db, run_id)

    def indexes(database) -> set[str]:
        return {index["name"] for index in inspect(database.engine).get_indexes("caption_edits")}

    assert "ix_caption_edits_dataset_id" in indexes(db)
    config = alembic_config(db)
    with db.engine.execution_options(langnav_write=True).begin() as connection:
        config.attributes["connection"] = connection
        command.downgrade(config, "0006_sweep_config")
    assert current_revision(db) == "0006_sweep_config" and "ix_caption_edits_dataset_id" not in indexes(db)
    url = db.engine.url.render_as_string(hide_password=False)
    reopened = open_database(url)
    try:
        assert current_revision(reopened) == head_revision() and "ix_caption_edits_dataset_id" in indexes(reopened)
        assert rows_key(reopened, run_id) == key and key[2:4] == (1, edit.id)
    finally:
        reopened.close()
