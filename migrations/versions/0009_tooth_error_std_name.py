"""calibration.tooth_errors: one name for the tooth errors' standard error

Each wheel's entry held "std_error_rad"; the drives' results, the API and the exports call the
same quantity "tooth_error_std_rad". The stored records are rewritten to that name.

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-18 09:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None

calibration = sa.table(
    "calibration", sa.column("id", sa.Integer), sa.column("tooth_errors", sa.JSON)
)


def _rename(old: str, new: str) -> None:
    bind = op.get_bind()
    for row_id, per_wheel in bind.execute(sa.select(calibration.c.id, calibration.c.tooth_errors)):
        renamed = {
            wheel: {new if key == old else key: value for key, value in entry.items()}
            for wheel, entry in (per_wheel or {}).items()
        }
        if renamed != per_wheel:
            bind.execute(
                calibration.update().where(calibration.c.id == row_id).values(tooth_errors=renamed)
            )


def upgrade() -> None:
    _rename("std_error_rad", "tooth_error_std_rad")


def downgrade() -> None:
    _rename("tooth_error_std_rad", "std_error_rad")
