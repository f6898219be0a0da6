"""calibration.source and .evidence, vehicle_learning, vehicle_change, drive_change_scan,
and an activation of no calibration

Calibration without driver input (issue 24): a record says where it came from ("manual",
"auto" when learned by itself, "swap" when a wheel swap was applied) and what started it. A
reset or a tire change puts the vehicle into learning: an activation row with no calibration
(nothing judges against the old tires any more; each drive is judged wheel against wheel) and a
vehicle_learning row that the worker advances until a record is learned.

Revision ID: 0018
Revises: 0017
Create Date: 2026-12-23 21:20:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0018"
down_revision = "0017"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("calibration") as batch_op:
        batch_op.add_column(
            sa.Column("source", sa.String(length=10), nullable=False, server_default="manual")
        )
        batch_op.add_column(sa.Column("evidence", sa.JSON(), nullable=True))
    with op.batch_alter_table("calibration_activation") as batch_op:
        batch_op.alter_column("calibration_id", existing_type=sa.Integer(), nullable=True)
    op.create_table(
        "vehicle_learning",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("vehicle_id", sa.Integer(), nullable=False),
        sa.Column("reason", sa.String(length=20), nullable=False),
        sa.Column("note", sa.Text(), nullable=True),
        sa.Column("evidence", sa.JSON(), nullable=True),
        sa.Column("started_at", sa.DateTime(), nullable=False),
        sa.Column("since", sa.DateTime(), nullable=False),
        sa.Column("driving_s", sa.Float(), nullable=False, server_default="0"),
        sa.Column("drive_ids", sa.JSON(), nullable=False),
        sa.Column("refusal", sa.Text(), nullable=True),
        sa.Column("ended_at", sa.DateTime(), nullable=True),
        sa.Column("calibration_id", sa.Integer(), nullable=True),
        sa.ForeignKeyConstraint(
            ["vehicle_id"],
            ["vehicle.id"],
            name=op.f("fk_vehicle_learning_vehicle_id_vehicle"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["calibration_id"],
            ["calibration.id"],
            name=op.f("fk_vehicle_learning_calibration_id_calibration"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_vehicle_learning")),
        sqlite_autoincrement=True,
    )
    with op.batch_alter_table("vehicle_learning") as batch_op:
        batch_op.create_index(batch_op.f("ix_vehicle_learning_vehicle_id"), ["vehicle_id"])
    op.create_table(
        "vehicle_change",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("vehicle_id", sa.Integer(), nullable=False),
        sa.Column("calibration_id", sa.Integer(), nullable=True),
        sa.Column("drive_id", sa.Integer(), nullable=True),
        sa.Column("kind", sa.String(length=20), nullable=False),
        sa.Column("name", sa.String(length=60), nullable=True),
        sa.Column("permutation", sa.JSON(), nullable=True),
        sa.Column("evidence", sa.JSON(), nullable=False),
        sa.Column("status", sa.String(length=10), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("decided_at", sa.DateTime(), nullable=True),
        sa.Column("result_calibration_id", sa.Integer(), nullable=True),
        sa.ForeignKeyConstraint(
            ["vehicle_id"],
            ["vehicle.id"],
            name=op.f("fk_vehicle_change_vehicle_id_vehicle"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["calibration_id"],
            ["calibration.id"],
            name=op.f("fk_vehicle_change_calibration_id_calibration"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["drive_id"],
            ["drive.id"],
            name=op.f("fk_vehicle_change_drive_id_drive"),
            ondelete="SET NULL",
        ),
        sa.ForeignKeyConstraint(
            ["result_calibration_id"],
            ["calibration.id"],
            name=op.f("fk_vehicle_change_result_calibration_id_calibration"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_vehicle_change")),
        sqlite_autoincrement=True,
    )
    with op.batch_alter_table("vehicle_change") as batch_op:
        batch_op.create_index(batch_op.f("ix_vehicle_change_vehicle_id"), ["vehicle_id"])
    op.create_table(
        "drive_change_scan",
        sa.Column("drive_id", sa.Integer(), nullable=False),
        sa.Column("calibration_id", sa.Integer(), nullable=False),
        sa.Column("drive_generation", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["drive_id"],
            ["drive.id"],
            name=op.f("fk_drive_change_scan_drive_id_drive"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["calibration_id"],
            ["calibration.id"],
            name=op.f("fk_drive_change_scan_calibration_id_calibration"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("drive_id", "calibration_id", name=op.f("pk_drive_change_scan")),
    )


def downgrade() -> None:
    op.drop_table("drive_change_scan")
    with op.batch_alter_table("vehicle_change") as batch_op:
        batch_op.drop_index(batch_op.f("ix_vehicle_change_vehicle_id"))
    op.drop_table("vehicle_change")
    with op.batch_alter_table("vehicle_learning") as batch_op:
        batch_op.drop_index(batch_op.f("ix_vehicle_learning_vehicle_id"))
    op.drop_table("vehicle_learning")
    op.execute("DELETE FROM calibration_activation WHERE calibration_id IS NULL")
    with op.batch_alter_table("calibration_activation") as batch_op:
        batch_op.alter_column("calibration_id", existing_type=sa.Integer(), nullable=False)
    with op.batch_alter_table("calibration") as batch_op:
        batch_op.drop_column("evidence")
        batch_op.drop_column("source")
