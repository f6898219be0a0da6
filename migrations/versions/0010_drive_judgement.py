"""drive_judgement, single_judgement: the detector's state after each judged drive (a vehicle's
chain) and after each drive alone, per calibration and settings

A vehicle's status was the detector run again over every track since the calibration on every
view; it is now the last row of a chain that the worker extends when a drive is processed and
re-folds when the drives, the calibration or the settings change. The drive tables and the
fleet comparison read each drive's own verdict from single_judgement the same way. Nothing is
filled in here: the first view of a vehicle finds its judgement missing and asks the worker.

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-18 15:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0010"
down_revision = "0009"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "drive_judgement",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("vehicle_id", sa.Integer(), nullable=False),
        sa.Column("calibration_id", sa.Integer(), nullable=False),
        sa.Column("settings_key", sa.String(length=40), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("drive_id", sa.Integer(), nullable=False),
        sa.Column("drive_generation", sa.Integer(), nullable=False),
        sa.Column("prefix_digest", sa.String(length=32), nullable=False),
        sa.Column("state", sa.LargeBinary(), nullable=False),
        sa.Column("judged_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["calibration_id"],
            ["calibration.id"],
            name=op.f("fk_drive_judgement_calibration_id_calibration"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["drive_id"],
            ["drive.id"],
            name=op.f("fk_drive_judgement_drive_id_drive"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["vehicle_id"],
            ["vehicle.id"],
            name=op.f("fk_drive_judgement_vehicle_id_vehicle"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_drive_judgement")),
        sa.UniqueConstraint(
            "calibration_id",
            "settings_key",
            "position",
            name=op.f("uq_drive_judgement_calibration_id_settings_key_position"),
        ),
        sqlite_autoincrement=True,
    )
    op.create_index(
        op.f("ix_drive_judgement_vehicle_id"), "drive_judgement", ["vehicle_id"], unique=False
    )
    op.create_index(
        op.f("ix_drive_judgement_drive_id"), "drive_judgement", ["drive_id"], unique=False
    )
    op.create_table(
        "single_judgement",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("vehicle_id", sa.Integer(), nullable=False),
        sa.Column("calibration_id", sa.Integer(), nullable=False),
        sa.Column("settings_key", sa.String(length=40), nullable=False),
        sa.Column("drive_id", sa.Integer(), nullable=False),
        sa.Column("drive_generation", sa.Integer(), nullable=False),
        sa.Column("deviation_hz", sa.JSON(), nullable=False),
        sa.Column("state", sa.LargeBinary(), nullable=False),
        sa.Column("judged_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["calibration_id"],
            ["calibration.id"],
            name=op.f("fk_single_judgement_calibration_id_calibration"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["drive_id"],
            ["drive.id"],
            name=op.f("fk_single_judgement_drive_id_drive"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["vehicle_id"],
            ["vehicle.id"],
            name=op.f("fk_single_judgement_vehicle_id_vehicle"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_single_judgement")),
        sa.UniqueConstraint(
            "drive_id",
            "calibration_id",
            "settings_key",
            name=op.f("uq_single_judgement_drive_id_calibration_id_settings_key"),
        ),
        sqlite_autoincrement=True,
    )
    op.create_index(
        op.f("ix_single_judgement_vehicle_id"), "single_judgement", ["vehicle_id"], unique=False
    )


def downgrade() -> None:
    op.drop_index(op.f("ix_single_judgement_vehicle_id"), table_name="single_judgement")
    op.drop_table("single_judgement")
    op.drop_index(op.f("ix_drive_judgement_drive_id"), table_name="drive_judgement")
    op.drop_index(op.f("ix_drive_judgement_vehicle_id"), table_name="drive_judgement")
    op.drop_table("drive_judgement")
