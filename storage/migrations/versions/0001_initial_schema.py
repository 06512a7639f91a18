"""Initial schema: datasets, models, runs, episode results, step decisions, append-only caption
edits, counterfactual results, correction sets and items, storage meta.

Revision ID: 0001_initial_schema
Revises: 
Create Date: 2026-12-13 01:53:18.049761
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision = '0001_initial_schema'
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('correction_sets',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('author', sa.String(length=200), nullable=False),
    sa.Column('notes', sa.Text(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('name')
    )
    op.create_table('datasets',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('path', sa.Text(), nullable=False),
    sa.Column('kind', sa.String(length=16), nullable=False),
    sa.Column('fingerprint', sa.String(length=64), nullable=False),
    sa.Column('captions_fingerprint', sa.String(length=64), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.CheckConstraint("kind IN ('real', 'embedded')", name='ck_datasets_kind'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('fingerprint')
    )
    op.create_table('models',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('path', sa.Text(), nullable=False),
    sa.Column('adapter', sa.Text(), nullable=False),
    sa.Column('revision', sa.String(length=64), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('path', 'adapter', 'revision', name='uq_models_identity')
    )
    op.create_table('storage_meta',
    sa.Column('key', sa.String(length=64), nullable=False),
    sa.Column('value', sa.Text(), nullable=False),
    sa.PrimaryKeyConstraint('key')
    )
    op.create_table('runs',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('dataset_id', sa.Integer(), nullable=False),
    sa.Column('model_id', sa.Integer(), nullable=False),
    sa.Column('split', sa.String(length=64), nullable=False),
    sa.Column('decode', sa.String(length=32), nullable=False),
    sa.Column('template_revision', sa.String(length=64), nullable=False),
    sa.Column('config', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.Column('metrics', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['dataset_id'], ['datasets.id'], ),
    sa.ForeignKeyConstraint(['model_id'], ['models.id'], ),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_runs_dataset_id'), ['dataset_id'], unique=False)
        batch_op.create_index(batch_op.f('ix_runs_model_id'), ['model_id'], unique=False)

    op.create_table('episode_results',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('instr_id', sa.String(length=64), nullable=False),
    sa.Column('scan', sa.String(length=128), nullable=False),
    sa.Column('trajectory', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.Column('ne', sa.Float(), nullable=False),
    sa.Column('success', sa.Boolean(), nullable=False),
    sa.Column('oracle_success', sa.Boolean(), nullable=False),
    sa.Column('spl', sa.Float(), nullable=False),
    sa.Column('tl', sa.Float(), nullable=False),
    sa.Column('ndtw', sa.Float(), nullable=False),
    sa.Column('sdtw', sa.Float(), nullable=False),
    sa.Column('first_wrong_step', sa.Integer(), nullable=True),
    sa.Column('n_steps', sa.Integer(), nullable=False),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('run_id', 'instr_id', name='uq_episode_results_run_instr')
    )
    with op.batch_alter_table('episode_results', schema=None) as batch_op:
        batch_op.create_index('ix_episode_results_run_success_scan', ['run_id', 'success', 'scan'], unique=False)

    op.create_table('step_decisions',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('episode_id', sa.Integer(), nullable=False),
    sa.Column('step', sa.Integer(), nullable=False),
    sa.Column('viewpoint', sa.String(length=128), nullable=False),
    sa.Column('view', sa.Integer(), nullable=False),
    sa.Column('candidates', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.Column('probabilities', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('generated_text', sa.Text(), nullable=True),
    sa.Column('choice', sa.Integer(), nullable=True),
    sa.Column('teacher_choice', sa.Integer(), nullable=True),
    sa.Column('answer', sa.Text(), nullable=False),
    sa.Column('prompt_hash', sa.String(length=64), nullable=False),
    sa.Column('details', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.ForeignKeyConstraint(['episode_id'], ['episode_results.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('episode_id', 'step', name='uq_step_decisions_episode_step')
    )
    op.create_table('caption_edits',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('dataset_id', sa.Integer(), nullable=False),
    sa.Column('scan', sa.String(length=128), nullable=False),
    sa.Column('viewpoint', sa.String(length=128), nullable=False),
    sa.Column('view', sa.Integer(), nullable=False),
    sa.Column('scope', sa.String(length=16), nullable=False),
    sa.Column('chain', sa.String(length=64), nullable=False),
    sa.Column('action', sa.String(length=8), nullable=False),
    sa.Column('old_text', sa.Text(), nullable=False),
    sa.Column('new_text', sa.Text(), nullable=False),
    sa.Column('author', sa.String(length=200), nullable=False),
    sa.Column('reason', sa.String(length=200), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('parent_id', sa.Integer(), nullable=True),
    sa.Column('decision_id', sa.Integer(), nullable=True),
    sa.Column('origin', sa.String(length=100), nullable=True),
    sa.CheckConstraint("action IN ('edit', 'undo')", name='ck_caption_edits_action'),
    sa.CheckConstraint("scope IN ('probe', 'correction')", name='ck_caption_edits_scope'),
    sa.ForeignKeyConstraint(['dataset_id'], ['datasets.id'], ),
    sa.ForeignKeyConstraint(['decision_id'], ['step_decisions.id'], ),
    sa.ForeignKeyConstraint(['parent_id'], ['caption_edits.id'], ),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('caption_edits', schema=None) as batch_op:
        batch_op.create_index('ix_caption_edits_author_id', ['author', 'id'], unique=False)
        batch_op.create_index('ix_caption_edits_decision', ['decision_id'], unique=False)
        batch_op.create_index('ix_caption_edits_view', ['dataset_id', 'scan', 'viewpoint', 'view'], unique=False)
        batch_op.create_index('uq_caption_edits_origin', ['origin'], unique=True, sqlite_where=sa.text('origin IS NOT NULL'), postgresql_where=sa.text('origin IS NOT NULL'))
        batch_op.create_index('uq_caption_edits_parent', ['parent_id'], unique=True, sqlite_where=sa.text('parent_id IS NOT NULL'), postgresql_where=sa.text('parent_id IS NOT NULL'))
        batch_op.create_index('uq_caption_edits_root', ['dataset_id', 'scan', 'viewpoint', 'view', 'chain'], unique=True, sqlite_where=sa.text('parent_id IS NULL'), postgresql_where=sa.text('parent_id IS NULL'))

    op.create_table('counterfactual_results',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('decision_id', sa.Integer(), nullable=False),
    sa.Column('choice', sa.Integer(), nullable=True),
    sa.Column('probabilities', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('details', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=False),
    sa.Column('flipped', sa.Boolean(), nullable=False),
    sa.Column('trajectory', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('metrics', sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), 'postgresql'), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['decision_id'], ['step_decisions.id'], ),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('counterfactual_results', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_counterfactual_results_decision_id'), ['decision_id'], unique=False)

    op.create_table('correction_items',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('set_id', sa.Integer(), nullable=False),
    sa.Column('edit_id', sa.Integer(), nullable=False),
    sa.Column('status', sa.String(length=16), nullable=False),
    sa.Column('review', sa.String(length=16), nullable=False),
    sa.Column('reviewer', sa.String(length=200), nullable=True),
    sa.Column('notes', sa.Text(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('updated_at', sa.DateTime(timezone=True), nullable=False),
    sa.CheckConstraint("review IN ('pending', 'accepted', 'rejected')", name='ck_correction_items_review'),
    sa.CheckConstraint("status IN ('draft', 'submitted', 'discarded')", name='ck_correction_items_status'),
    sa.ForeignKeyConstraint(['edit_id'], ['caption_edits.id'], ),
    sa.ForeignKeyConstraint(['set_id'], ['correction_sets.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('set_id', 'edit_id', name='uq_correction_items_set_edit')
    )
    with op.batch_alter_table('correction_items', schema=None) as batch_op:
        batch_op.create_index('ix_correction_items_edit', ['edit_id'], unique=False)
        batch_op.create_index('ix_correction_items_status_review_edit', ['status', 'review', 'edit_id'], unique=False)

    op.create_table('counterfactual_edits',
    sa.Column('counterfactual_id', sa.Integer(), nullable=False),
    sa.Column('edit_id', sa.Integer(), nullable=False),
    sa.ForeignKeyConstraint(['counterfactual_id'], ['counterfactual_results.id'], ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['edit_id'], ['caption_edits.id'], ),
    sa.PrimaryKeyConstraint('counterfactual_id', 'edit_id')
    )
    with op.batch_alter_table('counterfactual_edits', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_counterfactual_edits_edit_id'), ['edit_id'], unique=False)



def downgrade() -> None:
    with op.batch_alter_table('counterfactual_edits', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_counterfactual_edits_edit_id'))

    op.drop_table('counterfactual_edits')
    with op.batch_alter_table('correction_items', schema=None) as batch_op:
        batch_op.drop_index('ix_correction_items_status_review_edit')
        batch_op.drop_index('ix_correction_items_edit')

    op.drop_table('correction_items')
    with op.batch_alter_table('counterfactual_results', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_counterfactual_results_decision_id'))

    op.drop_table('counterfactual_results')
    with op.batch_alter_table('caption_edits', schema=None) as batch_op:
        batch_op.drop_index('uq_caption_edits_root', sqlite_where=sa.text('parent_id IS NULL'), postgresql_where=sa.text('parent_id IS NULL'))
        batch_op.drop_index('uq_caption_edits_parent', sqlite_where=sa.text('parent_id IS NOT NULL'), postgresql_where=sa.text('parent_id IS NOT NULL'))
        batch_op.drop_index('uq_caption_edits_origin', sqlite_where=sa.text('origin IS NOT NULL'), postgresql_where=sa.text('origin IS NOT NULL'))
        batch_op.drop_index('ix_caption_edits_view')
        batch_op.drop_index('ix_caption_edits_decision')
        batch_op.drop_index('ix_caption_edits_author_id')

    op.drop_table('caption_edits')
    op.drop_table('step_decisions')
    with op.batch_alter_table('episode_results', schema=None) as batch_op:
        batch_op.drop_index('ix_episode_results_run_success_scan')

    op.drop_table('episode_results')
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_runs_model_id'))
        batch_op.drop_index(batch_op.f('ix_runs_dataset_id'))

    op.drop_table('runs')
    op.drop_table('storage_meta')
    op.drop_table('models')
    op.drop_table('datasets')
    op.drop_table('correction_sets')
