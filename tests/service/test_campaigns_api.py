"""Campaigns over real HTTP: simulated drives of known truth, judged by the running product,
then each outcome checked against what that truth and the product's own verdicts imply."""

from __future__ import annotations

import io
import re

import pytest
from pypdf import PdfReader

from app.pipeline.scenarios import CALIBRATION, VEHICLES, Scenario
from tests import prefork
from tests.service.conftest import settled_status
from tests.service.drive_files import vehicle_body
from tests.service.test_judgements import upload

V70 = VEHICLES[0]
NOMINAL_KPA = 220.0
LOW_FROM_START = Scenario("RL 20 % low", losses={"RL": 0.2}, duration_s=90.0)
PUNCTURE = Scenario(
    "puncture: FR 20 % in 10 s after 2 min", {"FR": 0.2}, duration_s=240.0, loss_s=(120.0, 130.0)
)
NOMINAL = Scenario("nominal", duration_s=150.0, speed_range_kmh=(50.0, 110.0))


def measured(api, drive_id, low: dict[str, float] | None = None, *, after_only=False) -> None:
    """The gauge readings: every tire at nominal before; `low` ones so much below."""
    low = low or {}
    pressures = {
        w: {
            "before": NOMINAL_KPA * (1 - (0 if after_only else low.get(w, 0.0))),
            "after": NOMINAL_KPA * (1 - low.get(w, 0.0)),
        }
        for w in ("FL", "FR", "RL", "RR")
    }
    changed = api.patch(f"/api/drives/{drive_id}", json={"pressures_kpa": pressures})
    assert changed.status_code == 200, changed.text


WHEEL_PUNCTURE = Scenario(
    "puncture: FR 30 % in 10 s after 1 min", {"FR": 0.3}, duration_s=240.0, loss_s=(60.0, 70.0)
)


def test_without_a_calibration_a_puncture_is_timed_within_its_drive_on_every_view(api):
    """Wheel against wheel judged a drive as a whole: a campaign counted each such warning at
    the drive's end, and the pages showed no time for it."""
    vid = api.post("/api/vehicles", json=vehicle_body(V70, name="uncalibrated V70")).json()["id"]
    drive = upload(api, vid, WHEEL_PUNCTURE, 41, "2026-11-09T08:00:00")
    measured(api, drive, {"FR": 0.3}, after_only=True)
    for t_s, kpa in ((60.0, NOMINAL_KPA), (70.0, 0.7 * NOMINAL_KPA)):
        made = api.post(
            f"/api/drives/{drive}/markers",
            json={"t_s": t_s, "kind": "pressure", "wheel": "FR", "pressure_kpa": kpa},
        )
        assert made.status_code == 201, made.text
    said = api.get(f"/api/drives/{drive}/assessment").json()
    assert said["basis"] == "other_wheels" and said["status"] == "warning", said
    fr = said["wheels"]["FR"]
    # Its mean so far sits 1.5 Hz below the others once ~3 Hz has held for half the time
    # driven: near 130 s; never before the loss, never the drive's end.
    assert fr["warning_drive_id"] == drive and 70.0 < fr["warning_at_s"] < 200.0, fr
    assert all(said["wheels"][w]["warning_at_s"] is None for w in ("FL", "RL", "RR")), said
    page = api.get(f"/api/vehicles/{vid}/assessments", params={"limit": 100}).json()
    assert page[str(drive)]["wheels"] == said["wheels"], "the vehicle's drive list says the same"
    assert settled_status(api, vid)["wheels"] == said["wheels"], "and so does its status"

    made = api.post("/api/campaigns", json={"name": f"uncalibrated {vid}"})
    assert made.status_code == 201, made.text
    url = f"/api/campaigns/{made.json()['id']}"
    assert api.post(f"{url}/drives", json={"drive_ids": [drive]}).status_code == 200
    outcome = api.get(f"{url}/outcomes").json()["drives"][0]["wheels"]["FR"]
    assert outcome["class"] == "hit" and outcome["warning_at_s"] == fr["warning_at_s"], outcome
    assert outcome["detection_time_s"] == pytest.approx(fr["warning_at_s"] - 60.0, abs=1e-3)


# A leak that begins in the drive's second half: 25 % (about 2.5 Hz) over 90 s from 4 min on.
LEAK_IN_DRIVE = Scenario(
    "RR leaks 25 % from 4 min on", {"RR": 0.25}, duration_s=480.0, loss_s=(240.0, 330.0)
)


def test_without_a_calibration_a_leak_late_in_a_drive_is_warned_from_its_recent_driving(api):
    """Issue 24: wheel against wheel judged only the drive's mean, so a leak that began during
    a drive warned once the loss was about twice the test's 1.5 Hz (a reset, then a slow leak:
    28 % lost). Here the drive's mean sits about 1.2 Hz low, inside the test; its last two
    minutes sit about 2.7 Hz low."""
    vid = api.post("/api/vehicles", json=vehicle_body(V70, name="leaking V70")).json()["id"]
    drive = upload(api, vid, LEAK_IN_DRIVE, 43, "2026-11-10T08:00:00")
    said = api.get(f"/api/drives/{drive}/assessment").json()
    assert said["basis"] == "other_wheels" and said["status"] == "warning", said
    rr = said["wheels"]["RR"]
    assert rr["status"] == "warning" and rr["deviation_hz"] > -1.5, (
        "warned by a stretch of the drive, not its mean",
        rr,
    )
    # The 2-min mean sits 1.5 Hz below the others ~1.5 min into the loss (about 345 s):
    # never before it began, and well before the drive's end.
    assert 300.0 < rr["warning_at_s"] < 420.0, rr
    assert "over 120 s of driving" in rr["reason"], rr["reason"]
    assert [w for w, v in said["wheels"].items() if v["status"] == "warning"] == ["RR"], said
    assert settled_status(api, vid)["wheels"] == said["wheels"], "the vehicle's status says so"


def test_a_campaign_of_known_truth_gives_the_outcomes_that_truth_implies(api, service, tmp_path):
    vehicle = api.post("/api/vehicles", json=vehicle_body(V70, name="campaign V70")).json()
    vid = vehicle["id"]
    calibration = [upload(api, vid, CALIBRATION, s, f"2026-11-0{s}T08:00:00") for s in (1, 2)]
    assert (
        api.post(f"/api/vehicles/{vid}/calibrations", json={"drive_ids": calibration}).status_code
        == 201
    )

    low = upload(api, vid, LOW_FROM_START, 31, "2026-11-05T08:00:00")
    measured(api, low, {"RL": 0.2})
    puncture = upload(api, vid, PUNCTURE, 32, "2026-11-06T08:00:00")
    measured(api, puncture, {"FR": 0.2}, after_only=True)
    markers = f"/api/drives/{puncture}/markers"
    for t_s, kpa in ((120.0, NOMINAL_KPA), (130.0, 0.8 * NOMINAL_KPA)):
        made = api.post(
            markers, json={"t_s": t_s, "kind": "pressure", "wheel": "FR", "pressure_kpa": kpa}
        )
        assert made.status_code == 201, made.text
    nominal = upload(api, vid, NOMINAL, 33, "2026-11-07T08:00:00")
    measured(api, nominal)
    unmeasured = upload(api, vid, NOMINAL, 34, "2026-11-08T08:00:00")

    created = api.post("/api/campaigns", json={"name": f"winter validation {vid}"})
    assert created.status_code == 201, created.text
    campaign = created.json()
    url = f"/api/campaigns/{campaign['id']}"
    added = api.post(f"{url}/drives", json={"drive_ids": [low, puncture, nominal, unmeasured, low]})
    assert added.json() == {"added": 4, "drive_count": 4}, added.text
    assert api.post(f"{url}/drives", json={"drive_ids": [low]}).json()["added"] == 0

    got = api.get(f"{url}/outcomes")
    assert got.status_code == 200, got.text
    outcomes = got.json()
    by_drive = {d["drive_id"]: d["wheels"] for d in outcomes["drives"]}
    assert sorted(by_drive) == sorted([low, puncture, nominal, unmeasured])

    # What the product said of each drive, as its page shows it.
    said = api.get(f"/api/vehicles/{vid}/assessments", params={"limit": 100}).json()
    for drive_id, wheels in by_drive.items():
        for wheel, outcome in wheels.items():
            assert (
                outcome["warning_at_s"] == said[str(drive_id)]["wheels"][wheel]["warning_at_s"]
            ), f"drive {drive_id} {wheel}: the campaign reads the product's own verdict"

    rl = by_drive[low]["RL"]
    assert rl["class"] == "hit", f"the detector finds 20 % in one tire: {rl}"
    assert rl["true_loss_pct"] == pytest.approx(20.0) and rl["loss_start_s"] == 0.0, rl
    assert rl["detection_time_s"] == pytest.approx(rl["warning_at_s"]), rl
    for wheel in ("FL", "FR", "RR"):
        expected = (
            "false_warning"
            if by_drive[low][wheel]["warning_at_s"] is not None
            else ("correct_silence")
        )
        assert by_drive[low][wheel]["class"] == expected, by_drive[low][wheel]

    fr = by_drive[puncture]["FR"]
    assert fr["loss_start_s"] == 120.0 and fr["true_loss_pct"] == pytest.approx(20.0), fr
    if fr["warning_at_s"] is not None and fr["warning_at_s"] >= 120.0:
        assert fr["class"] == "hit" and fr["detection_time_s"] == pytest.approx(
            fr["warning_at_s"] - 120.0, abs=1e-3
        ), fr
        ramp = min(1.0, (fr["warning_at_s"] - 120.0) / 10.0)
        assert fr["lost_pct_when_warned"] == pytest.approx(20.0 * ramp, abs=0.01), fr
        assert fr["detection_driving_s"] <= fr["detection_time_s"] + 1e-6, fr
    else:
        assert fr["class"] in ("miss", "false_warning", "wrong_wheel"), fr

    assert {o["class"] for o in by_drive[unmeasured].values()} == {"no_truth"}
    silent = {w: o["class"] for w, o in by_drive[nominal].items()}
    assert set(silent.values()) <= {"correct_silence", "false_warning"}, silent

    # Nominal driving: the nominal drive whole, the puncture drive up to 120 s, none of the
    # drive low from the start, none of the one never measured.
    drives = {d["drive_id"]: d for d in outcomes["drives"]}
    assert (
        drives[low]["nominal_driving_s"] == 0.0 and drives[unmeasured]["nominal_driving_s"] == 0.0
    )
    assert drives[nominal]["nominal_driving_s"] == pytest.approx(
        drives[nominal]["driving_s"], abs=0.2
    )
    assert 0 < drives[puncture]["nominal_driving_s"] <= 120.0
    expected_hours = sum(d["nominal_driving_s"] for d in outcomes["drives"]) / 3600
    assert outcomes["nominal_hours"] == pytest.approx(expected_hours, abs=1e-3)
    classes = [o["class"] for w in by_drive.values() for o in w.values()]
    assert outcomes["false_warnings"] == classes.count("false_warning")
    assert outcomes["classes"]["hit"] == classes.count("hit")

    verdicts = {p["name"]: p for p in outcomes["procedures"]}
    one_tire = verdicts["UN R141 / R64: one tire"]
    hits = [d for d, w in ((low, "RL"), (puncture, "FR")) if by_drive[d][w]["class"] == "hit"]
    # Each drive is under 10 min: a hit passes, a tire not warned leaves the drive not judged.
    assert one_tire["verdict"] == "pass" and one_tire["passed_drive_ids"] == hits, one_tire
    assert verdicts["UN R141 / R64: all four tires"]["verdict"] == "not_applicable"
    assert verdicts["FMVSS 138"]["verdict"] == "not_applicable", "25 % was never lost"

    # The operating curve: the same drives judged again under 25 settings, from stored tracks.
    curve = api.get(f"{url}/operating-curve")
    assert curve.status_code == 200, curve.text
    points = curve.json()["points"]
    assert len(points) == 25 and sum(p["current"] for p in points) == 1
    now = next(p for p in points if p["current"])
    assert (now["threshold"], now["allowance_scale"]) == (10.0, 1.0)
    assert now["hits"] == outcomes["classes"]["hit"], "today's settings give today's outcomes"
    assert now["false_warnings"] == outcomes["false_warnings"]
    assert now["nominal_hours"] == pytest.approx(outcomes["nominal_hours"], abs=1e-3)
    for scale in {p["allowance_scale"] for p in points}:
        row = sorted(
            (p for p in points if p["allowance_scale"] == scale), key=lambda p: p["threshold"]
        )
        # A lower threshold never finds fewer losses, nor raises fewer false warnings.
        assert [p["hits"] for p in row] == sorted((p["hits"] for p in row), reverse=True), row
        assert [p["false_warnings"] for p in row] == sorted(
            (p["false_warnings"] for p in row), reverse=True
        ), row
    limits = {lim["name"]: lim["time_limit_s"] for lim in curve.json()["limits"]}
    assert limits["UN R141 / R64: one tire"] == 600.0

    # The report: one self-contained file with every section, as HTML and as PDF.
    sections = (
        "summary",
        "procedures",
        "detection",
        "detection-times",
        "outcomes",
        "drives",
        "calibrations",
    )
    page = api.get(f"{url}/report")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert "attachment" in page.headers["content-disposition"], page.headers
    for section in sections:
        assert f'id="{section}"' in page.text, f"the report has its {section} section"
    assert not re.search(r"(src|href)\s*=\s*[\"']?(https?:)?//", page.text), "nothing fetched"
    assert "<script" not in page.text
    assert f"#{puncture} " in page.text and "UN R141 / R64: one tire" in page.text
    pdf = api.get(f"{url}/report", params={"format": "pdf"}, timeout=180)
    assert pdf.status_code == 200 and pdf.content.startswith(b"%PDF"), pdf.text[:200]
    text = " ".join(p.extract_text() for p in PdfReader(io.BytesIO(pdf.content)).pages)
    for title in (
        "Summary",
        "Test procedures",
        "Detection by loss and tires",
        "Each drive's outcome",
        "The drives",
        "Calibration records and detection settings used",
    ):
        assert title in text, f"the PDF has {title!r}"
    written = tmp_path / "report.pdf"
    cli = prefork.run(
        ["campaign", "report", str(campaign["id"]), "--out", str(written)],
        env=service.env,
        check=False,
        timeout=120,
    )
    assert cli.returncode == 0, cli.stderr
    assert written.read_bytes().startswith(b"%PDF"), "the command writes the same report"
    missing = prefork.run(
        ["campaign", "report", "999999", "--out", str(written)],
        env=service.env,
        check=False,
        timeout=120,
    )
    assert missing.returncode == 1 and "campaign 999999 does not exist" in missing.stderr

    # Detection settings as a record: one that never alarms, for this vehicle alone. Its
    # verdicts name it, and the campaign's outcomes follow them; nothing is reprocessed.
    bad = api.post("/api/detection-settings", json={"values": {"threshold": 0}})
    assert bad.status_code == 422 and "threshold" in bad.json()["detail"], bad.text
    odd = api.post("/api/detection-settings", json={"values": {"window_s": 5.0}})
    assert odd.status_code == 422 and "window_s is not a detection setting" in odd.text, odd.text
    blind = api.post(
        "/api/detection-settings", json={"values": {"threshold": 1e6}, "note": "never warns"}
    )
    assert blind.status_code == 201, blind.text
    record = blind.json()
    assert record["values"]["threshold"] == 1e6 and record["values"]["common_drift_hz"] == 0.35
    before = api.get(f"/api/drives/{low}/assessment").json()
    assert before["detection_settings_id"] is None, "the code's defaults, no record"
    activated = api.post(
        f"/api/detection-settings/{record['id']}/activate", json={"vehicle_id": vid}
    )
    assert activated.json() == {
        "settings_id": record["id"],
        "vehicle_id": vid,
        "rejudging_vehicles": 1,
    }, activated.text
    after = api.get(f"/api/drives/{low}/assessment").json()
    assert after["detection_settings_id"] == record["id"], after
    assert after["wheels"]["RL"]["status"] != "warning", after["wheels"]["RL"]
    status = api.get(f"/api/vehicles/{vid}/status").json()
    assert status["detection_settings_id"] == record["id"], status
    blinded = {d["drive_id"]: d["wheels"] for d in api.get(f"{url}/outcomes").json()["drives"]}
    assert blinded[low]["RL"]["class"] == "miss", blinded[low]["RL"]
    listed = {s["id"]: s for s in api.get("/api/detection-settings").json()}
    assert listed[record["id"]]["active_for"] == [vid]
    trail = api.get("/api/audit", params={"object_type": "detection_settings"}).json()
    assert {"detection_settings.create", "detection_settings.activate"} <= {
        e["action"] for e in trail if e["object_id"] == record["id"]
    }

    # A threshold above the losses makes them nominal: the hits become false warnings.
    patched = api.patch(url, json={"loss_threshold_pct": 25.0})
    assert patched.status_code == 200, patched.text
    raised = {d["drive_id"]: d["wheels"] for d in api.get(f"{url}/outcomes").json()["drives"]}
    assert raised[low]["RL"]["class"] == "correct_silence", "nominal now, and not warned"

    # Out of the campaign, the drive stays; the campaign goes, the drives stay.
    assert api.delete(f"{url}/drives/{unmeasured}").status_code == 204
    assert api.get(f"{url}/drives").json() == sorted([low, puncture, nominal])
    assert api.delete(url).status_code == 204
    assert api.get(url).status_code == 404
    assert api.get(f"/api/drives/{low}").status_code == 200


def test_bad_campaign_requests_are_refused_naming_the_field_and_change_nothing(api):
    made = api.post("/api/campaigns", json={"name": "refusals"}).json()
    url = f"/api/campaigns/{made['id']}"
    cases = [
        (api.post("/api/campaigns", json={"name": "Refusals"}), 409, "already named"),
        (
            api.post("/api/campaigns", json={"name": "x", "loss_threshold_pct": 0}),
            422,
            "loss_threshold_pct",
        ),
        (api.post("/api/campaigns", json={"name": ""}), 422, "name"),
        (api.post(f"{url}/drives", json={"drive_ids": [999999]}), 409, "no drive 999999"),
        (api.post(f"{url}/drives", json={"drive_ids": []}), 422, "drive_ids"),
        (api.patch(url, json={"name": None}), 422, "name"),
        (api.delete(f"{url}/drives/999999"), 404, "not in campaign"),
        (api.get("/api/campaigns/999999/outcomes"), 404, "campaign 999999"),
        (
            api.post(
                "/api/procedures",
                json={
                    "name": "bad band",
                    "loss_pct": 20,
                    "tires_min": 1,
                    "tires_max": 1,
                    "time_limit_s": 60,
                    "speed_min_kmh": 120,
                    "speed_max_kmh": 40,
                },
            ),
            422,
            "speed_min_kmh",
        ),
    ]
    for response, status, names in cases:
        assert response.status_code == status, response.text
        assert names in response.json()["detail"], response.text
    assert api.get(url).json()["drive_count"] == 0
    assert "bad band" not in [p["name"] for p in api.get("/api/procedures").json()]
    api.delete(url)
