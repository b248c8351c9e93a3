"""The free robot's swimming speed: trials.swim_speed_m_s (issue 30).

Revision ID: 0006_trial_swim_speed
Revises: 0005_researcher_queue_approvals
Create Date: 2026-12-24 00:30:00

One nullable column (NULL for every tank trial). The model defers it, and reads load it only
from this revision on, so a database at 0005 or older is still read, unchanged, by the
read-only commands.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006_trial_swim_speed"
down_revision = "0005_researcher_queue_approvals"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("trials") as batch:
        batch.add_column(sa.Column("swim_speed_m_s", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("trials") as batch:
        batch.drop_column("swim_speed_m_s")
