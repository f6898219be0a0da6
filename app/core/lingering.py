"""Early refusals reach every client: the unread part of a request body is drained (up to a
bound) before the refusal is sent, as nginx's lingering close does.

A server that answers an upload before reading it (a 404 for a vehicle that does not exist, a
401, a 503 while the database is down) and then closes the socket with the body's bytes still
unread makes the kernel reset the connection: curl and httpx read the answer first and show
it, Python's urllib and http.client (still sending) see "connection reset by peer" and never
learn why (issue 22, defect 12). Reading the rest of the body first costs at most
`DRAIN_BYTES` or `DRAIN_S`; a body declared larger than that is not drained (its refusal,
413 or other, comes at once, and such a client may see the reset).
"""

from __future__ import annotations

import anyio
from starlette.types import ASGIApp, Message, Receive, Scope, Send

DRAIN_BYTES = 16 * 1024 * 1024
DRAIN_S = 2.0


class DrainBeforeRefusal:
    def __init__(self, app: ASGIApp, *, max_bytes: int = DRAIN_BYTES, max_s: float = DRAIN_S):
        self.app, self.max_bytes, self.max_s = app, max_bytes, max_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not _has_body(scope):
            await self.app(scope, receive, send)
            return
        read = {"bytes": 0, "done": False}

        async def counting_receive() -> Message:
            message = await receive()
            if message["type"] == "http.request":
                read["bytes"] += len(message.get("body", b""))
                read["done"] = not message.get("more_body", False)
            elif message["type"] == "http.disconnect":
                read["done"] = True
            return message

        async def draining_send(message: Message) -> None:
            if message["type"] == "http.response.start" and not read["done"]:
                await self._drain(counting_receive, read, _declared_length(scope))
            await send(message)

        await self.app(scope, counting_receive, draining_send)

    async def _drain(self, receive: Receive, read: dict, declared: int | None) -> None:
        if declared is not None and declared - read["bytes"] > self.max_bytes:
            return  # more than the bound: refused at once
        drained = 0
        with anyio.move_on_after(self.max_s):
            while not read["done"] and drained <= self.max_bytes:
                before = read["bytes"]
                await receive()
                drained += read["bytes"] - before


def _header(scope: Scope, name: bytes) -> bytes | None:
    return next((value for key, value in scope["headers"] if key == name), None)


def _declared_length(scope: Scope) -> int | None:
    value = _header(scope, b"content-length")
    return int(value) if value is not None and value.isdigit() else None


def _has_body(scope: Scope) -> bool:
    declared = _declared_length(scope)
    return bool(declared) or _header(scope, b"transfer-encoding") is not None
