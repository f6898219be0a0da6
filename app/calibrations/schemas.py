from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from app.core.db import MAX_ID
from app.core.types import Text, UtcDateTime
from app.pipeline.detection import Status
from app.pipeline.judgement import Basis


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
    bandwidth_hz: float | None = Field(
        default=None,
        description="median half-power bandwidth of its estimates (the tire's damping); null in "
        "records learned before it was kept",
    )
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
    source: Literal["manual", "auto", "swap"] = Field(
        description="manual: learned from drives an engineer chose; auto: learned by itself "
        "after a reset or a tire change; swap: a wheel swap applied to the record before"
    )
    evidence: dict[str, Any] | None = Field(
        default=None, description="what started an automatic record (the learning, its drives)"
    )


class ResetCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    note: Text | None = Field(default=None, max_length=2000, description="e.g. new winter tires")
    since: UtcDateTime | None = Field(
        default=None,
        description="the tires were changed (or inflated) then: drives driven from then on "
        "are learned from; now, unless given",
    )


class LearningRead(BaseModel):
    since_drive_id: int | None = Field(description="the first drive learned from, if any yet")
    since: UtcDateTime = Field(description="drives driven from then on are learned from")
    reason: str = Field(description='"reset", or the change that started it')
    driving_s: float = Field(description="learnable driving so far (above the minimum speed)")
    required_s: float
    drive_ids: list[int] = Field(description="the drives it would learn from")
    refusal: str | None = Field(
        default=None, description="why it will not finish yet although the driving is in"
    )
    text: str = Field(description='e.g. "learning: 3.2 of 5 min of driving above ..."')


class ChangeRead(BaseModel):
    id: int
    kind: Literal["reinflation", "swap", "new_tires", "ring", "reset"]
    drive_id: int | None = Field(description="the drive that showed it")
    at_s: float | None = Field(default=None, description="where in that drive, when known")
    calibration_id: int | None = Field(
        description="the record it was found against (a reset: the one active then, if any)"
    )
    name: str | None = Field(description='the pattern, e.g. "FL and RR swapped"')
    permutation: dict[str, str] | None = Field(
        description="each wheel -> the wheel its tire came from (a swap)"
    )
    evidence: dict[str, Any] = Field(
        description="misfit_now / misfit_best: chi-square (3 degrees of freedom) of the drive "
        "against the calibration as it is and under the best pattern; levels_hz, common_hz; "
        "bandwidth_change: the set's bandwidth against the record's, as a fraction (null where "
        "either lacks one)"
    )
    status: Literal["proposed", "applied", "dismissed"]
    created_at: UtcDateTime
    decided_at: UtcDateTime | None
    result_calibration_id: int | None = Field(description="the record applying it made")


class AlarmRead(BaseModel):
    """Where a test's statistic first reached its threshold."""

    drive_id: int = Field(description="the drive it happened on")
    at_s: float = Field(description="seconds into that drive")
    cumulative_s: float = Field(description="seconds into the judged sequence of drives")


class CusumRead(BaseModel):
    """One of the detector's two sequential tests (CUSUM) of a wheel's resonance."""

    deviation: float | None = Field(
        description="Hz over the recent driving: from the calibrated nominal (absolute test), "
        "or from the mean of the other wheels at the same moment (relative test)"
    )
    deviation_std: float | None = Field(description="standard error of deviation, Hz")
    statistic: float = Field(description="the CUSUM statistic at the end of the judged driving")
    peak: float = Field(description="its largest value over the judged driving")
    alarm: AlarmRead | None = Field(
        description="where it first reached the threshold; the wheel's warning is the earlier "
        "of the two tests' alarms"
    )
    n: int = Field(description="estimates behind the test")


class ResonanceIndicators(BaseModel):
    """The resonance tests behind a verdict against a calibration."""

    calibrated_hz: float | None = Field(description="the wheel's nominal at reference_speed_kmh")
    calibrated_std_hz: float | None = Field(description="spread of single estimates about it")
    reference_speed_kmh: float | None
    speed_slope_hz_per_kmh: float | None
    threshold: float = Field(description="the CUSUM alarm level both tests are held to")
    absolute: CusumRead
    relative: CusumRead


class RadiusEvidenceRead(BaseModel):
    """Eq. (5.2)'s wheel-radius comparison as evidence for this wheel. It has no alarm of its
    own: it cannot tell diagonal partners apart, so it never decides a verdict."""

    deviation: float | None = Field(
        description="eps deviation from the calibration, signed for this wheel (positive: this "
        "wheel or its diagonal partner turns faster, i.e. rolls on a smaller radius)"
    )
    deviation_std: float | None
    statistic: float = Field(description="what its own CUSUM reached, for comparison only")
    peak: float
    n: int = Field(description="2-s blocks behind it")


class RadiusIndicator(BaseModel):
    epsilon_evidence: RadiusEvidenceRead
    fused: bool = Field(
        description="whether it adds to the relative test as confirmation (never more than the "
        "resonance evidence, never alone)"
    )


class WheelIndicators(BaseModel):
    """The detector's evidence behind a verdict against a calibration."""

    resonance: ResonanceIndicators
    wheel_radius: RadiusIndicator | None = Field(
        description="absent without all four wheels' speed profiles or a calibrated eps"
    )


class WheelAssessment(BaseModel):
    status: Status
    deviation_hz: float | None = Field(
        description="Hz over the recent driving: from the calibrated nominal (basis "
        "calibration), or from the median of the other wheels' means (basis other_wheels)"
    )
    deviation_std_hz: float | None
    warning_at_s: float | None = Field(description="seconds into the drive the warning started")
    warning_drive_id: int | None = None
    reason: str | None = Field(default=None, description="why the status is what it is")
    indicators: WheelIndicators | None = Field(
        default=None, description="the detector's evidence; only for basis calibration"
    )


class AssessmentRead(BaseModel):
    status: Status
    basis: Basis = Field(
        description="what the verdict judged against: the active calibration, or (without "
        "one) each wheel against the other wheels of the same drive"
    )
    summary: str = Field(description="the verdict in one sentence")
    calibration_id: int | None
    drive_ids: list[int]
    driving_s: float
    common_mode_hz: float | None = Field(description="mean deviation of all wheels (the day)")
    detection_settings_id: int | None = Field(
        default=None,
        description="the detection settings record judged with (None: the code's defaults, "
        "or no detector at all: basis other_wheels)",
    )
    recent_s: float | None = Field(
        default=None,
        description="the span of driving, s, a deviation is the mean of (the detection "
        "settings' recent_s; None for basis other_wheels: the drive's mean)",
    )
    seasonal_hz: float = Field(
        default=0.0,
        description="the common-mode drift (all four tires: the season) the absolute test "
        "follows now, Hz; deviations stay from the calibration",
    )
    evidence_at: UtcDateTime | None = Field(
        default=None,
        description="without a calibration: when the drive judged (drive_ids) was driven, the "
        "latest whose wheels can be compared (a later crawl with no estimate does not hide it)",
    )
    pending_drive_ids: list[int] = Field(default_factory=list)
    rejudging_drives: int = Field(
        default=0,
        description="drives since the calibration not judged yet under it and today's "
        "detection settings (after a recalibration, a rollback, a late upload or a delete): "
        "the verdict is of the drives before them, and a worker is judging them now",
    )
    notes: list[str] = Field(default_factory=list)
    learning: LearningRead | None = Field(
        default=None,
        description="the vehicle is learning its tires by itself (after a reset or a tire "
        "change): meanwhile each drive is judged wheel against wheel",
    )
    wheels: dict[str, WheelAssessment]
