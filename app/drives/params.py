"""The query parameters that narrow a vehicle's drive list, shared by the lists that page it in
step (`GET /api/drives` and `GET /api/vehicles/{id}/assessments`), so one page of each holds
the same drives."""

from __future__ import annotations

import re
from datetime import date
from typing import Annotated, Any

from fastapi import Depends, Query
from pydantic import BeforeValidator

from app.drives.repository import DriveFilter


def _iso_day(value: Any) -> Any:
    """A day as the page's date inputs send it, "2026-12-01", only: pydantic would also take
    "0" (a Unix time) or "20261201" for a day."""
    if isinstance(value, str) and not re.fullmatch(r"\d{4}-\d{2}-\d{2}", value):
        raise ValueError("a day as YYYY-MM-DD")
    return value


Day = Annotated[date, BeforeValidator(_iso_day)]


def drive_narrowing(
    label: Annotated[
        str | None, Query(max_length=200, description="a piece of the label (any case)")
    ] = None,
    driven_from: Annotated[
        Day | None, Query(description="driven on or after this day (UTC), e.g. 2026-12-01")
    ] = None,
    driven_to: Annotated[
        Day | None, Query(description="driven on or before this day (UTC)")
    ] = None,
) -> DriveFilter:
    # driven_to before driven_from lets nothing through: an empty list, as a query language's
    # empty range is, not an error (each is a valid day on its own).
    return DriveFilter(label=label, driven_from=driven_from, driven_to=driven_to)


DriveNarrowing = Annotated[DriveFilter, Depends(drive_narrowing)]
