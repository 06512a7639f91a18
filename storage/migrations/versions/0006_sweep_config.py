"""A stored sweep keeps how it re-decided (``sweep_reports.config``: the model, adapter and
precision that made its "after", whether it re-rolled, its limit and step cap), as a blame report
always has; a sweep stored before gets ``{}`` (made with its run's model, as saved: the only way
the studio and ``langnav sweep`` then had unless told otherwise, and not recorded when told).

Revision ID: 0006_sweep_config
Revises: 0005_model_revision_digest
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision = "0006_sweep_config"
down_revision = "0005_model_revision_digest"
branch_labels = None
depends_on = None


def upgrade() -> None:
    json_type = sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql")
    with op.batch_alter_table("sweep_reports", schema=None) as batch_op:
        batch_op.add_column(sa.Column("config", json_type, nullable=False, server_default=sa.text("'{}'")))


def downgrade() -> None:
    with op.batch_alter_table("sweep_reports", schema=None) as batch_op:
        batch_op.drop_column("config")
