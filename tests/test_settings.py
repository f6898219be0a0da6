"""Settings refuse values that would break the service, naming the variable."""

import pytest
from pydantic import ValidationError

from app.core.config import Settings

POSITIVE = [
    "max_upload_mb",
    "max_events_per_wheel",
    "max_drive_duration_s",
    "max_decompressed_mb",
    "job_timeout_s",
    "job_memory_mb",
    "db_pool_size",
    "db_retry_s",
    "queue_poll_s",
]


@pytest.mark.parametrize("name", POSITIVE)
@pytest.mark.parametrize("value", ["0", "-1"])
def test_limits_must_be_positive(name, value, monkeypatch):
    monkeypatch.setenv(f"TPMS_{name.upper()}", value)
    with pytest.raises(ValidationError, match=name):
        Settings()


@pytest.mark.parametrize("name", POSITIVE)
def test_limits_are_read_from_the_environment(name, monkeypatch):
    monkeypatch.setenv(f"TPMS_{name.upper()}", "7")
    assert getattr(Settings(), name) == 7, f"TPMS_{name.upper()} not read"
