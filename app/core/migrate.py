"""Bring the database to the newest schema; every process that touches it calls this first.

Many processes start at once when scaled out (web replicas, workers, the one-shot `migrate`), and
two alembic runs on an empty PostgreSQL database both try to create `alembic_version`. So the
upgrade runs under a lock every starter takes: a PostgreSQL advisory lock held by the migrating
connection, or on SQLite a file lock beside the database. The second process then finds the
schema at head and does nothing.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import create_engine, text
from sqlalchemy.engine import Connection

from app.core.config import Settings

MIGRATIONS_DIR = Path(__file__).resolve().parents[2] / "migrations"
# Any fixed 64-bit key, the same in every process: "tpms" + "migr" in ASCII.
ADVISORY_LOCK_KEY = 0x74706D736D696772


def alembic_config(settings: Settings, connection: Connection | None = None) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", settings.sqlalchemy_url.replace("%", "%%"))
    if connection is not None:
        cfg.attributes["connection"] = connection  # migrations/env.py runs on it
    return cfg


@contextmanager
def _sqlite_lock(settings: Settings) -> Iterator[None]:
    lock = settings.data_dir / "migrate.lock"
    with os.fdopen(os.open(lock, os.O_CREAT | os.O_WRONLY | os.O_APPEND, 0o600), "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)  # released when the file closes, or the process dies
        yield


def upgrade(settings: Settings) -> None:
    settings.prepare_dirs()
    url = settings.sqlalchemy_url
    if url.startswith("sqlite"):
        with _sqlite_lock(settings):
            command.upgrade(alembic_config(settings), "head")
        return
    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            # Session-level: held across the migrations' own transactions, and released by the
            # server if this process dies.
            connection.execute(text("SELECT pg_advisory_lock(:key)"), {"key": ADVISORY_LOCK_KEY})
            connection.commit()
            try:
                command.upgrade(alembic_config(settings, connection), "head")
                connection.commit()
            finally:
                connection.execute(
                    text("SELECT pg_advisory_unlock(:key)"), {"key": ADVISORY_LOCK_KEY}
                )
                connection.commit()
    finally:
        engine.dispose()
