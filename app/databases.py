"""The ``--db`` flag: the database a command works on, opened with errors that name the flag."""

from __future__ import annotations

from typing import Any

from core.errors import ConfigError

DB_FLAG = "--db"


def open_db(url: str | None, **options: Any) -> Any:
    """`storage.open_database` (``options``: ``migrate``, ``must_exist``) of the ``--db`` URL; a URL
    it cannot use is a `ConfigError` naming ``--db``, not the library's "database URL"."""
    from storage.database import DatabaseUrlError, open_database

    try:
        return open_database(url, **options)
    except DatabaseUrlError as exc:
        raise ConfigError(DB_FLAG, exc.value, exc.expected) from None
