"""The dashboard as real users meet it: private, managed from the page, robust, and usable on a
phone (issue: dashboard for real drives and real users)."""

import re
import time

import pytest

from bench.localserver import wait_for_js
from tests.e2e.conftest import open_page, plot_data
from tests.service.conftest import wait_for
from tests.service.drive_files import csv_bytes, simulated, v70

PAGES = ("/", "/vehicles/{vehicle}", "/drives/{drive}", "/compare")


def urls(svc, ids):
    return [svc.url + p.format(vehicle=ids["vehicle"], drive=ids["drives"][0]) for p in PAGES]


def test_no_page_asks_another_origin_and_no_plot_offers_to_share(fleet, browser):
    svc, ids = fleet
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    page = context.new_page()
    requests = []
    page.on("request", lambda r: requests.append(r.url))
    for url in urls(svc, ids):
        open_page(page, url)
        page.wait_for_timeout(500)
        page.mouse.move(700, 600)  # hovering a plot shows its toolbar
        assert page.locator("[data-title*='Share'], [data-title*='Chart Studio']").count() == 0, url
    foreign = [
        u for u in requests if not u.startswith(svc.url) and not u.startswith(("data:", "blob:"))
    ]
    assert foreign == [], foreign
    context.close()


def test_png_exports_are_named_after_vehicle_drive_and_plot(fleet, page):
    svc, ids = fleet
    drive_id = ids["drives"][0]
    open_page(page, svc.url + f"/drives/{drive_id}")
    wait_for_js(page, "document.getElementById('plot-spectrogram').data")
    names = page.evaluate(
        "['plot-speed', 'plot-spectrogram'].map(id => document.getElementById(id)"
        "._context.toImageButtonOptions.filename)"
    )
    assert names == [
        f"img_src_x_onerror_alert_1_V70-drive{drive_id}-speed",
        f"img_src_x_onerror_alert_1_V70-drive{drive_id}-spectrogram-FL",
    ], names
    title = page.evaluate("document.getElementById('plot-speed').layout.title.text")
    assert f"drive {drive_id}" in title and "&lt;img" in title, (
        "the image says whose it is, as text"
    )


def test_a_failed_panel_says_so_and_the_rest_of_the_page_stays(fleet, page):
    svc, ids = fleet
    page.route("**/spectrogram*", lambda route: route.abort())
    open_page(page, svc.url + f"/drives/{ids['drives'][0]}")
    page.wait_for_selector("#plot-spectrogram .panel-error")
    assert "spectrogram could not be loaded" in page.inner_text("#plot-spectrogram")
    for node in ("plot-speed", "plot-resonance", "plot-periodogram", "plot-teeth"):
        wait_for_js(page, f"document.getElementById('{node}').data")
    assert page.locator("#assessment").count() == 1


def test_the_zoom_lives_in_the_url(fleet, page):
    svc, ids = fleet
    drive_id = ids["drives"][0]
    open_page(page, svc.url + f"/drives/{drive_id}")
    wait_for_js(page, "document.getElementById('plot-resonance').data")
    page.evaluate("Plotly.relayout('plot-resonance', {'xaxis.range': [12, 24]})")
    page.wait_for_selector("body[data-zoomed=true]")
    assert re.search(r"[?&]t0=12\.0&t1=24\.0", page.url), page.url
    shared = page.url
    open_page(page, shared)
    wait_for_js(page, "document.getElementById('plot-speed').data")
    ranges = page.evaluate(
        "['plot-speed', 'plot-resonance'].map(id => document.getElementById(id).layout.xaxis.range)"
    )
    assert ranges == [[12, 24], [12, 24]], "both time plots open on the shared range"
    speed = plot_data(page, "plot-speed")[0]["x"]
    assert speed and min(speed) >= 12 and max(speed) <= 24, "and only that range was fetched"


def test_upload_with_metadata_edit_reprocess_and_delete_from_the_pages(fleet, page, tmp_path):
    svc, ids = fleet
    page.on("dialog", lambda dialog: dialog.accept())
    open_page(page, svc.url + f"/vehicles/{ids['other']}")
    page.click("#upload-meta summary")
    page.fill("#upload-label", "metadata drive")
    page.fill("#upload-started", "2026-12-09T08:15")
    page.fill("#upload-RR-before", "154")
    page.fill("#upload-RR-after", "150")
    log = tmp_path / "meta.csv"
    log.write_bytes(csv_bytes(simulated(seconds=12.0, seed=61)))
    page.set_input_files("#file-input", [str(log)])
    page.wait_for_selector("[data-file='meta.csv'][data-state=done]", timeout=120_000)
    drive_id = int(page.locator("[data-file='meta.csv'] a").first.inner_text().split()[-1])
    with svc.client() as api:
        drive = api.get(f"/api/drives/{drive_id}").json()
    assert drive["label"] == "metadata drive" and drive["started_at"] == "2026-12-09T08:15:00Z"
    assert drive["pressures_kpa"] == {"RR": {"before": 154.0, "after": 150.0}}

    open_page(page, svc.url + f"/drives/{drive_id}")
    page.click("#drive-edit >> xpath=.. >> summary")
    page.fill("#edit-label", "edited <b>label</b>")
    page.fill("#edit-FL-after", "219")
    page.click("#drive-edit button[type=submit]")
    wait_for_js(page, "document.querySelector('h1').textContent.includes('edited')")
    assert page.inner_text("h1").endswith("edited <b>label</b>"), "typed text stays text"
    assert page.locator("h1 b").count() == 0
    # Issue 25, defect 8: the page drawn again still says it was saved.
    saved = page.locator("#drive-edit .form-message")
    assert saved.is_visible() and saved.inner_text().startswith("Saved at "), saved.inner_text()
    with svc.client() as api:
        assert api.get(f"/api/drives/{drive_id}").json()["pressures_kpa"] == {
            "RR": {"before": 154.0, "after": 150.0},
            "FL": {"after": 219.0},
        }
    # An emptied field deletes its reading (the form sends it as null; the API merges).
    page.fill("#edit-RR-after", "")
    page.click("#drive-edit button[type=submit]")
    wait_for_js(
        page, "document.querySelector('#drive-edit .form-message').textContent.startsWith('Saved')"
    )
    with svc.client() as api:
        assert api.get(f"/api/drives/{drive_id}").json()["pressures_kpa"] == {
            "RR": {"before": 154.0},
            "FL": {"after": 219.0},
        }
    page.click("#drive-reprocess")
    with svc.client() as api:
        assert wait_for(api, drive_id)["status"] == "done"
    open_page(page, svc.url + f"/drives/{drive_id}")
    page.click("#drive-edit >> xpath=.. >> summary")
    page.click("#drive-delete")
    page.wait_for_url(f"**/vehicles/{ids['other']}")
    with svc.client() as api:
        assert api.get(f"/api/drives/{drive_id}").status_code == 404
        others = api.get("/api/drives", params={"vehicle_id": ids["other"]}).json()

    # After a pipeline update or a corrected ABS spec: every drive again, with its progress.
    page.click("#reprocess-all")
    wait_for_js(
        page,
        "document.querySelector('#reprocess-progress').textContent.startsWith('Reprocessed:')",
        timeout_ms=180_000,
    )
    total = len([d for d in others if d["status"] in ("done", "failed")])
    assert page.inner_text("#reprocess-progress").startswith(
        f"Reprocessed: {total} of {total} drive"
    ), page.inner_text("#reprocess-progress")
    with svc.client() as api:
        runs = api.get("/api/reprocess", params={"vehicle_id": ids["other"]}).json()
        assert runs[0]["state"] == "done" and runs[0]["total"] == total, runs


def test_vehicle_rename_clash_is_explained_and_a_vehicle_can_be_deleted(fleet, page):
    svc, _ = fleet
    page.on("dialog", lambda dialog: dialog.accept())
    with svc.client() as api:
        spare = api.post(
            "/api/vehicles", json={"name": "spare", "teeth": 48, "clock_period_s": 4e-7}
        ).json()
    open_page(page, svc.url + f"/vehicles/{spare['id']}")
    page.click("#vehicle-edit >> xpath=.. >> summary")
    page.fill("#vehicle-name", "V40")
    page.click("#vehicle-edit button[type=submit]")
    page.wait_for_selector("#vehicle-edit .form-message.error")
    assert "is already named 'V40'" in page.inner_text("#vehicle-edit .form-message")
    # The channel map for a logger's ECU names, set on the page: a bad pattern is explained,
    # a good one saved (and FR/RL left at their own names are sent as they are).
    page.fill("#vehicle-name", "spare")
    page.fill("#vehicle-channel-FL", "(")
    page.click("#vehicle-edit button[type=submit]")
    deadline = time.monotonic() + 10
    while "regular expression" not in page.inner_text("#vehicle-edit .form-message"):
        assert time.monotonic() < deadline, page.inner_text("#vehicle-edit .form-message")
        time.sleep(0.1)
    page.fill("#vehicle-channel-FL", ".*_FL$")
    page.fill("#vehicle-channel-RR", "WhlCntr_RR")
    page.click("#vehicle-edit button[type=submit]")
    expected = {"FL": ".*_FL$", "FR": "FR", "RL": "RL", "RR": "WhlCntr_RR"}
    deadline = time.monotonic() + 10
    while True:
        with svc.client() as api:
            saved = api.get(f"/api/vehicles/{spare['id']}").json()["channel_map"]
        if saved == expected or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert saved == expected, saved
    open_page(page, svc.url + f"/vehicles/{spare['id']}")
    page.click("#vehicle-edit >> xpath=.. >> summary")
    assert page.input_value("#vehicle-channel-RR") == "WhlCntr_RR", "shown as saved"
    page.click("#vehicle-delete")
    page.wait_for_url(svc.url + "/")
    with svc.client() as api:
        assert api.get(f"/api/vehicles/{spare['id']}").status_code == 404


def test_an_uncalibrated_drive_compares_its_wheels_and_says_so(fleet, page):
    svc, ids = fleet
    open_page(page, svc.url + f"/drives/{ids['drives'][0]}")  # RR at 70 %, no calibration
    card = page.locator("#assessment")
    card.wait_for()
    assert "wheels compared with each other" in card.inner_text()
    assert card.locator("[data-state=warning]").count() == 1
    assert card.locator("[data-wheel=RR][data-state=warning]").count() == 1, "RR, not another"
    assert "RR sits more than 1.5 Hz below the other wheels" in page.inner_text("#drive-summary")


@pytest.mark.parametrize("width", [360, 390, 768, 2560])
def test_no_page_scrolls_sideways(fleet, browser, width):
    svc, ids = fleet
    context = browser.new_context(viewport={"width": width, "height": 900})
    page = context.new_page()
    for url in urls(svc, ids):
        open_page(page, url)
        page.wait_for_timeout(300)
        overflow = page.evaluate(
            "document.documentElement.scrollWidth - document.documentElement.clientWidth"
        )
        assert overflow <= 0, f"{url} at {width} px scrolls sideways by {overflow} px"
    context.close()


def serious_violations(page) -> list[str]:
    from axe_playwright_python.sync_playwright import Axe

    result = Axe().run(page)
    return [
        f"{v['impact']} {v['id']}: {v['help']} at {[n['target'] for n in v['nodes'][:3]]}"
        for v in result.response["violations"]
        if v["impact"] in ("serious", "critical")
    ]


def test_axe_finds_no_serious_or_critical_violation_on_any_page(fleet, page):
    svc, ids = fleet
    for url in urls(svc, ids):
        open_page(page, url)
        page.wait_for_timeout(800)
        assert serious_violations(page) == [], url
    open_page(page, svc.url + "/no/such/page")
    assert serious_violations(page) == []


def test_the_drives_table_is_a_few_keys_away_and_sorts_from_the_keyboard(fleet, page):
    svc, ids = fleet
    open_page(page, svc.url + f"/vehicles/{ids['vehicle']}")
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.textContent") == "Skip to content"
    page.keyboard.press("Enter")
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.textContent") == "Jump to the drives table"
    page.keyboard.press("Enter")
    for _ in range(12):  # the filters and the calibrate controls, then the table
        page.keyboard.press("Tab")
        if page.evaluate("!!document.activeElement.closest('#drives-table')"):
            break
    assert page.evaluate("!!document.activeElement.closest('#drives-table')"), "reached the table"
    rows = page.locator("#drives-table tbody tr")
    first = rows.first.get_attribute("data-drive")
    page.focus("[data-sort-button=id]")
    page.keyboard.press("Enter")  # already ascending by id: descending now
    assert page.get_attribute("th[data-sort=id]", "aria-sort") == "descending"
    assert rows.first.get_attribute("data-drive") != first
    page.keyboard.press("Enter")
    assert page.get_attribute("th[data-sort=id]", "aria-sort") == "ascending"
    assert rows.first.get_attribute("data-drive") == first


def test_drives_with_stops_crawling_and_two_wheels_render_every_panel(fleet, page):
    svc, ids = fleet
    from app.pipeline.simulate import DriveScenario, Leg, WheelSetup, simulate_drive
    from tests.service.drive_files import parquet_bytes

    kinds = {
        "stop": ((Leg(40, 60), Leg(20, 0), Leg(60, 70)), ("FL", "FR", "RL", "RR")),
        "crawl": (tuple(Leg(10, v) for v in (8, 0, 25, 0, 15, 4, 30)), ("FL", "RR")),
    }
    with svc.client() as api:
        made = {}
        for name, (legs, wheels) in kinds.items():
            sim = simulate_drive(
                DriveScenario(legs=legs, wheels={w: WheelSetup() for w in wheels}), seed=71
            )
            r = api.post(
                f"/api/vehicles/{ids['other']}/drives",
                files={"file": (f"{name}.parquet", parquet_bytes(sim))},
                data={"label": name},
            )
            made[name] = r.json()["id"]
        for drive_id in made.values():
            assert wait_for(api, drive_id)["status"] == "done"
    for name, drive_id in made.items():
        open_page(page, svc.url + f"/drives/{drive_id}")
        for node in ("plot-speed", "plot-resonance", "plot-spectrogram", "plot-periodogram"):
            wait_for_js(
                page,
                f"document.getElementById('{node}').data"
                f" || document.querySelector('#{node} .panel-error')",
            )
        assert page.locator(".panel-error").count() == 0, f"{name}: a panel failed"
    assert page.console_errors == [], page.console_errors


def test_a_drive_with_a_wrong_abs_spec_is_not_judged_wheel_against_wheel(fleet, page):
    svc, ids = fleet
    from app.pipeline.simulate import DriveScenario, Leg, simulate_drive
    from app.pipeline.vehicle import TESTVEHICLE_2
    from tests.service.drive_files import parquet_bytes

    sim = simulate_drive(DriveScenario(legs=[Leg(90, 80)], abs_spec=TESTVEHICLE_2), seed=72)
    with svc.client() as api:  # a V40 log on the (V70-spec) vehicle
        r = api.post(
            f"/api/vehicles/{ids['other']}/drives",
            files={"file": ("v40.parquet", parquet_bytes(sim))},
        )
        drive = wait_for(api, r.json()["id"])
    assert drive["warnings"], "the spec check flags it"
    open_page(page, svc.url + f"/drives/{drive['id']}")
    page.locator("#drive-warnings").wait_for()
    assert "Not judged: the declared ABS spec does not fit" in page.inner_text("#drive-summary")
    assert page.locator("#assessment [data-state=warning]").count() == 0


def test_a_huge_standard_error_does_not_squash_the_resonance_plot(fleet, page):
    """A wrong-spec 1-hour drive had estimates with a standard error of 8e6 Hz: their band set
    the axis to +-5 MHz and every track became a flat line. The axis follows the estimates."""
    svc, _ = fleet
    open_page(page, svc.url + "/")
    y_range = page.evaluate(
        """import('/static/js/drive.js').then((m) => m.estimateRange(
            { wheels: { FL: { f_hz: [45.0, 46.0, 44.0], std_hz: [0.2, 8e6, 0.3] },
                        RR: { f_hz: [43.5], std_hz: [1e3] } } },
            ['FL', 'RR'], [{ y: [44.8, 45.6] }]).range)"""
    )
    assert y_range == pytest.approx([43.0, 46.5]), "every estimate shown, the 8 MHz band not"


def test_the_vehicle_history_follows_uploads_on_its_page_and_names_deleted_drives(
    fleet, page, tmp_path
):
    """Issue 25, defect 7: the history went stale after an upload on the same page, and its
    link to a deleted drive opened 'Something went wrong'."""
    svc, _ = fleet
    with svc.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
    open_page(page, svc.url + f"/vehicles/{vehicle['id']}")
    log = tmp_path / "history.csv"
    log.write_bytes(csv_bytes(simulated(seconds=12.0, seed=63)))
    page.set_input_files("#file-input", [str(log)])
    page.wait_for_selector("[data-file='history.csv'][data-state=done]", timeout=120_000)
    drive_id = int(page.locator("[data-file='history.csv'] a").first.inner_text().split()[-1])
    page.wait_for_selector(f"#history a[href='/drives/{drive_id}']", timeout=30_000)
    with svc.client() as api:
        assert api.delete(f"/api/drives/{drive_id}").status_code == 204
    page.reload()
    page.wait_for_selector("#history tr[data-action='drive.delete']")
    assert page.locator(f"#history a[href='/drives/{drive_id}']").count() == 0
    named = page.locator("#history tr[data-action='drive.upload'] td").nth(3).inner_text()
    assert named == f"drive {drive_id} (deleted)", named
    assert page.console_errors == [], page.console_errors
