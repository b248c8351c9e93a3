"""The researcher in the loop: enqueued settings and proposals waiting for approval.

Revision ID: 0005_researcher_queue_approvals
Revises: 0004_audit_log
Create Date: 2026-12-23 18:00:00

Only new tables, as in 0002 to 0004: a database at 0004 stays readable, unchanged, by
read-only commands.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005_researcher_queue_approvals"
down_revision = "0004_audit_log"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "queued_settings",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("frequency_hz", sa.Float(), nullable=False),
        sa.Column("amplitude_deg", sa.Float(), nullable=False),
        sa.Column("note", sa.Text(), nullable=True),
        sa.Column("enqueued_at", sa.DateTime(), nullable=False),
        sa.Column("enqueued_by", sa.String(length=255), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=True),
        sa.Column("taken_at", sa.DateTime(), nullable=True),
        sa.ForeignKeyConstraint(["campaign_id"], ["campaigns.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["trial_id"], ["trials.id"], ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index(
        op.f("ix_queued_settings_campaign_id"), "queued_settings", ["campaign_id"], unique=False
    )
    op.create_table(
        "trial_approvals",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("index", sa.Integer(), nullable=False),
        sa.Column("frequency_hz", sa.Float(), nullable=False),
        sa.Column("amplitude_deg", sa.Float(), nullable=False),
        sa.Column("worker", sa.String(length=200), nullable=True),
        sa.Column("state", sa.String(length=16), nullable=False),
        sa.Column("reason", sa.Text(), nullable=True),
        sa.Column("requested_at", sa.DateTime(), nullable=False),
        sa.Column("decided_at", sa.DateTime(), nullable=True),
        sa.Column("decided_by", sa.String(length=255), nullable=True),
        sa.ForeignKeyConstraint(["campaign_id"], ["campaigns.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["trial_id"], ["trials.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("trial_id"),
    )
    op.create_index(
        op.f("ix_trial_approvals_campaign_id"), "trial_approvals", ["campaign_id"], unique=False
    )


def downgrade() -> None:
    op.drop_index(op.f("ix_trial_approvals_campaign_id"), table_name="trial_approvals")
    op.drop_table("trial_approvals")
    op.drop_index(op.f("ix_queued_settings_campaign_id"), table_name="queued_settings")
    op.drop_table("queued_settings")
