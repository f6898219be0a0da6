"""drive.status: only the four states the code knows (DriveStatus), enforced by the database

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-14 03:40:00
"""

from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None

# Frozen here as the code had them: a migration must not change when the code does.
STATUS_CHECK = "status IN ('queued', 'processing', 'done', 'failed')"


def upgrade() -> None:
    # On SQLite a constraint needs the table rebuilt; it keeps AUTOINCREMENT (ids never reused).
    with op.batch_alter_table("drive", table_kwargs={"sqlite_autoincrement": True}) as batch_op:
        batch_op.create_check_constraint(batch_op.f("ck_drive_status_known"), STATUS_CHECK)


def downgrade() -> None:
    with op.batch_alter_table("drive", table_kwargs={"sqlite_autoincrement": True}) as batch_op:
        batch_op.drop_constraint(batch_op.f("ck_drive_status_known"), type_="check")
