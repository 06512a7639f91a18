"""Named Alembic revisions, oldest first (``{number}_{name}.py``)."""
