"""An upload's multipart body, streamed from the socket straight into the uploads folder.

Starlette's form parser spools a file part to the system temp folder before the handler runs,
so the size limit could only be checked once the whole body had arrived (a 300 MB body against
a 5 MB limit was spooled whole), and the file was then copied a second time. Here the body is
parsed as it arrives: the file part is hashed and written to its temporary file beside its final
place, the small text fields are kept in memory (bounded), and the limit is enforced on the
declared `Content-Length` before a byte is read and on the bytes while they stream. The
caller's parse can begin on the file part while it is still arriving (a CSV is read as it is
written, `app.drives.storage.GrowingFile`), and a limit that parse passes ends the upload early.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import anyio
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.requests import Request

from app.core.config import Settings
from app.core.errors import BadInputError, TooLargeError, UploadStalledError
from app.drives.storage import GrowingFile, IncomingFile, ReceivedFile

if TYPE_CHECKING:  # python-multipart declares its callbacks' type for checkers only
    from python_multipart.multipart import MultipartCallbacks

FILE_FIELD = "file"
MAX_FIELD_BYTES = 64 * 1024  # a label or a pressure table, never megabytes
FORM_OVERHEAD_BYTES = 1 << 20  # boundaries, part headers and text fields beside the file
WRITE_BUFFER_BYTES = 1 << 20  # disk writes and hashing leave the event loop in these


class Parsing(Protocol):
    """A parse begun on the file part as it arrives (`app.drives.service.ParseInProgress`)."""

    def failed(self) -> BaseException | None: ...

    def wait(self) -> None: ...


@dataclass
class UploadForm:
    """The fields of an upload form; `file` is None when the form had no file part. `parsing`
    is the parse begun while the file arrived, when the caller asked for one."""

    fields: dict[str, str] = field(default_factory=dict)
    file: ReceivedFile | None = None
    filename: str | None = None
    parsing: Parsing | None = None


def _too_large(settings: Settings) -> TooLargeError:
    return TooLargeError(f"file is larger than the limit of {settings.max_upload_mb} MB")


class _PartReader:
    """python-multipart's callbacks for one upload form: the file part goes to its temporary
    file (through `buffer`), every other part into `form.fields` as bounded text."""

    def __init__(self, settings: Settings, parse: Callable[[Path, GrowingFile], Parsing] | None):
        self.settings = settings
        self.parse = parse
        self.form = UploadForm()
        self.incoming: IncomingFile | None = None
        self.buffer = bytearray()  # file bytes not yet written
        self._name = ""  # the current part's form field name
        self._headers: dict[bytes, bytes] = {}
        self._header = b""
        self._value = b""
        self._text = bytearray()

    def callbacks(self) -> MultipartCallbacks:
        return {
            "on_part_begin": self._part_begin,
            "on_header_field": self._header_field,
            "on_header_value": self._header_value,
            "on_header_end": self._header_end,
            "on_headers_finished": self._headers_finished,
            "on_part_data": self._part_data,
            "on_part_end": self._part_end,
        }

    @property
    def in_file(self) -> bool:
        return self._name == FILE_FIELD and self.incoming is not None

    def _part_begin(self) -> None:
        self._headers = {}

    def _header_field(self, data: bytes, start: int, end: int) -> None:
        self._header += data[start:end]

    def _header_value(self, data: bytes, start: int, end: int) -> None:
        self._value += data[start:end]

    def _header_end(self) -> None:
        self._headers[self._header.lower()] = self._value
        self._header, self._value = b"", b""

    def _headers_finished(self) -> None:
        _, options = parse_options_header(self._headers.get(b"content-disposition", b""))
        self._name = options.get(b"name", b"").decode("utf-8", "replace")
        self._text.clear()
        # The part named "file" is the file, with a file name or without one (a script may
        # leave it out or send it empty: the drive is then called "upload").
        if self._name == FILE_FIELD:
            if self.incoming is not None:
                raise BadInputError("the form has more than one 'file' part")
            self.form.filename = options.get(b"filename", b"").decode("utf-8", "replace")
            if "\x00" in self.form.filename:
                raise BadInputError("the file name contains a NUL character")
            self.incoming = IncomingFile(self.settings)
            if self.parse is not None:
                self.form.parsing = self.parse(self.incoming.path, self.incoming.growing)

    def _part_data(self, data: bytes, start: int, end: int) -> None:
        if self.in_file:
            self.buffer.extend(data[start:end])
            return
        self._text.extend(data[start:end])
        if len(self._text) > MAX_FIELD_BYTES:
            raise BadInputError(
                f"form field {self._name[:40]!r} is longer than {MAX_FIELD_BYTES} bytes"
            )

    def _part_end(self) -> None:
        if self.in_file:
            return
        if self._name in self.form.fields:
            raise BadInputError(f"form field {self._name[:40]!r} is given twice")
        try:
            self.form.fields[self._name] = self._text.decode("utf-8")
        except UnicodeDecodeError:
            raise BadInputError(f"form field {self._name[:40]!r} is not UTF-8 text") from None

    async def flush(self) -> None:
        """Write the buffered file bytes (off the event loop)."""
        if self.incoming is not None and self.buffer:
            data = bytes(self.buffer)
            self.buffer.clear()
            await anyio.to_thread.run_sync(self.incoming.write, data)

    def raise_early_refusal(self) -> None:
        """A limit the parse has passed (events per wheel, duration) ends the upload now, not
        after the rest of the body."""
        early = self.form.parsing.failed() if self.form.parsing is not None else None
        if isinstance(early, BadInputError | TooLargeError):
            raise early


async def receive_form(
    request: Request,
    settings: Settings,
    parse: Callable[[Path, GrowingFile], Parsing] | None = None,
) -> UploadForm:
    """Parse a ``multipart/form-data`` body; the caller owns (and must keep or discard) the
    returned file. Raises `BadInputError` or `TooLargeError`, leaving no file behind.

    `parse` is begun on the file part as soon as it starts (`UploadForm.parsing`), reading
    the bytes as they are written."""
    content_type, params = parse_options_header(request.headers.get("content-type", ""))
    if content_type != b"multipart/form-data" or not params.get(b"boundary"):
        raise BadInputError("the body must be multipart/form-data with a 'file' part")
    limit = settings.max_upload_bytes + FORM_OVERHEAD_BYTES
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise _too_large(settings)  # answered before the body is read
    reader = _PartReader(settings, parse)
    parser = MultipartParser(params[b"boundary"], callbacks=reader.callbacks())
    received = 0
    chunks = request.stream().__aiter__()
    try:
        while True:
            try:
                with anyio.fail_after(settings.upload_stall_s):
                    chunk = await chunks.__anext__()
            except StopAsyncIteration:
                break
            except TimeoutError:
                # A client that stopped sending holds a connection, a parse thread and three
                # descriptors: after `upload_stall_s` without a byte it is let go.
                raise UploadStalledError(
                    f"the upload stalled: no bytes for {settings.upload_stall_s:g} s"
                ) from None
            received += len(chunk)
            if received > limit:
                raise _too_large(settings)
            try:
                parser.write(chunk)
            except (BadInputError, TooLargeError):
                raise
            except Exception as exc:  # python-multipart's parse errors
                raise BadInputError(f"the multipart body is malformed: {exc}") from None
            if len(reader.buffer) >= WRITE_BUFFER_BYTES:
                await reader.flush()
                reader.raise_early_refusal()
        parser.finalize()
        await reader.flush()
        if reader.incoming is not None:
            reader.form.file = reader.incoming.finish()
    except BaseException:
        if reader.incoming is not None:
            reader.incoming.discard()  # a parse waiting for more bytes ends at once
        if reader.form.parsing is not None:
            await anyio.to_thread.run_sync(reader.form.parsing.wait)
        raise
    return reader.form
