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


def receive(source: BinaryIO, settings: Settings) -> ReceivedFile:
    """Stream `source` to disk in chunks, hashing it; never holds the file in memory."""
    settings.prepare_dirs()
    digest = hashlib.sha256()
    size = 0
    fd, name = tempfile.mkstemp(prefix=TEMP_PREFIX, dir=settings.uploads_dir)
    path = Path(name)
    try:
        with os.fdopen(fd, "wb") as out:
            while chunk := source.read(CHUNK_BYTES):
                size += len(chunk)
                if size > settings.max_upload_bytes:
                    raise TooLargeError(
                        f"file is larger than the limit of {settings.max_upload_mb} MB"
                    )
                digest.update(chunk)
                out.write(chunk)
        if size == 0:
            raise BadInputError("file is empty")
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    return ReceivedFile(temp_path=path, sha256=digest.hexdigest(), size=size)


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
