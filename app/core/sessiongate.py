"""A moment when no session of the process is open, to replace every pooled connection in.

Why: a process that cannot write the `-wal`/`-shm` files beside a SQLite database (left by a
process killed after a write) maps the `-shm` read-only, and SQLite keeps one mapping per file
and process, shared by all of the process's connections, old and new, until the last one
closes. Dropping the pools while a session is out therefore fixes nothing once the files are
writable again: its connection keeps the read-only mapping alive for the next ones, and under
load some session is out at every moment (issue 22, defect 10). The pools must be dropped when
no connection is out at all, and no new one may be drawn until they are.

Sessions take a lease; `drained(action)` stops new leases, waits until the open ones are
returned and runs `action` with none out. The wait is bounded on both sides: a session that
does not end within `wait_s` makes the drain give up (it is tried again at the next trigger),
and a new session waits at most that long. A thread that already holds a lease is never made
to wait (a session opened inside another), so the drain cannot deadlock on its own caller.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager


class SessionGate:
    def __init__(self, *, wait_s: float = 2.0, min_interval_s: float = 1.0) -> None:
        self.wait_s = wait_s
        self.min_interval_s = min_interval_s
        self._cond = threading.Condition()
        self._out = 0
        self._draining = False
        self._last_drain = -float("inf")
        self._held = threading.local()

    @contextmanager
    def lease(self) -> Iterator[None]:
        held = getattr(self._held, "count", 0)
        with self._cond:
            if not held and self._draining:
                self._cond.wait_for(lambda: not self._draining, timeout=self.wait_s)
            self._out += 1
        # Counted up and down, not restored: coroutines of one event-loop thread interleave.
        self._held.count = held + 1
        try:
            yield
        finally:
            self._held.count -= 1
            with self._cond:
                self._out -= 1
                if self._out == 0:
                    self._cond.notify_all()

    def drained(self, action: Callable[[], None]) -> bool:
        """Run `action` at a moment no lease is out; False (and not run) if another drain is
        under way, one ran less than `min_interval_s` ago, or the leases did not come back
        within `wait_s`. Call it from a thread that holds no lease."""
        with self._cond:
            now = time.monotonic()
            if self._draining or now - self._last_drain < self.min_interval_s:
                return False
            self._draining = True
            self._last_drain = now
            try:
                if not self._cond.wait_for(lambda: self._out == 0, timeout=self.wait_s):
                    return False
                action()
                return True
            finally:
                self._draining = False
                self._cond.notify_all()

    def drain_soon(self, action: Callable[[], None]) -> None:
        """`drained(action)` on a thread of its own: the caller may hold a lease."""
        if self._draining or time.monotonic() - self._last_drain < self.min_interval_s:
            return  # a read without the lock: `drained` checks again under it
        threading.Thread(target=self.drained, args=(action,), name="db-drain", daemon=True).start()
