"""A reprocess run as the API serves it, and what starts one."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from app.core.types import UtcDateTime
from app.reprocessing.service import VERSION_PATTERN, RunProgress


class FleetReprocess(BaseModel):
    """`POST /api/reprocess`: every finished drive, or those processed by a pipeline older
    than `older_than` (and those never processed to the end)."""

    model_config = ConfigDict(extra="forbid")

    older_than: str | None = Field(
        default=None,
        max_length=20,
        pattern=VERSION_PATTERN,
        description='a pipeline version, e.g. "1.2.0"',
    )


class ReprocessRunRead(BaseModel):
    id: int
    scope: Literal["vehicle", "all", "older_than"]
    vehicle_id: int | None
    older_than: str | None
    requested_by: str
    state: Literal["running", "cancelling", "cancelled", "done"]
    created_at: UtcDateTime
    cancelled_at: UtcDateTime | None
    finished_at: UtcDateTime | None
    total: int = Field(description="drives the run selected")
    pending: int = Field(description="not sent yet")
    in_flight: int = Field(description="queued again, not finished yet")
    done: int
    failed: int
    cancelled: int = Field(description="not sent before the run was cancelled")
    remaining_s: float | None = Field(
        description="the time left at the pace so far; null before a drive has finished"
    )

    @classmethod
    def of(cls, run: RunProgress) -> ReprocessRunRead:
        return cls.model_validate(run, from_attributes=True)  # `state`, `remaining_s` too
