"""One Settings object, read from the environment (``TPMS_*``); tests build their own."""

from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import Literal

from pydantic import field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Service configuration.

    Attributes
    ----------
    data_dir : Path
        Where the SQLite database, the queue and the original uploads live (``TPMS_DATA_DIR``).
    database_url : str, optional
        Any SQLAlchemy URL (PostgreSQL when scaled out); default SQLite in `data_dir`.
    queue_url : str, optional
        ``redis://...`` for a Redis-backed queue shared by many machines; default an SQLite
        queue file in `data_dir` (one machine).
    max_upload_mb : int
        Largest accepted upload.
    abandoned_upload_after_s : float
        At start-up a web process deletes the temporary files of uploads (``uploads/incoming-*``)
        untouched for this long: a process killed mid-upload leaves them. Not zero: another
        web process may be receiving one right now.
    heartbeat_s, stale_after_s : float
        A worker refreshes its job's heartbeat every `heartbeat_s`; a job whose heartbeat is
        older than `stale_after_s` belongs to a dead worker and is queued again.
    workers : int
        Worker threads per worker process.
    calibration_min_driving_s, calibration_min_speed_kmh : float
        A calibration drive needs this much driving with resonance estimates above this speed
        on every wheel (`app.pipeline.detection.CalibrationConfig`).
    """

    model_config = SettingsConfigDict(env_prefix="TPMS_", extra="ignore")

    env: Literal["development", "test", "production"] = "development"
    data_dir: Path = Path("./data")
    database_url: str | None = None
    queue_url: str | None = None
    max_upload_mb: int = 2048
    abandoned_upload_after_s: float = 600.0
    heartbeat_s: float = 2.0
    stale_after_s: float = 30.0
    workers: int = 1
    calibration_min_driving_s: float = 120.0
    calibration_min_speed_kmh: float = 30.0

    @field_validator("max_upload_mb", "calibration_min_driving_s", "calibration_min_speed_kmh")
    @classmethod
    def _positive(cls, value: float) -> float:
        if value <= 0:
            raise ValueError("must be positive")
        return value

    @model_validator(mode="after")
    def _heartbeat_below_stale(self) -> Settings:
        if self.heartbeat_s <= 0 or self.stale_after_s <= 2 * self.heartbeat_s:
            raise ValueError("stale_after_s must exceed twice heartbeat_s (and both be > 0)")
        return self

    @cached_property
    def sqlalchemy_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'tpms.sqlite3').resolve()}"

    @property
    def uploads_dir(self) -> Path:
        return self.data_dir / "uploads"

    @property
    def max_upload_bytes(self) -> int:
        return self.max_upload_mb * 1024 * 1024

    def prepare_dirs(self) -> None:
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.uploads_dir.mkdir(parents=True, exist_ok=True)
