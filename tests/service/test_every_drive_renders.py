"""Every results endpoint answers 200 for the drives real users record: stops, crawling, wrong
ABS specs, only some wheels, very short driving (issue: any drive with a stop gave a 500)."""

import itertools
import math

import pytest

from app.pipeline.simulate import DriveScenario, Leg, WheelSetup, simulate_drive
from app.pipeline.vehicle import TESTVEHICLE_2
from tests.service.conftest import wait_for
from tests.service.drive_files import V70, csv_bytes, parquet_bytes

ENDPOINTS = (
    "/resonance",
    "/speed",
    "/spectrogram?wheel={wheel}",
    "/periodogram",
    "/tooth_errors",
    "/assessment",
    "/resonance?format=csv",
    "/speed?format=csv",
)


def drive_of(legs, wheels=("FL", "FR", "RL", "RR"), spec=None, seed=1):
    scenario = DriveScenario(legs=legs, wheels={w: WheelSetup() for w in wheels})
    if spec is not None:
        scenario = DriveScenario(legs=legs, wheels=scenario.wheels, abs_spec=spec)
    return simulate_drive(scenario, seed=seed)


KINDS = {
    "city with a stop": lambda: parquet_bytes(
        drive_of((Leg(60, 50), Leg(90, 70), Leg(25, 0), Leg(120, 60)))
    ),
    # Times in seconds at walking pace: grid points with no tooth event in the kernel's reach.
    "crawling, wheel,time_s": lambda: csv_bytes(
        drive_of((Leg(20, 6), Leg(20, 3), Leg(20, 8)), wheels=("FL", "RR")), "time_s"
    ),
    "wrong ABS spec (a V40 log on a V70)": lambda: parquet_bytes(
        drive_of((Leg(90, 80),), spec=TESTVEHICLE_2)
    ),
    "one wheel, 6 s": lambda: parquet_bytes(drive_of((Leg(6, 80),), wheels=("RL",))),
    "stop and go": lambda: parquet_bytes(
        drive_of(tuple(Leg(15, v) for v in (40, 0, 55, 0, 35, 0, 70)), wheels=("FL", "FR"))
    ),
}


@pytest.fixture(scope="module")
def drives(service):
    with service.client() as api:
        vehicle = api.post("/api/vehicles", json=V70 | {"name": "renders"}).json()
        ids = {}
        for kind, make in KINDS.items():
            r = api.post(
                f"/api/vehicles/{vehicle['id']}/drives",
                files={"file": (f"{kind}.bin", make())},
                data={"label": kind},
            )
            assert r.status_code == 202, r.text
            ids[kind] = r.json()["id"]
        for drive_id in ids.values():
            assert wait_for(api, drive_id)["status"] == "done"
    return ids


def finite_everywhere(value):
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(finite_everywhere(v) for v in value.values())
    if isinstance(value, list):
        return all(v is not None and finite_everywhere(v) for v in value)
    return True


@pytest.mark.parametrize("kind", list(KINDS))
def test_every_results_endpoint_answers_for_every_kind_of_drive(api, drives, kind):
    drive = api.get(f"/api/drives/{drives[kind]}").json()
    for wheel in drive["wheels"]:
        for endpoint in ENDPOINTS:
            path = f"/api/drives/{drive['id']}" + endpoint.format(wheel=wheel)
            response = api.get(path)
            assert response.status_code == 200, f"{kind}: {path}: {response.text[:300]}"
            if "csv" not in endpoint:
                assert finite_everywhere(response.json()), f"{kind}: {path} holds NaN or inf"


def test_the_spectrogram_keeps_the_segments_after_a_stop(api, drives):
    drive_id = drives["city with a stop"]
    spec = api.get(f"/api/drives/{drive_id}/spectrogram", params={"wheel": "FL"}).json()
    t = spec["t_s"]
    assert t and t[-1] > 250, "columns after the stop are there, at their own times"
    gaps = [b - a for a, b in itertools.pairwise(t)]
    assert max(gaps) < 30, "no long hole where the car drove"
