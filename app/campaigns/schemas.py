from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.campaigns.models import NAME_MAX_CHARS
from app.core.db import MAX_ID
from app.core.types import Text, UtcDateTime, not_nullable, numbers_only
from app.pipeline.outcomes import OutcomeClass

Name = Annotated[Text, Field(min_length=1, max_length=NAME_MAX_CHARS)]
DESCRIPTION_MAX_CHARS = 5000
Description = Annotated[Text, Field(max_length=DESCRIPTION_MAX_CHARS)]
Percent = Annotated[float, Field(gt=0, lt=100)]
MAX_DRIVES_PER_REQUEST = 1000


class CampaignCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: Name
    description: Description | None = None
    loss_threshold_pct: Percent = Field(
        default=10.0, description="below this true loss a tire counts as nominal"
    )

    @model_validator(mode="before")
    @classmethod
    def _numbers(cls, data: Any) -> Any:
        return numbers_only(data, ("loss_threshold_pct",))


class CampaignUpdate(BaseModel):
    """What a PATCH may change; omitted fields stay."""

    model_config = ConfigDict(
        extra="forbid", json_schema_extra=not_nullable("name", "loss_threshold_pct")
    )

    name: Name | None = None
    description: Description | None = None
    loss_threshold_pct: Percent | None = None

    @model_validator(mode="before")
    @classmethod
    def _numbers(cls, data: Any) -> Any:
        return numbers_only(data, ("loss_threshold_pct",))


class CampaignRead(BaseModel):
    id: int
    name: str
    description: str | None
    loss_threshold_pct: float
    drive_count: int
    created_at: UtcDateTime


class CampaignDrives(BaseModel):
    model_config = ConfigDict(extra="forbid")

    drive_ids: list[Annotated[int, Field(ge=1, le=MAX_ID)]] = Field(
        min_length=1, max_length=MAX_DRIVES_PER_REQUEST
    )


class DrivesAdded(BaseModel):
    added: int
    drive_count: int


class WheelOutcomeRead(BaseModel):
    # `class` is the field name; a Python keyword, hence the alias.
    model_config = ConfigDict(populate_by_name=True)

    outcome_class: OutcomeClass = Field(alias="class")
    true_loss_pct: float | None = Field(description="the largest true loss of the drive")
    loss_start_s: float | None = Field(description="None: no loss, or its start is not known")
    warning_at_s: float | None = Field(description="when the product first warned; 0: at once")
    detection_time_s: float | None = Field(description="seconds of the log, loss to warning")
    detection_driving_s: float | None = Field(description="the same, seconds of driving only")
    lost_pct_when_warned: float | None
    lossy: bool = Field(description="the true loss reached the campaign's threshold")


class DriveOutcomeRead(BaseModel):
    drive_id: int
    vehicle_id: int
    label: str | None
    driving_s: float
    nominal_driving_s: float = Field(description="driving before any loss: false-warning time")
    wheels: dict[str, WheelOutcomeRead]


class NotJudgedRead(BaseModel):
    drive_id: int
    reason: str


class ProcedureVerdictRead(BaseModel):
    procedure_id: int
    name: str
    verdict: Literal["pass", "fail", "not_applicable"]
    reasons: list[str]
    passed_drive_ids: list[int]
    failed_drive_ids: list[int]


class DetectionRow(BaseModel):
    loss_level: str
    tires: int
    lossy_wheels: int
    hits: int
    detection_rate: float | None
    median_detection_driving_s: float | None


class OutcomesRead(BaseModel):
    campaign_id: int
    loss_threshold_pct: float
    drives: list[DriveOutcomeRead]
    not_judged: list[NotJudgedRead]
    procedures: list[ProcedureVerdictRead]
    classes: dict[str, int] = Field(description="wheels per outcome class")
    detection: list[DetectionRow] = Field(description="by loss level and number of lossy tires")
    nominal_hours: float
    false_warnings: int
    false_warnings_per_hour_upper_95: float | None = Field(
        description="one-sided 95 % upper bound (Poisson): with none in 3 h, 1.0"
    )


class ProcedureCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: Name
    description: Description | None = None
    loss_pct: Percent
    tires_min: int = Field(ge=1, le=4)
    tires_max: int = Field(ge=1, le=4)
    time_limit_s: float = Field(gt=0, le=86400)
    speed_min_kmh: float = Field(ge=0, le=500)
    speed_max_kmh: float = Field(gt=0, le=500)

    @model_validator(mode="before")
    @classmethod
    def _numbers(cls, data: Any) -> Any:
        return numbers_only(
            data,
            (
                "loss_pct",
                "tires_min",
                "tires_max",
                "time_limit_s",
                "speed_min_kmh",
                "speed_max_kmh",
            ),
        )


class ProcedureRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    name: str
    description: str | None
    loss_pct: float
    tires_min: int
    tires_max: int
    time_limit_s: float
    speed_min_kmh: float
    speed_max_kmh: float


class CurvePointRead(BaseModel):
    threshold: float = Field(description="the CUSUM alarm level")
    allowance_scale: float = Field(description="both tests' allowances, times the current")
    common_drift_hz: float
    wheel_drift_hz: float
    settings_key: str
    values: dict[str, Any] = Field(
        description="every tunable setting of this point: POST them to /api/detection-settings "
        "to adopt it"
    )
    current: bool = Field(description="the settings the product judges with now")
    lossy_wheels: int
    hits: int
    detection_rate: float | None
    median_detection_driving_s: float | None
    false_warnings: int
    nominal_hours: float
    false_warnings_per_hour: float | None
    false_warnings_per_hour_upper_95: float | None


class ProcedureLimit(BaseModel):
    name: str
    time_limit_s: float


class OperatingCurveRead(BaseModel):
    campaign_id: int
    points: list[CurvePointRead]
    limits: list[ProcedureLimit] = Field(description="the procedures' time limits, to draw")
