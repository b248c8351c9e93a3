"""Several workers on one campaign: the workers that joined it, and per-trial leases.

Revision ID: 0003_trial_leases_multi_worker
Revises: 0002_campaign_lease
Create Date: 2026-12-16 19:30:00

Only new tables, as in 0002: a database at 0002 stays readable, unchanged, by read-only
commands. Plain DDL that SQLite and PostgreSQL both run (no batch copy-and-move needed).
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003_trial_leases_multi_worker"
down_revision = "0002_campaign_lease"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "campaign_workers",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("host", sa.String(length=255), nullable=False),
        sa.Column("pid", sa.Integer(), nullable=False),
        sa.Column("token", sa.Integer(), nullable=False),
        sa.Column("rig", sa.Text(), nullable=True),
        sa.Column("rig_identity", sa.Text(), nullable=True),
        sa.Column("calibration_json", sa.Text(), nullable=True),
        sa.Column("estimator_hash", sa.String(length=64), nullable=True),
        sa.Column("grace_seconds", sa.Float(), nullable=False),
        sa.Column("started_at", sa.DateTime(), nullable=False),
        sa.Column("heartbeat_at", sa.DateTime(), nullable=False),
        sa.Column("expires_at", sa.DateTime(), nullable=False),
        sa.Column("stopped_at", sa.DateTime(), nullable=True),
        sa.ForeignKeyConstraint(["campaign_id"], ["campaigns.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("campaign_id", "name", name="uq_worker_name"),
    )
    op.create_index(
        op.f("ix_campaign_workers_campaign_id"), "campaign_workers", ["campaign_id"], unique=False
    )
    op.create_table(
        "trial_leases",
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("worker", sa.String(length=200), nullable=False),
        sa.Column("host", sa.String(length=255), nullable=False),
        sa.Column("pid", sa.Integer(), nullable=False),
        sa.Column("token", sa.Integer(), nullable=False),
        sa.Column("grace_seconds", sa.Float(), nullable=False),
        sa.Column("acquired_at", sa.DateTime(), nullable=False),
        sa.Column("heartbeat_at", sa.DateTime(), nullable=False),
        sa.Column("expires_at", sa.DateTime(), nullable=False),
        sa.Column("released_at", sa.DateTime(), nullable=True),
        sa.Column("rig", sa.Text(), nullable=True),
        sa.Column("rig_identity", sa.Text(), nullable=True),
        sa.Column("calibration_json", sa.Text(), nullable=True),
        sa.Column("estimator_hash", sa.String(length=64), nullable=True),
        sa.ForeignKeyConstraint(["campaign_id"], ["campaigns.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["trial_id"], ["trials.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("trial_id"),
    )
    op.create_index(
        op.f("ix_trial_leases_campaign_id"), "trial_leases", ["campaign_id"], unique=False
    )


def downgrade() -> None:
    op.drop_index(op.f("ix_trial_leases_campaign_id"), table_name="trial_leases")
    op.drop_table("trial_leases")
    op.drop_index(op.f("ix_campaign_workers_campaign_id"), table_name="campaign_workers")
    op.drop_table("campaign_workers")
