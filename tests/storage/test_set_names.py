"""Correction-set names that differ only in case or in Unicode normalisation: a new name whose
NFC form is an existing set's is refused (naming that set), and such sets already in a database
(made before the check) are distinct sets on
SQLite and PostgreSQL alike, found by their exact name, and listed (the Corrections tab's set
choices, the edit log's "in sets" column) in the same code-point order on both, also on a
PostgreSQL database whose collation is ICU's en-US rather than the test server's C."""

from __future__ import annotations

import threading
import time
import unicodedata

import pytest
from sqlalchemy import insert

from core.errors import DataError
from storage import add_items, create_set, open_database, record_edit, set_items
from storage.browse import set_names
from storage.corrections import SetExistsError, ensure_set, ensure_set_in, memberships
from storage.export import export_set
from storage.ingest import import_records
from storage.schema import CorrectionSetRow

NAMES = ["b", "B", "a", "A", "caf\u00e9", "cafe\u0301", "Zed"]  # é composed, then e + combining acute


@pytest.fixture(params=["sqlite", "postgresql", "postgresql-icu"])
def any_db(request, tmp_path):
    if request.param == "sqlite":
        database = open_database(f"sqlite:///{tmp_path / 'names.db'}")
    else:
        server = request.getfixturevalue("pg_server")
        url = server.create_database()
        if request.param == "postgresql-icu":
            import psycopg

            name = url.split("?")[0].split("/")[-1]
            with psycopg.connect(server.admin_url, autocommit=True) as connection:
                connection.execute(f'DROP DATABASE "{name}"')
                connection.execute(f"""CREATE DATABASE "{name}" TEMPLATE template0 LOCALE_PROVIDER icu ICU_LOCALE 'en-US' LOCALE 'C'""")
        database = open_database(url)
    yield database
    database.close()


def _old_set(db, name: str) -> None:
    """Set ``name`` inserted as a database made before names were checked for their NFC form holds it."""
    db.write(lambda session: session.execute(insert(CorrectionSetRow).values(name=name, author="ann", notes="")))


def _made(db, names) -> None:
    """``names`` as sets: each by `create_set`, but one reading as an earlier one (its NFC form) as an old database has it."""
    for name in names:
        if unicodedata.normalize("NFC", name) in {unicodedata.normalize("NFC", n) for n in set_names(db)}:
            _old_set(db, name)
        else:
            create_set(db, name, "ann")


def test_names_differing_in_case_or_normalisation_are_distinct_and_sorted_by_code_point(any_db):
    _made(any_db, NAMES)
    assert set_names(any_db) == sorted(NAMES) == ["A", "B", "Zed", "a", "b", "cafe\u0301", "caf\u00e9"]
    for name in NAMES:
        with pytest.raises(SetExistsError):
            create_set(any_db, name, "bob")


def test_the_edit_logs_sets_column_lists_them_in_the_same_order(recorded):
    db, dataset, _ = recorded
    edit = record_edit(db, dataset, "synth01", "a", 12, "a table", scope="correction", author="ann")
    _made(db, NAMES)
    for name in NAMES:
        add_items(db, name, [edit.id])
    assert [name for name, _, _ in memberships(db, [edit.id])[edit.id]] == sorted(NAMES)
    assert [i.edit.id for i in set_items(db, "cafe\u0301")] == [edit.id]


@pytest.mark.parametrize("first, second", [("caf\u00e9", "cafe\u0301"), ("cafe\u0301", "caf\u00e9"), ("\u212a", "K")])
def test_a_new_name_reading_as_an_existing_sets_is_refused_naming_it(any_db, first, second):
    create_set(any_db, first, "ann")
    for make in (create_set, ensure_set):
        with pytest.raises(SetExistsError) as refused:
            make(any_db, second, "bob")
        assert repr(second) in str(refused.value) and repr(first) in str(refused.value), str(refused.value)
    assert set_names(any_db) == [first]
    create_set(any_db, "Caf\u00e9", "bob")  # another case is another name, as before
    assert ensure_set(any_db, first, "bob").name == first  # the exact name is the set itself


def test_sets_an_old_database_holds_under_both_forms_stay_usable(any_db):
    create_set(any_db, "caf\u00e9", "ann")
    _old_set(any_db, "cafe\u0301")
    assert ensure_set(any_db, "cafe\u0301", "bob").name == "cafe\u0301"  # found, not refused
    assert set_names(any_db) == ["cafe\u0301", "caf\u00e9"]


def test_an_import_into_a_look_alike_of_a_set_held_is_refused(curated, tmp_path):
    db, _, _, _ = curated
    export_set(db, "fixes", tmp_path / "out")
    create_set(db, "caf\u00e9", "ann")
    with pytest.raises(DataError, match=r"a correction set named 'café' already exists") as refused:
        import_records(db, tmp_path / "out" / "records.jsonl", set_name="cafe\u0301")
    assert "records.jsonl" in str(refused.value) and "'cafe\u0301'" in str(refused.value)
    assert set_names(db) == ["caf\u00e9", "fixes"]  # nothing imported


def test_two_look_alike_names_created_at_once_on_postgresql_make_one_set(pg_server):
    """A second writer's check waits for the first's transaction (the sets table is locked): it
    then sees the set made and refuses its look-alike, where both used to pass unseen."""
    db = open_database(pg_server.create_database())
    inside, outcome = threading.Event(), {}

    def first(session):
        ensure_set_in(session, "caf\u00e9", "ann")
        inside.set()
        time.sleep(1.0)  # the second writer reaches its check meanwhile

    def second():
        inside.wait(10)
        try:
            create_set(db, "cafe\u0301", "bob")
            outcome["second"] = "made"
        except SetExistsError as exc:
            outcome["second"] = str(exc)

    thread = threading.Thread(target=second)
    thread.start()
    db.write(first)
    thread.join(30)
    assert "'caf\u00e9' already exists" in outcome["second"] and set_names(db) == ["caf\u00e9"]
    db.close()
