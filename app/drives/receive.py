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
from typing import Protocol

import anyio
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.requests import Request

from app.core.config import Settings
from app.core.errors import BadInputError, TooLargeError
from app.drives.storage import GrowingFile, IncomingFile, ReceivedFile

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

    form = UploadForm()
    state: dict = {"name": None, "filename": None, "header": b"", "value": b"", "headers": {}}
    incoming: IncomingFile | None = None
    buffer = bytearray()
    text = bytearray()

    def on_part_begin() -> None:
        state["headers"] = {}

    def on_header_field(data: bytes, start: int, end: int) -> None:
        state["header"] += data[start:end]

    def on_header_value(data: bytes, start: int, end: int) -> None:
        state["value"] += data[start:end]

    def on_header_end() -> None:
        state["headers"][state["header"].lower()] = state["value"]
        state["header"], state["value"] = b"", b""

    def on_headers_finished() -> None:
        nonlocal incoming
        _disposition, options = parse_options_header(
            state["headers"].get(b"content-disposition", b"")
        )
        name = options.get(b"name", b"").decode("utf-8", "replace")
        state["name"] = name
        text.clear()
        if name == FILE_FIELD and b"filename" in options:
            if incoming is not None:
                raise BadInputError("the form has more than one 'file' part")
            form.filename = options[b"filename"].decode("utf-8", "replace")
            incoming = IncomingFile(settings)
            if parse is not None:
                form.parsing = parse(incoming.path, incoming.growing)

    def on_part_data(data: bytes, start: int, end: int) -> None:
        if state["name"] == FILE_FIELD and incoming is not None:
            buffer.extend(data[start:end])
        else:
            text.extend(data[start:end])
            if len(text) > MAX_FIELD_BYTES:
                raise BadInputError(
                    f"form field {state['name'][:40]!r} is longer than {MAX_FIELD_BYTES} bytes"
                )

    def on_part_end() -> None:
        name = state["name"]
        if name != FILE_FIELD or incoming is None:
            if name in form.fields:
                raise BadInputError(f"form field {name[:40]!r} is given twice")
            try:
                form.fields[name] = text.decode("utf-8")
            except UnicodeDecodeError:
                raise BadInputError(f"form field {name[:40]!r} is not UTF-8 text") from None

    parser = MultipartParser(
        params[b"boundary"],
        callbacks={
            "on_part_begin": on_part_begin,
            "on_header_field": on_header_field,
            "on_header_value": on_header_value,
            "on_header_end": on_header_end,
            "on_headers_finished": on_headers_finished,
            "on_part_data": on_part_data,
            "on_part_end": on_part_end,
        },
    )
    received = 0
    try:
        async for chunk in request.stream():
            received += len(chunk)
            if received > limit:
                raise _too_large(settings)
            try:
                parser.write(chunk)
            except (BadInputError, TooLargeError):
                raise
            except Exception as exc:  # python-multipart's parse errors
                raise BadInputError(f"the multipart body is malformed: {exc}") from None
            if incoming is not None and len(buffer) >= WRITE_BUFFER_BYTES:
                data = bytes(buffer)
                buffer.clear()
                await anyio.to_thread.run_sync(incoming.write, data)
                # A limit the parse has passed (events per wheel, duration) ends the upload
                # now, not after the rest of the body.
                if form.parsing is not None:
                    early = form.parsing.failed()
                    if isinstance(early, BadInputError | TooLargeError):
                        raise early
        parser.finalize()
        if incoming is not None:
            if buffer:
                await anyio.to_thread.run_sync(incoming.write, bytes(buffer))
                buffer.clear()
            form.file = incoming.finish()
    except BaseException:
        if incoming is not None:
            incoming.discard()  # a parse waiting for more bytes ends at once
        if form.parsing is not None:
            await anyio.to_thread.run_sync(form.parsing.wait)
        raise
    return form
