"""drive_wheel.raw_key, uniform_key: a wheel's raw events and 240 Hz speed in the blob store

The two largest columns of the database (17 and 14 MB per drive-hour) move to the blob store
(`app.core.blobs`), packed (`app.drives.packed`), named by their content. A row names its
blobs; `raw` becomes nullable and stays for rows stored before, which `python -m app migrate`
(and every worker at its start) moves out. The keys go before the blob columns: SQLite walks
every blob stored before a column it reads.

Revision ID: 0012
Revises: 0011
Create Date: 2026-12-18 19:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0012"
down_revision = "0011"
branch_labels = None
depends_on = None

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
    "raw_key",
    "uniform_key",
    "results",
    "uniform",
    "raw",
)


def upgrade() -> None:
    sqlite = op.get_context().dialect.name == "sqlite"
    with op.batch_alter_table(
        "drive_wheel",
        recreate="always" if sqlite else "auto",
        table_kwargs={"sqlite_autoincrement": True},
        partial_reordering=[DRIVE_WHEEL_ORDER] if sqlite else (),
    ) as batch_op:
        batch_op.add_column(sa.Column("raw_key", sa.String(length=100), nullable=True))
        batch_op.add_column(sa.Column("uniform_key", sa.String(length=100), nullable=True))
        batch_op.alter_column("raw", existing_type=sa.LargeBinary(), nullable=True)
        batch_op.create_index(batch_op.f("ix_drive_wheel_raw_key"), ["raw_key"], unique=False)
        batch_op.create_index(
            batch_op.f("ix_drive_wheel_uniform_key"), ["uniform_key"], unique=False
        )


def downgrade() -> None:
    # Only a database whose blobs were never moved out goes back (the rows would lose them).
    with op.batch_alter_table("drive_wheel", table_kwargs={"sqlite_autoincrement": True}) as b:
        b.drop_index(b.f("ix_drive_wheel_uniform_key"))
        b.drop_index(b.f("ix_drive_wheel_raw_key"))
        b.drop_column("uniform_key")
        b.drop_column("raw_key")
        b.alter_column("raw", existing_type=sa.LargeBinary(), nullable=False)
