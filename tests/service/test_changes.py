"""What a vehicle's history shows changed (issue 24), over real HTTP with a real worker: a
wheel swap proposed with its pattern and applied as a new record, a dismissal, new tires
starting learning, and nothing on an ordinary nominal drive."""

from __future__ import annotations

import time
from dataclasses import replace

import pytest

from app.pipeline.changes import SWAP_PATTERNS
from app.pipeline.scenarios import VEHICLES, Scenario
from tests.service.conftest import wait_for
from tests.service.drive_files import scenario_parquet
from tests.service.test_learning import calibrated_vehicle, learning_after

V70 = VEHICLES[0]
DRIVE = Scenario("nominal", duration_s=240.0, speed_range_kmh=(50.0, 110.0))


def drive_on(api, vehicle_id, car, seed, day) -> int:
    sent = api.post(
        f"/api/vehicles/{vehicle_id}/drives",
        files={"file": (f"{seed}.parquet", scenario_parquet(car, DRIVE, seed))},
        data={"started_at": f"2026-11-{day:02d}T08:00:00"},
    )
    assert sent.status_code == 202, sent.text
    drive_id = sent.json()["id"]
    assert wait_for(api, drive_id)["status"] == "done"
    return drive_id


def changes_after(api, vehicle_id, count, timeout=120.0) -> list[dict]:
    deadline = time.monotonic() + timeout
    while True:
        found = api.get(f"/api/vehicles/{vehicle_id}/changes").json()
        if len(found) >= count:
            return found
        assert time.monotonic() < deadline, found
        time.sleep(0.3)


def test_a_swap_is_proposed_with_its_pattern_and_applied_as_a_new_record(api, service):
    vehicle_id, manual_id = calibrated_vehicle(api, "swapped V70")
    ordinary = drive_on(api, vehicle_id, V70, 81, 5)
    pattern = SWAP_PATTERNS["FR and RL swapped"]
    swapped = drive_on(api, vehicle_id, V70.with_tires(came_from=pattern), 82, 6)
    (change,) = changes_after(api, vehicle_id, 1)
    assert change["kind"] == "swap" and change["status"] == "proposed", change
    assert change["drive_id"] == swapped, "the ordinary drive before showed nothing"
    assert change["name"] == "FR and RL swapped" and change["permutation"] == pattern
    assert change["calibration_id"] == manual_id
    assert change["evidence"]["misfit_best"] < 11.34 < 16.27 < change["evidence"]["misfit_now"]

    # Until it is decided, the swap, not a loss, explains the moved wheels' deviation.
    verdict = api.get(f"/api/drives/{swapped}/assessment").json()
    held = {
        w: v
        for w, v in verdict["wheels"].items()
        if "FR and RL swapped on drive" in (v["reason"] or "")
    }
    assert set(held) and set(held) <= {"FR", "RL"}, verdict["wheels"]
    assert all(v["status"] == "unknown" for v in held.values()), held
    assert verdict["status"] != "warning", verdict
    status = api.get(f"/api/vehicles/{vehicle_id}/status").json()
    assert {v["status"] for v in status["wheels"].values()} <= {"ok", "unknown"}, status
    assert status["summary"].startswith(f"FR and RL swapped on drive {swapped}? Apply"), status
    table = api.get(f"/api/vehicles/{vehicle_id}/assessments").json()
    assert table[str(swapped)]["wheels"] == verdict["wheels"], "the drive table says the same"
    assert f"/api/vehicles/{vehicle_id}/changes/{change['id']}/apply" in next(
        v["reason"] for v in held.values()
    )

    url = f"/api/vehicles/{vehicle_id}/changes/{change['id']}"
    with service.client(service.token("viewer")) as viewer:
        assert viewer.post(f"{url}/apply").status_code == 403
    applied = api.post(f"{url}/apply")
    assert applied.status_code == 200, applied.text
    assert applied.json()["status"] == "applied"
    record = api.get(f"/api/calibrations/{applied.json()['result_calibration_id']}").json()
    old = api.get(f"/api/calibrations/{manual_id}").json()
    assert record["source"] == "swap" and record["active"], record
    for wheel, came_from in pattern.items():
        assert record["wheels"][wheel]["resonance_hz"] == old["wheels"][came_from]["resonance_hz"]
        assert (
            record["wheels"][wheel]["tooth_errors_rad"] == old["wheels"][wheel]["tooth_errors_rad"]
        ), "the tooth errors stay with the hub's ring"
    again = api.post(f"{url}/apply")
    assert again.status_code == 409 and "applied already" in again.json()["detail"], again.text

    # The next drive on the swapped car is judged against the swapped record, and fits it.
    after = drive_on(api, vehicle_id, V70.with_tires(came_from=pattern), 83, 7)
    status = learning_after(api, vehicle_id, lambda s: after in s["drive_ids"])
    assert status["calibration_id"] == record["id"] and status["status"] == "ok", status
    time.sleep(1.0)  # the worker's scan of that drive
    assert len(api.get(f"/api/vehicles/{vehicle_id}/changes").json()) == 1, "nothing new"
    assert ordinary < swapped


def test_a_dismissed_swap_stays_dismissed_and_new_tires_start_learning(api):
    vehicle_id, _ = calibrated_vehicle(api, "new-tires V70")
    pattern = SWAP_PATTERNS["front and rear swapped"]
    drive_on(api, vehicle_id, V70.with_tires(came_from=pattern), 84, 5)
    (change,) = changes_after(api, vehicle_id, 1)
    url = f"/api/vehicles/{vehicle_id}/changes/{change['id']}"
    assert api.post(f"{url}/dismiss").json()["status"] == "dismissed"
    assert api.post(f"{url}/apply").status_code == 409, "a dismissed swap is not applied"
    drive_on(api, vehicle_id, V70.with_tires(came_from=pattern), 85, 6)
    time.sleep(1.0)
    assert len(api.get(f"/api/vehicles/{vehicle_id}/changes").json()) == 1, "not proposed again"

    tires = V70.with_tires(shifts_hz={"FL": 1.2, "FR": -0.4, "RL": 0.6, "RR": -1.1})
    new_set = drive_on(api, vehicle_id, tires, 86, 7)
    found = changes_after(api, vehicle_id, 2)
    assert found[0]["kind"] == "new_tires" and found[0]["drive_id"] == new_set, found[0]
    assert found[0]["status"] == "applied", "new tires start learning at once"
    status = learning_after(api, vehicle_id, lambda s: s["learning"] is not None)
    assert status["learning"]["reason"] == "new_tires" and status["calibration_id"] is None
    assert status["basis"] == "other_wheels", "while learning, wheel against wheel"
    assert api.get(f"/api/vehicles/{vehicle_id}/changes/999999").status_code in (404, 405)
    missing = api.post(f"/api/vehicles/{vehicle_id}/changes/999999/apply")
    assert missing.status_code == 404, missing.text


def test_a_warned_tire_re_inflated_ends_its_warning_and_keeps_the_calibration(api):
    from tests.service.test_learning import RL_LOW

    vehicle_id, manual_id = calibrated_vehicle(api, "re-inflated V70")
    sent = api.post(
        f"/api/vehicles/{vehicle_id}/drives",
        files={"file": ("low.parquet", scenario_parquet(V70, RL_LOW, 91))},
        data={"started_at": "2026-11-05T08:00:00"},
    )
    low = sent.json()["id"]
    assert wait_for(api, low)["status"] == "done"
    warned = learning_after(api, vehicle_id, lambda s: low in s["drive_ids"])
    assert warned["wheels"]["RL"]["status"] == "warning", warned["wheels"]

    inflated = drive_on(api, vehicle_id, V70, 92, 6)
    ended = learning_after(api, vehicle_id, lambda s: s["drive_ids"] == [inflated])
    assert ended["status"] == "ok" and ended["calibration_id"] == manual_id, ended
    assert ended["notes"][0].startswith(f"judged from drive {inflated} on: a tire was re-inflated")
    (change,) = [c for c in api.get(f"/api/vehicles/{vehicle_id}/changes").json()]
    assert (change["kind"], change["name"], change["drive_id"], change["status"]) == (
        "reinflation",
        "RL re-inflated",
        inflated,
        "applied",
    ), change
    events = api.get("/api/audit", params={"action": "vehicle.reinflated"}).json()
    assert [e["actor_name"] for e in events if e["object_id"] == vehicle_id] == ["tpms-worker"]
    # A drive judged later still judges from the re-inflation on.
    later = drive_on(api, vehicle_id, V70, 93, 7)
    after = learning_after(api, vehicle_id, lambda s: s["drive_ids"] == [inflated, later])
    assert after["status"] == "ok", after


def test_a_changed_abs_ring_is_learned_again_and_the_tires_nominals_stay(api):
    vehicle_id, manual_id = calibrated_vehicle(api, "new-ring V70")
    new_ring = replace(V70, ring_seeds=V70.ring_seeds | {"RL": 77})
    shown = drive_on(api, vehicle_id, new_ring, 94, 5)
    (change,) = changes_after(api, vehicle_id, 1)
    assert (change["kind"], change["name"], change["drive_id"]) == (
        "ring",
        "RL ABS ring or sensor changed",
        shown,
    ), change
    old = api.get(f"/api/calibrations/{manual_id}").json()
    new = api.get(f"/api/calibrations/{change['result_calibration_id']}").json()
    assert new["source"] == "auto" and new["active"] and new["evidence"]["ring"] == ["RL"], new
    assert new["wheels"]["RL"]["tooth_errors_rad"] != old["wheels"]["RL"]["tooth_errors_rad"]
    for wheel in ("FL", "FR", "RR"):
        assert new["wheels"][wheel]["tooth_errors_rad"] == old["wheels"][wheel]["tooth_errors_rad"]
    for wheel in ("FL", "FR", "RL", "RR"):
        assert new["wheels"][wheel]["resonance_hz"] == old["wheels"][wheel]["resonance_hz"]
    assert new["drive_ids"] == old["drive_ids"], "judging goes on over the same drives"
    status = learning_after(api, vehicle_id, lambda s: s["calibration_id"] == new["id"])
    assert shown in status["drive_ids"] and status["status"] == "ok", status


def test_tires_damped_otherwise_are_learned_and_a_lower_such_set_waits_for_an_engineer(
    api, service
):
    # A set of another compound at the old resonances: learning starts by itself.
    vehicle_id, _ = calibrated_vehicle(api, "softer-compound V70")
    calm = drive_on(api, vehicle_id, V70.with_tires(damping_per_s=7.0), 87, 5)
    (change,) = changes_after(api, vehicle_id, 1)
    assert (change["kind"], change["status"], change["drive_id"]) == (
        "new_tires",
        "applied",
        calm,
    ), change
    assert change["evidence"]["bandwidth_change"] < -0.2, change["evidence"]
    status = learning_after(api, vehicle_id, lambda s: s["learning"] is not None)
    assert status["learning"]["reason"] == "new_tires", status["learning"]

    # Damped otherwise and all four 1 Hz lower: four tires 10 % low look alike in resonance.
    vehicle_id, manual_id = calibrated_vehicle(api, "lower new set V70")
    lower = V70.with_tires(shifts_hz=dict.fromkeys(V70.nominal_hz, -1.0), damping_per_s=14.0)
    shown = drive_on(api, vehicle_id, lower, 88, 5)
    (change,) = changes_after(api, vehicle_id, 1)
    assert (change["kind"], change["status"], change["name"]) == (
        "new_tires",
        "proposed",
        "new tires?",
    ), change
    assert change["evidence"]["bandwidth_change"] > 0.2, change["evidence"]
    assert change["evidence"]["common_hz"] < -0.35, change["evidence"]
    status = learning_after(api, vehicle_id, lambda s: shown in s["drive_ids"])
    assert status["learning"] is None and status["calibration_id"] == manual_id, status
    assert status["status"] == "warning", "until an engineer says new tires, it is a loss"
    assert status["notes"][0].startswith(f"new tires on drive {shown}? Their damping"), status
    again = drive_on(api, vehicle_id, lower, 89, 6)
    time.sleep(1.0)  # the worker's scan of that drive
    assert len(api.get(f"/api/vehicles/{vehicle_id}/changes").json()) == 1, "asked once"

    url = f"/api/vehicles/{vehicle_id}/changes/{change['id']}"
    with service.client(service.token("viewer")) as viewer:
        assert viewer.post(f"{url}/apply").status_code == 403
    applied = api.post(f"{url}/apply")
    assert applied.status_code == 200 and applied.json()["status"] == "applied", applied.text
    # Its two drives hold the 5 minutes learning needs: the new record follows at once.
    status = learning_after(api, vehicle_id, lambda s: s["calibration_id"] not in (None, manual_id))
    record = api.get(f"/api/calibrations/{status['calibration_id']}").json()
    old = api.get(f"/api/calibrations/{manual_id}").json()
    assert record["source"] == "auto" and set(record["drive_ids"]) == {shown, again}, record
    for wheel, learned in record["wheels"].items():
        was = old["wheels"][wheel]
        # -1 Hz, and the days' drift (±0.3 Hz) of the two drives it learned from
        assert learned["resonance_hz"] - was["resonance_hz"] == pytest.approx(-1.0, abs=0.4)
        assert learned["bandwidth_hz"] / was["bandwidth_hz"] > 1.2, (wheel, learned, was)
    events = api.get("/api/audit", params={"action": "vehicle.new_tires"}).json()
    (event,) = [e for e in events if e["object_id"] == vehicle_id]
    assert event["details"]["active"] == [manual_id, None], event
    assert api.post(f"{url}/apply").status_code == 409, "applied already"
