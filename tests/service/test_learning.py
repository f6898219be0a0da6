"""A vehicle learning its tires by itself after a reset (issue 24), over real HTTP with a real
worker: the reset and its role, learning's progress and finish, each refusal, the verdict
meanwhile, and the audit record of the automatic calibration."""

from __future__ import annotations

import json
import time

from app.pipeline.scenarios import CALIBRATION, VEHICLES, Scenario
from tests.service.conftest import wait_for
from tests.service.drive_files import scenario_parquet, vehicle_body
from tests.service.test_judgements import upload

V70 = VEHICLES[0]
NOMINAL = Scenario("nominal", duration_s=150.0, speed_range_kmh=(50.0, 110.0))
RL_LOW = Scenario("RL 20 % low", losses={"RL": 0.2}, duration_s=200.0)
NOMINAL_KPA = 220.0


def calibrated_vehicle(api, name: str) -> tuple[int, int]:
    """A V70 with a manual calibration from one 5-minute nominal drive: (vehicle, record)."""
    body = vehicle_body(V70, name=name) | {"nominal_pressure_kpa": NOMINAL_KPA}
    vehicle_id = api.post("/api/vehicles", json=body).json()["id"]
    drive_id = upload(api, vehicle_id, CALIBRATION, 1, "2026-11-01T08:00:00")
    made = api.post(f"/api/vehicles/{vehicle_id}/calibrations", json={"drive_ids": [drive_id]})
    assert made.status_code == 201, made.text
    assert made.json()["source"] == "manual", made.json()
    return vehicle_id, made.json()["id"]


def learning_after(api, vehicle_id: int, done, timeout=120.0) -> dict:
    """The vehicle's status once `done(status)` holds (the worker learns after each drive)."""
    deadline = time.monotonic() + timeout
    while True:
        status = api.get(f"/api/vehicles/{vehicle_id}/status").json()
        if done(status):
            return status
        assert time.monotonic() < deadline, json.dumps(status)[:800]
        time.sleep(0.3)


def test_a_reset_learns_the_new_tires_by_itself_and_the_record_says_where_it_came_from(
    api, service
):
    vehicle_id, manual_id = calibrated_vehicle(api, "learning V70")
    reset = f"/api/vehicles/{vehicle_id}/reset"
    with service.client(service.token("viewer")) as viewer:
        assert viewer.post(reset, json={}).status_code == 403, "a viewer cannot reset"
    with service.client(service.token("engineer")) as engineer:
        started = engineer.post(
            reset, json={"note": "winter tires", "since": "2026-11-10T00:00:00Z"}
        )
    assert started.status_code == 202, started.text
    assert started.json()["driving_s"] == 0 and started.json()["required_s"] == 300.0

    (change,) = api.get(f"/api/vehicles/{vehicle_id}/changes").json()
    assert (change["kind"], change["status"], change["calibration_id"]) == (
        "reset",
        "applied",
        manual_id,
    ), change
    status = api.get(f"/api/vehicles/{vehicle_id}/status").json()
    assert status["calibration_id"] is None, "the old tires' record no longer judges"
    assert status["basis"] == "other_wheels", status
    assert status["learning"]["text"].startswith("learning: 0.0 of 5 min"), status["learning"]

    first = upload(api, vehicle_id, NOMINAL, 51, "2026-11-11T08:00:00")
    halfway = learning_after(
        api, vehicle_id, lambda s: s["learning"] and s["learning"]["drive_ids"] == [first]
    )
    assert 100 < halfway["learning"]["driving_s"] < 150, halfway["learning"]
    assert halfway["learning"]["since_drive_id"] == first
    assert halfway["calibration_id"] is None, "not enough driving to learn from yet"

    more = [upload(api, vehicle_id, NOMINAL, s, f"2026-11-1{s - 50}T08:00:00") for s in (52, 53)]
    # Both: on PostgreSQL a status's statements each see the latest commit.
    learned = learning_after(
        api, vehicle_id, lambda s: s["learning"] is None and s["calibration_id"] is not None
    )
    assert learned["basis"] == "calibration", learned
    assert learned["drive_ids"] == [], "the drives it learned from are its calibration's"
    record = api.get(f"/api/calibrations/{learned['calibration_id']}").json()
    assert record["source"] == "auto" and record["active"], record
    assert record["drive_ids"] == [first, *more], record["drive_ids"]
    assert record["note"] == "learned by itself after a reset: winter tires", record["note"]
    assert record["evidence"]["reason"] == "reset", record["evidence"]
    assert record["id"] != manual_id
    events = api.get("/api/audit", params={"action": "calibration.learned"}).json()
    mine = [e for e in events if e["object_id"] == record["id"]]
    assert [e["actor_name"] for e in mine] == ["tpms-worker"], events
    resets = api.get("/api/audit", params={"action": "vehicle.reset"}).json()
    assert any(e["object_id"] == vehicle_id for e in resets), resets
    # The learned record judges the next drive as a manual one would.
    after = upload(api, vehicle_id, NOMINAL, 54, "2026-11-15T08:00:00")
    judged = learning_after(api, vehicle_id, lambda s: s["drive_ids"] == [after])
    assert judged["status"] == "ok" and judged["calibration_id"] == record["id"], judged


def test_learning_refuses_a_low_tire_and_meanwhile_the_wheels_are_judged_against_each_other(
    api,
):
    vehicle_id, manual_id = calibrated_vehicle(api, "low-tire V70")
    reset = api.post(f"/api/vehicles/{vehicle_id}/reset", json={"since": "2026-11-10T00:00:00Z"})
    assert reset.status_code == 202, reset.text
    for seed in (61, 62):
        upload(api, vehicle_id, RL_LOW, seed, f"2026-11-1{seed - 60}T08:00:00")
    refused = learning_after(
        api, vehicle_id, lambda s: s["learning"] and s["learning"]["refusal"] is not None
    )
    assert refused["learning"]["driving_s"] >= 300, refused["learning"]
    assert refused["learning"]["refusal"].startswith("RL sits "), refused["learning"]
    assert (
        "lower against the other wheels than on the tires before" in refused["learning"]["refusal"]
    ), "the wheel is judged against the pattern of the tires before"
    assert refused["calibration_id"] is None, "a low tire is never learned as nominal"
    assert refused["status"] == "warning" and refused["basis"] == "other_wheels", refused
    assert refused["wheels"]["RL"]["status"] == "warning", refused["wheels"]
    assert any(n.startswith("not learned yet: RL sits") for n in refused["notes"]), refused
    records = api.get(f"/api/vehicles/{vehicle_id}/calibrations").json()
    assert [r["source"] for r in records] == ["manual"], records

    # Rolling back to the old record ends learning.
    assert api.post(f"/api/calibrations/{manual_id}/activate").status_code == 200
    back = api.get(f"/api/vehicles/{vehicle_id}/status").json()
    assert back["learning"] is None and back["calibration_id"] == manual_id, back


def test_a_gauge_reading_of_a_low_tire_stops_learning(api):
    vehicle_id, _ = calibrated_vehicle(api, "gauge V70")
    reset = api.post(f"/api/vehicles/{vehicle_id}/reset", json={"since": "2026-11-10T00:00:00Z"})
    assert reset.status_code == 202, reset.text
    readings = {w: NOMINAL_KPA for w in ("FL", "FR", "RR")} | {"RL": 190.0}
    for seed in (71, 72, 73):
        sent = api.post(
            f"/api/vehicles/{vehicle_id}/drives",
            files={"file": (f"{seed}.parquet", scenario_parquet(V70, NOMINAL, seed))},
            data={
                "started_at": f"2026-11-1{seed - 70}T08:00:00",
                "pressures_kpa": json.dumps(readings if seed == 72 else {}),
            },
        )
        assert sent.status_code == 202, sent.text
        assert wait_for(api, sent.json()["id"])["status"] == "done"
    refused = learning_after(
        api, vehicle_id, lambda s: s["learning"] and s["learning"]["refusal"] is not None
    )
    refusal = refused["learning"]["refusal"]
    assert "RL was measured at 190 kPa (before), 86 % of the nominal 220 kPa" in refusal, refusal
    assert refused["calibration_id"] is None


def test_a_reset_of_a_missing_vehicle_or_with_a_bad_body_is_refused_and_changes_nothing(api):
    vehicle_id, manual_id = calibrated_vehicle(api, "refused-reset V70")
    assert api.post("/api/vehicles/999999/reset", json={}).status_code == 404
    bad = api.post(f"/api/vehicles/{vehicle_id}/reset", json={"since": "yesterday"})
    assert bad.status_code == 422 and "since" in bad.text, bad.text
    extra = api.post(f"/api/vehicles/{vehicle_id}/reset", json={"tires": "new"})
    assert extra.status_code == 422, extra.text
    status = api.get(f"/api/vehicles/{vehicle_id}/status").json()
    assert status["learning"] is None and status["calibration_id"] == manual_id, status
