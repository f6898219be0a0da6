"""How long an idle HTTP connection stays open: the server closes one idle this long, so our
own clients (the upload command, the benchmarks', the tests') drop theirs sooner. A client that
sends on a connection at the moment the server closes it gets "Server disconnected without
sending a response" (httpx retries nothing it may have sent); seen under load, when a script
spends seconds between two requests (reading a zip member, simulating a drive)."""

from __future__ import annotations

import httpx

SERVER_KEEP_ALIVE_S = 5.0  # uvicorn's default, stated where the clients can see it
CLIENT_LIMITS = httpx.Limits(keepalive_expiry=SERVER_KEEP_ALIVE_S / 2)
