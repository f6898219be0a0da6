"""A deadline for a request's line and headers (issue 22, defect 7): uvicorn has none.

Without it a client that opens a connection and sends nothing, or trickles a header byte every
few seconds (slowloris), holds the connection for as long as it likes: uvicorn's keep-alive
timer runs only between requests, and every byte received resets it. Each such connection is
a socket and a descriptor of a web process, and a few thousand of them take the process's
descriptor limit. The upload body has its own deadline (`upload_stall_s`, in the upload's
reader); this is the one before the request exists.

The deadline runs from the connection's start, and again from each response's end (a kept-alive
connection's next request); the connection is answered 408 and closed when it passes before the
request's headers are complete. `TPMS_HEADER_TIMEOUT_S` (20 s: Apache's mod_reqtimeout allows
20-40 s, nginx 60 s; a browser sends its headers in one packet).
"""

from __future__ import annotations

import asyncio
from typing import ClassVar

import h11
from uvicorn.protocols.http.h11_impl import H11Protocol

from app.core.config import Settings

_TIMEOUT_BODY = b"the request's headers came too slowly\n"
_TIMEOUT_RESPONSE = (
    b"HTTP/1.1 408 Request Timeout\r\ncontent-type: text/plain; charset=utf-8\r\n"
    b"connection: close\r\ncontent-length: %d\r\n\r\n%s" % (len(_TIMEOUT_BODY), _TIMEOUT_BODY)
)


class HeaderDeadlineProtocol(H11Protocol):
    """uvicorn's h11 protocol with a deadline for each request's headers (`serve` passes it
    as ``http=``; a class uvicorn can import by name in each web process)."""

    timeout_s: ClassVar[float | None] = None  # read from the settings at the first connection
    _deadline: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm()

    def _arm(self) -> None:
        if HeaderDeadlineProtocol.timeout_s is None:
            HeaderDeadlineProtocol.timeout_s = Settings().header_timeout_s
        self._disarm()
        self._deadline = self.loop.call_later(HeaderDeadlineProtocol.timeout_s, self._passed)

    def _disarm(self) -> None:
        if self._deadline is not None:
            self._deadline.cancel()
            self._deadline = None

    def handle_events(self) -> None:
        super().handle_events()
        if self.conn.their_state is not h11.IDLE:  # the headers are in: the request runs
            self._disarm()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing():
            self._arm()  # the next request's headers on this connection
            if self.conn.their_state is not h11.IDLE:  # a pipelined one is in already
                self._disarm()

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)

    def _passed(self) -> None:
        self._deadline = None
        if self.conn.their_state is h11.IDLE and not self.transport.is_closing():
            # No request to answer in h11's terms: the status line is written as bytes.
            self.transport.write(_TIMEOUT_RESPONSE)
            self.transport.close()
