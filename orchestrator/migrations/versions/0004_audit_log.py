"""The audit log: every exclude, include, note and import (and, later, enqueue/approve).

Revision ID: 0004_audit_log
Revises: 0003_trial_leases_multi_worker
Create Date: 2027-01-12 10:00:00

One new table, as in 0002 and 0003: a database at 0003 stays readable, unchanged, by the
read-only commands (they see no exclusions and no notes). Plain DDL that SQLite and
PostgreSQL both run.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004_audit_log"
down_revision = "0003_trial_leases_multi_worker"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "audit_log",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("at", sa.DateTime(), nullable=False),
        sa.Column("user", sa.String(length=200), nullable=False),
        sa.Column("host", sa.String(length=255), nullable=False),
        sa.Column("action", sa.String(length=40), nullable=False),
        sa.Column("trial_index", sa.Integer(), nullable=True),
        sa.Column("detail", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(["campaign_id"], ["campaigns.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index(op.f("ix_audit_log_campaign_id"), "audit_log", ["campaign_id"], unique=False)


def downgrade() -> None:
    op.drop_index(op.f("ix_audit_log_campaign_id"), table_name="audit_log")
    op.drop_table("audit_log")
