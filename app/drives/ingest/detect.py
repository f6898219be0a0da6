"""What a file is, from its first bytes (not its name): CSV (plain or gzip/bzip2/zstd),
Parquet, MDF 3.x/4.x; and a compressed CSV opened as a decompressing stream, held to the
decompressed-size limit."""

from __future__ import annotations

import io
from pathlib import Path
from typing import BinaryIO

import pyarrow as pa

from app.core.errors import BadInputError, TooLargeError
from app.drives.ingest.common import Arriving, IngestLimits

PARQUET_MAGIC = b"PAR1"


MDF_MAGIC = b"MDF     "


ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a zip's first entry, or an empty zip


# An MDF 4 file its logger did not finalise (power lost mid-drive); asammdf reads and finalises it.
UNFINISHED_MDF_MAGIC = b"UnFinMF "


# Compressed CSV: the codec pyarrow decompresses it with, and the format name a drive records.
COMPRESSED_CSV = {
    b"\x1f\x8b": ("gzip", "csv.gz"),
    b"BZh": ("bz2", "csv.bz2"),
    b"\x28\xb5\x2f\xfd": ("zstd", "csv.zst"),
}


CODEC_OF_FORMAT = {fmt: codec for codec, fmt in COMPRESSED_CSV.values()}


class _Decompressed(io.RawIOBase):
    """A compressed file read as its content, refusing to unpack beyond `limit_bytes` (a small
    file can unpack to terabytes)."""

    def __init__(self, raw: BinaryIO, codec: str, limit_bytes: int) -> None:
        self._raw = raw
        self._stream = pa.CompressedInputStream(raw, codec)
        self._codec = codec
        self._limit = limit_bytes
        self._count = 0

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        try:
            data = self._stream.read(len(buffer))
        except (OSError, pa.ArrowException) as exc:
            raise BadInputError(f"not a readable {self._codec} file: {exc}") from None
        self._count += len(data)
        if self._count > self._limit:
            raise TooLargeError(
                f"the compressed file unpacks to more than the limit of "
                f"{self._limit / 2**20:,.0f} MB (TPMS_MAX_DECOMPRESSED_MB)"
            )
        buffer[: len(data)] = data
        return len(data)

    def close(self) -> None:
        if not self.closed:
            self._stream.close()
            self._raw.close()
        super().close()


def open_content(
    path: Path, arriving: Arriving | None, file_format: str, limits: IngestLimits
) -> BinaryIO:
    """The file's content from the start: its bytes, or a compressed CSV's decompressed text."""
    raw = path.open("rb") if arriving is None else arriving.open()
    codec = CODEC_OF_FORMAT.get(file_format)
    if codec is None:
        return raw
    return io.BufferedReader(_Decompressed(raw, codec, limits.max_decompressed_bytes))


def detect_format(
    path: Path, arriving: Arriving | None = None, limits: IngestLimits | None = None
) -> str:
    with path.open("rb") if arriving is None else arriving.open() as fh:
        head = fh.read(4096)
    if not head:
        raise BadInputError("file is empty")
    if head.startswith(PARQUET_MAGIC):
        return "parquet"
    if head.startswith(MDF_MAGIC):
        return mdf_version(head)
    if head.startswith(UNFINISHED_MDF_MAGIC):
        return "mdf4"
    if head.startswith(ZIP_MAGIC):
        # One upload is one drive; a campaign's zip is unpacked by its client, entry by entry.
        raise BadInputError(
            "file is a zip archive: a drive is one file; the vehicle page and "
            "`python -m app upload` send a zip's files as a drive each"
        )
    for magic, (_, file_format) in COMPRESSED_CSV.items():
        if head.startswith(magic):
            _check_compressed_csv(path, arriving, file_format, limits or IngestLimits())
            return file_format
    if not _is_text(head):
        raise BadInputError("file is not CSV, Parquet or MDF (binary content with no known header)")
    return "csv"


def _is_text(head: bytes) -> bool:
    """UTF-8 without NUL; a multi-byte character cut at the end of a 4096-byte sample is fine."""
    try:
        (head if len(head) < 4096 else head[:-4]).decode("utf-8")
    except UnicodeDecodeError:
        return False
    return b"\x00" not in head


def _check_compressed_csv(
    path: Path, arriving: Arriving | None, file_format: str, limits: IngestLimits
) -> None:
    """A compressed file must hold text: Parquet and MDF compress inside themselves."""
    with open_content(path, arriving, file_format, limits) as fh:
        head = fh.read(4096)
    if head.startswith((PARQUET_MAGIC, MDF_MAGIC, UNFINISHED_MDF_MAGIC)):
        inner = "Parquet" if head.startswith(PARQUET_MAGIC) else "MDF"
        raise BadInputError(
            f"file is a compressed {inner} file: upload the {inner} file itself (it compresses "
            "its data inside); only CSV is accepted compressed"
        )
    if not head:
        raise BadInputError("file is empty once decompressed")
    if not _is_text(head):
        raise BadInputError("file is compressed but holds no CSV (binary content)")


def mdf_version(head: bytes) -> str:
    """The format an MDF file records: ``mdf3`` or ``mdf4``, from its ID block's version."""
    return "mdf3" if head[8:9] in (b"2", b"3") else "mdf4"
