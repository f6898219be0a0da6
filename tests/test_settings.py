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
    "session_ttl_s",
    "login_window_s",
    "login_max_failures_per_account",
    "login_max_failures_per_address",
    "rate_limit_per_s",
    "rate_limit_burst",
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


def test_a_short_bootstrap_token_is_refused_and_an_empty_one_is_none():
    with pytest.raises(ValidationError, match="bootstrap_token"):
        Settings(bootstrap_token="too-short")
    assert Settings(bootstrap_token="").bootstrap_token is None, "compose's empty default"
    assert Settings(bootstrap_token=" " + "x" * 32 + " ").bootstrap_token == "x" * 32
