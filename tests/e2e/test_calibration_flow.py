"""Calibrating a vehicle and reading its warnings in the real browser."""

import json
from collections.abc import Iterator

import pytest

from app.pipeline.scenarios import CALIBRATION, VEHICLES, Scenario
from tests.e2e.conftest import SCREENSHOTS, open_page, plot_data
from tests.service.conftest import Service, make_service, wait_for
from tests.service.drive_files import scenario_parquet, vehicle_body

V70 = VEHICLES[0]


@pytest.fixture(scope="module")
def calibrating(tmp_path_factory) -> Iterator[tuple[Service, dict]]:
    """A vehicle with two nominal drives and one with RL 20 % low, not yet calibrated; and a
    second vehicle that stays uncalibrated."""
    svc = make_service(tmp_path_factory.mktemp("calibration-e2e"))
    svc.start_server()
    with svc.client() as api:
        vehicle = api.post("/api/vehicles", json=vehicle_body(V70, name="Test V70")).json()
        bare = api.post("/api/vehicles", json=vehicle_body(V70, name="Bare V70")).json()
        ids = {}
        for key, scenario, seed, day, target in (
            ("cal", CALIBRATION, 1, "2026-12-01", vehicle),
            ("cal2", CALIBRATION, 2, "2026-12-02", vehicle),
            ("low", Scenario("RL low", {"RL": 0.2}, duration_s=180.0), 3, "2026-12-03", vehicle),
            ("bare_drive", Scenario("nominal", duration_s=60.0), 4, "2026-12-03", bare),
        ):
            r = api.post(
                f"/api/vehicles/{target['id']}/drives",
                files={"file": (f"{key}.parquet", scenario_parquet(V70, scenario, seed))},
                data={
                    "label": key,
                    "started_at": f"{day}T09:00:00",
                    "pressures_kpa": json.dumps({"RL": 176 if key == "low" else 220}),
                },
            )
            ids[key] = r.json()["id"]
        for drive_id in ids.values():
            assert wait_for(api, drive_id)["status"] == "done"
    yield svc, {"vehicle": vehicle["id"], "bare": bare["id"], **ids}
    svc.stop()


def ensure_calibrated(svc, ids):
    """Calibrated from the nominal drive (the flow test does it in the page; alone, here)."""
    with svc.client() as api:
        path = f"/api/vehicles/{ids['vehicle']}/calibrations"
        if not api.get(path).json():
            assert api.post(path, json={"drive_ids": [ids["cal"]]}).status_code == 201


def tick(page, drive_id, on=True):
    box = page.locator(f"input[data-select='{drive_id}']")
    box.check() if on else box.uncheck()


def test_calibrate_refuse_roll_back_and_see_the_warning(calibrating, page):
    svc, ids = calibrating
    open_page(page, svc.url + f"/vehicles/{ids['vehicle']}")
    assert "Not calibrated yet" in page.inner_text("#vehicle-status")
    assert page.is_disabled("#calibrate"), "nothing selected, nothing to calibrate from"

    # A drive with a soft tire is refused, and the page says which and why.
    tick(page, ids["cal"])
    tick(page, ids["low"])
    page.click("#calibrate")
    page.wait_for_selector("#calibrate-message.error")
    refusal = page.inner_text("#calibrate-message")
    assert f"drive {ids['low']}" in refusal and "RL" in refusal, refusal
    assert refusal.startswith("Not calibrated:")
    assert page.locator("#calibration-history").count() == 0, "the refusal made no record"

    # The nominal drive alone calibrates; the RL drive after it is then judged low.
    tick(page, ids["low"], on=False)
    page.fill("#calibration-note", "first")
    page.click("#calibrate")
    page.wait_for_selector("#calibration-history tr.active")
    assert "learned from 1 drive(s) and active" in page.inner_text("#calibrate-message")
    page.wait_for_selector("#vehicle-summary.state-warning")
    assert "RL has lost pressure" in page.inner_text("#vehicle-summary")
    low_row = page.locator(f"tr[data-drive='{ids['low']}'] .verdict")
    assert low_row.locator("[data-wheel=RL][data-state=warning]").count() == 1
    assert low_row.locator("[data-state=warning]").count() == 1, "only RL is called low"
    first = page.locator("#calibration-history tr.active").get_attribute("data-calibration")

    # A second record becomes active; rolling back re-activates the first.
    tick(page, ids["cal2"])
    page.click("#calibrate")
    page.wait_for_function(
        "document.querySelectorAll('#calibration-history tbody tr').length === 2"
    )
    second = page.locator("#calibration-history tr.active").get_attribute("data-calibration")
    assert second != first
    page.click(f"button[data-activate='{first}']")
    page.wait_for_selector(f"#calibration-history tr.active[data-calibration='{first}']")
    assert page.locator(f"button[data-activate='{second}']").count() == 1
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SCREENSHOTS / "vehicle-calibrated.png"), full_page=True)
    # The browser reports the refused request's 422 itself; nothing else may go wrong.
    assert [e for e in page.console_errors if "status of 422" not in e] == []
    assert len(page.console_errors) == 1, page.console_errors


def test_drive_page_shows_the_reference_band_and_where_the_warning_started(calibrating, page):
    svc, ids = calibrating
    ensure_calibrated(svc, ids)
    with svc.client() as api:
        verdict = api.get(f"/api/drives/{ids['low']}/assessment").json()
    open_page(page, svc.url + f"/drives/{ids['low']}")
    page.wait_for_function("document.getElementById('plot-resonance').data")
    assert "RL has lost pressure" in page.inner_text("#drive-summary")
    rows = page.locator("#assessment tr[data-wheel=RL]")
    assert (
        "low" in rows.inner_text()
        and f"{verdict['wheels']['RL']['deviation_hz']:.2f}" in rows.inner_text()
    )
    traces = {t["name"] for t in plot_data(page, "plot-resonance")}
    assert {"FL calibrated", "RL calibrated"} <= traces
    calibrated = next(t for t in plot_data(page, "plot-resonance") if t["name"] == "RL calibrated")
    nominal = verdict["wheels"]["RL"]["indicators"]["resonance"]["calibrated_hz"]
    assert abs(sum(calibrated["y"]) / len(calibrated["y"]) - nominal) < 0.6, "band at the nominal"
    shapes = page.evaluate("document.getElementById('plot-resonance').layout.shapes")
    assert [s["x0"] for s in shapes] == [verdict["wheels"]["RL"]["warning_at_s"]]
    page.screenshot(path=str(SCREENSHOTS / "drive-warning.png"), full_page=True)
    assert page.console_errors == [], page.console_errors


def test_fleet_shows_the_state_since_calibration_and_says_when_there_is_none(calibrating, page):
    svc, ids = calibrating
    ensure_calibrated(svc, ids)
    open_page(page, svc.url + "/")
    calibrated = page.locator(f"tr[data-vehicle='{ids['vehicle']}']")
    assert calibrated.locator("[data-wheel=RL][data-state=warning]").count() == 1
    assert calibrated.locator("[data-state=ok]").count() == 3
    bare = page.locator(f"tr[data-vehicle='{ids['bare']}']")
    assert "not calibrated" in bare.inner_text()
    assert bare.locator("[data-state=ok]").count() == 4, "a nominal drive: no wheel stands out"
    page.screenshot(path=str(SCREENSHOTS / "fleet.png"), full_page=True)
    assert page.console_errors == [], page.console_errors
