"""What a client is told when the storage under the service fails (issue 22, defects 9 and
11): a full disk is 507, a database that cannot be reached or written now is 503 with
Retry-After, anything else stays a 500. The errors are real ones, raised by the real
drivers."""

from __future__ import annotations

import errno
import sqlite3

import pytest
import sqlalchemy as sa

from app.core.errors import ServiceUnavailableError, StorageFullError, as_unavailable
from bench.localbackends import free_port


def raised(call) -> BaseException:
    with pytest.raises(Exception) as caught:
        call()
    return caught.value


def test_a_database_nobody_listens_on_is_503_with_retry_after():
    engine = sa.create_engine(
        f"postgresql+psycopg://tpms@127.0.0.1:{free_port()}/tpms",
        connect_args={"connect_timeout": 2},
    )
    try:
        error = raised(lambda: engine.connect())
    finally:
        engine.dispose()
    answer = as_unavailable(error)
    assert isinstance(answer, ServiceUnavailableError), (type(error), error)
    assert int(answer.headers["Retry-After"]) >= 1


def test_a_locked_or_read_only_sqlite_is_503(tmp_path):
    path = tmp_path / "db.sqlite3"
    holder = sqlite3.connect(path, isolation_level=None)
    holder.execute("CREATE TABLE t (x)")
    holder.execute("BEGIN IMMEDIATE")  # holds the write lock
    engine = sa.create_engine(f"sqlite:///{path}", connect_args={"timeout": 0.1})
    try:
        with engine.connect() as connection:
            locked = raised(lambda: connection.exec_driver_sql("BEGIN IMMEDIATE"))
        holder.execute("ROLLBACK")
        holder.close()
        # Opened read-only (what a read-only mount gives; root ignores a file's mode).
        read_only = sa.create_engine(f"sqlite:///file:{path}?mode=ro&uri=true")
        with read_only.connect() as connection:
            refused = raised(lambda: connection.exec_driver_sql("INSERT INTO t VALUES (1)"))
        read_only.dispose()
    finally:
        engine.dispose()
    assert isinstance(as_unavailable(locked), ServiceUnavailableError), locked
    assert "readonly database" in str(refused), refused
    assert isinstance(as_unavailable(refused), ServiceUnavailableError), refused


def test_a_full_disk_is_507_and_other_failures_stay_ours():
    assert isinstance(as_unavailable(OSError(errno.ENOSPC, "No space left")), StorageFullError)
    assert as_unavailable(OSError(errno.ENOENT, "No such file")) is None
    assert as_unavailable(ValueError("a bug")) is None
    engine = sa.create_engine("sqlite://")
    with engine.connect() as connection:
        syntax = raised(lambda: connection.exec_driver_sql("SELEC 1"))
    assert as_unavailable(syntax) is None, "an error in a query is a fault of ours: 500"
