"""detection_settings, detection_settings_activation: the detector's settings as records

Versioned (a record is never changed), audited, per vehicle with a fleet default (issue 23).
Without any activation the code's defaults judge, as before.

Revision ID: 0017
Revises: 0016
Create Date: 2026-12-23 19:10:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0017"
down_revision = "0016"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "detection_settings",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("note", sa.String(length=500), nullable=True),
        sa.Column("values", sa.JSON(), nullable=False),
        sa.Column("settings_key", sa.String(length=40), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_detection_settings")),
        sqlite_autoincrement=True,
    )
    op.create_table(
        "detection_settings_activation",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("settings_id", sa.Integer(), nullable=False),
        sa.Column("vehicle_id", sa.Integer(), nullable=True),
        sa.Column("activated_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["settings_id"],
            ["detection_settings.id"],
            name=op.f("fk_detection_settings_activation_settings_id_detection_settings"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["vehicle_id"],
            ["vehicle.id"],
            name=op.f("fk_detection_settings_activation_vehicle_id_vehicle"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_detection_settings_activation")),
        sqlite_autoincrement=True,
    )
    with op.batch_alter_table("detection_settings_activation") as batch_op:
        batch_op.create_index(
            batch_op.f("ix_detection_settings_activation_settings_id"), ["settings_id"]
        )
        batch_op.create_index(
            batch_op.f("ix_detection_settings_activation_vehicle_id"), ["vehicle_id"]
        )


def downgrade() -> None:
    op.drop_table("detection_settings_activation")
    op.drop_table("detection_settings")
