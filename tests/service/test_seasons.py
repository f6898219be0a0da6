"""A season of cold over real HTTP with a real worker (issue 24): all four tires drift -1 Hz in
eight weeks, the stored judgement follows it slowly and warns of nothing, each drive's own page
agrees, and a vehicle whose settings follow nothing warns of the season."""

from __future__ import annotations

from datetime import datetime, timedelta

import pytest
from sqlalchemy import delete

from app.judgements.models import DriveJudgement, SingleJudgement
from app.pipeline.scenarios import Scenario
from tests.conftest import SQLITE
from tests.service.conftest import settled_status
from tests.service.test_judgements import upload
from tests.service.test_learning import calibrated_vehicle

# The fold is the backends' alike; the chain's storage on both is tested by test_judgements.
pytestmark = pytest.mark.parametrize("backend", [SQLITE], indirect=True)

DAY0 = datetime(2026, 11, 1, 8, 0)  # the calibration's day (test_learning.calibrated_vehicle)


def cold_season(api, vehicle_id: int) -> list[int]:
    """Drives every 6 days for 8 weeks, the common mode -1 Hz by the end."""
    drive_ids = []
    for k, day in enumerate(range(6, 57, 6)):
        drift_hz = -1.0 * day / 56
        scenario = Scenario(f"day {day}", duration_s=60.0, drift_hz=drift_hz)
        started = (DAY0 + timedelta(days=day)).isoformat()
        drive_ids.append(upload(api, vehicle_id, scenario, 500 + k, started))
    return drive_ids


def test_a_cold_season_is_followed_slowly_and_warns_of_nothing(api, service_db):
    vehicle_id, _ = calibrated_vehicle(api, "winter V70")
    drive_ids = cold_season(api, vehicle_id)
    status = settled_status(api, vehicle_id)
    warned = {w for w, v in status["wheels"].items() if v["status"] == "warning"}
    assert warned == set(), status["wheels"]
    # 9 drives 6 days apart: up to 0.3 Hz a step at 0.05 Hz a day, never past 1 Hz.
    assert -1.0 <= status["seasonal_hz"] < -0.6, status["seasonal_hz"]
    assert any("follows the common drift of all four tires" in n for n in status["notes"])
    last = api.get(f"/api/drives/{drive_ids[-1]}/assessment").json()
    assert last["status"] != "warning", (
        "a drive judged on its own starts from the season the vehicle has followed",
        last["wheels"],
    )
    assert last["wheels"]["FL"]["deviation_hz"] < -0.6, "deviations stay from the calibration"

    # The moment after the last drive is done and before the worker has stored its row in the
    # chain (and its own judgement): the status folds it in memory, and its page must judge it
    # from the same season, not from none (a fresh-clone run read the page then, and it warned).
    with service_db.write_session() as session:
        for table in (DriveJudgement, SingleJudgement):
            session.execute(delete(table).where(table.drive_id == drive_ids[-1]))
    alone = api.get(f"/api/drives/{drive_ids[-1]}/assessment").json()
    assert alone["status"] != "warning", ("judged with no season", alone["wheels"])
    assert alone == last, "the same verdict as once the worker has stored it"
    listed = api.get(f"/api/vehicles/{vehicle_id}/assessments").json()[str(drive_ids[-1])]
    assert listed["status"] != "warning", ("the drives' table, with no season", listed["wheels"])


def test_settings_that_follow_no_season_warn_of_it(api):
    vehicle_id, _ = calibrated_vehicle(api, "winter V70, fixed reference")
    fixed = api.post(
        "/api/detection-settings",
        json={"values": {"seasonal_rate_hz_per_day": 0}, "note": "no seasonal allowance"},
    )
    assert fixed.status_code == 201, fixed.text
    activated = api.post(
        f"/api/detection-settings/{fixed.json()['id']}/activate", json={"vehicle_id": vehicle_id}
    )
    assert activated.status_code == 200, activated.text
    cold_season(api, vehicle_id)
    status = settled_status(api, vehicle_id)
    assert status["seasonal_hz"] == 0.0, status
    warned = {w for w, v in status["wheels"].items() if v["status"] == "warning"}
    # -0.7 to -0.9 Hz by the end, past the 0.35 Hz allowance: the wheels warn one by one.
    assert warned, status["wheels"]
