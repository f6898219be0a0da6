from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.core.types import Text, UtcDateTime, numbers_only
from app.drives.models import LABEL_MAX_CHARS, DriveStatus
from app.pipeline.vehicle import WheelName


class DroppedStretch(BaseModel):
    first_event: int
    last_event: int
    reason: str
    duration_s: float
    # On the drive's time axis (s from its first event); None for drives processed before
    # they were stored (reprocess to have them).
    start_s: float | None = None
    end_s: float | None = None


class WheelSummary(BaseModel):
    events: int
    valid_fraction: float | None
    resonance_hz_mean: float | None
    resonance_hz_std: float | None
    error: str | None = None
    dropped: list[DroppedStretch] | None = None
    pattern_teeth: int | None = Field(
        default=None, description="tooth count the data shows (the error pattern's period)"
    )
    line_estimates: int | None = Field(
        default=None, description="windows whose peak was a narrow line, not a tire (left out)"
    )


class DriveRead(BaseModel):
    id: int
    vehicle_id: int
    label: str | None
    started_at: UtcDateTime | None
    pressures_kpa: dict[str, dict[str, float]] | None  # wheel -> {"before": kPa, "after": kPa}
    original_filename: str
    file_format: str
    file_size: int
    status: DriveStatus
    error: str | None
    pipeline_version: str | None
    duration_s: float | None
    warnings: list[str] = Field(default_factory=list)
    tooth_error_calibration_id: int | None = Field(
        default=None, description="calibration whose tooth errors the processing started from"
    )
    attempts: int
    created_at: UtcDateTime
    wheels: dict[str, WheelSummary]


Kpa = Annotated[float, Field(gt=0, lt=2000)]


class PressurePair(BaseModel):
    """A tire's pressure measured before and after the drive, kPa (either may be left out)."""

    model_config = ConfigDict(extra="forbid")

    before: Kpa | None = None
    after: Kpa | None = None

    @model_validator(mode="before")
    @classmethod
    def _numbers(cls, data: Any) -> Any:
        return numbers_only(data, ("before", "after"))


class DriveUpdate(BaseModel):
    """What a drive's metadata PATCH may change; omitted fields stay, null clears."""

    model_config = ConfigDict(extra="forbid")

    label: Text | None = Field(default=None, max_length=LABEL_MAX_CHARS)
    started_at: datetime | None = None
    pressures_kpa: dict[WheelName, Kpa | PressurePair | None] | None = Field(
        default=None,
        description='merged into the readings (RFC 7396): {"RL": {"after": 205}} sets RL\'s '
        '"after" and keeps the rest; {"RL": {"after": null}} deletes it, {"RL": null} deletes '
        'RL\'s readings, null deletes them all; {"FL": 230} is FL\'s "before". kPa',
    )

    @model_validator(mode="before")
    @classmethod
    def _numbers(cls, data: Any) -> Any:
        if isinstance(data, dict) and isinstance(data.get("pressures_kpa"), dict):
            numbers_only(data["pressures_kpa"], tuple(data["pressures_kpa"]))
        return data


class DriveCreated(BaseModel):
    id: int
    status: DriveStatus


class WheelSeries(BaseModel):
    wheels: dict[str, dict[str, Any]]
    decimated: bool = Field(
        False,
        description="true when a series was averaged down to max_points; a narrower window "
        "(t0_s/t1_s) or format=csv gives every stored sample",
    )
