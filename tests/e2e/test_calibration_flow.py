"""Calibrating a vehicle and reading its warnings in the real browser."""

import json
import re
from collections.abc import Iterator
from datetime import datetime

import pytest

from app.pipeline.changes import SWAP_PATTERNS
from app.pipeline.scenarios import CALIBRATION, VEHICLES, Scenario
from bench.localserver import wait_for_js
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
            # Before bare_drive: the fleet's "last drive" of the bare vehicle stays nominal.
            ("bare_low", Scenario("RL low", {"RL": 0.25}, duration_s=60.0), 5, "2026-12-02", bare),
        ):
            r = api.post(
                f"/api/vehicles/{target['id']}/drives",
                files={"file": (f"{key}.parquet", scenario_parquet(V70, scenario, seed))},
                data={
                    "label": key,
                    "started_at": f"{day}T09:00:00",
                    "pressures_kpa": json.dumps({"RL": 176 if key.endswith("low") else 220}),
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
    wait_for_js(page, "document.querySelectorAll('#calibration-history tbody tr').length === 2")
    second = page.locator("#calibration-history tr.active").get_attribute("data-calibration")
    assert second != first
    page.click(f"button[data-activate='{first}']")
    page.wait_for_selector(f"#calibration-history tr.active[data-calibration='{first}']")
    assert page.locator(f"button[data-activate='{second}']").count() == 1
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SCREENSHOTS / "vehicle-calibrated.png"), full_page=True)
    # The browser reports the refused request's 409 itself; nothing else may go wrong.
    assert [e for e in page.console_errors if "status of 409" not in e] == []
    assert len(page.console_errors) == 1, page.console_errors


def test_drive_page_shows_the_reference_band_and_where_the_warning_started(calibrating, page):
    svc, ids = calibrating
    ensure_calibrated(svc, ids)
    with svc.client() as api:
        verdict = api.get(f"/api/drives/{ids['low']}/assessment").json()
    open_page(page, svc.url + f"/drives/{ids['low']}")
    wait_for_js(page, "document.getElementById('plot-resonance').data")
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


def shown_verdict(page) -> dict:
    """What the drive page's pressure card shows: the summary and, per wheel, state and why."""
    page.wait_for_selector("#drive-summary")
    wheels = {}
    for row in page.locator("#assessment tr[data-wheel]").all():
        chip = row.locator(".chip")
        wheels[row.get_attribute("data-wheel")] = {
            "status": chip.get_attribute("data-state"),
            "reason": row.locator("td.reason").inner_text(),
        }
    return {"summary": page.inner_text("#drive-summary"), "wheels": wheels}


@pytest.mark.parametrize("drive", ["bare_low", "low"], ids=["not-calibrated", "calibrated"])
def test_the_page_shows_the_verdict_the_api_gives(calibrating, page, drive):
    svc, ids = calibrating
    ensure_calibrated(svc, ids)
    with svc.client() as api:
        verdict = api.get(f"/api/drives/{ids[drive]}/assessment").json()
    open_page(page, svc.url + f"/drives/{ids[drive]}")
    shown = shown_verdict(page)
    expected = {
        "summary": verdict["summary"],
        "wheels": {
            w: {"status": v["status"], "reason": v["reason"]} for w, v in verdict["wheels"].items()
        },
    }
    assert shown == expected
    # Both drives have RL 25 % / 20 % low: the verdict is a warning on RL alone, on either basis.
    assert verdict["basis"] == ("other_wheels" if drive == "bare_low" else "calibration")
    assert [w for w, v in verdict["wheels"].items() if v["status"] == "warning"] == ["RL"]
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


def test_a_zoom_refetches_exactly_the_series_that_were_thinned(calibrating, page):
    svc, ids = calibrating
    asked: list[str] = []
    page.on("request", lambda r: "/api/" in r.url and asked.append(r.url))
    open_page(page, svc.url + f"/drives/{ids['cal']}")  # 5 minutes: 3000 speed samples a wheel
    for node in ("plot-speed", "plot-resonance", "plot-spectrogram"):
        wait_for_js(page, f"document.getElementById('{node}').data")
    first = {k: next(u for u in asked if f"/{k}?" in u) for k in ("speed", "resonance")}
    with svc.client() as api:
        thinned = {k: api.get(u).json()["decimated"] for k, u in first.items()}
    assert thinned["speed"], "the full view of 3000 samples is thinned to the page's budget"
    before = len(plot_data(page, "plot-speed")[0]["x"])
    asked.clear()
    page.evaluate("Plotly.relayout('plot-speed', {'xaxis.range': [60, 120]})")
    page.wait_for_selector("body[data-zoomed=true]")
    for kind, was_thinned in thinned.items():
        again = [u for u in asked if f"/{kind}?" in u]
        assert bool(again) == was_thinned, (kind, asked)
        assert all("t0_s=60" in u and "t1_s=120" in u for u in again), again
    speed = plot_data(page, "plot-speed")[0]["x"]
    assert min(speed) >= 60 and max(speed) <= 120 and len(speed) > before / 5 * 1.5, (
        "the window at full detail: more samples per second than the thinned view"
    )
    ranges = page.evaluate(
        "['plot-speed', 'plot-resonance', 'plot-spectrogram']"
        ".map(id => document.getElementById(id).layout.xaxis.range)"
    )
    assert ranges == [[60, 120]] * 3
    page.evaluate("Plotly.relayout('plot-resonance', {'xaxis.autorange': true})")
    page.wait_for_selector("body[data-zoomed=false]")
    assert len(plot_data(page, "plot-speed")[0]["x"]) == before, "back to the whole drive"
    assert page.console_errors == [], page.console_errors


def axis_type(node_id: str) -> str:
    """A JS expression: the x axis type of a plot, while the page may be drawing it anew."""
    return f"document.getElementById('{node_id}')?.layout?.xaxis?.type"


def test_time_axes_can_show_the_clock_and_a_clock_zoom_is_kept_in_seconds(calibrating, page):
    svc, ids = calibrating
    ensure_calibrated(svc, ids)
    open_page(page, svc.url + f"/drives/{ids['low']}")  # started 2026-12-03 09:00
    wait_for_js(page, "document.getElementById('plot-resonance').data")
    seconds = plot_data(page, "plot-speed")[0]["x"]
    page.check("#clock-time")
    wait_for_js(page, f"{axis_type('plot-speed')} === 'date'")
    wait_for_js(page, f"{axis_type('plot-resonance')} === 'date'")
    wait_for_js(page, "document.getElementById('plot-spectrogram').data")
    assert "clock=1" in page.url
    clock = plot_data(page, "plot-speed")[0]["x"]
    start = datetime(2026, 12, 3, 9, 0, 0)
    for s, c in zip(seconds[:50:7], clock[:50:7], strict=True):
        shown = datetime.fromisoformat(c)
        assert abs((shown - start).total_seconds() - s) < 1e-3, (s, c)
    with svc.client() as api:
        warning_at_s = api.get(f"/api/drives/{ids['low']}/assessment").json()["wheels"]["RL"][
            "warning_at_s"
        ]
    shape = page.evaluate("document.getElementById('plot-resonance').layout.shapes[0].x0")
    assert abs((datetime.fromisoformat(shape) - start).total_seconds() - warning_at_s) < 1e-3
    page.evaluate(
        "Plotly.relayout('plot-resonance', "
        "{'xaxis.range': ['2026-12-03 09:01:00', '2026-12-03 09:02:00']})"
    )
    page.wait_for_selector("body[data-zoomed=true]")
    assert re.search(r"[?&]t0=60\.0&t1=120\.0", page.url), page.url
    speed_range = page.evaluate("document.getElementById('plot-speed').layout.xaxis.range")
    assert [datetime.fromisoformat(v) for v in speed_range] == [
        datetime(2026, 12, 3, 9, 1),
        datetime(2026, 12, 3, 9, 2),
    ], "the other time panel follows, on the clock"
    page.screenshot(path=str(SCREENSHOTS / "drive-clock.png"), full_page=False)
    # A zoom of the speed plot moves the resonance axis, which reports the window back in clock
    # time: that echo must not start a second round of requests.
    asked: list[str] = []
    page.on("request", lambda r: "/spectrogram" in r.url and asked.append(r.url))
    page.evaluate(
        "document.body.dataset.zoomed = 'pending'; Plotly.relayout('plot-speed', "
        "{'xaxis.range': ['2026-12-03 09:01:10.12345', '2026-12-03 09:01:50.98765']})"
    )
    page.wait_for_selector("body[data-zoomed=true]")
    page.wait_for_timeout(300)
    assert len(asked) == 1, asked
    page.uncheck("#clock-time")
    wait_for_js(page, f"{axis_type('plot-resonance')} === 'linear'")
    wait_for_js(page, f"{axis_type('plot-speed')} === 'linear'")
    wait_for_js(page, "document.getElementById('plot-speed').data")
    speed_range = page.evaluate("document.getElementById('plot-speed').layout.xaxis.range")
    assert speed_range == [70.1, 111.0], "the range of the URL (0.1 s)"
    assert page.console_errors == [], page.console_errors


def test_a_reset_on_the_vehicle_page_shows_learning_there_and_on_the_fleet(calibrating, page):
    svc, _ = calibrating
    with svc.client() as api:
        vehicle = api.post("/api/vehicles", json=vehicle_body(V70, name="Reset V70")).json()
    open_page(page, svc.url + f"/vehicles/{vehicle['id']}")
    assert page.locator("#vehicle-status .learning").count() == 0, "not learning yet"
    page.click("#reset-box summary")
    page.fill("#reset-note", "new summer tires")
    page.click("#reset")
    page.wait_for_selector("#vehicle-status .learning")
    line = page.inner_text("#vehicle-status .learning")
    assert line == "learning 0.0 of 5 min of driving", line
    with svc.client() as api:
        events = api.get("/api/audit", params={"action": "vehicle.reset"}).json()
    assert [e["details"]["note"] for e in events if e["object_id"] == vehicle["id"]] == [
        "new summer tires"
    ], events
    open_page(page, svc.url + "/")
    chip = page.locator(f"tr[data-vehicle='{vehicle['id']}'] .state-learning")
    assert chip.inner_text() == "learning", "the fleet says which vehicles are learning"
    assert page.console_errors == [], page.console_errors


def test_a_proposed_swap_is_applied_from_the_vehicle_page(calibrating, page):
    from tests.service.test_changes import changes_after, drive_on
    from tests.service.test_learning import calibrated_vehicle

    svc, _ = calibrating
    with svc.client() as api:
        vehicle_id, manual_id = calibrated_vehicle(api, "Swap V70")
        swapped = V70.with_tires(came_from=SWAP_PATTERNS["FR and RL swapped"])
        drive_on(api, vehicle_id, swapped, 87, 5)
        (change,) = changes_after(api, vehicle_id, 1)
    open_page(page, svc.url + f"/vehicles/{vehicle_id}")
    row = page.locator(f"#change-list tr[data-change='{change['id']}']")
    assert "FR and RL swapped?" in row.inner_text(), row.inner_text()
    row.locator("[data-apply]").click()
    page.wait_for_selector(f"#change-list tr[data-change='{change['id']}'][data-status=applied]")
    active = page.locator("#calibration-history tr.active")
    assert "a wheel swap applied" in active.inner_text(), active.inner_text()
    with svc.client() as api:
        records = api.get(f"/api/vehicles/{vehicle_id}/calibrations").json()
    assert [(r["source"], r["active"]) for r in records] == [("swap", True), ("manual", False)]
    assert records[1]["id"] == manual_id
    assert page.console_errors == [], page.console_errors


def test_new_tires_that_sit_lower_are_learned_from_the_vehicle_page_once_confirmed(
    calibrating, page
):
    from tests.service.test_changes import changes_after, drive_on
    from tests.service.test_learning import calibrated_vehicle

    svc, _ = calibrating
    lower = V70.with_tires(shifts_hz=dict.fromkeys(V70.nominal_hz, -1.0), damping_per_s=14.0)
    with svc.client() as api:
        vehicle_id, _ = calibrated_vehicle(api, "Lower-set V70")
        drive_on(api, vehicle_id, lower, 88, 5)
        (change,) = changes_after(api, vehicle_id, 1)
    open_page(page, svc.url + f"/vehicles/{vehicle_id}")
    row = page.locator(f"#change-list tr[data-change='{change['id']}']")
    assert "new tires? Or all four low" in row.inner_text(), row.inner_text()
    said = page.inner_text("#vehicle-status")
    assert f"new tires on drive {change['drive_id']}? Their damping" in said, said
    assert "check the pressures" in said, "what to do, and why the warning stands"
    row.locator("[data-apply]", has_text="Learn the new tires").click()
    page.wait_for_selector(f"#change-list tr[data-change='{change['id']}'][data-status=applied]")
    # The page shows learning at once, and its progress once the worker has counted the drive
    # that showed the tires (it polls every 10 s while learning).
    wait_for_js(
        page,
        "(document.querySelector('#vehicle-status .learning') || {}).textContent"
        "?.startsWith('learning 4.0 of 5 min')",
    )
    assert page.console_errors == [], page.console_errors
