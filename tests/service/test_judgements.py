"""The stored judgement equals a fresh one, after every kind of change, on both backends.

One vehicle goes through every change its history can see: new drives, a drive dated before
the others, a new start time, a reprocess, a delete, a recalibration and a rollback. After each,
once the worker has caught up, the status the API serves (from the stored chain) must equal the
detector run again over every track, field for field, and the stored chain must be complete and
its last state equal, array for array, to a fold over the tracks.
"""

from __future__ import annotations

import json
import time

import numpy as np
from sqlalchemy import select

from app.calibrations import assessment
from app.calibrations import repository as calibrations
from app.judgements import repository as stored
from app.judgements import service as judgements
from app.judgements.models import DriveJudgement, SingleJudgement
from app.pipeline.detection import DetectorState, calendar_day
from app.pipeline.scenarios import CALIBRATION, VEHICLES, Scenario
from tests.service.conftest import settled_status, wait_for
from tests.service.drive_files import scenario_parquet, vehicle_body

V70 = VEHICLES[0]
SHORT = Scenario("nominal", duration_s=150.0, speed_range_kmh=(50.0, 110.0))
RL_LOW = Scenario("RL 20 % low", losses={"RL": 0.2}, duration_s=90.0)


def upload(api, vehicle_id, scenario, seed, started_at):
    response = api.post(
        f"/api/vehicles/{vehicle_id}/drives",
        files={"file": (f"{scenario.name}-{seed}.parquet", scenario_parquet(V70, scenario, seed))},
        data={"started_at": started_at},
    )
    assert response.status_code == 202, response.text
    drive_id = response.json()["id"]
    assert wait_for(api, drive_id)["status"] == "done"
    return drive_id


def assert_stored_equals_fresh(api, db, vehicle_id, what):
    served = settled_status(api, vehicle_id)
    fresh = assessment.reference_status(db=db, vehicle_id=vehicle_id).model_dump(mode="json")
    fresh["rejudging_drives"] = 0
    assert served == fresh, f"{what}: served {json.dumps(served)[:600]} != fresh"
    # The status may have caught up in the request (a few drives behind); the worker stores.
    deadline = time.monotonic() + 120  # generous: the suite loads both cores
    while True:
        with db.read_session() as session:
            record = calibrations.get(session, calibrations.active_id(session, vehicle_id))
            judged = judgements.judged_drives(session, record)
            links = stored.chain(session, record.id, judgements.DETECTION.key)
            complete = len(links) == len(judged.usable)
            if complete and judgements.valid_prefix(links, judged.usable) == len(links):
                last = judgements.state_from_blob(stored.state_of(session, links[-1]))
                tracks = judgements.drives.stored_results(session, [r.id for r in judged.usable])
                break
        assert time.monotonic() < deadline, f"{what}: the worker did not store the chain: {links}"
        time.sleep(0.1)
    folded = DetectorState()
    for ref in judged.usable:
        folded = folded.after(
            {w: s.wheel_track() for w, s in tracks[ref.id].items()},
            record.learned_nominal(),
            judgements.DETECTION,
            driven_day=calendar_day(ref.when),  # the seasonal allowance's clock
        )
    _assert_singles_equal_fresh(api, db, vehicle_id, what)
    want, got = folded.to_arrays(), last.to_arrays()
    assert sorted(got) == sorted(want), f"{what}: stored arrays {sorted(got)}"
    for name in want:
        np.testing.assert_array_equal(got[name], want[name], err_msg=f"{what}: {name}")
    return served


def _assert_singles_equal_fresh(api, db, vehicle_id, what):
    """Each drive's own verdict, as the drive table reads it (stored), equals the drive judged
    again from its tracks; and the worker has stored every one."""
    deadline = time.monotonic() + 120  # generous: the suite loads both cores
    while True:
        with db.read_session() as session:
            record = calibrations.get(session, calibrations.active_id(session, vehicle_id))
            refs = [
                r
                for r in judgements.drives.drive_refs(session, vehicle_id)
                if r.status == "done" and r.spec_fits
            ]
            kept = stored.singles(
                session, record.id, judgements.DETECTION.key, [r.id for r in refs]
            )
        if all(r.id in kept and kept[r.id].drive_generation == r.generation for r in refs):
            break
        assert time.monotonic() < deadline, f"{what}: the worker did not store every single"
        time.sleep(0.1)
    listed = api.get(f"/api/vehicles/{vehicle_id}/assessments")
    assert listed.status_code == 200, listed.text
    assert int(listed.headers["X-Total-Count"]) >= len(refs)
    verdicts = listed.json()
    assert sorted(int(i) for i in verdicts) == sorted(r.id for r in refs), what
    for drive_id, verdict in verdicts.items():
        fresh = assessment.drive_assessment(db=db, drive_id=int(drive_id)).model_dump(mode="json")
        assert verdict == fresh, f"{what}: drive {drive_id} alone"
        deviations = {w: v["deviation_hz"] for w, v in verdict["wheels"].items()}
        assert kept[int(drive_id)].deviation_hz == deviations, f"{what}: drive {drive_id}"


def stored_pairs(db, vehicle_id) -> set[tuple[int, str]]:
    """The (calibration, settings key) pairs the vehicle's chain rows and own judgements are
    stored under."""
    with db.read_session() as session:
        return {
            (row.calibration_id, row.settings_key)
            for table in (DriveJudgement, SingleJudgement)
            for row in session.execute(
                select(table.calibration_id, table.settings_key).where(
                    table.vehicle_id == vehicle_id
                )
            )
        }


def test_the_stored_judgement_equals_a_fresh_one_after_every_kind_of_change(api, service_db):
    db = service_db
    vehicle = api.post("/api/vehicles", json=vehicle_body(V70, name="judged V70")).json()
    vid = vehicle["id"]
    cal = [upload(api, vid, CALIBRATION, seed, f"2026-12-01T0{seed}:00:00") for seed in (1, 2)]
    first = api.post(f"/api/vehicles/{vid}/calibrations", json={"drive_ids": cal})
    assert first.status_code == 201, first.text

    day = [upload(api, vid, SHORT, 10 + i, f"2026-12-0{2 + i}T08:00:00") for i in range(3)]
    status = assert_stored_equals_fresh(api, db, vid, "new drives")
    assert status["drive_ids"] == day and status["status"] == "ok", status["summary"]

    low = upload(api, vid, RL_LOW, 20, "2026-12-09T08:00:00")
    status = assert_stored_equals_fresh(api, db, vid, "a new drive with a loss")
    assert status["wheels"]["RL"]["status"] == "warning", status["wheels"]["RL"]

    late = upload(api, vid, SHORT, 30, "2026-12-02T12:00:00")  # between day[0] and day[1]
    status = assert_stored_equals_fresh(api, db, vid, "a late upload dated before others")
    assert status["drive_ids"] == [day[0], late, day[1], day[2], low]

    moved = api.patch(f"/api/drives/{day[0]}", json={"started_at": "2026-12-08T08:00:00"})
    assert moved.status_code == 200, moved.text
    status = assert_stored_equals_fresh(api, db, vid, "a new start time")
    assert status["drive_ids"] == [late, day[1], day[2], day[0], low]

    assert api.post(f"/api/drives/{day[1]}/reprocess").status_code == 202
    assert wait_for(api, day[1])["status"] == "done"
    assert_stored_equals_fresh(api, db, vid, "a reprocess")

    assert api.delete(f"/api/drives/{late}").status_code == 204
    status = assert_stored_equals_fresh(api, db, vid, "a delete")
    assert late not in status["drive_ids"]

    second = api.post(f"/api/vehicles/{vid}/calibrations", json={"drive_ids": [day[1], day[2]]})
    assert second.status_code == 201, second.text
    status = assert_stored_equals_fresh(api, db, vid, "a recalibration")
    assert status["calibration_id"] == second.json()["id"]
    assert status["drive_ids"] == [day[0], low], "since the new calibration's drives"
    # Only the active pair's rows are kept: a fleet that changed its settings kept a dead
    # chain of every vehicle's history, tens of kB a drive.
    default = judgements.DETECTION.key
    assert stored_pairs(db, vid) == {(second.json()["id"], default)}, "the first's rows went"

    assert api.post(f"/api/calibrations/{first.json()['id']}/activate").status_code == 200
    status = assert_stored_equals_fresh(api, db, vid, "a rollback")
    assert status["calibration_id"] == first.json()["id"]
    assert status["drive_ids"] == [day[1], day[2], day[0], low]
    assert stored_pairs(db, vid) == {(first.json()["id"], default)}, "judged again, alone"

    spread = api.get(
        "/api/fleet/spread",
        params={"group_by": "vehicle", "metric": "deviation", "max_groups": 1000},
    )
    assert spread.status_code == 200, spread.text
    boxes = {b["wheel"]: b for b in spread.json()["boxes"] if b["group"] == f"judged V70 (#{vid})"}
    verdicts = api.get(f"/api/vehicles/{vid}/assessments").json()
    assert set(boxes) == {"FL", "FR", "RL", "RR"}
    for wheel, box in boxes.items():
        values = [
            v["wheels"][wheel]["deviation_hz"]
            for v in verdicts.values()
            if v["wheels"][wheel]["deviation_hz"] is not None
        ]
        want = np.percentile(values, [25, 50, 75])
        got = [box["q1"], box["median"], box["q3"]]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9, err_msg=f"{wheel}: the box")
        assert box["n"] == len(values) and min(values) <= box["lower_fence"], wheel
