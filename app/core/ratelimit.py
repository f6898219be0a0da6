"""A token bucket per credential: `rate_per_s` requests a second on average, bursts of `burst`."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from app.core.errors import TooManyRequestsError


class RateLimiter:
    """Buckets in this process's memory, keyed by credential ("token:12", "session:3"). The
    oldest idle buckets are dropped past `max_keys`, so a stream of bad credentials cannot
    grow it (a dropped bucket is a full one, which is what an idle credential has anyway)."""

    def __init__(
        self,
        rate_per_s: float,
        burst: int,
        *,
        clock: Callable[[], float] = time.monotonic,
        max_keys: int = 10_000,
    ) -> None:
        self.rate_per_s, self.burst, self._clock, self._max_keys = (
            rate_per_s,
            burst,
            clock,
            max_keys,
        )
        self._buckets: dict[str, tuple[float, float]] = {}  # key -> (tokens, at)
        self._lock = threading.Lock()

    def take(self, key: str) -> float:
        """Spend one request of `key`'s budget: 0 if allowed, else the seconds to wait."""
        now = self._clock()
        with self._lock:
            tokens, at = self._buckets.pop(key, (float(self.burst), now))
            tokens = min(float(self.burst), tokens + (now - at) * self.rate_per_s)
            wait_s = 0.0
            if tokens >= 1.0:
                tokens -= 1.0
            else:
                wait_s = (1.0 - tokens) / self.rate_per_s
            self._buckets[key] = (tokens, now)  # re-inserted: dict order is least recent first
            while len(self._buckets) > self._max_keys:
                del self._buckets[next(iter(self._buckets))]
            return wait_s


class ConcurrencyLimit:
    """At most `limit` at once per key (uploads in flight per user, in this process)."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self._held: dict[str, int] = {}
        self._lock = threading.Lock()

    @contextmanager
    def hold(self, key: str, what: str) -> Iterator[None]:
        """One of `key`'s places for the block; TooManyRequestsError when all are taken."""
        with self._lock:
            if self._held.get(key, 0) >= self.limit:
                raise TooManyRequestsError(
                    f"{self.limit} {what} of this user are in progress already; wait for one "
                    "to finish",
                    5.0,
                )
            self._held[key] = self._held.get(key, 0) + 1
        try:
            yield
        finally:
            with self._lock:
                self._held[key] -= 1
                if not self._held[key]:
                    del self._held[key]
