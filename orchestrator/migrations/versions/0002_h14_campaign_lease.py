"""Campaign leases (one running process per campaign) and campaign provenance.

Revision ID: 0002_campaign_lease
Revises: 0001_initial
Create Date: 2026-12-16 16:00:00

Only new tables: a database at 0001 stays readable, unchanged, by read-only commands.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002_campaign_lease"
down_revision = "0001_initial"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "campaign_leases",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("scope", sa.String(length=200), nullable=False),
        sa.Column("owner", sa.Text(), nullable=False),
        sa.Column("host", sa.String(length=255), nullable=False),
        sa.Column("pid", sa.Integer(), nullable=False),
        sa.Column("token", sa.Integer(), nullable=False),
        sa.Column("grace_seconds", sa.Float(), nullable=False),
        sa.Column("acquired_at", sa.DateTime(), nullable=False),
        sa.Column("heartbeat_at", sa.DateTime(), nullable=False),
        sa.Column("expires_at", sa.DateTime(), nullable=False),
        sa.Column("released_at", sa.DateTime(), nullable=True),
        sa.ForeignKeyConstraint(["campaign_id"], ["campaigns.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("campaign_id", "scope", name="uq_lease_scope"),
    )
    with op.batch_alter_table("campaign_leases", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_campaign_leases_campaign_id"), ["campaign_id"], unique=False
        )
    op.create_table(
        "campaign_provenance",
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("source_dir", sa.Text(), nullable=True),
        sa.Column("estimator_hash", sa.String(length=64), nullable=True),
        sa.ForeignKeyConstraint(["campaign_id"], ["campaigns.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("campaign_id"),
    )


def downgrade() -> None:
    op.drop_table("campaign_provenance")
    with op.batch_alter_table("campaign_leases", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_campaign_leases_campaign_id"))
    op.drop_table("campaign_leases")
