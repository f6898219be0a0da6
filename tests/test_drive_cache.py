"""The run's cache of simulated drives (tests/service/drive_files.scenario_parquet): a cached
drive is the file a fresh simulation makes, and anything that changes the drive changes its
name."""

from __future__ import annotations

import os
from dataclasses import replace

import pytest

from app.pipeline.scenarios import VEHICLES, Scenario
from tests.conftest import DRIVE_CACHE_ENV
from tests.service import drive_files

SHORT = Scenario("short", duration_s=20.0)


@pytest.mark.slow
def test_a_cached_drive_is_the_fresh_one_and_each_input_names_its_own(tmp_path, monkeypatch):
    monkeypatch.setenv(DRIVE_CACHE_ENV, str(tmp_path))
    first = drive_files.scenario_parquet(VEHICLES[0], SHORT, 3)
    assert len(os.listdir(tmp_path)) == 1, "made once and kept"
    again = drive_files.scenario_parquet(VEHICLES[0], SHORT, 3)
    monkeypatch.delenv(DRIVE_CACHE_ENV)
    fresh = drive_files.scenario_parquet(VEHICLES[0], SHORT, 3)
    assert first == again == fresh, "the cache hands back exactly what the simulator makes"
    monkeypatch.setenv(DRIVE_CACHE_ENV, str(tmp_path))
    others = [
        drive_files.scenario_parquet(VEHICLES[0], SHORT, 4),
        drive_files.scenario_parquet(VEHICLES[0], replace(SHORT, losses={"RL": 0.2}), 3),
        drive_files.scenario_parquet(VEHICLES[0].with_tires(shifts_hz={"FL": -1.0}), SHORT, 3),
    ]
    assert len(os.listdir(tmp_path)) == 4, sorted(os.listdir(tmp_path))
    assert all(other != first for other in others), "a seed, a loss or a tire each change it"
    assert not [n for n in os.listdir(tmp_path) if n.endswith(".partial")]


@pytest.mark.slow
def test_a_cached_simulated_drive_logs_the_events_a_fresh_one_does(tmp_path, monkeypatch):
    monkeypatch.setenv(DRIVE_CACHE_ENV, str(tmp_path))
    cached = [drive_files.simulated(seconds=5.0, seed=9) for _ in range(2)]
    assert len(os.listdir(tmp_path)) == 1
    monkeypatch.delenv(DRIVE_CACHE_ENV)
    fresh = drive_files.simulated(seconds=5.0, seed=9)
    for drive in cached:
        assert drive is not fresh and drive_files.parquet_bytes(drive) == drive_files.parquet_bytes(
            fresh
        ), "each caller gets its own copy of the same drive"
    monkeypatch.setenv(DRIVE_CACHE_ENV, str(tmp_path))
    drive_files.simulated(seconds=5.0, seed=9, low_rr=False)
    assert len(os.listdir(tmp_path)) == 2, "another setup, another file"
