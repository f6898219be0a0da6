"""An index of each vehicle's drives by when they were driven

A vehicle without a calibration is judged from its newest drive whose wheels can be compared;
finding it read all of the fleet's wheel rows and ranked all of the vehicle's drives on every
fleet and vehicle page. With this index it is read from the newest end of the vehicle's drives.

Revision ID: 0019
Revises: 0018
Create Date: 2026-12-24 05:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0019"
down_revision = "0018"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_index(
        "ix_drive_vehicle_driven",
        "drive",
        ["vehicle_id", sa.text("coalesce(started_at, created_at)"), "id"],
    )


def downgrade() -> None:
    op.drop_index("ix_drive_vehicle_driven", table_name="drive")
