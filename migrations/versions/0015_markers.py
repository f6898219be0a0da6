"""marker: notes and pressure events on a drive's timeline

The truth a campaign judges the product against (issue 23): a pressure event is a marker of
kind "pressure" with a wheel and its pressure from `t_s` on.

Revision ID: 0015
Revises: 0014
Create Date: 2026-12-23 18:45:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0015"
down_revision = "0014"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "marker",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("drive_id", sa.Integer(), nullable=False),
        sa.Column("t_s", sa.Float(), nullable=False),
        sa.Column("end_s", sa.Float(), nullable=True),
        sa.Column("kind", sa.String(length=40), nullable=False),
        sa.Column("text", sa.String(length=500), nullable=True),
        sa.Column("wheel", sa.String(length=2), nullable=True),
        sa.Column("pressure_kpa", sa.Float(), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.CheckConstraint(
            "end_s IS NULL OR end_s >= t_s", name=op.f("ck_marker_ends_after_start")
        ),
        sa.CheckConstraint(
            "kind != 'pressure' OR (wheel IS NOT NULL AND pressure_kpa IS NOT NULL"
            " AND end_s IS NULL)",
            name=op.f("ck_marker_pressure_event_complete"),
        ),
        sa.ForeignKeyConstraint(
            ["drive_id"], ["drive.id"], name=op.f("fk_marker_drive_id_drive"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_marker")),
        sqlite_autoincrement=True,
    )
    with op.batch_alter_table("marker") as batch_op:
        batch_op.create_index(batch_op.f("ix_marker_drive_id"), ["drive_id"], unique=False)


def downgrade() -> None:
    op.drop_table("marker")
