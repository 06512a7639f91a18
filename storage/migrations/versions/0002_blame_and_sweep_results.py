"""Blame and sweep results of the counterfactual tools (storage/blames.py): blame_reports,
episode_blames, sweep_reports.

Revision ID: 0002_blame_and_sweep_results
Revises: 0001_initial_schema
Create Date: 2026-12-13 01:58:18.862130
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision = '0002_blame_and_sweep_results'
down_revision = '0001_initial_schema'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('blame_reports',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('config', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.Column('summary', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('blame_reports', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_blame_reports_run_id'), ['run_id'], unique=False)

    op.create_table('sweep_reports',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('rules', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.Column('slices', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.Column('episodes', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('sweep_reports', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_sweep_reports_run_id'), ['run_id'], unique=False)

    op.create_table('episode_blames',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('report_id', sa.Integer(), nullable=False),
    sa.Column('episode_id', sa.Integer(), nullable=False),
    sa.Column('decision_id', sa.Integer(), nullable=True),
    sa.Column('instr_id', sa.String(length=64), nullable=False),
    sa.Column('step', sa.Integer(), nullable=False),
    sa.Column('fixable', sa.Boolean(), nullable=False),
    sa.Column('rerollout_success', sa.Boolean(), nullable=False),
    sa.Column('blame_source', sa.String(length=16), nullable=False),
    sa.Column('result', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.ForeignKeyConstraint(['decision_id'], ['step_decisions.id'], ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['episode_id'], ['episode_results.id'], ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['report_id'], ['blame_reports.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('episode_blames', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_episode_blames_episode_id'), ['episode_id'], unique=False)
        batch_op.create_index(batch_op.f('ix_episode_blames_report_id'), ['report_id'], unique=False)



def downgrade() -> None:
    with op.batch_alter_table('episode_blames', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_episode_blames_report_id'))
        batch_op.drop_index(batch_op.f('ix_episode_blames_episode_id'))

    op.drop_table('episode_blames')
    with op.batch_alter_table('sweep_reports', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_sweep_reports_run_id'))

    op.drop_table('sweep_reports')
    with op.batch_alter_table('blame_reports', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_blame_reports_run_id'))

    op.drop_table('blame_reports')
