from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

from app.core.db import MAX_ID
from app.core.types import Text, UtcDateTime
from app.pipeline.detection import Status


class CalibrationCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    drive_ids: list[Annotated[int, Field(ge=1, le=MAX_ID)]] = Field(
        min_length=1,
        max_length=50,
        description="done drives of this vehicle at nominal pressure, each once",
        json_schema_extra={"uniqueItems": True},
    )
    note: Text | None = Field(default=None, max_length=2000)

    @field_validator("drive_ids", mode="before")
    @classmethod
    def _ids_are_numbers(cls, value: Any) -> Any:
        if isinstance(value, list) and any(isinstance(v, bool | str) for v in value):
            raise ValueError("drive ids must be JSON numbers")
        return value


class CalibrationWheel(BaseModel):
    resonance_hz: float = Field(description="nominal resonance at reference_speed_kmh")
    resonance_hz_std: float = Field(description="spread of single estimates about the nominal")
    resonance_hz_se: float = Field(description="standard error of resonance_hz")
    speed_slope_hz_per_kmh: float = Field(description="0 where the data showed no slope")
    speed_slope_se: float | None
    reference_speed_kmh: float
    speed_range_kmh: tuple[float, float]
    noise_scale: float
    driving_s: float
    n_estimates: int
    tooth_errors_rad: list[float]
    tooth_error_std_rad: list[float]


class CalibrationSource(BaseModel):
    """A drive the record was learned from, as it was then."""

    drive_id: int
    label: str | None
    started_at: UtcDateTime | None
    created_at: UtcDateTime
    duration_s: float | None
    original_filename: str


class CalibrationRead(BaseModel):
    id: int
    vehicle_id: int
    active: bool
    created_at: UtcDateTime
    drive_ids: list[int]
    note: str | None
    sources: list[CalibrationSource]
    teeth: int
    clock_period_s: float
    rolling_radius_m: float
    pipeline_version: str
    wheels: dict[str, CalibrationWheel]
    wheel_radius: dict[str, Any] | None = Field(
        description="eq. (5.2)'s eps = w_FL/w_FR - w_RL/w_RR at nominal, with its scatter"
    )


class Alarm(BaseModel):
    drive_id: int
    at_s: float = Field(description="seconds into that drive")
    cumulative_s: float = Field(description="seconds into the judged sequence of drives")


class TestRead(BaseModel):
    deviation: float | None
    deviation_std: float | None
    statistic: float
    peak: float
    alarm: Alarm | None
    n: int


class WheelAssessment(BaseModel):
    status: Status
    deviation_hz: float | None = Field(description="from the calibrated nominal, recent driving")
    deviation_std_hz: float | None
    warning_at_s: float | None = Field(description="seconds into the drive the warning started")
    warning_drive_id: int | None = None
    reason: str | None = Field(default=None, description="why the status is what it is")
    indicators: dict[str, Any]


class AssessmentRead(BaseModel):
    status: Status
    calibration_id: int | None
    drive_ids: list[int]
    driving_s: float
    common_mode_hz: float | None = Field(description="mean deviation of all wheels (the day)")
    pending_drive_ids: list[int] = Field(default_factory=list)
    notes: list[str] = Field(default_factory=list)
    wheels: dict[str, WheelAssessment]
