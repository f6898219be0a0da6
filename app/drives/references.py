"""One rule for sharing and deleting blobs: the blobs a new drive names are made sure of, and
the drive inserted, under the same lock under which a delete checks that no drive names a
blob before it deletes it.

Blobs are named by their content, so two drives of the same bytes (on two vehicles) share
them. Without the lock, a delete could check "unused" between another upload's put (a no-op:
the blob was there) and that upload's commit, and delete what the new drive was about to
name: its original was gone while its drive said `done` (issue 22, defect 8). With it, either
the delete comes first and the upload puts the blob again, or the upload commits first and
the delete sees the drive. The lock is held for a few existence checks and one insert.

PostgreSQL: a session-level advisory lock, which every web process and worker on every host
sees. SQLite (one host): an exclusive `flock` on a file in the data directory.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager

from app.core.config import Settings
from app.core.db import Database

ADVISORY_KEY = 0x7470_6D73_0B10  # "tpms" + blob: this lock's number among the database's


@contextmanager
def references_locked(db: Database, settings: Settings) -> Iterator[None]:
    if db.write_engine.dialect.name == "postgresql":
        with db.write_engine.connect() as connection:
            connection = connection.execution_options(isolation_level="AUTOCOMMIT")
            connection.exec_driver_sql(f"SELECT pg_advisory_lock({ADVISORY_KEY})")
            try:
                yield
            finally:
                connection.exec_driver_sql(f"SELECT pg_advisory_unlock({ADVISORY_KEY})")
        return
    settings.prepare_dirs()
    path = settings.data_dir / "blob-references.lock"
    fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # released when the descriptor closes, or the process dies
        yield
    finally:
        os.close(fd)
