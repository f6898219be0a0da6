"""What `/healthz` reports: can this process reach the database and the queue, and when did a
worker last say it was alive."""

from __future__ import annotations

import shutil
import time
from datetime import timedelta

from app.core.blobs import blob_store
from app.core.config import Settings
from app.core.db import Database, utcnow
from app.worker import repository
from app.worker.queue import JobQueue

# Below this much free space in the data directory (64 MB, or 5 % of a small disk) an upload
# cannot be received or a login recorded: /healthz says the storage is full as the writes
# start failing.
MIN_FREE_BYTES = 64 * 1024 * 1024
MIN_FREE_FRACTION = 0.05


class StorageFullError(Exception):
    pass


def _timed(check) -> dict:
    started = time.perf_counter()
    try:
        extra = check()
    except Exception as exc:  # the report says what failed; the endpoint still answers
        return {"ok": False, "error": type(exc).__name__}
    return {"ok": True, "latency_ms": round(1000 * (time.perf_counter() - started), 1), **extra}


def report(db: Database, queue: JobQueue, settings: Settings) -> dict:
    """`ok` is whether this web process can serve: database reachable and writable, room in
    the data directory, queue and blob store reachable.
    Workers are reported (a web process can accept uploads while none runs; they wait in the
    queue)."""
    workers: dict = {}

    def database() -> dict:
        with db.read_session() as session:
            live_after = utcnow() - timedelta(seconds=settings.stale_after_s)
            alive, last = repository.liveness(session, live_after=live_after)
        workers["alive"] = alive
        workers["last_heartbeat_at"] = last.isoformat() + "Z" if last else None
        workers["last_heartbeat_age_s"] = (
            round((utcnow() - last).total_seconds(), 1) if last else None
        )
        return {"backend": db.write_engine.dialect.name}

    def queue_check() -> dict:
        return {
            "backend": "redis" if settings.queue_url else "sqlite",
            "pending": queue.ping(),
            "undelivered_wakeups": len(queue.owed),
        }

    def blobs_check() -> dict:
        store = blob_store(settings.data_dir, settings.blob_url)
        store.exists("healthz")  # one request to the object store (or a stat)
        return {"backend": "s3" if settings.blob_url else "local"}

    def writable() -> dict:
        # A database that answers reads may still refuse every write (a read-only file, mount
        # or replica): a write statement that changes nothing, rolled back, says so.
        with db.write_session() as session:
            repository.probe_write(session)
            session.rollback()
        return {}

    def storage_check() -> dict:
        usage = shutil.disk_usage(settings.data_dir)
        free = usage.free
        if free < min(MIN_FREE_BYTES, MIN_FREE_FRACTION * usage.total):
            raise StorageFullError(f"{free} bytes free")
        return {"free_mb": round(free / 1e6)}

    checks = {
        "database": _timed(database),
        "database_writable": _timed(writable),
        "storage": _timed(storage_check),
        "queue": _timed(queue_check),
        "blobs": _timed(blobs_check),
    }
    ok = all(c["ok"] for c in checks.values())
    return {"status": "ok" if ok else "unavailable", **checks, "workers": workers}
