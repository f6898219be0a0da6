"""Uploads as they arrive (streamed to a temp file, hashed, size-limited), and the original
uploads kept byte for byte in the blob store (`app.core.blobs`), named by their SHA-256."""

from __future__ import annotations

import contextlib
import hashlib
import io
import logging
import os
import re
import tempfile
import threading
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, cast

import pyarrow as pa

from app.core.blobs import BlobMissingError, BlobStore, blob_store
from app.core.config import Settings
from app.core.db import Database
from app.core.errors import BadInputError, TooLargeError
from app.drives import csvpack
from app.drives.references import references_locked

CHUNK_BYTES = 1 << 20
TEMP_PREFIX = "incoming-"
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReceivedFile:
    """An upload streamed to a temporary file beside its final place."""

    temp_path: Path
    sha256: str
    size: int


class UploadAbandonedError(Exception):
    """The upload a reader was waiting for was refused or broke off."""


class GrowingFile:
    """A file that is still being written, for readers that start before it is complete: each
    read waits until its bytes have arrived, so the upload is parsed while it is received."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._changed = threading.Condition()
        self._size = 0
        self._state = "growing"  # then "complete" or "abandoned"

    def grew(self, size: int) -> None:
        with self._changed:
            self._size = size
            self._changed.notify_all()

    def _end(self, state: str) -> None:
        with self._changed:
            if self._state == "growing":
                self._state = state
            self._changed.notify_all()

    def complete(self) -> None:
        self._end("complete")

    def abandon(self) -> None:
        self._end("abandoned")

    def wait_for(self, end: int | None = None) -> int:
        """Block until `end` bytes are written (all of them when None) or the file is complete;
        the bytes written. Raises `UploadAbandonedError` when the upload broke off."""
        with self._changed:
            while self._state == "growing" and (end is None or self._size < end):
                self._changed.wait()
            if self._state == "abandoned":
                raise UploadAbandonedError("the upload was abandoned while it was being read")
            return self._size

    def wait_complete(self) -> None:
        self.wait_for(None)

    def open(self) -> BinaryIO:
        """A reader from the start; a read returns fewer bytes than asked only at the end."""
        return io.BufferedReader(_GrowingReader(self), buffer_size=CHUNK_BYTES)


class _GrowingReader(io.RawIOBase):
    def __init__(self, growing: GrowingFile) -> None:
        self._growing = growing
        self._fh = open(growing.path, "rb", buffering=0)  # noqa: SIM115 (closed in close)
        self._pos = 0

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        written = self._growing.wait_for(self._pos + len(buffer))
        view = memoryview(buffer)[: max(0, min(len(buffer), written - self._pos))]
        n = self._fh.readinto(view) or 0
        self._pos += n
        return n

    def close(self) -> None:
        self._fh.close()
        super().close()


class IncomingFile:
    """An upload being written to a temporary file beside its final place, hashed as it
    arrives; refused (`TooLargeError`) the moment it passes the size limit. Use as a context
    manager: leaving it by an exception deletes the file."""

    def __init__(self, settings: Settings) -> None:
        settings.prepare_dirs()
        self._settings = settings
        self._digest = hashlib.sha256()
        self.size = 0
        fd, name = tempfile.mkstemp(prefix=TEMP_PREFIX, dir=settings.uploads_dir)
        self.path = Path(name)
        self._out = os.fdopen(fd, "wb")
        self.growing = GrowingFile(self.path)

    def write(self, chunk: bytes) -> None:
        self.size += len(chunk)
        if self.size > self._settings.max_upload_bytes:
            raise TooLargeError(
                f"file is larger than the limit of {self._settings.max_upload_mb} MB"
            )
        self._digest.update(chunk)
        self._out.write(chunk)
        self._out.flush()  # what a reader of `growing` is told has arrived must be readable
        self.growing.grew(self.size)

    def finish(self) -> ReceivedFile:
        self._out.close()
        if self.size == 0:
            self.discard()
            raise BadInputError("file is empty")
        self.growing.complete()
        return ReceivedFile(temp_path=self.path, sha256=self._digest.hexdigest(), size=self.size)

    def discard(self) -> None:
        self._out.close()
        self.growing.abandon()
        self.path.unlink(missing_ok=True)

    def __enter__(self) -> IncomingFile:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.discard()


def receive(source: BinaryIO, settings: Settings) -> ReceivedFile:
    """Stream `source` to disk in chunks, hashing it; never holds the file in memory."""
    with IncomingFile(settings) as incoming:
        while chunk := source.read(CHUNK_BYTES):
            incoming.write(chunk)
        return incoming.finish()


ORIGINALS_PREFIX = "originals/"
ORIGINAL_CODEC = "zstd"


def original_key(sha256: str) -> str:
    """Where the original with this SHA-256 is kept: as packed CSV columns (`app.drives.csvpack`)
    or zstd-compressed, told apart by the blob's first bytes."""
    return f"{ORIGINALS_PREFIX}{sha256[:2]}/{sha256}"


def zstd_key(sha256: str) -> str:
    """Where it is kept zstd-compressed from its upload until `Originals.compact` moves it
    (and where every original was kept before the CSV codec)."""
    return f"{original_key(sha256)}.zst"


def original_hash(key: str) -> str:
    """The SHA-256 an original's key names (either of its keys)."""
    return key.rsplit("/", 1)[-1].removesuffix(".zst")


@dataclass(frozen=True)
class Originals:
    """The original uploads in the blob store, each named by its SHA-256 (identical bytes are
    kept once, whoever uploaded them). A CSV log the codec renders back exactly is kept as its
    columns, packed (a drive-hour in about a fifth of what zstd makes of it, docs/storage.md);
    any other file zstd-compressed (a Parquet or MDF file stays about its size). They come
    back byte for byte. Files of older layouts (``uploads/<2 hex>/<sha256>`` uncompressed,
    ``originals/…/<sha256>.zst``) are read where they are until `migrate_layout` has moved
    them."""

    blobs: BlobStore
    legacy_root: Path
    # Where `compact` unpacks and packs (its own directory: the uploads directory holds only
    # uploads arriving, and its files are what a test or an operator counts as left behind).
    work_root: Path

    def _legacy(self, sha256: str) -> Path:
        return self.legacy_root / sha256[:2] / sha256

    def keep(self, received: ReceivedFile) -> None:
        """Store a received upload's bytes, zstd-compressed (a no-op if those bytes are kept
        already); `compact` packs them as columns later, off the upload's path. The temp file
        stays: the caller removes it once the drive that names the bytes is committed."""
        if not self.stored(received.sha256):
            self._put_zstd(zstd_key(received.sha256), received.temp_path)

    def stored(self, sha256: str) -> bool:
        return self.blobs.exists(original_key(sha256)) or self.blobs.exists(zstd_key(sha256))

    def _put_zstd(self, key: str, path: Path) -> None:
        fd, name = tempfile.mkstemp(prefix=f"{TEMP_PREFIX}zst-", dir=path.parent)
        os.close(fd)
        compressed = Path(name)
        try:
            with path.open("rb") as source, pa.CompressedOutputStream(name, ORIGINAL_CODEC) as out:
                while chunk := source.read(CHUNK_BYTES):
                    out.write(chunk)
            self.blobs.put_file(key, compressed)
        finally:
            compressed.unlink(missing_ok=True)

    def compact(
        self, sha256: str, *, references: Callable[[], AbstractContextManager[object]]
    ) -> bool:
        """Move a zstd original (as an upload keeps it) to its final key: as packed columns
        when the CSV codec renders it back exactly, else the same zstd bytes. Whether there
        was one to move. Safe in many processes at once: the blob is put whole before the zstd
        one goes, and a reader tries the final key first.

        `references`: the lock deletes take (`app.drives.references`). The packing (seconds
        for a drive-hour) runs outside it; the final put runs under it, and only while the zstd
        blob is still there: a drive deleted meanwhile took that blob, and a put after the
        delete would keep bytes no drive names (a CI run saw one)."""
        if not self.blobs.exists(zstd_key(sha256)):
            return False  # compacted already (a reprocessed drive), or deleted
        self.work_root.mkdir(mode=0o700, parents=True, exist_ok=True)
        names = [
            tempfile.mkstemp(prefix=f"{what}-", dir=self.work_root)
            for what in ("zst", "plain", "pack")
        ]
        for fd, _ in names:
            os.close(fd)
        compressed, plain, columns = (Path(name) for _, name in names)
        try:
            try:
                with self.blobs.open(zstd_key(sha256)) as stored, compressed.open("wb") as out:
                    while chunk := stored.read(CHUNK_BYTES):
                        out.write(chunk)
            except BlobMissingError:  # compacted already (or deleted) by another process
                return False
            packed: Path | None = None  # None: another process has put the final key
            if not self.blobs.exists(original_key(sha256)):
                unpacked = pa.CompressedInputStream(str(compressed), ORIGINAL_CODEC)
                with unpacked as source, plain.open("wb") as out:
                    while chunk := source.read(CHUNK_BYTES):
                        out.write(chunk)
                with columns.open("wb") as out:
                    packed = columns if csvpack.pack_file(plain, out) else compressed
            with references():
                if not self.blobs.exists(zstd_key(sha256)):
                    return False  # deleted (or compacted by another process) meanwhile
                if packed is not None and not self.blobs.exists(original_key(sha256)):
                    self.blobs.put_file(original_key(sha256), packed)
                self.blobs.delete(zstd_key(sha256))
            return True
        finally:
            for path in (compressed, plain, columns):
                path.unlink(missing_ok=True)

    def _put(self, sha256: str, path: Path) -> None:
        """An uncompressed original (of the layout before the blob store) to its final key."""
        fd, name = tempfile.mkstemp(prefix=f"{TEMP_PREFIX}pack-", dir=path.parent)
        encoded = Path(name)
        try:
            with os.fdopen(fd, "wb") as out:
                as_columns = csvpack.pack_file(path, out)
            if not as_columns:
                with (
                    path.open("rb") as source,
                    pa.CompressedOutputStream(name, ORIGINAL_CODEC) as out,
                ):
                    while chunk := source.read(CHUNK_BYTES):
                        out.write(chunk)
            self.blobs.put_file(original_key(sha256), encoded)
        finally:
            encoded.unlink(missing_ok=True)

    def open(self, sha256: str) -> BinaryIO | None:
        """A reader of the original bytes, streamed; None when they are not (or no longer)
        stored. Close it."""
        for key in (original_key(sha256), zstd_key(sha256)):
            try:
                stored = self.blobs.open(key)
            except BlobMissingError:
                continue
            prefix = stored.read(len(csvpack.MAGIC))
            if csvpack.is_packed_csv(prefix):
                return csvpack.reader(stored)
            return cast(
                BinaryIO, pa.CompressedInputStream(_Prefixed(prefix, stored), ORIGINAL_CODEC)
            )
        legacy = self._legacy(sha256)
        return legacy.open("rb") if legacy.is_file() else None

    def delete(self, sha256: str) -> None:
        """Forget these bytes (nothing happens if they are not stored)."""
        self.blobs.delete(original_key(sha256))
        self.blobs.delete(zstd_key(sha256))
        self._legacy(sha256).unlink(missing_ok=True)

    def migrate_layout(self, *, references: Callable[[], AbstractContextManager[object]]) -> int:
        """Move the originals of older layouts into today's: uncompressed files into the blob
        store, zstd blobs (of the layout before the CSV codec, or an upload's whose drive was
        not finished) to their final key; how many moved. Safe while the
        service runs (a reader finds each original in one place or the other) and in many
        processes at once (a blob is put whole; a missing one is skipped)."""
        moved = 0
        if self.work_root.is_dir():  # left by a process killed mid-compaction
            cutoff = time.time() - 3600
            for stale in self.work_root.iterdir():
                with contextlib.suppress(FileNotFoundError):
                    if stale.stat().st_mtime < cutoff:
                        stale.unlink()
        if self.legacy_root.is_dir():
            for path in sorted(self.legacy_root.glob("??/*")):
                sha256 = path.name
                if not _SHA256.match(sha256) or path.parent.name != sha256[:2]:
                    continue  # a temp file, or nothing of ours
                try:
                    if not self.blobs.exists(original_key(sha256)):
                        self._put(sha256, path)
                    path.unlink()
                except FileNotFoundError:  # another process moved it meanwhile
                    continue
                moved += 1
        for key in sorted(self.blobs.keys(ORIGINALS_PREFIX)):
            sha256 = original_hash(key)
            if key == zstd_key(sha256) and _SHA256.match(sha256):
                moved += self.compact(sha256, references=references)
        return moved


class _Prefixed(io.RawIOBase):
    """A stream whose first bytes were read already (to tell the encodings apart)."""

    def __init__(self, prefix: bytes, rest: BinaryIO) -> None:
        self._prefix = prefix
        self._rest = rest

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        if self._prefix:
            n = min(len(buffer), len(self._prefix))
            buffer[:n] = self._prefix[:n]
            self._prefix = self._prefix[n:]
            return n
        data = self._rest.read(len(buffer))
        buffer[: len(data)] = data
        return len(data)

    def close(self) -> None:
        self._rest.close()
        super().close()


_SHA256 = re.compile(r"^[0-9a-f]{64}$")
EVENTS_PREFIX = "events/"  # a wheel's raw events, packed (`app.drives.ingest.encode_events`)
UNIFORM_PREFIX = "uniform/"  # a wheel's corrected speed at 240 Hz (`results.pack_uniform`)


def content_key(prefix: str, blob: bytes) -> str:
    """A blob's key from its bytes: equal content is stored once, whichever rows name it."""
    sha256 = hashlib.sha256(blob).hexdigest()
    return f"{prefix}{sha256[:2]}/{sha256}"


@dataclass(frozen=True)
class WheelBlobs:
    """The wheels' bulky arrays in the blob store, each under its content key. A key is
    written before the row that names it is committed, and deleted only once no row names it
    (`app.drives.service.forget_unused_blobs`), so a reader of a committed row always finds its
    blob."""

    blobs: BlobStore

    def put(self, prefix: str, blob: bytes) -> str:
        key = content_key(prefix, blob)
        self.ensure(key, blob)
        return key

    def ensure(self, key: str, blob: bytes) -> None:
        """Put the blob under its key unless it is there (again, if a delete took it since)."""
        if not self.blobs.exists(key):
            self.blobs.put(key, blob)

    def get(self, key: str) -> bytes:
        return self.blobs.get(key)

    def discard(self, key: str) -> None:
        """Delete the blob (callers check first that no row names it)."""
        self.blobs.delete(key)


def wheel_blobs(settings: Settings) -> WheelBlobs:
    return WheelBlobs(blob_store(settings.data_dir, settings.blob_url))


def originals(settings: Settings) -> Originals:
    return Originals(
        blob_store(settings.data_dir, settings.blob_url),
        settings.uploads_dir,
        settings.data_dir / "compacting",
    )


def compact(db: Database, settings: Settings, sha256: str) -> bool:
    """`Originals.compact` under the lock deletes take."""
    return originals(settings).compact(sha256, references=lambda: references_locked(db, settings))


def migrate_layout(db: Database, settings: Settings) -> int:
    """`Originals.migrate_layout`, logged."""
    moved = originals(settings).migrate_layout(references=lambda: references_locked(db, settings))
    if moved:
        log.warning("moved %d original upload(s) into the blob store, compressed", moved)
    return moved


def discard(received: ReceivedFile) -> None:
    received.temp_path.unlink(missing_ok=True)


def remove_abandoned_uploads(settings: Settings) -> int:
    """Delete upload temp files untouched for `settings.abandoned_upload_after_s` (left by a
    process killed mid-upload); returns how many."""
    if not settings.uploads_dir.is_dir():
        return 0
    cutoff = time.time() - settings.abandoned_upload_after_s
    removed = 0
    for path in settings.uploads_dir.glob(f"{TEMP_PREFIX}*"):
        try:
            if path.stat().st_mtime < cutoff:
                path.unlink()
                removed += 1
        except FileNotFoundError:  # another process removed or kept it meanwhile
            continue
    if removed:
        where = settings.uploads_dir
        log.warning("removed %d abandoned upload temp file(s) from %s", removed, where)
    return removed
