"""drive.recent_relative_lows: when each wheel's mean over 2 minutes of driving sat too low

A vehicle without a calibration, or learning one, is judged wheel against wheel. Its verdict
read each wheel's mean over the whole drive, so a leak that began during a drive was warned
only once the loss was about twice as deep as the test's 1.5 Hz. The worker now also compares
the wheels over each 2-minute stretch (`app.pipeline.judgement.recent_relative_lows`) and
stores when a wheel first sat too low. NULL: a drive processed before; it is judged on its
mean alone until it is reprocessed (`python -m app reprocess --older-than 1.2.0`). The drive
table holds no blobs, so the column is added at its end.

Revision ID: 0020
Revises: 0019
Create Date: 2026-12-24 07:30:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0020"
down_revision = "0019"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("drive", sa.Column("recent_relative_lows", sa.JSON(), nullable=True))


def downgrade() -> None:
    # Not a batch copy of the table (it would lose the expression index of 0019): SQLite has
    # dropped columns itself since 3.35, as PostgreSQL does.
    op.execute("ALTER TABLE drive DROP COLUMN recent_relative_lows")
