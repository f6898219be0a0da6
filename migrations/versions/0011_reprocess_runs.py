"""reprocess_run, reprocess_item: bulk reprocessing (a vehicle, the fleet, or the drives of an
older pipeline), its selection and its progress kept in the database so that it resumes after
any restart

Revision ID: 0011
Revises: 0010
Create Date: 2026-12-18 18:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0011"
down_revision = "0010"
branch_labels = None
depends_on = None

# As of this revision (app.reprocessing.models.ITEM_STATE_CHECK may grow later).
ITEM_STATE_CHECK = "state IN ('pending', 'sent', 'done', 'failed', 'cancelled')"


def upgrade() -> None:
    op.create_table(
        "reprocess_run",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("scope", sa.String(length=20), nullable=False),
        sa.Column("vehicle_id", sa.Integer(), nullable=True),
        sa.Column("older_than", sa.String(length=20), nullable=True),
        sa.Column("requested_by", sa.String(length=200), nullable=False),
        sa.Column("total", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("cancelled_at", sa.DateTime(), nullable=True),
        sa.Column("finished_at", sa.DateTime(), nullable=True),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_reprocess_run")),
        sqlite_autoincrement=True,
    )
    op.create_index(
        op.f("ix_reprocess_run_finished_at"), "reprocess_run", ["finished_at"], unique=False
    )
    op.create_table(
        "reprocess_item",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("drive_id", sa.Integer(), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("vehicle_id", sa.Integer(), nullable=False),
        sa.Column("state", sa.String(length=20), nullable=False),
        sa.Column("sent_at", sa.DateTime(), nullable=True),
        sa.CheckConstraint(ITEM_STATE_CHECK, name=op.f("ck_reprocess_item_state_known")),
        sa.ForeignKeyConstraint(
            ["drive_id"],
            ["drive.id"],
            name=op.f("fk_reprocess_item_drive_id_drive"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["run_id"],
            ["reprocess_run.id"],
            name=op.f("fk_reprocess_item_run_id_reprocess_run"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_reprocess_item")),
        sqlite_autoincrement=True,
    )
    op.create_index(
        "ix_reprocess_item_run_id_state_position",
        "reprocess_item",
        ["run_id", "state", "position"],
        unique=False,
    )
    op.create_index(
        op.f("ix_reprocess_item_drive_id"), "reprocess_item", ["drive_id"], unique=False
    )


def downgrade() -> None:
    op.drop_index(op.f("ix_reprocess_item_drive_id"), table_name="reprocess_item")
    op.drop_index("ix_reprocess_item_run_id_state_position", table_name="reprocess_item")
    op.drop_table("reprocess_item")
    op.drop_index(op.f("ix_reprocess_run_finished_at"), table_name="reprocess_run")
    op.drop_table("reprocess_run")
