"""login_session.csrf_token dropped: a session's CSRF token is derived from its cookie's secret

The token was kept in plain text beside the secret's hash (issue 22, defect 5). It is now an
HMAC of the cookie's secret, which the database never holds, so a copy of the database gives
neither. Sessions signed in before keep working; their pages fetch the new token on their next
load (/api/auth/me), and a change sent with the old one is refused with "sign in again".

Revision ID: 0013
Revises: 0012
Create Date: 2026-12-20 04:00:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0013"
down_revision = "0012"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table(
        "login_session", table_kwargs={"sqlite_autoincrement": True}
    ) as batch_op:
        batch_op.drop_column("csrf_token")


def downgrade() -> None:
    # The old column back, filled with tokens nobody holds: each session signs in again for
    # changes.
    with op.batch_alter_table(
        "login_session", table_kwargs={"sqlite_autoincrement": True}
    ) as batch_op:
        batch_op.add_column(
            sa.Column("csrf_token", sa.String(length=64), nullable=False, server_default="")
        )
