"""Engine and sessions.

SQLite must survive a web process and several workers writing at once: WAL lets readers go on
while one writer writes, the busy timeout makes a writer wait for the lock instead of failing, and
write transactions begin IMMEDIATE, because a deferred transaction that later upgrades to a write
fails at once with "database is locked" whatever the timeout. Reads use a second engine whose
transactions stay deferred, so fifty readers do not queue behind one writer.

Services never commit: `write_session` commits when its block succeeds and rolls back otherwise.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any, cast

from sqlalchemy import MetaData, create_engine, event
from sqlalchemy.engine import CursorResult, Engine
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import DeclarativeBase, Session, sessionmaker
from sqlalchemy.sql.dml import UpdateBase

from app.core.config import Settings
from app.core.sessiongate import SessionGate

# The largest id the API accepts: PostgreSQL's `integer` (the id columns, SERIAL); a larger one
# in a query is an error there, not "not found". Two billion drives are plenty, and every JSON
# client (a browser's doubles) keeps such ids exact.
MAX_ID = 2**31 - 1

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> datetime:
    """Naive UTC, the one time convention of every stored timestamp (SQLite keeps no zone)."""
    return datetime.now(UTC).replace(tzinfo=None)


def as_stored_time(value: datetime | None) -> datetime | None:
    """A time as stored: one with a zone is converted to UTC (``07:30+05:00`` is 02:30); one
    without is taken as given (the lab's convention: UTC, or the logger's clock)."""
    if value is None or value.tzinfo is None:
        return value
    return value.astimezone(UTC).replace(tzinfo=None)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


def rows_changed(session: Session, statement: UpdateBase) -> int:
    """Execute an UPDATE or DELETE and say how many rows it changed. (`Session.execute` is typed
    as returning a `Result`; for a DML statement it is a `CursorResult`, which has the count.)"""
    return cast(CursorResult[Any], session.execute(statement)).rowcount


def is_sqlite(url: str) -> bool:
    return url.startswith("sqlite")


def is_read_only_refusal(exc: BaseException) -> bool:
    """SQLite's "attempt to write a readonly database" (the file, its -wal or -shm)."""
    return isinstance(exc, DBAPIError) and "readonly database" in str(exc.orig).lower()


def _make_engine(url: str, *, immediate: bool, settings: Settings) -> Engine:
    if not is_sqlite(url):
        # pre_ping: after a PostgreSQL restart every pooled connection is dead; a checkout
        # tests and replaces it instead of failing the request that drew it.
        return create_engine(
            url,
            pool_pre_ping=True,
            pool_size=settings.db_pool_size,
            max_overflow=settings.db_max_overflow,
        )
    engine = create_engine(url, connect_args={"timeout": 60, "check_same_thread": False})

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        # Take transaction control from the sqlite3 module so BEGIN is ours (see "begin").
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA busy_timeout=60000")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Any) -> None:
        connection.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return engine


@dataclass
class Database:
    """The two engines and their session factories, built from settings.

    Every session holds a lease of `gate`. A SQLite write refused as read-only drops both pools
    at a moment no session is out (see `sessiongate`): connections opened while the files could
    not be written stay read-only, and so does every new one while any of them is open.
    When the files are writable again, the first write refused after it recovers the process
    (issue 22, defect 10); while they are not, the new connections are refused the same way.
    """

    write_engine: Engine
    read_engine: Engine
    gate: SessionGate = field(default_factory=SessionGate)

    @classmethod
    def from_settings(cls, settings: Settings) -> Database:
        url = settings.sqlalchemy_url
        return cls(
            _make_engine(url, immediate=True, settings=settings),
            _make_engine(url, immediate=False, settings=settings),
        )

    def __post_init__(self) -> None:
        self._writer = sessionmaker(self.write_engine, expire_on_commit=False)
        self._reader = sessionmaker(self.read_engine, expire_on_commit=False)

    @contextmanager
    def write_session(self) -> Iterator[Session]:
        with self.gate.lease():
            session = self._writer()
            try:
                yield session
                session.commit()
            except BaseException as exc:
                session.rollback()
                self._after_failure(exc)
                raise
            finally:
                session.close()

    @contextmanager
    def read_session(self) -> Iterator[Session]:
        with self.gate.lease():
            session = self._reader()
            try:
                yield session
            except BaseException as exc:
                self._after_failure(exc)
                raise
            finally:
                # close, not rollback: loaded objects stay readable after the block (detached).
                session.close()

    def _after_failure(self, exc: BaseException) -> None:
        if is_read_only_refusal(exc) and is_sqlite(str(self.write_engine.url)):
            self.gate.drain_soon(self.dispose)

    def dispose(self) -> None:
        self.write_engine.dispose()
        self.read_engine.dispose()
