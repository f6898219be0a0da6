"""Every query on the workers' own table: each worker process's heartbeat row."""

from __future__ import annotations

import os
import socket
from datetime import datetime

from sqlalchemy import delete, func, select, text, update
from sqlalchemy.orm import Session

from app.core.db import rows_changed
from app.worker.models import WorkerBeat


def beat(
    session: Session, *, name: str, threads: int, now: datetime, forget_before: datetime
) -> None:
    """Say this worker process is alive; its first beat also forgets long-gone workers."""
    updated = rows_changed(
        session, update(WorkerBeat).where(WorkerBeat.name == name).values(seen_at=now)
    )
    if not updated:
        session.add(
            WorkerBeat(
                name=name,
                host=socket.gethostname()[:200],
                pid=os.getpid(),
                threads=threads,
                started_at=now,
                seen_at=now,
            )
        )
        session.execute(delete(WorkerBeat).where(WorkerBeat.seen_at < forget_before))


def forget(session: Session, *, name: str) -> None:
    session.execute(delete(WorkerBeat).where(WorkerBeat.name == name))


def liveness(session: Session, *, live_after: datetime) -> tuple[int, datetime | None]:
    """How many workers beat since `live_after`, and the latest beat of any."""
    alive, last = session.execute(
        select(func.count().filter(WorkerBeat.seen_at >= live_after), func.max(WorkerBeat.seen_at))
    ).one()
    return int(alive), last


def live_threads(session: Session, *, live_after: datetime) -> int:
    """Worker threads of the processes that beat since `live_after`, on every machine."""
    query = select(func.coalesce(func.sum(WorkerBeat.threads), 0)).where(
        WorkerBeat.seen_at >= live_after
    )
    return int(session.scalar(query) or 0)


def probe_write(session: Session) -> None:
    """A write statement that changes nothing: refused by a database that takes no writes (a
    read-only file, mount or replica)."""
    session.execute(text("DELETE FROM worker_beat WHERE 1 = 0"))
