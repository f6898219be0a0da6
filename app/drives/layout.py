"""Moving a data directory forward to the blob store, and keeping the store tidy.

Run by `python -m app migrate` and by every worker at its start (in the background: until a
row is moved, it is read where it is). Each step is idempotent and safe in many processes at
once, and a crash in the middle loses nothing: a blob is put whole before the row that names
it is changed, and a row's old bytes are cleared in the statement that names the blob.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

from app.core.config import Settings
from app.core.db import Database
from app.drives import repository, results, storage

log = logging.getLogger(__name__)
BATCH_ROWS = 16  # a batch holds its rows' blobs in memory (a wheel-hour: ~8 MB)
# A blob no row names is deleted once it is this old: an upload or a job puts its blobs before
# the commit that names them, and one in flight must not lose them.
ORPHAN_AFTER_S = 6 * 3600.0


@dataclass(frozen=True)
class Moved:
    originals: int = 0
    wheels: int = 0
    orphans: int = 0


def upgrade(db: Database, settings: Settings) -> Moved:
    """Originals of the old layout into the blob store, the wheels' raw events and speeds out
    of the database into it, and orphaned blobs deleted."""
    originals = storage.migrate_layout(db, settings)
    wheels = move_wheel_blobs(db, settings)
    orphans = sweep_orphans(db, settings)
    if wheels:
        log.warning("moved %d wheel row(s)' raw events and speed into the blob store", wheels)
    if orphans:
        log.warning("deleted %d blob(s) no row names", orphans)
    return Moved(originals, wheels, orphans)


def move_wheel_blobs(db: Database, settings: Settings) -> int:
    """The rows stored before the blob store: their events (.npz) and speed, packed, into the
    store; how many rows were moved."""
    from app.drives import ingest  # pandas and pyarrow's readers: rarely needed by a worker

    blobs = storage.wheel_blobs(settings)
    moved = 0
    while True:
        with db.read_session() as session:
            batch = repository.wheels_with_inline_blobs(session, BATCH_ROWS)
        if not batch:
            return moved
        for row in batch:
            raw_key = uniform_key = None
            if row.raw is not None:
                events = ingest.decode_events(row.raw)
                bits = None
                if row.raw_kind == "counter":
                    # The vehicle's bits, unless its spec changed since and they no longer
                    # hold the stored values: then the stored type's (as exact, a little
                    # larger).
                    fits = events.size == 0 or int(events.max()) < 2**row.counter_bits
                    bits = row.counter_bits if fits else 8 * events.dtype.itemsize
                raw_key = blobs.put(
                    storage.EVENTS_PREFIX, ingest.encode_events(events, counter_bits=bits)
                )
            if row.uniform is not None:
                speed = results.read_part(row.uniform, results.UniformSpeed)
                if speed is not None:
                    uniform_key = blobs.put(storage.UNIFORM_PREFIX, results.to_packed_blob(speed))
            with db.write_session() as session:
                moved += repository.name_wheel_blobs(
                    session, row.id, raw_key=raw_key, uniform_key=uniform_key
                )


def sweep_orphans(db: Database, settings: Settings, *, older_than_s: float = ORPHAN_AFTER_S) -> int:
    """Delete the blobs no row names that are older than `older_than_s`: a wheel's speed put
    by a job killed for its limits, an original compacted while its drive was deleted. How
    many."""
    store = storage.wheel_blobs(settings).blobs
    cutoff = time.time() - older_than_s
    deleted = 0
    for prefix in (storage.EVENTS_PREFIX, storage.UNIFORM_PREFIX, storage.ORIGINALS_PREFIX):
        old = [key for key, modified in store.entries(prefix) if modified < cutoff]
        for start in range(0, len(old), 500):
            chunk = old[start : start + 500]
            with db.read_session() as session:
                if prefix == storage.ORIGINALS_PREFIX:
                    by_hash = {storage.original_hash(key): key for key in chunk}
                    used_hashes = repository.hashes_in_use(session, sorted(by_hash))
                    used = {key for key in chunk if storage.original_hash(key) in used_hashes}
                else:
                    used = repository.blob_keys_in_use(session, chunk)
            for key in chunk:
                if key not in used:
                    store.delete(key)
                    deleted += 1
    return deleted
