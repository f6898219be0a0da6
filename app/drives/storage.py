"""Original uploads, kept byte for byte under ``data_dir/uploads`` and named by their SHA-256."""

from __future__ import annotations

import hashlib
import io
import logging
import os
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Protocol

from app.core.config import Settings
from app.core.errors import BadInputError, TooLargeError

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


class OriginalStore(Protocol):
    """Where the original uploads live, each named by its SHA-256 (identical bytes are kept
    once). Every web replica and worker must reach the same store; an object store would
    implement these three calls (and serve `/file` from a stream instead of a path)."""

    def keep(self, received: ReceivedFile) -> None:
        """Take over a received upload's temp file (a no-op if those bytes are kept already)."""

    def local_path(self, sha256: str) -> Path | None:
        """The file to send for these bytes; None when they are not (or no longer) stored."""

    def delete(self, sha256: str) -> None:
        """Forget these bytes (nothing happens if they are not stored)."""


@dataclass(frozen=True)
class LocalOriginals:
    """Originals in a directory, ``<root>/<2 hex>/<sha256>``: the data directory on one machine,
    a volume every replica mounts when scaled out (docker-compose.yml's `uploads`)."""

    root: Path

    def _path(self, sha256: str) -> Path:
        return self.root / sha256[:2] / sha256

    def keep(self, received: ReceivedFile) -> None:
        target = self._path(received.sha256)
        target.parent.mkdir(parents=True, exist_ok=True)
        if target.exists():
            received.temp_path.unlink(missing_ok=True)
        else:
            os.replace(received.temp_path, target)  # atomic: readers never see half a file

    def local_path(self, sha256: str) -> Path | None:
        path = self._path(sha256)
        return path if path.exists() else None

    def delete(self, sha256: str) -> None:
        self._path(sha256).unlink(missing_ok=True)


def originals(settings: Settings) -> OriginalStore:
    return LocalOriginals(settings.uploads_dir)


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
