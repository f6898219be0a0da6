"""The token bucket against its definition, on a clock the test moves."""

from __future__ import annotations

import pytest

from app.core.ratelimit import RateLimiter


class Clock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def test_a_burst_then_the_average_rate():
    clock = Clock()
    limiter = RateLimiter(rate_per_s=2.0, burst=3, clock=clock)
    assert [limiter.take("a") for _ in range(3)] == [0.0, 0.0, 0.0], "the burst is free"
    assert limiter.take("a") == pytest.approx(0.5), "empty: one request per 1/rate s"
    clock.now_s += 0.5  # refilled one request's worth (the refused one spent nothing)
    assert limiter.take("a") == 0.0
    assert limiter.take("a") == pytest.approx(0.5)
    clock.now_s += 60.0
    assert [limiter.take("a") for _ in range(4)][-1] == pytest.approx(0.5), "full again: 3"


def test_each_key_has_its_own_budget():
    limiter = RateLimiter(rate_per_s=1.0, burst=1, clock=Clock())
    assert limiter.take("token:1") == 0.0
    assert limiter.take("token:1") > 0.0
    assert limiter.take("token:2") == 0.0, "another credential is not slowed by the first"


def test_the_table_of_buckets_stays_bounded_and_drops_the_idlest():
    clock = Clock()
    limiter = RateLimiter(rate_per_s=1.0, burst=1, clock=clock, max_keys=3)
    for key in ("a", "b", "c"):
        limiter.take(key)
    limiter.take("a")  # a is now the most recently used
    limiter.take("d")  # over the bound: b, the idlest, goes
    assert list(limiter._buckets) == ["c", "a", "d"]
    assert limiter.take("b") == 0.0, "a dropped bucket comes back full"
