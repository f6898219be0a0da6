"""What `/healthz` reports: can this process reach the database and the queue, and when did a
worker last say it was alive."""

from __future__ import annotations

import time
from datetime import timedelta

from app.core.blobs import blob_store
from app.core.config import Settings
from app.core.db import Database, utcnow
from app.worker import repository
from app.worker.queue import JobQueue


def _timed(check) -> dict:
    started = time.perf_counter()
    try:
        extra = check()
    except Exception as exc:  # the report says what failed; the endpoint still answers
        return {"ok": False, "error": type(exc).__name__}
    return {"ok": True, "latency_ms": round(1000 * (time.perf_counter() - started), 1), **extra}


def report(db: Database, queue: JobQueue, settings: Settings) -> dict:
    """`ok` is whether this web process can serve: database, queue and blob store reachable.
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

    checks = {
        "database": _timed(database),
        "queue": _timed(queue_check),
        "blobs": _timed(blobs_check),
    }
    ok = all(c["ok"] for c in checks.values())
    return {"status": "ok" if ok else "unavailable", **checks, "workers": workers}
