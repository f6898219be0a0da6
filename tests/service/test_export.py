"""Every export reopened by its reference library (asammdf, pyarrow) equals the JSON API."""

from __future__ import annotations

import io

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq
import pytest
from asammdf import MDF
from numpy.testing import assert_allclose

from tests.service.conftest import wait_for
from tests.service.drive_files import parquet_bytes, simulated, v70


@pytest.fixture(scope="module")
def drive(service):
    with service.client() as api:
        vehicle = api.post("/api/vehicles", json=v70(tire="195/65 R15")).json()
        data = parquet_bytes(simulated(seconds=40.0, seed=71, wheels=("FL", "RR")))
        response = api.post(
            f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("e.parquet", data)}
        )
        assert response.status_code == 202, response.text
        drive_id = response.json()["id"]
        assert wait_for(api, drive_id)["status"] == "done"
        resonance = api.get(
            f"/api/drives/{drive_id}/resonance", params={"max_points": 100_000}
        ).json()["wheels"]
        profile = api.get(f"/api/drives/{drive_id}/speed", params={"max_points": 100_000})
        tooth = api.get(f"/api/drives/{drive_id}/tooth_errors").json()["wheels"]
        exports = {}
        for fmt in ("mf4", "parquet", "csv"):
            got = api.get(f"/api/drives/{drive_id}/export", params={"format": fmt})
            assert got.status_code == 200, got.text
            assert f'filename="drive-{drive_id}.{fmt}"' in got.headers["content-disposition"]
            exports[fmt] = got
        return {
            "id": drive_id,
            "resonance": resonance,
            "profile": profile.json()["wheels"],
            "tooth": tooth,
            "exports": exports,
        }


def check_against_api(drive, wheel: str, series: dict[str, dict[str, np.ndarray]]) -> None:
    res, api_res = series["resonance"], drive["resonance"][wheel]
    # The JSON rounds times to 0.1 ms and values to 1e-5; the export keeps every digit.
    assert_allclose(res["t_s"], api_res["t_s"], atol=5e-5, err_msg=f"{wheel} track times")
    for column, api_column in (
        ("resonance_hz", "f_hz"),
        ("resonance_std_hz", "std_hz"),
        ("speed_rad_s", "speed_rad_s"),
        ("speed_kmh", "speed_kmh"),
    ):
        assert_allclose(res[column], api_res[api_column], atol=5e-6, err_msg=f"{wheel} {column}")
    tooth, api_tooth = series["tooth_errors"], drive["tooth"][wheel]
    assert_allclose(tooth["tooth_error_rad"], api_tooth["tooth_errors_rad"], rtol=1e-12)
    assert_allclose(tooth["tooth_error_std_rad"], api_tooth["tooth_error_std_rad"], rtol=1e-12)
    assert tooth["tooth"].tolist() == list(range(48))
    # The 240 Hz speed: the means of its blocks of 24 samples are the API's 10 Hz profile.
    speed, profile = series["speed"], drive["profile"][wheel]
    assert_allclose(np.median(np.diff(speed["t_s"])), 1 / 240.0, rtol=1e-9, err_msg="its rate")
    for t_s, expected in zip(profile["t_s"][:50], profile["speed_rad_s"][:50], strict=True):
        first = int(np.searchsorted(speed["t_s"], t_s - 0.05 - 2e-4))  # times are to 0.1 ms
        block = speed["speed_rad_s"][first : first + 24]
        assert_allclose(np.mean(block), expected, rtol=1e-6, err_msg=f"{wheel} at {t_s} s")


def split_long(table: pa.Table) -> dict[str, dict[str, dict[str, np.ndarray]]]:
    out: dict = {}
    rows = table.to_pydict()
    for wheel in set(rows["wheel"]):
        out[wheel] = {}
        for series in ("resonance", "speed", "tooth_errors"):
            pairs = zip(rows["wheel"], rows["series"], strict=True)
            keep = [w == wheel and s == series for w, s in pairs]
            out[wheel][series] = {
                c: np.array([v for v, k in zip(rows[c], keep, strict=True) if k], dtype=float)
                for c in table.column_names
                if c not in ("wheel", "series")
            }
    return out


def test_parquet_export_reads_back_with_units_and_equals_the_api(drive):
    table = pq.read_table(io.BytesIO(drive["exports"]["parquet"].content))
    assert table.schema.field("resonance_hz").metadata[b"unit"] == b"Hz"
    assert table.schema.field("speed_kmh").metadata[b"unit"] == b"km/h"
    assert table.schema.field("tooth_error_rad").metadata[b"unit"] == b"rad"
    meta = table.schema.metadata
    assert (
        meta[b"tpms.drive_id"] == str(drive["id"]).encode()
        and meta[b"tpms.speed_rate_hz"] == b"240"
    )
    wheels = split_long(table)
    assert set(wheels) == {"FL", "RR"}
    for wheel, series in wheels.items():
        check_against_api(drive, wheel, series)


def test_csv_export_reads_back_and_equals_the_api(drive):
    response = drive["exports"]["csv"]
    assert response.headers["content-type"].startswith("text/csv")
    table = pa_csv.read_csv(io.BytesIO(response.content))
    assert table.column_names[:4] == ["wheel", "series", "t_s", "resonance_hz"]
    for wheel, series in split_long(table).items():
        check_against_api(drive, wheel, series)


def test_mf4_export_opens_in_asammdf_with_units_and_comments_and_equals_the_api(drive):
    mdf = MDF(io.BytesIO(drive["exports"]["mf4"].content))
    assert f"drive_id: {drive['id']}" in mdf.header.comment
    units = {
        "resonance_hz": "Hz",
        "resonance_std_hz": "Hz",
        "resonance_speed_rad_s": "rad/s",
        "resonance_speed_kmh": "km/h",
        "speed_rad_s": "rad/s",
        "speed_kmh": "km/h",
        "tooth_error_rad": "rad",
        "tooth_error_std_rad": "rad",
    }
    for wheel in ("FL", "RR"):
        signals = {name: mdf.get(f"{wheel}.{name}") for name in units}
        for name, signal in signals.items():
            assert signal.unit == units[name], (wheel, name, signal.unit)
            assert signal.comment, f"{wheel}.{name} has a description"
        track, uniform = signals["resonance_hz"], signals["speed_rad_s"]
        series = {
            "resonance": {
                "t_s": track.timestamps,
                "resonance_hz": track.samples,
                "resonance_std_hz": signals["resonance_std_hz"].samples,
                "speed_rad_s": signals["resonance_speed_rad_s"].samples,
                "speed_kmh": signals["resonance_speed_kmh"].samples,
            },
            "speed": {"t_s": uniform.timestamps, "speed_rad_s": uniform.samples},
            "tooth_errors": {
                "tooth": signals["tooth_error_rad"].timestamps.astype(int),
                "tooth_error_rad": signals["tooth_error_rad"].samples,
                "tooth_error_std_rad": signals["tooth_error_std_rad"].samples,
            },
        }
        check_against_api(drive, wheel, series)


def test_an_unknown_export_format_is_refused_naming_it(api):
    response = api.get("/api/drives/1/export", params={"format": "xlsx"})
    assert response.status_code == 422 and "format" in response.text, response.text
