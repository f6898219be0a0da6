"""Calibration records and assessments over real HTTP, on drives the real worker processed."""

import json
import time

import pytest

from app.pipeline.scenarios import CALIBRATION, VEHICLES, Scenario, loss_scenarios
from tests.service.conftest import settled_status, wait_for
from tests.service.drive_files import scenario_parquet, vehicle_body

V70 = VEHICLES[0]
NOMINAL_KPA = {w: 220 for w in ("FL", "FR", "RL", "RR")}


def upload(api, vehicle_id, scenario, seed, **form):
    data = {k: json.dumps(v) if isinstance(v, dict) else v for k, v in form.items()}
    response = api.post(
        f"/api/vehicles/{vehicle_id}/drives",
        files={"file": (f"{scenario.name}-{seed}.parquet", scenario_parquet(V70, scenario, seed))},
        data=data,
    )
    assert response.status_code == 202, response.text
    return response.json()["id"]


def calibrate(api, vehicle_id, drive_ids, note=None):
    return api.post(
        f"/api/vehicles/{vehicle_id}/calibrations", json={"drive_ids": drive_ids, "note": note}
    )


def first_calibration(api, vehicle, ids):
    """The vehicle's first calibration (from the two nominal drives), made active; made now if
    this test runs alone."""
    history = api.get(f"/api/vehicles/{vehicle['id']}/calibrations").json()
    if not history:
        history = [calibrate(api, vehicle["id"], [ids["cal"], ids["cal2"]]).json()]
    first = history[-1]
    assert api.post(f"/api/calibrations/{first['id']}/activate").status_code == 200
    return first


@pytest.fixture(scope="module")
def fleet(service):
    """A V70 with two nominal calibration drives, a nominal day, a 20 %-RL drive, and a car
    with all four tires 20 % low; then a second vehicle for cross-vehicle refusals."""
    with service.client() as api:
        vehicle = api.post("/api/vehicles", json=vehicle_body(V70, name="cal V70")).json()
        other = api.post("/api/vehicles", json=vehicle_body(V70, name="cal other")).json()
        ids = {
            "cal": upload(
                api,
                vehicle["id"],
                CALIBRATION,
                1,
                started_at="2026-12-01T08:00:00",
                pressures_kpa=NOMINAL_KPA,
            ),
            "cal2": upload(api, vehicle["id"], CALIBRATION, 2, started_at="2026-12-01T09:00:00"),
            "nominal": upload(
                api,
                vehicle["id"],
                Scenario("day", drift_hz=-0.3),
                3,
                started_at="2026-12-02T08:00:00",
            ),
            "rl": upload(
                api, vehicle["id"], Scenario("RL", {"RL": 0.2}), 4, started_at="2026-12-03T08:00:00"
            ),
            "four": upload(
                api,
                vehicle["id"],
                Scenario("4", dict.fromkeys(NOMINAL_KPA, 0.2)),
                5,
                started_at="2026-11-30T08:00:00",
            ),
            "short": upload(api, vehicle["id"], Scenario("short", duration_s=40.0), 6),
            "soft_measured": upload(
                api,
                vehicle["id"],
                CALIBRATION,
                7,
                pressures_kpa={"RL": {"before": 154, "after": 153}},
            ),
            "elsewhere": upload(api, other["id"], CALIBRATION, 8),
        }
        for drive_id in ids.values():
            assert wait_for(api, drive_id)["status"] == "done"
    return vehicle, other, ids


def test_before_any_calibration_the_wheels_are_judged_against_each_other(api, fleet):
    _, other, ids = fleet
    body = api.get(f"/api/drives/{ids['elsewhere']}/assessment").json()
    assert body["basis"] == "other_wheels" and body["calibration_id"] is None
    assert body["status"] == "ok", "a nominal drive: no wheel stands out"
    assert body["summary"].startswith("No wheel sits more than 1.5 Hz below the others")
    assert set(body["wheels"]) == {"FL", "FR", "RL", "RR"}
    for wheel, verdict in body["wheels"].items():
        assert verdict["status"] == "ok" and verdict["indicators"] is None, wheel
        assert verdict["reason"].endswith("the median of the other wheels"), verdict
        assert abs(verdict["deviation_hz"]) < 1.5
    status = settled_status(api, other["id"])
    assert status["basis"] == "other_wheels" and status["drive_ids"] == [ids["elsewhere"]]
    assert status["wheels"] == body["wheels"], "the vehicle's tires now: its latest drive's"
    assert status["notes"][0].startswith("no calibration yet")
    assert api.get(f"/api/vehicles/{other['id']}/calibrations").json() == []


def test_calibration_create_list_show_and_judge(api, fleet):
    vehicle, _, ids = fleet
    created = calibrate(api, vehicle["id"], [ids["cal"], ids["cal2"]], note="new tires")
    assert created.status_code == 201, created.text
    record = created.json()
    assert record["active"] is True and record["vehicle_id"] == vehicle["id"]
    assert record["drive_ids"] == [ids["cal"], ids["cal2"]] and record["note"] == "new tires"
    assert [s["drive_id"] for s in record["sources"]] == [ids["cal"], ids["cal2"]]
    assert record["teeth"] == 48 and record["rolling_radius_m"] == V70.wheel_radius_m
    assert set(record["wheels"]) == {"FL", "FR", "RL", "RR"}
    for wheel, cal in record["wheels"].items():
        assert cal["resonance_hz"] == pytest.approx(V70.nominal_hz[wheel], abs=0.3), wheel
        assert 0 < cal["resonance_hz_std"] < 0.5 and 0 < cal["resonance_hz_se"] < 0.15
        assert -0.009 < cal["speed_slope_hz_per_kmh"] < 0, "the simulator's -0.005 Hz/(km/h)"
        assert len(cal["tooth_errors_rad"]) == 48 == len(cal["tooth_error_std_rad"])
    assert record["wheel_radius"]["epsilon_std"] > 0
    assert api.get(f"/api/calibrations/{record['id']}").json() == record
    history = api.get(f"/api/vehicles/{vehicle['id']}/calibrations").json()
    assert history[0] == record

    nominal = api.get(f"/api/drives/{ids['nominal']}/assessment").json()
    assert nominal["status"] == "ok", nominal
    assert nominal["calibration_id"] == record["id"]
    assert nominal["common_mode_hz"] == pytest.approx(-0.3, abs=0.2), "a -0.3 Hz day, no alarm"
    rl = api.get(f"/api/drives/{ids['rl']}/assessment").json()
    assert rl["status"] == "warning"
    assert {w for w, v in rl["wheels"].items() if v["status"] == "warning"} == {"RL"}
    assert rl["wheels"]["RL"]["warning_at_s"] < 60
    assert rl["wheels"]["RL"]["deviation_hz"] < -1.5
    assert "below its calibrated" in rl["wheels"]["RL"]["reason"]
    indicators = rl["wheels"]["RL"]["indicators"]
    assert indicators["resonance"]["absolute"]["alarm"]["drive_id"] == ids["rl"]
    assert indicators["wheel_radius"]["epsilon_evidence"]["deviation"] > 0.001
    # The radius evidence never decides a verdict, so it carries no alarm; an ok wheel shows
    # none anywhere (it had one on ok wheels of an uneven load, which a client showed as one).
    for verdict in (*nominal["wheels"].values(), *rl["wheels"].values()):
        radius = verdict["indicators"]["wheel_radius"]
        assert radius is None or "alarm" not in radius["epsilon_evidence"]
        if verdict["status"] == "ok":
            tests = verdict["indicators"]["resonance"]
            assert tests["absolute"]["alarm"] is None and tests["relative"]["alarm"] is None
    four = api.get(f"/api/drives/{ids['four']}/assessment").json()
    assert {w for w, v in four["wheels"].items() if v["status"] == "warning"} == set(NOMINAL_KPA)


def test_a_later_drive_starts_from_the_calibrated_tooth_errors(api, fleet):
    vehicle, _, ids = fleet
    active = first_calibration(api, vehicle, ids)["id"]
    drive_id = upload(api, vehicle["id"], Scenario("later", duration_s=30.0), 9)
    drive = wait_for(api, drive_id)
    assert drive["tooth_error_calibration_id"] == active


def test_recalibration_and_rollback_rejudge_stored_drives(api, fleet):
    vehicle, _, ids = fleet
    first = first_calibration(api, vehicle, ids)
    # Calibrating from the car with four soft tires (nothing says they were soft) makes it
    # "nominal": now that drive is fine and the others look high, not low.
    wrong = calibrate(api, vehicle["id"], [ids["four"]], note="oops: four soft tires").json()
    assert wrong["active"] and wrong["id"] > first["id"]
    assert api.get(f"/api/drives/{ids['four']}/assessment").json()["status"] == "ok"
    history = api.get(f"/api/vehicles/{vehicle['id']}/calibrations").json()
    assert [c["id"] for c in history] == sorted((c["id"] for c in history), reverse=True)
    assert [c["active"] for c in history].count(True) == 1 and history[0]["active"]
    rolled = api.post(f"/api/calibrations/{first['id']}/activate")
    assert rolled.status_code == 200 and rolled.json()["active"]
    again = api.get(f"/api/drives/{ids['four']}/assessment").json()
    assert again["status"] == "warning" and again["calibration_id"] == first["id"]
    assert not api.get(f"/api/calibrations/{wrong['id']}").json()["active"]
    # The record itself never changed.
    assert api.get(f"/api/calibrations/{wrong['id']}").json()["wheels"] == wrong["wheels"]


def test_vehicle_status_judges_the_drives_since_the_calibration_in_time_order(api, fleet):
    vehicle, _, ids = fleet
    first_calibration(api, vehicle, ids)
    status = settled_status(api, vehicle["id"])
    # After the calibration drives (Dec 1): the nominal day (Dec 2), then the RL drive (Dec 3),
    # then the drives without a start time (upload time, today). Not the Nov 30 drive.
    assert status["drive_ids"][:2] == [ids["nominal"], ids["rl"]]
    assert ids["four"] not in status["drive_ids"] and ids["cal"] not in status["drive_ids"]
    assert status["status"] == "warning"
    rl = status["wheels"]["RL"]
    assert rl["status"] == "warning" and rl["warning_drive_id"] == ids["rl"]
    assert rl["warning_at_s"] < 60
    assert {w for w, v in status["wheels"].items() if v["status"] == "warning"} == {"RL"}


@pytest.mark.parametrize(
    ("key", "code", "detail"),
    [
        # A well-formed request that a drive stands in the way of: missing, or in a state that
        # cannot calibrate (409; a 404 would say the vehicle in the path is missing).
        (999999, 409, "drive 999999 does not exist"),
        ("elsewhere", 409, "belongs to vehicle"),
        ("short", 409, "has only"),
        ("soft_measured", 409, "RL was measured at 154 kPa (before), 70 % of the nominal 220 kPa"),
    ],
)
def test_calibration_refusals_say_which_drive_and_why(api, fleet, key, code, detail):
    vehicle, _, ids = fleet
    drive_id = ids.get(key, key)
    before = api.get(f"/api/vehicles/{vehicle['id']}/calibrations").json()
    response = calibrate(api, vehicle["id"], [ids["cal"], drive_id])
    assert response.status_code == code, response.text
    assert detail in response.json()["detail"]
    assert f"drive {drive_id}" in response.json()["detail"]
    assert api.get(f"/api/vehicles/{vehicle['id']}/calibrations").json() == before, "nothing made"


def test_drives_that_disagree_are_refused(api, fleet):
    vehicle, _, ids = fleet
    response = calibrate(api, vehicle["id"], [ids["cal"], ids["rl"]])
    assert response.status_code == 409
    detail = response.json()["detail"]
    assert "disagree on RL" in detail and f"drive {ids['rl']} at nominal pressure" in detail


def test_bad_calibration_requests(api, fleet):
    vehicle, _, ids = fleet
    assert calibrate(api, vehicle["id"], []).status_code == 422
    dup = calibrate(api, vehicle["id"], [ids["cal"], ids["cal"]])
    assert dup.status_code == 422 and "only once" in dup.json()["detail"]
    assert calibrate(api, 999999, [ids["cal"]]).status_code == 404
    assert api.get("/api/calibrations/999999").status_code == 404
    assert api.post("/api/calibrations/999999/activate").status_code == 404
    assert api.get("/api/drives/999999/assessment").status_code == 404
    assert api.get("/api/vehicles/999999/status").status_code == 404
    extra = api.post(f"/api/vehicles/{vehicle['id']}/calibrations", json={"drive_ids": [1], "x": 1})
    assert extra.status_code == 422 and "x" in extra.json()["detail"]


def test_a_queued_drive_cannot_calibrate_or_be_assessed(fresh_service):
    fresh_service.start_server(worker=False)
    with fresh_service.client() as api:
        vehicle = api.post("/api/vehicles", json=vehicle_body(V70)).json()
        drive_id = upload(api, vehicle["id"], Scenario("q", duration_s=20.0), 10)
        response = calibrate(api, vehicle["id"], [drive_id])
        assert response.status_code == 409
        assert f"drive {drive_id} is queued" in response.json()["detail"]
        assert api.get(f"/api/drives/{drive_id}/assessment").status_code == 409


def test_a_wrong_tooth_count_is_named_and_not_judged(api):
    wrong = api.post("/api/vehicles", json=vehicle_body(V70, name="43?", teeth=43)).json()
    drive_id = upload(api, wrong["id"], Scenario("teeth", duration_s=120.0), 11)
    drive = wait_for(api, drive_id)
    assert drive["status"] == "done"
    assert any("the ring has 48 teeth, not the 43 declared" in w for w in drive["warnings"])
    assert any("48 teeth, 0.4 µs clock (like " in w for w in drive["warnings"]), drive["warnings"]
    assert {w["pattern_teeth"] for w in drive["wheels"].values()} == {48}
    refused = calibrate(api, wrong["id"], [drive_id])
    assert refused.status_code == 409 and "cannot calibrate" in refused.json()["detail"]


@pytest.mark.parametrize("scenario", loss_scenarios(), ids=lambda s: s.name)
def test_each_loss_scenario_through_the_api(api, fleet, scenario):
    vehicle, _, ids = fleet
    first_calibration(api, vehicle, ids)
    drive_id = upload(api, vehicle["id"], scenario, 40)
    assert wait_for(api, drive_id, timeout=300)["status"] == "done"
    body = api.get(f"/api/drives/{drive_id}/assessment").json()
    warned = {w for w, v in body["wheels"].items() if v["status"] == "warning"}
    assert warned == set(scenario.losses), body
    start = scenario.loss_s[0] if scenario.loss_s else 0.0
    times = [body["wheels"][w]["warning_at_s"] - start for w in scenario.losses]
    loss = max(scenario.losses.values())
    if scenario.loss_s and scenario.loss_s[1] - scenario.loss_s[0] > 60:  # the slow leak
        span = scenario.loss_s[1] - scenario.loss_s[0]
        lost = [loss * t / span for t in times]
        assert all(0.05 <= x < 0.20 for x in lost), f"warned at {lost} lost"
    elif loss >= 0.2:
        assert max(times) <= 60, times
    else:
        assert max(times) <= 300, times


@pytest.mark.parametrize("drift", [-0.3, 0.3])
def test_nominal_days_with_stops_do_not_warn(api, fleet, drift):
    vehicle, _, ids = fleet
    first_calibration(api, vehicle, ids)
    day = Scenario(
        "day", duration_s=600.0, drift_hz=drift, speed_range_kmh=(30, 150), stop_every_s=150.0
    )
    drive_id = upload(api, vehicle["id"], day, 50 + int(10 * drift))
    assert wait_for(api, drive_id)["status"] == "done"
    assert api.get(f"/api/drives/{drive_id}/assessment").json()["status"] == "ok"


def test_a_latched_warning_says_when_the_tire_has_come_back(api):
    """The resonance came back, but the gauge that came with the drive says RL is still low:
    no re-inflation ends the warning (issue 24), and the latched warning says why it stays."""
    body = vehicle_body(V70, name="latched V70") | {"nominal_pressure_kpa": 220}
    vehicle_id = api.post("/api/vehicles", json=body).json()["id"]
    cal = upload(api, vehicle_id, CALIBRATION, 1, started_at="2026-12-01T08:00:00")
    assert wait_for(api, cal)["status"] == "done"
    assert calibrate(api, vehicle_id, [cal]).status_code == 201
    low = upload(api, vehicle_id, Scenario("RL", {"RL": 0.2}), 4, started_at="2026-12-03T08:00:00")
    assert wait_for(api, low)["status"] == "done"
    for seed, day in ((60, 4), (61, 5), (62, 6)):
        later = upload(
            api,
            vehicle_id,
            Scenario("came back", duration_s=400.0, drift_hz=0.0),
            seed,
            started_at=f"2026-12-0{day}T08:00:00",
            pressures_kpa={"RL": {"before": 176, "after": 176}},
        )
        assert wait_for(api, later)["status"] == "done"
    status = settled_status(api, vehicle_id)
    time.sleep(1.0)  # the worker's look for a re-inflation after judging
    assert api.get(f"/api/vehicles/{vehicle_id}/changes").json() == [], "the gauge says low"
    status = settled_status(api, vehicle_id)
    rl = status["wheels"]["RL"]
    assert rl["status"] == "warning" and rl["warning_drive_id"] == low, "latched"
    assert "has come back since" in rl["reason"] and "calibrate again" in rl["reason"], rl
