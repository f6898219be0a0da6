"""drive.claim_generation: each claim of a drive has its own number, never reset

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-13 18:40:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("drive") as batch_op:
        batch_op.add_column(
            sa.Column("claim_generation", sa.Integer(), nullable=False, server_default="0")
        )


def downgrade() -> None:
    with op.batch_alter_table("drive") as batch_op:
        batch_op.drop_column("claim_generation")
