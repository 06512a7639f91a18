"""The edit log indexed by dataset and id (``ix_caption_edits_dataset_id``): the count a kept
fold of a dataset's caption chains checks itself by on every rebuild of Browse's rows
(`storage.chains.ChainLog`: the dataset's events at or below the newest id folded) walks this
narrow index instead of the table (PostgreSQL; about half the time at 100,000 edits), and the
events above that id are one range of it. Rows are unchanged.

Revision ID: 0007_edits_by_dataset
Revises: 0006_sweep_config
"""

from __future__ import annotations

from alembic import op

revision = "0007_edits_by_dataset"
down_revision = "0006_sweep_config"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("caption_edits", schema=None) as batch_op:
        batch_op.create_index("ix_caption_edits_dataset_id", ["dataset_id", "id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("caption_edits", schema=None) as batch_op:
        batch_op.drop_index("ix_caption_edits_dataset_id")
