"""What a request handler can ask for; named aliases keep route signatures readable."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Protocol

from fastapi import Depends, Path, Query, Request

from app.core.config import Settings
from app.core.db import MAX_ID, Database
from app.core.ratelimit import ConcurrencyLimit, RateLimiter


class DriveQueue(Protocol):
    """Where a drive's wake-up goes; the app is handed one where it is built (app.main gives
    it `app.worker.queue.JobQueue`): the web layer does not import the worker."""

    def enqueue(self, drive_id: int) -> bool: ...

    def rejudge(self, vehicle_id: int) -> bool:
        """Ask a worker to store the vehicle's judgement from where it stopped being valid."""
        ...

    def remind_rejudge(self, vehicle_id: int) -> bool:
        """`rejudge`, at most every few seconds per vehicle (status views ask for it)."""
        ...


@dataclass
class AppContext:
    settings: Settings
    db: Database
    queue: DriveQueue
    rate_limiter: RateLimiter
    upload_slots: ConcurrencyLimit


def get_context(request: Request) -> AppContext:
    return request.app.state.context


Context = Annotated[AppContext, Depends(get_context)]

# A larger id in a URL is a 422 naming the parameter, not an OverflowError (500) in the driver.
Id = Annotated[int, Path(ge=1, le=MAX_ID)]
IdQuery = Annotated[int | None, Query(ge=1, le=MAX_ID)]


MAX_PAGE = 1000
DEFAULT_PAGE = 100


@dataclass(frozen=True)
class BoundedPage:
    """`?limit=&offset=` of a list: every list is served a page at a time (`DEFAULT_PAGE`
    unless asked, at most `MAX_PAGE`), whatever the fleet's size; its total is in
    `X-Total-Count`."""

    limit: int
    offset: int


def get_bounded_page(
    limit: Annotated[
        int, Query(ge=1, le=MAX_PAGE, description=f"at most this many (default {DEFAULT_PAGE})")
    ] = DEFAULT_PAGE,
    offset: Annotated[int, Query(ge=0, le=MAX_ID, description="skip this many first")] = 0,
) -> BoundedPage:
    return BoundedPage(limit, offset)


DefaultPaging = Annotated[BoundedPage, Depends(get_bounded_page)]
TOTAL_HEADER = {
    "X-Total-Count": {
        "description": "how many items the whole list has",
        "schema": {"type": "integer"},
    }
}
