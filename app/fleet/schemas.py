"""The fleet summary as the API serves it: one row per vehicle."""

from __future__ import annotations

from pydantic import BaseModel, Field

from app.calibrations.schemas import AssessmentRead
from app.core.types import UtcDateTime
from app.drives.models import DriveStatus
from app.vehicles.schemas import VehicleRead


class DriveCounts(BaseModel):
    total: int
    queued: int
    processing: int
    done: int
    failed: int

    @classmethod
    def of(cls, by_status: dict[str, int]) -> DriveCounts:
        counts = {s.value: by_status.get(s.value, 0) for s in DriveStatus}
        return cls(total=sum(counts.values()), **counts)


class LastDrive(BaseModel):
    id: int
    label: str | None
    status: DriveStatus
    started_at: UtcDateTime | None
    created_at: UtcDateTime


class FleetVehicleRead(BaseModel):
    vehicle: VehicleRead
    drives: DriveCounts
    last_drive: LastDrive | None = Field(
        description="the latest drive by when it was driven (its start, else its upload)"
    )
    status: AssessmentRead = Field(description="the tires now, as /api/vehicles/{id}/status")


class SpreadBox(BaseModel):
    """One box of the fleet comparison: one group's values of one wheel (Tukey's box: the
    whiskers end at the furthest values within 1.5 interquartile ranges of the box)."""

    group: str
    wheel: str
    n: int
    mean: float
    q1: float
    median: float
    q3: float
    lower_fence: float
    upper_fence: float
    outliers: list[float] = Field(description="values beyond the fences (at most 100)")


class SpreadRead(BaseModel):
    group_by: str
    metric: str
    boxes: list[SpreadBox] = Field(
        description="of at most `max_groups` groups: of more, those whose lowest wheel median "
        "sits lowest"
    )
    groups_total: int = Field(description="groups with any value, shown or not")
    drives: int = Field(description="done drives in the fleet")
    not_calibrated: int = Field(description="done drives of vehicles without a calibration")
    not_judged: int = Field(
        description="done drives of calibrated vehicles whose own verdict is not stored yet "
        "(just processed, or the vehicle just recalibrated: a worker is judging them), or "
        "whose declared ABS spec does not fit"
    )
