"""Where the bulky bytes live: one interface, a directory or an S3-compatible object store.

Keys are paths of ``/``-separated parts (``originals/ab/ab12....zst``). A blob is written whole
or not at all (a reader never sees half of one), and rewriting a key replaces it whole; deleting
a missing key is not an error. Every web process and worker of a deployment must reach the same
store: the data directory on one machine, an object store (MinIO, S3) when scaled out.

``TPMS_BLOB_URL`` unset: ``<data_dir>/blobs``. ``s3://bucket/prefix``: that bucket (created if
missing), through boto3 with its usual configuration: ``AWS_ENDPOINT_URL`` for MinIO or any
other S3-compatible endpoint, ``AWS_ACCESS_KEY_ID`` / ``AWS_SECRET_ACCESS_KEY``,
``AWS_DEFAULT_REGION``.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Protocol
from urllib.parse import urlsplit

from app.core.errors import NotFoundError, ServiceUnavailableError

_KEY = re.compile(r"^[A-Za-z0-9_.-]+(/[A-Za-z0-9_.-]+)*$")
COPY_CHUNK_BYTES = 1 << 20


class BlobMissingError(NotFoundError):
    """A key the store does not hold (a 404 where a request asked for it)."""


class BlobStoreUnavailableError(ServiceUnavailableError):
    """The object store cannot be reached, or says it cannot serve now (a 5xx after boto3's
    retries): a 503 with Retry-After to a client, as a database outage is, not a 500."""


# S3 error codes that mean "not now" rather than "never" (the rest of 5xx are by status).
_S3_BUSY_CODES = {"SlowDown", "ServiceUnavailable", "RequestTimeout", "InternalError"}


def check_key(key: str) -> str:
    if not _KEY.match(key) or any(part in (".", "..") for part in key.split("/")):
        raise ValueError(f"a blob key is /-separated names of letters, digits, _ . -: {key!r}")
    return key


class BlobStore(Protocol):
    def put(self, key: str, data: bytes) -> None:
        """Store `data` under `key`, replacing what was there."""

    def put_file(self, key: str, path: Path) -> None:
        """Store a local file's bytes under `key` (the file stays; large files stream)."""

    def get(self, key: str) -> bytes:
        """The blob's bytes; `BlobMissingError` when there is none."""

    def open(self, key: str) -> BinaryIO:
        """A reader of the blob, from its start, streamed; `BlobMissingError` when there is
        none. Close it."""

    def exists(self, key: str) -> bool: ...

    def delete(self, key: str) -> None:
        """Forget the blob (nothing happens when there is none)."""

    def keys(self, prefix: str = "") -> Iterator[str]:
        """Every key that starts with `prefix`."""

    def entries(self, prefix: str = "") -> Iterator[tuple[str, float]]:
        """Every key that starts with `prefix`, with when it was written (epoch seconds)."""


@dataclass(frozen=True)
class LocalBlobs:
    """Blobs as files under `root`: written to a temporary file beside their place and renamed
    over it, so a reader (or a crash) never sees half a blob."""

    root: Path

    def _path(self, key: str) -> Path:
        return self.root / check_key(key)

    def _write(self, key: str, fill) -> None:
        target = self._path(key)
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, temp = tempfile.mkstemp(prefix=".incoming-", dir=target.parent)
        try:
            with os.fdopen(fd, "wb") as out:
                fill(out)
            os.replace(temp, target)
        except BaseException:
            Path(temp).unlink(missing_ok=True)
            raise

    def put(self, key: str, data: bytes) -> None:
        self._write(key, lambda out: out.write(data))

    def put_file(self, key: str, path: Path) -> None:
        def copy(out: BinaryIO) -> None:
            with path.open("rb") as source:
                while chunk := source.read(COPY_CHUNK_BYTES):
                    out.write(chunk)

        self._write(key, copy)

    def get(self, key: str) -> bytes:
        try:
            return self._path(key).read_bytes()
        except FileNotFoundError:
            raise BlobMissingError(f"blob {key} is missing from the store") from None

    def open(self, key: str) -> BinaryIO:
        try:
            return self._path(key).open("rb")
        except FileNotFoundError:
            raise BlobMissingError(f"blob {key} is missing from the store") from None

    def exists(self, key: str) -> bool:
        return self._path(key).is_file()

    def delete(self, key: str) -> None:
        self._path(key).unlink(missing_ok=True)

    def keys(self, prefix: str = "") -> Iterator[str]:
        return (key for key, _ in self.entries(prefix))

    def entries(self, prefix: str = "") -> Iterator[tuple[str, float]]:
        if not self.root.is_dir():
            return
        for path in sorted(self.root.rglob("*")):
            key = path.relative_to(self.root).as_posix()
            if path.is_file() and not path.name.startswith(".incoming-") and key.startswith(prefix):
                try:
                    yield key, path.stat().st_mtime
                except FileNotFoundError:  # deleted meanwhile
                    continue


class S3Blobs:
    """Blobs as objects of one bucket, under a key prefix. A PUT is atomic in S3: a reader
    gets the old object or the new one, never a part."""

    def __init__(self, bucket: str, prefix: str = "", client: Any = None) -> None:
        import boto3  # the `s3` extra; only a deployment with an object store needs it
        from botocore.config import Config

        self.bucket = bucket
        self.prefix = prefix.strip("/") + "/" if prefix.strip("/") else ""
        # Timeouts and retries: an unreachable store must fail a request, not hang it.
        config = Config(connect_timeout=5, read_timeout=60, retries={"max_attempts": 5})
        self.client = client or boto3.client("s3", config=config)
        self._errors = self.client.exceptions
        self._ensure_bucket()

    def _ensure_bucket(self) -> None:
        from botocore.exceptions import ClientError

        try:
            with self._reachable():
                self.client.head_bucket(Bucket=self.bucket)
        except ClientError as exc:
            if exc.response.get("Error", {}).get("Code") not in ("404", "NoSuchBucket"):
                raise
            # Another process may make it meanwhile.
            with contextlib.suppress(
                self._errors.BucketAlreadyOwnedByYou, self._errors.BucketAlreadyExists
            ):
                self.client.create_bucket(Bucket=self.bucket)

    def _key(self, key: str) -> str:
        return self.prefix + check_key(key)

    @contextlib.contextmanager
    def _reachable(self) -> Iterator[None]:
        """botocore's outage errors as `BlobStoreUnavailableError`; any other error as it is."""
        from boto3.exceptions import S3UploadFailedError
        from botocore.exceptions import ClientError, HTTPClientError
        from botocore.exceptions import ConnectionError as S3ConnectionError

        try:
            yield
        except (S3ConnectionError, HTTPClientError) as exc:  # refused, timed out, cut off
            raise BlobStoreUnavailableError(
                "the object store cannot be reached; try again shortly"
            ) from exc
        except (ClientError, S3UploadFailedError) as exc:
            # upload_file wraps the ClientError (as its context) in an S3UploadFailedError.
            cause = exc if isinstance(exc, ClientError) else exc.__context__
            if isinstance(cause, ClientError) and _s3_busy(cause):
                raise BlobStoreUnavailableError(
                    "the object store cannot serve now; try again shortly"
                ) from exc
            if isinstance(cause, (S3ConnectionError, HTTPClientError)):
                raise BlobStoreUnavailableError(
                    "the object store cannot be reached; try again shortly"
                ) from exc
            raise

    def put(self, key: str, data: bytes) -> None:
        with self._reachable():
            self.client.put_object(Bucket=self.bucket, Key=self._key(key), Body=data)

    def put_file(self, key: str, path: Path) -> None:
        with self._reachable():  # multipart when large
            self.client.upload_file(str(path), self.bucket, self._key(key))

    def _body(self, key: str) -> Any:
        try:
            with self._reachable():
                return self.client.get_object(Bucket=self.bucket, Key=self._key(key))["Body"]
        except self._errors.NoSuchKey:
            raise BlobMissingError(f"blob {key} is missing from the store") from None

    def get(self, key: str) -> bytes:
        body = self._body(key)
        try:
            return body.read()
        finally:
            body.close()

    def open(self, key: str) -> BinaryIO:
        return self._body(key)

    def exists(self, key: str) -> bool:
        from botocore.exceptions import ClientError

        try:
            with self._reachable():
                self.client.head_object(Bucket=self.bucket, Key=self._key(key))
        except ClientError as exc:
            if exc.response.get("Error", {}).get("Code") in ("404", "NoSuchKey", "NotFound"):
                return False
            raise
        return True

    def delete(self, key: str) -> None:
        with self._reachable():
            self.client.delete_object(Bucket=self.bucket, Key=self._key(key))

    def keys(self, prefix: str = "") -> Iterator[str]:
        return (key for key, _ in self.entries(prefix))

    def entries(self, prefix: str = "") -> Iterator[tuple[str, float]]:
        pages = self.client.get_paginator("list_objects_v2").paginate(
            Bucket=self.bucket, Prefix=self.prefix + prefix
        )
        with self._reachable():
            for page in pages:
                for item in page.get("Contents", []):
                    yield item["Key"][len(self.prefix) :], item["LastModified"].timestamp()


def _s3_busy(error: Any) -> bool:
    status = error.response.get("ResponseMetadata", {}).get("HTTPStatusCode") or 0
    return status >= 500 or error.response.get("Error", {}).get("Code") in _S3_BUSY_CODES


_stores: dict[tuple[str, str], BlobStore] = {}
_stores_lock = threading.Lock()


def blob_store(data_dir: Path, blob_url: str | None) -> BlobStore:
    """The store the settings name (one per process and URL: an S3 client is reused)."""
    if not blob_url:
        return LocalBlobs(data_dir / "blobs")
    parts = urlsplit(blob_url)
    if parts.scheme != "s3" or not parts.netloc:
        raise ValueError(f"TPMS_BLOB_URL must be s3://bucket[/prefix], got {blob_url!r}")
    with _stores_lock:
        key = (blob_url, os.environ.get("AWS_ENDPOINT_URL", ""))
        if key not in _stores:
            _stores[key] = S3Blobs(parts.netloc, parts.path)
        return _stores[key]
