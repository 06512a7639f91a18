"""Alembic environment: runs on the connection `storage.database.upgrade` hands over, or on
the ``-x url=...`` database (else ``sqlalchemy.url``) when invoked from the ``alembic`` command line
(``alembic -c storage/migrations/alembic.ini -x url=sqlite:///path.db ...``)."""

from __future__ import annotations

from alembic import context

from storage.schema import Base

config = context.config
target_metadata = Base.metadata


def _run(connection) -> None:
    context.configure(
        connection=connection, target_metadata=target_metadata,
        render_as_batch=connection.dialect.name == "sqlite",  # SQLite ALTERs go through table copies
        compare_type=True,
    )
    with context.begin_transaction():
        context.run_migrations()


def _url() -> str:
    """The database of a command-line run: ``-x url=...`` (as alembic.ini documents), else ``sqlalchemy.url``."""
    return context.get_x_argument(as_dictionary=True).get("url") or config.get_main_option("sqlalchemy.url")


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    from storage.database import make_engine

    engine = make_engine(_url())
    with engine.execution_options(langnav_write=True).begin() as connection:
        _run(connection)
    engine.dispose()


if context.is_offline_mode():
    context.configure(url=_url(), target_metadata=target_metadata, literal_binds=True)
    with context.begin_transaction():
        context.run_migrations()
else:
    run_migrations_online()
