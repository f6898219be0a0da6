"""Original uploads, kept byte for byte under ``data_dir/uploads`` and named by their SHA-256."""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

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

    def write(self, chunk: bytes) -> None:
        self.size += len(chunk)
        if self.size > self._settings.max_upload_bytes:
            raise TooLargeError(
                f"file is larger than the limit of {self._settings.max_upload_mb} MB"
            )
        self._digest.update(chunk)
        self._out.write(chunk)

    def finish(self) -> ReceivedFile:
        self._out.close()
        if self.size == 0:
            self.discard()
            raise BadInputError("file is empty")
        return ReceivedFile(temp_path=self.path, sha256=self._digest.hexdigest(), size=self.size)

    def discard(self) -> None:
        self._out.close()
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


def final_path(settings: Settings, sha256: str) -> Path:
    return settings.uploads_dir / sha256[:2] / sha256


def keep(received: ReceivedFile, settings: Settings) -> Path:
    """Move the upload to its content-addressed place (a no-op if the same bytes are there)."""
    target = final_path(settings, received.sha256)
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.exists():
        received.temp_path.unlink(missing_ok=True)
    else:
        os.replace(received.temp_path, target)
    return target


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
