"""Alembic migrations of the storage schema (applied by `storage.database.upgrade` on open)."""
