"""A model's revision holds a ``sha256:`` digest of its weights' whole content (71 characters;
`core.policy.weights_identity.weights_digest`), which runs are matched by wherever the model was
loaded from: ``models.revision`` widens from 64 to 128 characters. Existing rows keep their
(sampled-fingerprint) revisions.

Revision ID: 0005_model_revision_digest
Revises: 0004_review_events
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005_model_revision_digest"
down_revision = "0004_review_events"
branch_labels = None
depends_on = None


def _enforces_lengths() -> bool:
    """SQLite stores any length in a VARCHAR column (type affinity TEXT), so its declared type is
    left alone there (a batch rebuild of ``models`` would drop a table the runs refer to)."""
    return op.get_bind().dialect.name != "sqlite"


def upgrade() -> None:
    if _enforces_lengths():
        op.alter_column("models", "revision", existing_type=sa.String(length=64), type_=sa.String(length=128),
                        existing_nullable=False)


def downgrade() -> None:
    if _enforces_lengths():
        longer = op.get_bind().execute(sa.text("SELECT id FROM models WHERE length(revision) > 64 ORDER BY id")).scalars().all()
        if longer:  # the model rows themselves hold the revisions: deleting their runs alone does not let this through
            ids = ", ".join(str(i) for i in longer)
            raise RuntimeError(f"models.revision: {len(longer)} model row(s) have a revision longer than 64 characters (a "
                               "sha256: weights digest), which revision 0004 cannot hold; delete those models (ids "
                               f"{ids}) and their runs first: DELETE FROM runs WHERE model_id IN ({ids}); "
                               f"DELETE FROM models WHERE id IN ({ids})")
        op.alter_column("models", "revision", existing_type=sa.String(length=128), type_=sa.String(length=64),
                        existing_nullable=False)
