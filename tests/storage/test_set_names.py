"""Correction-set names that differ only in case or in Unicode normalisation: distinct sets on
SQLite and PostgreSQL alike, found by their exact name, and listed (the Corrections tab's set
choices, the edit log's "in sets" column) in the same code-point order on both, also on a
PostgreSQL database whose collation is ICU's en-US rather than the test server's C."""

from __future__ import annotations

import pytest

from storage import add_items, create_set, open_database, record_edit, set_items
from storage.browse import set_names
from storage.corrections import SetExistsError, memberships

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


def test_names_differing_in_case_or_normalisation_are_distinct_and_sorted_by_code_point(any_db):
    for name in NAMES:
        create_set(any_db, name, "ann")
    assert set_names(any_db) == sorted(NAMES) == ["A", "B", "Zed", "a", "b", "cafe\u0301", "caf\u00e9"]
    for name in NAMES:
        with pytest.raises(SetExistsError):
            create_set(any_db, name, "bob")


def test_the_edit_logs_sets_column_lists_them_in_the_same_order(recorded):
    db, dataset, _ = recorded
    edit = record_edit(db, dataset, "synth01", "a", 12, "a table", scope="correction", author="ann")
    for name in NAMES:
        create_set(db, name, "ann")
        add_items(db, name, [edit.id])
    assert [name for name, _, _ in memberships(db, [edit.id])[edit.id]] == sorted(NAMES)
    assert [i.edit.id for i in set_items(db, "cafe\u0301")] == [edit.id]
