"""vehicle.channel_map: which channel of a logger's file is which wheel

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-14 04:40:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("vehicle", table_kwargs={"sqlite_autoincrement": True}) as batch_op:
        batch_op.add_column(sa.Column("channel_map", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("vehicle", table_kwargs={"sqlite_autoincrement": True}) as batch_op:
        batch_op.drop_column("channel_map")
