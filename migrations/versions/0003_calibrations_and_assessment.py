"""calibrations and their activations; rolling radius; spec warnings; ids never reused

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13 16:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

# Tables whose ids others refer to get AUTOINCREMENT, so SQLite never hands a deleted id out
# again (a calibration names its drives; without it a new drive could take a deleted one's id).
NEVER_REUSED = ("vehicle", "drive", "drive_wheel")
# SQLite reads a row's columns in order, walking the overflow pages of every blob before the
# column it wants: with the megabytes of raw events first, listing drives read them all. The
# small columns go first, the blobs last (the biggest at the very end).
DRIVE_WHEEL_ORDER = (
    "id",
    "drive_id",
    "wheel",
    "events",
    "raw_kind",
    "valid_fraction",
    "resonance_hz_mean",
    "resonance_hz_std",
    "dropped",
    "error",
    "pattern_teeth",
    "line_estimates",
    "results",
    "uniform",
    "raw",
)


def upgrade() -> None:
    op.create_table(
        "calibration",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("vehicle_id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("note", sa.Text(), nullable=True),
        sa.Column("drive_ids", sa.JSON(), nullable=False),
        sa.Column("sources", sa.JSON(), nullable=False),
        sa.Column("teeth", sa.Integer(), nullable=False),
        sa.Column("clock_period_s", sa.Float(), nullable=False),
        sa.Column("rolling_radius_m", sa.Float(), nullable=False),
        sa.Column("pipeline_version", sa.String(length=20), nullable=False),
        sa.Column("nominal", sa.JSON(), nullable=False),
        sa.Column("tooth_errors", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["vehicle_id"],
            ["vehicle.id"],
            name=op.f("fk_calibration_vehicle_id_vehicle"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_calibration")),
        sqlite_autoincrement=True,
    )
    with op.batch_alter_table("calibration", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_calibration_vehicle_id"), ["vehicle_id"], unique=False)

    op.create_table(
        "calibration_activation",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("vehicle_id", sa.Integer(), nullable=False),
        sa.Column("calibration_id", sa.Integer(), nullable=False),
        sa.Column("activated_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["calibration_id"],
            ["calibration.id"],
            name=op.f("fk_calibration_activation_calibration_id_calibration"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["vehicle_id"],
            ["vehicle.id"],
            name=op.f("fk_calibration_activation_vehicle_id_vehicle"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_calibration_activation")),
        sqlite_autoincrement=True,
    )
    with op.batch_alter_table("calibration_activation", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_calibration_activation_vehicle_id"), ["vehicle_id"], unique=False
        )

    with op.batch_alter_table("vehicle", schema=None) as batch_op:
        batch_op.add_column(sa.Column("rolling_radius_m", sa.Float(), nullable=True))
        batch_op.create_check_constraint(
            batch_op.f("ck_vehicle_rolling_radius_positive"), "rolling_radius_m > 0"
        )
    with op.batch_alter_table("drive", schema=None) as batch_op:
        batch_op.add_column(sa.Column("warnings", sa.JSON(), nullable=True))
        batch_op.add_column(sa.Column("tooth_error_calibration_id", sa.Integer(), nullable=True))
        batch_op.create_foreign_key(
            batch_op.f("fk_drive_tooth_error_calibration_id_calibration"),
            "calibration",
            ["tooth_error_calibration_id"],
            ["id"],
            ondelete="SET NULL",
        )
    with op.batch_alter_table("drive_wheel", schema=None) as batch_op:
        batch_op.add_column(sa.Column("pattern_teeth", sa.Integer(), nullable=True))
        batch_op.add_column(sa.Column("line_estimates", sa.Integer(), nullable=True))

    if op.get_context().dialect.name == "sqlite":
        for table in NEVER_REUSED:
            with op.batch_alter_table(
                table,
                recreate="always",
                table_kwargs={"sqlite_autoincrement": True},
                partial_reordering=[DRIVE_WHEEL_ORDER] if table == "drive_wheel" else (),
            ):
                pass


def downgrade() -> None:
    with op.batch_alter_table("drive_wheel", schema=None) as batch_op:
        batch_op.drop_column("line_estimates")
        batch_op.drop_column("pattern_teeth")
    with op.batch_alter_table("drive", schema=None) as batch_op:
        batch_op.drop_constraint(
            batch_op.f("fk_drive_tooth_error_calibration_id_calibration"), type_="foreignkey"
        )
        batch_op.drop_column("tooth_error_calibration_id")
        batch_op.drop_column("warnings")
    with op.batch_alter_table("vehicle", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("ck_vehicle_rolling_radius_positive"), type_="check")
        batch_op.drop_column("rolling_radius_m")
    with op.batch_alter_table("calibration_activation", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_calibration_activation_vehicle_id"))
    op.drop_table("calibration_activation")
    with op.batch_alter_table("calibration", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_calibration_vehicle_id"))
    op.drop_table("calibration")
