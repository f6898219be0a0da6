import html
import re

import numpy as np
import pytest

from bench.localserver import wait_for_js
from tests.e2e.conftest import SCREENSHOTS, open_page, plot_data
from tests.service.conftest import make_service, wait_for
from tests.service.drive_files import csv_bytes, simulated, v70


def test_fleet_page_lists_vehicles_escaped_and_flags_the_low_wheel(fleet, page):
    svc, ids = fleet
    open_page(page, svc.url + "/")
    rows = page.locator("#fleet tbody tr")
    assert rows.count() == 2
    name = page.locator(f"tr[data-vehicle='{ids['vehicle']}'] td a").first
    assert name.inner_text() == "<img src=x onerror=alert(1)> V70", "user text shown as text"
    assert page.locator("#fleet img").count() == 0, "and never as HTML"
    # The last drive of the first vehicle is nominal; the V40's is too: no red chip.
    assert page.locator("tr[data-vehicle] .chip").count() == 8
    assert page.console_errors == []


def test_vehicle_page_plots_one_point_per_drive_and_wheel(fleet, page):
    svc, ids = fleet
    open_page(page, svc.url + f"/vehicles/{ids['vehicle']}")
    wait_for_js(page, "document.getElementById('vehicle-resonance').data")
    traces = page.evaluate(
        "document.getElementById('vehicle-resonance').data.map(t => ({ name: t.name,"
        " symbol: t.marker.symbol, legend: t.showlegend !== false, x: t.x, y: t.y }))"
    )
    symbols = {"circle": "FL", "square": "FR", "diamond": "RL", "triangle-up": "RR"}
    by_wheel: dict[str, dict[str, float]] = {}
    for t in traces:
        by_wheel.setdefault(symbols[t["symbol"].removesuffix("-open")], {}).update(
            zip(t["x"], t["y"], strict=True)
        )
    assert set(by_wheel) == {"FL", "FR", "RL", "RR"}
    with svc.client() as api:
        drives = api.get("/api/drives", params={"vehicle_id": ids["vehicle"]}).json()
    for wheel, points in by_wheel.items():
        expected = [d["wheels"][wheel]["resonance_hz_mean"] for d in drives]
        got = [points[next(x for x in points if x.startswith(f"#{d['id']}"))] for d in drives]
        np.testing.assert_allclose(got, expected, err_msg=f"{wheel} means as the API says")
    # Issue 25: FR and RL were never measured: hollow, named in the legend once (they were
    # drawn near-black, with no legend entry).
    unmeasured = [t for t in traces if t["symbol"].endswith("-open")]
    assert {symbols[t["symbol"].removesuffix("-open")] for t in unmeasured} == {"FR", "RL"}
    assert [t["name"] for t in unmeasured if t["legend"]] == ["no measured pressure (hollow)"]
    low = next(d for d in drives if d["label"].startswith("70 %"))
    assert low["wheels"]["RR"]["resonance_hz_mean"] < low["wheels"]["FL"]["resonance_hz_mean"] - 2
    assert page.locator("#drives-table td", has_text="70 % RR <b>bold</b>").count() == 1
    # Filtering (on the server, over the whole history: issue 21) and sorting.
    asked: list[str] = []
    page.on("request", lambda r: "/api/drives?" in r.url and asked.append(r.url))
    page.fill("#label-filter", "nominal")
    wait_for_js(page, "document.querySelectorAll('#drives-table tbody tr').length === 1")
    assert any("label=nominal" in u for u in asked), asked
    assert "label=nominal" in page.url, "kept in the URL, for the pager's links and a reload"
    open_page(page, page.url)
    wait_for_js(page, "document.querySelectorAll('#drives-table tbody tr').length === 1")
    assert page.input_value("#label-filter") == "nominal"
    page.fill("#date-from", "2001-01-01")
    page.fill("#date-to", "2001-01-02")
    page.wait_for_selector("#drives-table .empty, #drives-table:has-text('No drive matches')")
    assert "No drive matches the filter." in page.inner_text("#drives-table")
    page.fill("#date-from", "")
    page.fill("#date-to", "")
    page.fill("#label-filter", "")
    wait_for_js(
        page, f"document.querySelectorAll('#drives-table tbody tr').length === {len(drives)}"
    )
    rows = page.locator("#drives-table tbody tr")
    page.click("th[data-sort=id]")  # sorted by id already: a click reverses
    assert int(rows.first.get_attribute("data-drive")) == max(d["id"] for d in drives)
    page.click("th[data-sort=id]")
    assert int(rows.first.get_attribute("data-drive")) == min(d["id"] for d in drives)
    page.screenshot(path=str(SCREENSHOTS / "vehicle.png"), full_page=True)
    assert page.console_errors == []


def test_upload_through_the_page_until_done_and_a_rejected_file(fleet, page, tmp_path):
    svc, ids = fleet
    open_page(page, svc.url + f"/vehicles/{ids['other']}")
    good = tmp_path / "fresh.csv"
    good.write_bytes(csv_bytes(simulated(seconds=20.0, seed=44)))
    bad = tmp_path / "broken.csv"
    bad.write_bytes(b"wheel,counter\nFL,12\nXX,13\n")
    page.set_input_files("#file-input", [str(good), str(bad)])
    page.wait_for_selector("[data-file='fresh.csv'][data-state=done]", timeout=120_000)
    page.wait_for_selector("[data-file='broken.csv'][data-state=rejected]", timeout=60_000)
    reason = page.locator("[data-file='broken.csv'] .error").inner_text()
    assert "line 3, column wheel: unknown wheel 'XX'" in reason
    assert page.locator("[data-file='fresh.csv'] progress").get_attribute("value") == "100"
    page.wait_for_selector("#drives-table tbody tr >> nth=1")
    # The browser reports the rejected upload's 422 itself; nothing else may go wrong.
    unexpected = [e for e in page.console_errors if "status of 422" not in e]
    assert unexpected == [] and len(page.console_errors) == 1, page.console_errors


def test_drive_page_plots_hold_the_api_data_and_a_zoom_moves_every_time_panel(fleet, page):
    svc, ids = fleet
    drive_id = ids["drives"][0]
    sizes: list[int] = []
    page.on(
        "response",
        lambda r: (
            "/api/" in r.url and sizes.append(int(r.headers.get("content-length", len(r.body()))))
        ),
    )
    open_page(page, svc.url + f"/drives/{drive_id}")
    for node in (
        "plot-speed",
        "plot-resonance",
        "plot-spectrogram",
        "plot-periodogram",
        "plot-teeth",
    ):
        wait_for_js(page, f"document.getElementById('{node}').data")
    with svc.client() as api:
        resonance = api.get(
            f"/api/drives/{drive_id}/resonance", params={"max_points": 2000}
        ).json()["wheels"]
        teeth = api.get(f"/api/drives/{drive_id}/tooth_errors").json()["wheels"]["FL"]
    lines = {t["name"]: t for t in plot_data(page, "plot-resonance")}
    for wheel in ("FL", "FR", "RL", "RR"):
        np.testing.assert_allclose(lines[wheel]["y"], resonance[wheel]["f_hz"], err_msg=wheel)
        assert f"{wheel} ±1σ" in lines, "uncertainty band"  # noqa: RUF001
    bars = plot_data(page, "plot-teeth")[0]
    np.testing.assert_allclose(np.array(bars["y"]) / 1e3, teeth["tooth_errors_rad"], rtol=1e-9)
    heat = plot_data(page, "plot-spectrogram")
    assert (
        heat[0]["type"] == "heatmap"
        and heat[0]["z"] > 10
        and heat[1]["name"] == "FL resonance track"
    )
    with svc.client() as api:
        spec = api.get(f"/api/drives/{drive_id}/spectrogram", params={"wheel": "FL"}).json()
    z = page.evaluate("document.getElementById('plot-spectrogram').data[0].z")
    np.testing.assert_allclose(
        np.array(z), np.array(spec["power_db"]).T, atol=0.3, err_msg="heatmap = the API's power"
    )
    spectra = {t["name"] for t in plot_data(page, "plot-periodogram")}
    assert spectra == {"raw speed", "corrected speed"}
    assert sum(sizes) < 2 * 1024 * 1024, f"plot data {sum(sizes)} bytes"
    page.screenshot(path=str(SCREENSHOTS / "drive.png"), full_page=True)
    # The export links download with the signed-in session (the files' content: test_export).
    links = page.eval_on_selector_all("#drive-export a", "as => as.map(a => [a.text, a.href])")
    assert [text for text, _ in links] == ["MDF4", "Parquet", "CSV"], links
    mdf = page.request.get(links[0][1])
    assert mdf.ok and mdf.body().startswith(b"MDF     "), (mdf.status, mdf.body()[:8])

    asked: list[str] = []
    page.on("request", lambda r: "/api/" in r.url and asked.append(r.url))
    page.evaluate("Plotly.relayout('plot-resonance', {'xaxis.range': [10, 20]})")
    page.wait_for_selector("body[data-zoomed=true]")
    ranges = page.evaluate(
        "['plot-speed', 'plot-resonance', 'plot-spectrogram']"
        ".map(id => document.getElementById(id).layout.xaxis.range)"
    )
    assert ranges == [[10, 20]] * 3, "the three time panels show the zoomed range"
    # A 40-s drive's series came whole (not decimated): only the spectrogram needs the detail.
    assert [u for u in asked if "/speed" in u or "/resonance" in u] == [], asked
    assert any("/spectrogram" in u and "t0_s=10" in u for u in asked), asked
    columns = plot_data(page, "plot-spectrogram")[0]["x"]
    assert columns and all(10 <= t <= 20 for t in columns), "columns of the window only"
    assert page.console_errors == [], page.console_errors


def test_compare_keeps_the_groups_whose_wheels_sit_lowest_and_says_so(fleet, page):
    """Issue 21: /compare at 500 vehicles drew 2000 boxes (338 kB, 2.9 s to draw, unreadable).
    Of more than `max_groups` groups, the server keeps those whose lowest wheel median sits
    lowest, and the page says how many it shows."""
    svc, _ = fleet
    with svc.client() as api:
        every = api.get("/api/fleet/spread", params={"group_by": "vehicle", "metric": "resonance"})
        assert every.status_code == 200, every.text
        lowest: dict[str, float] = {}
        for box in every.json()["boxes"]:
            lowest[box["group"]] = min(box["median"], lowest.get(box["group"], box["median"]))
        assert every.json()["groups_total"] == len(lowest) == 2, lowest
        cut = api.get(
            "/api/fleet/spread",
            params={"group_by": "vehicle", "metric": "resonance", "max_groups": 1},
        ).json()
        assert {b["group"] for b in cut["boxes"]} == {min(lowest, key=lowest.get)}, cut["boxes"]
        assert cut["groups_total"] == 2 and cut["drives"] == every.json()["drives"]
        kept = [b for b in every.json()["boxes"] if b["group"] == min(lowest, key=lowest.get)]
        assert cut["boxes"] == kept, "the kept group's boxes are the same as uncut"
        for bad in (0, 1001, "x"):
            refused = api.get("/api/fleet/spread", params={"max_groups": bad})
            assert refused.status_code == 422 and "max_groups" in refused.text, refused.text
    page.route(
        "**/api/fleet/spread?*",
        lambda route: route.continue_(url=route.request.url + "&max_groups=1"),
    )
    open_page(page, svc.url + "/compare?group_by=vehicle&metric=resonance")
    wait_for_js(page, "document.getElementById('plot-spread')?.data")
    note = page.inner_text("#spread-note")
    assert "Showing the 1 of 2 vehicle groups whose lowest wheel sits lowest." in note, note
    assert page.console_errors == [], page.console_errors


def test_compare_page_groups_the_fleet_and_overlays_drives(fleet, page):
    svc, ids = fleet
    open_page(page, svc.url + "/compare")
    wait_for_js(page, "document.getElementById('plot-overlay').data")
    assert "without a calibration are not shown" in page.inner_text("#spread-note")
    page.select_option("#metric", "resonance")
    wait_for_js(
        page,
        "document.getElementById('plot-spread').layout.title.text.startsWith('Mean resonance')",
    )
    boxes = {b["name"]: b for b in plot_data(page, "plot-spread")}
    assert set(boxes) == {"FL", "FR", "RL", "RR"}
    with svc.client() as api:
        listed = api.get("/api/drives", params={"status": "done", "limit": 1000})
        done = listed.json()
        assert int(listed.headers["X-Total-Count"]) == len(done)
        names = {v["id"]: v["name"] for v in api.get("/api/vehicles").json()}
    for wheel, box in boxes.items():
        for k, group in enumerate(box["x"]):
            label = html.unescape(group)  # plotText's escaping: user text drawn as text
            means = [
                d["wheels"][wheel]["resonance_hz_mean"]
                for d in done
                if wheel in d["wheels"]
                and f"{names[d['vehicle_id']]} (#{d['vehicle_id']})" == label
            ]
            q1, median, q3 = np.percentile(means, [25, 50, 75])
            got = (box["q1"][k], box["median"][k], box["q3"][k])
            assert got == pytest.approx((q1, median, q3)), f"{wheel} {group}: the server's box"
    ticks = set(
        page.eval_on_selector_all("#plot-spread .xtick text", "ns => ns.map(n => n.textContent)")
    )
    assert ticks == {
        f"<img src=x onerror=alert(1)> V70 (#{ids['vehicle']})",
        f"V40 (#{ids['other']})",
    }, "grouped by vehicle id, user text shown as text"
    assert page.locator("#plot-spread img").count() == 0
    page.select_option("#group-by", "pressure")
    page.wait_for_timeout(300)
    groups = {x for b in plot_data(page, "plot-spread") for x in b["x"]}
    # A drive uploaded without measured pressures (the upload test's) is "unknown".
    assert {"nominal", "under-inflated"} <= groups <= {"nominal", "under-inflated", "unknown"}
    overlay = plot_data(page, "plot-overlay")
    assert len(overlay) == 2, "two drives, one wheel at a time"
    page.select_option("#overlay-wheel", "RR")
    wait_for_js(page, "document.getElementById('plot-overlay').layout.title.text.includes('RR')")
    page.screenshot(path=str(SCREENSHOTS / "compare.png"), full_page=True)
    # What is compared is in the URL (issue 25): opened again, the page shows the same.
    picked = page.eval_on_selector_all("#drive-picker option:checked", "os => os.map(o => o.value)")
    assert f"drives={'%2C'.join(picked)}" in page.url and "wheel=RR" in page.url, page.url
    open_page(page, re.sub(r"group_by=\w+", "group_by=tire", page.url))
    wait_for_js(page, "document.getElementById('plot-overlay').layout.title.text.includes('RR')")
    assert page.input_value("#group-by") == "tire" and page.input_value("#overlay-wheel") == "RR"
    again = page.eval_on_selector_all("#drive-picker option:checked", "os => os.map(o => o.value)")
    assert again == picked, (again, picked)
    assert page.console_errors == []


def test_empty_queued_and_failed_states_say_what_to_do(browser, tmp_path):
    svc = make_service(tmp_path / "empty")
    try:
        svc.start_server(worker=False)
        context = browser.new_context()
        page = context.new_page()
        open_page(page, svc.url + "/")
        assert "No vehicles yet" in page.inner_text("main")
        open_page(page, svc.url + "/compare")
        assert "No processed drives yet" in page.inner_text("main")
        with svc.client() as api:
            vehicle = api.post("/api/vehicles", json=v70()).json()
            open_page(page, svc.url + f"/vehicles/{vehicle['id']}")
            assert "No drives yet" in page.inner_text("main")
            drive = api.post(
                f"/api/vehicles/{vehicle['id']}/drives",
                files={"file": ("q.csv", csv_bytes(simulated(seconds=10.0, seed=45)))},
            ).json()
            open_page(page, svc.url + f"/drives/{drive['id']}")
            assert "is queued; the page updates when it is done" in page.inner_text("#drive-state")
            failing = api.post(
                f"/api/vehicles/{vehicle['id']}/drives",
                files={"file": ("f.csv", b"wheel,counter\n" + b"FL,7\n" * 300)},
            ).json()
        svc.start_worker()
        page.wait_for_selector("#plot-resonance", timeout=120_000)  # the queued one finishes
        with svc.client() as api:
            for _ in range(600):
                if api.get(f"/api/drives/{failing['id']}").json()["status"] == "failed":
                    break
                page.wait_for_timeout(100)
        open_page(page, svc.url + f"/drives/{failing['id']}")
        text = page.inner_text("#drive-state")
        assert "Processing failed" in text and "no valid stretch of driving" in text
        open_page(page, svc.url + "/no/such/page")
        assert "Page not found" in page.inner_text("main")
        context.close()
    finally:
        svc.stop()


@pytest.mark.parametrize(
    "asset", ["/vendor/plotly.min.js", "/static/js/app.js", "/static/style.css"]
)
def test_assets_are_served_locally_and_compressed(fleet, asset):
    svc, _ = fleet
    with svc.anonymous() as anonymous:
        signed_out = anonymous.get(asset)
    # Only the login page's own files are public; the app's code needs a signed-in user.
    assert signed_out.status_code == (200 if asset == "/static/style.css" else 401)
    with svc.client() as api:
        r = api.get(asset, headers={"Accept-Encoding": "gzip"})
        assert r.status_code == 200
        if asset.endswith(".js") and "plotly" in asset:
            assert r.headers["content-encoding"] == "gzip"
            assert int(r.headers.get("content-length", 0)) < 600_000, "the partial bundle, gzipped"
            plain = api.get(asset, headers={"Accept-Encoding": "identity"})
            assert "content-encoding" not in plain.headers, "a client without gzip gets the file"
            assert plain.content == r.content, "the same script either way (httpx decodes gzip)"
            assert b"Plotly" in plain.content[:2000]


def test_the_fleet_page_asks_the_same_at_3_and_at_103_vehicles_and_pages_them(tmp_path, page):
    """Issue 21: its requests do not grow with the fleet (it asked for every drive, then one
    status per vehicle); past 100 vehicles it shows them a page at a time."""
    svc = make_service(tmp_path / "data")
    svc.start_server(worker=False)
    try:
        open_page(page, svc.url + "/")  # signed in before anything is counted
        asked: list[str] = []
        page.on("request", lambda r: "/api/" in r.url and asked.append(r.url.split("?")[0]))
        counts = {}
        with svc.client() as api:
            for size in (3, 103):
                while int(api.get("/api/vehicles").headers["X-Total-Count"]) < size:
                    assert api.post("/api/vehicles", json=v70()).status_code == 201
                asked.clear()
                page.goto(svc.url + "/")
                page.wait_for_selector("#fleet tbody tr")
                page.wait_for_load_state("networkidle")
                counts[size] = sorted(asked)
                shown = page.locator("#fleet tbody tr").count()
                assert shown == min(size, 100), (size, shown)
        assert counts[3] == counts[103], counts
        assert counts[103].count(svc.url + "/api/fleet") == 1, counts
        assert page.locator("#fleet-pages").inner_text() == "vehicles 1\u2013100 of 103 next »"
        page.click("#fleet-pages a")
        page.wait_for_url("**/?offset=100")
        page.wait_for_selector("#fleet tbody tr")
        assert page.locator("#fleet tbody tr").count() == 3
        pages = page.locator("#fleet-pages").inner_text()
        assert pages == "« previous vehicles 101\u2013103 of 103", pages
        assert page.console_errors == [], page.console_errors
    finally:
        svc.stop()


def test_compare_asks_the_same_at_3_and_at_103_vehicles(tmp_path, page):
    """Issue 21: /compare's requests and what they carry do not grow with the fleet. It named
    the picker's drives from `GET /api/vehicles?limit=1000`, a list as long as the fleet; it
    now asks for the vehicles of the drives it shows, by id."""
    svc = make_service(tmp_path / "data")
    svc.start_server()
    try:
        with svc.client() as api:
            vehicle = api.post("/api/vehicles", json=v70()).json()
            drive = api.post(
                f"/api/vehicles/{vehicle['id']}/drives",
                files={"file": ("c.csv", csv_bytes(simulated(seconds=10.0, seed=46)))},
            ).json()
            assert wait_for(api, drive["id"])["status"] == "done"
            open_page(page, svc.url + "/")  # signed in before anything is counted
            carried = {}
            for size in (3, 103):
                while int(api.get("/api/vehicles").headers["X-Total-Count"]) < size:
                    assert api.post("/api/vehicles", json=v70()).status_code == 201
                page.goto(svc.url + "/compare")
                page.wait_for_selector("#drive-picker option")
                page.wait_for_load_state("networkidle")
                # What each API request carried, as the browser decoded it.
                carried[size] = sorted(
                    page.evaluate(
                        "performance.getEntriesByType('resource')"
                        ".filter(e => e.name.includes('/api/'))"
                        ".map(e => [new URL(e.name).pathname, e.decodedBodySize])"
                    )
                )
                picked = page.locator("#drive-picker option").first.inner_text()
                assert picked.startswith(f"#{drive['id']} ") and "V70" in picked, picked
        assert carried[3] == carried[103], carried
        assert page.console_errors == [], page.console_errors
    finally:
        svc.stop()


def test_campaign_report_shows_the_apis_outcomes_and_verdicts(fleet, page, tmp_path):
    svc, ids = fleet
    with svc.client() as api:
        campaign = api.post("/api/campaigns", json={"name": "e2e <b>campaign</b>"}).json()
        added = api.post(
            f"/api/campaigns/{campaign['id']}/drives", json={"drive_ids": ids["drives"]}
        )
        assert added.status_code == 200, added.text
        outcomes = api.get(f"/api/campaigns/{campaign['id']}/outcomes").json()
    open_page(page, svc.url + "/campaigns")
    assert page.locator("table.campaigns td a", has_text="e2e <b>campaign</b>").count() == 1
    page.click("table.campaigns td a")
    page.wait_for_selector("#outcomes tbody tr")
    want = [
        (str(d["drive_id"]), wheel, o["class"])
        for d in outcomes["drives"]
        for wheel, o in d["wheels"].items()
    ]
    rows = page.locator("#outcomes tbody tr")
    got = [
        (
            rows.nth(i).locator("a").get_attribute("href").rsplit("/", 1)[1],
            rows.nth(i).locator("td").nth(1).inner_text(),
            rows.nth(i).get_attribute("data-class"),
        )
        for i in range(rows.count())
    ]
    assert got == want, "one row per drive and wheel, as the API classes it"
    low = next(d for d in outcomes["drives"] if d["drive_id"] == ids["drives"][0])
    assert low["wheels"]["RR"]["true_loss_pct"] == 30.0, "154 of 220 kPa from the start"
    verdicts = page.locator("#procedures tbody tr")
    assert [verdicts.nth(i).get_attribute("data-verdict") for i in range(verdicts.count())] == [
        p["verdict"] for p in outcomes["procedures"]
    ]
    bound = outcomes["false_warnings_per_hour_upper_95"]
    assert f"at most {bound:.1f} per hour (95 %)" in page.locator("#false-warnings").inner_text()
    assert page.evaluate("document.getElementById('plot-curve').data") is None, "asked for only"
    page.click("#curve-compute")
    wait_for_js(page, "document.getElementById('plot-curve').data")
    with svc.client() as api:
        curve = api.get(f"/api/campaigns/{campaign['id']}/operating-curve").json()
    drawn = plot_data(page, "plot-curve")
    timed = [p for p in curve["points"] if p["median_detection_driving_s"] is not None]
    assert sum(len(t["x"]) for t in drawn) == len(timed), "one point per setting with a time"
    assert len(drawn[1]["x"]) == sum(p["current"] for p in timed), "the current one apart"
    page.screenshot(path=str(SCREENSHOTS / "campaign.png"), full_page=True)
    # The report link gives one file that opens with no request beyond itself.
    with page.expect_download() as download:
        page.click("#report-links a:text('HTML')")
    saved = tmp_path / "report.html"
    download.value.save_as(saved)
    asked = []
    reader = page.context.new_page()
    reader.on("request", lambda r: asked.append(r.url))
    reader.goto(saved.as_uri())
    assert reader.locator("h2#procedures").count() == 1
    assert [u for u in asked if not u.startswith(("file:", "data:"))] == [], asked
    reader.close()
    page.select_option("#outcome-filter", "correct_silence")
    silent = sum(1 for _, _, c in want if c == "correct_silence")
    assert page.locator("#outcomes tbody tr").count() == silent
    assert page.console_errors == []


def test_an_admin_adopts_a_point_of_the_operating_curve_for_the_fleet(fleet, page):
    svc, ids = fleet
    with svc.client() as api:
        campaign = api.post("/api/campaigns", json={"name": "e2e adopt"}).json()
        api.post(f"/api/campaigns/{campaign['id']}/drives", json={"drive_ids": ids["drives"]})
    open_page(page, svc.url + f"/campaigns/{campaign['id']}")
    page.click("#curve-compute")
    page.wait_for_selector("#curve-settings tbody tr")
    rows = page.locator("#curve-settings tbody tr")
    assert rows.count() == 25, "one row per setting of the curve"
    assert page.locator("#curve-settings tr.current").count() == 1, "the settings in use marked"
    chosen = page.locator("#curve-settings [data-adopt]").nth(3)
    key = chosen.get_attribute("data-adopt")
    try:
        chosen.click()
        page.wait_for_selector(f"#curve-settings tr.current[data-key='{key}']")
        message = page.locator("#adopt-message").inner_text()
        assert re.fullmatch(
            r"Settings #\d+ are the fleet's now; \d+ vehicle\(s\) being judged again\.", message
        ), message
        with svc.client() as api:
            records = api.get("/api/detection-settings").json()
            fleet_record = next(r for r in records if None in r["active_for"])
        assert fleet_record["settings_key"] == key, (fleet_record, key)
        assert "operating curve" in fleet_record["note"], fleet_record
        assert page.console_errors == [], page.console_errors
    finally:  # the module's other tests judge under the code's defaults
        with svc.client() as api:
            defaults = api.post("/api/detection-settings", json={"values": {}}).json()
            api.post(f"/api/detection-settings/{defaults['id']}/activate", json={})
