"""Review verdicts kept as append-only events (``review_events``): a verdict that replaces
another reviewer's no longer erases it. Existing verdicts become one event each, dated by their
item's last change.

Revision ID: 0004_review_events
Revises: 0003_item_author
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004_review_events"
down_revision = "0003_item_author"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table("review_events",
                    sa.Column("id", sa.Integer(), nullable=False),
                    sa.Column("item_id", sa.Integer(), nullable=False),
                    sa.Column("review", sa.String(length=16), nullable=False),
                    sa.Column("reviewer", sa.String(length=200), nullable=True),
                    sa.Column("notes", sa.Text(), nullable=False),
                    sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
                    sa.CheckConstraint("review IN ('pending', 'accepted', 'rejected')", name="ck_review_events_review"),
                    sa.ForeignKeyConstraint(["item_id"], ["correction_items.id"], ondelete="CASCADE"),
                    sa.PrimaryKeyConstraint("id"))
    with op.batch_alter_table("review_events", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_review_events_item_id"), ["item_id"], unique=False)
    op.execute("INSERT INTO review_events (item_id, review, reviewer, notes, created_at) "
               "SELECT id, review, reviewer, notes, updated_at FROM correction_items "
               "WHERE review <> 'pending' ORDER BY id")


def downgrade() -> None:
    with op.batch_alter_table("review_events", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_review_events_item_id"))
    op.drop_table("review_events")
