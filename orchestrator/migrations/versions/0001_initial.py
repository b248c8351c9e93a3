"""Initial schema: campaigns, campaign_configs, trials, blobs, rescores.

Revision ID: 0001_initial
Revises: (none)
Create Date: 2026-12-12 07:17:37.006709
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001_initial"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "campaigns",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("yaml_text", sa.Text(), nullable=False),
        sa.Column("config_hash", sa.String(length=64), nullable=False),
        sa.Column("software_version", sa.String(length=64), nullable=False),
        sa.Column("status", sa.String(length=20), nullable=False),
        sa.Column("status_reason", sa.Text(), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("updated_at", sa.DateTime(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("name"),
    )
    op.create_table(
        "campaign_configs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("yaml_text", sa.Text(), nullable=False),
        sa.Column("config_hash", sa.String(length=64), nullable=False),
        sa.Column("software_version", sa.String(length=64), nullable=False),
        sa.Column("reason", sa.String(length=200), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(["campaign_id"], ["campaigns.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("campaign_configs", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_campaign_configs_campaign_id"), ["campaign_id"], unique=False
        )

    op.create_table(
        "trials",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("index", sa.Integer(), nullable=False),
        sa.Column("attempt", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(length=20), nullable=False),
        sa.Column("reason", sa.Text(), nullable=True),
        sa.Column("frequency_hz", sa.Float(), nullable=False),
        sa.Column("amplitude_deg", sa.Float(), nullable=False),
        sa.Column("ratio", sa.Float(), nullable=True),
        sa.Column("offset_deg", sa.Float(), nullable=False),
        sa.Column("objective", sa.Float(), nullable=True),
        sa.Column("twi", sa.Float(), nullable=True),
        sa.Column("tip_deflection_rad", sa.Float(), nullable=True),
        sa.Column("thrust_mean_n", sa.Float(), nullable=True),
        sa.Column("thrust_std_n", sa.Float(), nullable=True),
        sa.Column("scores_json", sa.Text(), nullable=True),
        sa.Column("truth_twi", sa.Float(), nullable=True),
        sa.Column("truth_tip_deflection_rad", sa.Float(), nullable=True),
        sa.Column("truth_thrust_mean_n", sa.Float(), nullable=True),
        sa.Column("started_at", sa.DateTime(), nullable=True),
        sa.Column("finished_at", sa.DateTime(), nullable=True),
        sa.Column("duration_seconds", sa.Float(), nullable=True),
        sa.Column("wall_seconds", sa.Float(), nullable=True),
        sa.Column("proposal_phase", sa.String(length=40), nullable=True),
        sa.Column("acquisition_value", sa.Float(), nullable=True),
        sa.Column("posterior_mean", sa.Float(), nullable=True),
        sa.Column("posterior_std", sa.Float(), nullable=True),
        sa.Column("overexploit_retries", sa.Integer(), nullable=True),
        sa.Column("fit_seconds", sa.Float(), nullable=True),
        sa.Column("generation_seconds", sa.Float(), nullable=True),
        sa.Column("proposal_json", sa.Text(), nullable=True),
        sa.Column("estimator_hash", sa.String(length=64), nullable=True),
        sa.Column("recording_json", sa.Text(), nullable=True),
        sa.Column("frames_expected", sa.Integer(), nullable=True),
        sa.Column("frames_received", sa.Integer(), nullable=True),
        sa.Column("frames_dropped", sa.Integer(), nullable=True),
        sa.Column("crc_errors", sa.Integer(), nullable=True),
        sa.Column("resyncs", sa.Integer(), nullable=True),
        sa.Column("stalls", sa.Integer(), nullable=True),
        sa.Column("reconnects", sa.Integer(), nullable=True),
        sa.Column("servo_tracking_error_rad", sa.Float(), nullable=True),
        sa.Column("quality_valid", sa.Boolean(), nullable=True),
        sa.Column("quality_reasons", sa.Text(), nullable=True),
        sa.ForeignKeyConstraint(["campaign_id"], ["campaigns.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("campaign_id", "index", "attempt", name="uq_trial_attempt"),
    )
    with op.batch_alter_table("trials", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_trials_campaign_id"), ["campaign_id"], unique=False)
        batch_op.create_index(batch_op.f("ix_trials_status"), ["status"], unique=False)

    op.create_table(
        "blobs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("dtype", sa.String(length=40), nullable=False),
        sa.Column("shape", sa.String(length=200), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(["trial_id"], ["trials.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("trial_id", "name", name="uq_blob_name"),
    )
    with op.batch_alter_table("blobs", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_blobs_trial_id"), ["trial_id"], unique=False)

    op.create_table(
        "rescores",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("estimator_hash", sa.String(length=64), nullable=False),
        sa.Column("estimator_name", sa.Text(), nullable=False),
        sa.Column("objective", sa.Float(), nullable=True),
        sa.Column("twi", sa.Float(), nullable=True),
        sa.Column("tip_deflection_rad", sa.Float(), nullable=True),
        sa.Column("thrust_mean_n", sa.Float(), nullable=True),
        sa.Column("thrust_std_n", sa.Float(), nullable=True),
        sa.Column("scores_json", sa.Text(), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(["trial_id"], ["trials.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("trial_id", "estimator_hash", name="uq_rescore"),
    )
    with op.batch_alter_table("rescores", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_rescores_trial_id"), ["trial_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("rescores", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_rescores_trial_id"))

    op.drop_table("rescores")
    with op.batch_alter_table("blobs", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_blobs_trial_id"))

    op.drop_table("blobs")
    with op.batch_alter_table("trials", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_trials_status"))
        batch_op.drop_index(batch_op.f("ix_trials_campaign_id"))

    op.drop_table("trials")
    with op.batch_alter_table("campaign_configs", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_campaign_configs_campaign_id"))

    op.drop_table("campaign_configs")
    op.drop_table("campaigns")
