"""Correction items carry their edit's author (copied; edits never change), indexed with status
and review, so the studio's curation filter (status/review/author) needs no join.

Revision ID: 0003_item_author
Revises: 0002_blame_and_sweep_results
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003_item_author"
down_revision = "0002_blame_and_sweep_results"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("correction_items", schema=None) as batch_op:
        batch_op.add_column(sa.Column("author", sa.String(length=200), nullable=True))
    op.execute("UPDATE correction_items SET author = (SELECT caption_edits.author FROM caption_edits "
               "WHERE caption_edits.id = correction_items.edit_id)")
    with op.batch_alter_table("correction_items", schema=None) as batch_op:
        batch_op.alter_column("author", existing_type=sa.String(length=200), nullable=False)
        batch_op.create_index("ix_correction_items_author_status_review_edit", ["author", "status", "review", "edit_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("correction_items", schema=None) as batch_op:
        batch_op.drop_index("ix_correction_items_author_status_review_edit")
        batch_op.drop_column("author")
