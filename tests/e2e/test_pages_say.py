"""The pages say what they mean (issue 25), on the demo fleet `make run` shows a new user: its
drive with a stop, its all-four-low drive, its crawl and its compare page, at phone and desktop
widths, measured in the browser."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from bench.localserver import wait_for_js
from tests.e2e.conftest import SCREENSHOTS, open_page
from tests.service.conftest import Service, make_service, seeded_demo

# The boxes of a plot's parts, in page pixels: [left, top, right, bottom].
BOXES = """(id) => {
  const node = document.getElementById(id);
  const box = (e) => {
    const b = e.getBoundingClientRect();
    return [b.left, b.top, b.right, b.bottom];
  };
  const one = (selector) => {
    const e = node.querySelector(selector);
    return e ? box(e) : null;
  };
  return { plot: one('.main-svg'), legend: one('.legend'), xtitle: one('.g-xtitle'),
           title: one('.g-gtitle'), ticks: one('.xaxislayer-above'),
           annotations: [...node.querySelectorAll('.annotation')].map(box) };
}"""


def overlap(a: list[float] | None, b: list[float] | None) -> bool:
    """Two boxes share area (touching edges do not)."""
    if a is None or b is None:
        return False
    return a[0] < b[2] - 0.5 and b[0] < a[2] - 0.5 and a[1] < b[3] - 0.5 and b[1] < a[3] - 0.5


def inside(a: list[float], b: list[float]) -> bool:
    return a[0] >= b[0] - 0.5 and a[2] <= b[2] + 0.5


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> Iterator[tuple[Service, dict[str, int]]]:
    """The demo fleet, seeded by its own command (`seeded_demo`), served; its drives by
    label."""
    svc = make_service(tmp_path_factory.mktemp("demo"))
    seeded_demo(svc)
    svc.start_server()
    with svc.client() as api:
        drives = {d["label"]: d["id"] for d in api.get("/api/drives?limit=1000").json()}
        vehicles = {v["name"]: v["id"] for v in api.get("/api/vehicles").json()}
    yield svc, {**drives, **{f"vehicle:{name}": i for name, i in vehicles.items()}}
    svc.stop()


STOP = "nominal, city with a stop"
FOUR_LOW = "all four at 80 %"
CRAWL = "stop and go in a car park, FL and RR only"


def open_drive(page, svc: Service, drive_id: int) -> None:
    open_page(page, svc.url + f"/drives/{drive_id}")
    wait_for_js(page, "document.getElementById('plot-resonance').data")
    wait_for_js(page, "document.getElementById('plot-speed').data")


def test_a_stop_is_a_gap_on_every_time_plot_and_says_stopped(demo, page):
    """Defect 1: the stop's gap (160.75-163.35 s in the speed API) was drawn as a straight line
    at about 12 km/h."""
    svc, ids = demo
    with svc.client() as api:
        speed = api.get(f"/api/drives/{ids[STOP]}/speed", params={"max_points": 100_000}).json()
        drive = api.get(f"/api/drives/{ids[STOP]}").json()
    t = speed["wheels"]["FL"]["t_s"]
    widest = max(range(1, len(t)), key=lambda i: t[i] - t[i - 1])
    gap = (t[widest - 1], t[widest])
    assert gap[1] - gap[0] > 1.0, f"the stop is a gap in the API's series: {gap}"
    stretches = [d for d in drive["wheels"]["FL"]["dropped"] if d["start_s"] is not None]
    assert stretches and all(d["end_s"] >= d["start_s"] for d in stretches), stretches
    open_drive(page, svc, ids[STOP])
    for plot_id in ("plot-speed", "plot-resonance"):
        traces = page.evaluate(
            "(id) => document.getElementById(id).data.filter(t => !t.fill)"
            ".map(t => ({ name: t.name, x: Array.from(t.x) }))",
            plot_id,
        )
        for trace in traces:
            xs = trace["x"]
            inside_gap = [x for x in xs if x is not None and gap[0] + 0.01 < x < gap[1] - 0.01]
            assert not inside_gap, f"{plot_id} {trace['name']} draws inside the gap: {inside_gap}"
            if plot_id == "plot-speed":
                k = next(i for i, x in enumerate(xs) if x is not None and x >= gap[1] - 0.01)
                assert xs[k - 1] is None, f"{plot_id} {trace['name']}: no line across the gap"
        layout = page.evaluate("(id) => document.getElementById(id).layout", plot_id)
        bands = [
            (s["x0"], s["x1"])
            for s in layout["shapes"]
            if s["type"] == "rect" and s["x0"] <= gap[0] + 1 and s["x1"] >= gap[1] - 1
        ]
        assert len(bands) == 1, f"{plot_id}: one band over the stop {gap}: {layout['shapes']}"
        words = [a["text"] for a in layout.get("annotations", [])]
        said = words.count("stopped / below minimum speed")
        assert said == (1 if plot_id == "plot-speed" else 0), (plot_id, words)
    chips = page.locator("#quality [data-reason]").all_inner_texts()
    assert chips and not any("_" in c for c in chips), f"reasons in words: {chips}"
    assert page.console_errors == [], page.console_errors


def test_warnings_at_one_moment_share_one_label_clear_of_the_title(demo, page):
    """Defect 2: four "XX low" labels at 14-17 s merged into one blob over the caption."""
    svc, ids = demo
    open_drive(page, svc, ids[FOUR_LOW])
    layout = page.evaluate("document.getElementById('plot-resonance').layout")
    labels = [a["text"] for a in layout["annotations"] if a["text"].endswith(" low")]
    assert labels == ["FL, FR, RL, RR low"], labels
    lines = [s for s in layout["shapes"] if s["type"] == "line" and s["line"]["dash"] == "dash"]
    assert len(lines) == 4, "each wheel keeps its line"
    boxes = page.evaluate(BOXES, "plot-resonance")
    assert boxes["annotations"], boxes
    for box in boxes["annotations"]:
        assert not overlap(box, boxes["title"]), f"a label on the title: {box} {boxes['title']}"
    assert page.console_errors == [], page.console_errors


@pytest.mark.parametrize("width", [360, 390, 1400, 2560])
def test_every_legend_and_title_fits_its_plot_at_every_width(demo, browser, width):
    """Defects 4 and 6: at 390 px the resonance legend ran to 515 px in a 380 px plot, the
    periodogram's and the compare overlay's legends covered the x-axis title, titles were cut
    and the assessment table scrolled sideways."""
    svc, ids = demo
    context = browser.new_context(viewport={"width": width, "height": 900})
    page = context.new_page()
    try:
        checked = []
        for url, plots in (
            (
                f"/drives/{ids[STOP]}",
                ["plot-speed", "plot-resonance", "plot-spectrogram", "plot-periodogram"],
            ),
            ("/compare", ["plot-spread", "plot-overlay"]),
        ):
            open_page(page, svc.url + url)
            for plot_id in plots:
                wait_for_js(page, f"document.getElementById('{plot_id}').data")
            page.wait_for_timeout(300)
            for plot_id in plots:
                b = page.evaluate(BOXES, plot_id)
                if b["legend"]:
                    assert inside(b["legend"], b["plot"]), f"{width}px {plot_id}: legend {b}"
                    assert not overlap(b["legend"], b["xtitle"]), f"{width}px {plot_id}: {b}"
                assert not overlap(b["ticks"], b["xtitle"]), f"{width}px {plot_id}: ticks {b}"
                if b["title"]:
                    assert inside(b["title"], b["plot"]), f"{width}px {plot_id}: title cut {b}"
                checked.append(plot_id)
            if url.startswith("/drives"):
                table = page.evaluate(
                    "(() => { const t = document.querySelector('#assessment .scroll');"
                    " return [t.scrollWidth, t.clientWidth]; })()"
                )
                assert table[0] <= table[1] + 1, f"{width}px: the assessment scrolls {table}"
        assert len(checked) == 6
    finally:
        context.close()


def test_an_empty_resonance_plot_says_why_and_shows_no_axes(demo, page):
    """Defect 5: the crawl showed axes of -1..6 s and -1..4 Hz and "see the warnings above",
    where there were none."""
    svc, ids = demo
    open_drive(page, svc, ids[CRAWL])
    layout = page.evaluate("document.getElementById('plot-resonance').layout")
    assert layout["xaxis"]["visible"] is False and layout["yaxis"]["visible"] is False, layout
    (text,) = [a["text"] for a in layout["annotations"]]
    said = text.replace("<br>", " ")
    assert said.startswith("No resonance estimates: too slow."), said
    assert "31 km/h" in said and "43-tooth" in said, said
    assert "warnings above" not in said
    assert page.locator("#drive-warnings").count() == 0


def test_a_zoom_reset_lines_the_time_panels_up_again(demo, page):
    """Defect 9: after a double-click reset, the resonance axis ran 16 s before and 15 s after
    the speed axis."""
    svc, ids = demo
    open_drive(page, svc, ids[STOP])
    wait_for_js(page, "document.getElementById('plot-spectrogram').data")
    page.evaluate("Plotly.relayout('plot-speed', {'xaxis.range': [50, 120]})")
    page.wait_for_selector("body[data-zoomed=true]")
    box = page.locator("#plot-resonance .nsewdrag").first.bounding_box()
    assert box
    page.mouse.dblclick(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.wait_for_selector("body[data-zoomed=false]")
    page.wait_for_timeout(500)
    ranges = page.evaluate(
        "['plot-speed', 'plot-resonance', 'plot-spectrogram']"
        ".map(id => document.getElementById(id)._fullLayout.xaxis.range.map(v => +v.toFixed(3)))"
    )
    with svc.client() as api:
        duration = api.get(f"/api/drives/{ids[STOP]}").json()["duration_s"]
    assert ranges == [[0, round(duration, 3)]] * 3, ranges
    assert "t0=" not in page.url, page.url
    assert page.console_errors == [], page.console_errors


SHOTS = {
    "fleet": "/",
    "vehicle": "/vehicles/{vehicle:Volvo V70 #1}",
    "vehicle-not-calibrated": "/vehicles/{vehicle:Volvo V40 #4 (not calibrated)}",
    "drive-all-four-low": "/drives/{all four at 80 %}",
    "drive-with-a-stop": "/drives/{nominal, city with a stop}",
    "drive-crawl": "/drives/{stop and go in a car park, FL and RR only}",
    "compare": "/compare",
}


@pytest.mark.parametrize("width", [390, 1400])
def test_screenshots_of_the_demo_pages(demo, browser, width):
    """docs/screenshots: the pages a new user meets first, as they are now (looked at by the
    engineer who changed them; the test only makes them and checks nothing broke)."""
    svc, ids = demo
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    context = browser.new_context(viewport={"width": width, "height": 1000})
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        for name, path in SHOTS.items():
            url = path
            for key, value in ids.items():
                url = url.replace("{" + key + "}", str(value))
            open_page(page, svc.url + url)
            page.wait_for_timeout(2500)
            suffix = "" if width == 1400 else "-phone"
            page.screenshot(path=str(SCREENSHOTS / f"demo-{name}{suffix}.png"), full_page=True)
            assert not page.locator("[role=alert].error").count(), f"{name}: a panel failed"
        assert errors == [], errors
    finally:
        context.close()


def test_the_fleet_keeps_an_uncalibrated_low_tire_and_says_why_a_warning_stays(demo, page):
    """Friction 10 and 11: V40 #4 (not calibrated) showed "FL unknown / RR unknown" from its
    crawl, while the drive before flagged FL low; a latched warning gave no reason."""
    svc, ids = demo
    v40 = ids["vehicle:Volvo V40 #4 (not calibrated)"]
    with svc.client() as api:
        status = api.get(f"/api/vehicles/{v40}/status").json()
    assert status["drive_ids"] == [ids["FL at 75 %"]], status
    assert status["wheels"]["FL"]["status"] == "warning", status["wheels"]
    assert status["evidence_at"].startswith("2026-12-08"), status
    assert any(f"later drive {ids[CRAWL]} had nothing to compare" in n for n in status["notes"])
    open_page(page, svc.url + "/")
    row = page.locator(f"#fleet tr[data-vehicle='{v40}']")
    assert row.locator("[data-wheel=FL]").get_attribute("data-state") == "warning"
    assert f"on drive {ids['FL at 75 %']} of 2026-12-08" in row.inner_text(), row.inner_text()
    v70 = ids["vehicle:Volvo V70 #1"]
    raised = page.locator(f"#fleet tr[data-vehicle='{v70}'] .raised")
    assert raised.count() == 1, page.locator(f"#fleet tr[data-vehicle='{v70}']").inner_text()
    text = raised.inner_text()
    assert text.startswith(f"RL low since drive {ids['RL at 80 %']},"), text
    assert "calibrated again" in page.locator(f"#fleet tr[data-vehicle='{v70}']").inner_text()
    # Its own page said only "not calibrated yet": the same per-wheel verdict, and its drive.
    open_page(page, svc.url + f"/vehicles/{v40}")
    page.wait_for_selector("#vehicle-status tr[data-wheel]")
    shown = {
        r.get_attribute("data-wheel"): r.locator(".chip").get_attribute("data-state")
        for r in page.locator("#vehicle-status tr[data-wheel]").all()
    }
    assert shown == {w: v["status"] for w, v in status["wheels"].items()}, shown
    basis = page.inner_text("#vehicle-basis")
    assert f"not calibrated: wheels vs each other on drive {ids['FL at 75 %']}" in basis, basis


def test_a_calibration_with_no_drive_since_shows_no_empty_table(demo, page):
    """V40 #6 learned its record from its last two drives: its page showed the verdict table's
    header with no row under it."""
    svc, ids = demo
    v40 = ids["vehicle:Volvo V40 #6 (new tires)"]
    with svc.client() as api:
        status = api.get(f"/api/vehicles/{v40}/status").json()
    assert status["basis"] == "calibration" and status["wheels"] == {}, status
    open_page(page, svc.url + f"/vehicles/{v40}")
    page.wait_for_selector("#vehicle-summary")
    assert "No processed drive since the calibration" in page.inner_text("#vehicle-summary")
    assert page.locator("#vehicle-status table").count() == 0, page.inner_text("#vehicle-status")


def test_times_are_shown_and_taken_on_the_browsers_clock_and_stored_in_utc(demo, browser):
    """Friction 12: 10:00 entered in a Stockholm browser was stored as 10:00Z, and nothing said
    so; the drives' "Date" column mixed start and upload times."""
    svc, ids = demo
    drive_id = ids["nominal, highway"]  # started 2026-12-02 09:00 UTC
    context = browser.new_context(
        viewport={"width": 1400, "height": 1000}, timezone_id="Europe/Stockholm"
    )
    page = context.new_page()
    try:
        open_page(page, svc.url + f"/drives/{drive_id}")
        started = page.locator(".facts div", has_text="Started").inner_text()
        assert started.endswith("2026-12-02 10:00 UTC+1"), started
        page.click("summary:has-text('Edit details')")
        assert page.input_value("#edit-started") == "2026-12-02T10:00"
        assert "your time, UTC+1" in page.locator("#drive-edit").inner_text()
        page.fill("#edit-started", "2026-12-02T11:30")
        page.click("#drive-edit button[type=submit]")
        page.wait_for_selector("#drive-edit .form-message:has-text('Saved at')")
        with svc.client() as api:
            stored = api.get(f"/api/drives/{drive_id}").json()["started_at"]
        assert stored == "2026-12-02T10:30:00Z", stored
        open_page(page, svc.url + f"/vehicles/{ids['vehicle:Volvo V70 #1']}")
        header = page.locator("#drives-table th[data-sort=date]").inner_text()
        cell = page.locator(f"#drives-table tr[data-drive='{drive_id}'] td").nth(2).inner_text()
        assert header.startswith("Driven") and cell == "2026-12-02 11:30 UTC+1", (header, cell)
    finally:
        context.close()
        with svc.client() as api:  # the other tests' demo as it was
            api.patch(f"/api/drives/{drive_id}", json={"started_at": "2026-12-02T09:00:00Z"})


def test_the_vehicle_form_refuses_in_its_own_units_before_sending(demo, page):
    """Friction 13: "clock_period_s: Input should be less than or equal to 0.001" under a
    field labelled "Clock period (µs)"."""
    svc, _ = demo
    open_page(page, svc.url + "/")
    posts: list[str] = []
    page.on(
        "request", lambda r: r.method == "POST" and "/api/vehicles" in r.url and posts.append(r.url)
    )
    page.fill("#add-vehicle input[name=name]", "typo car")
    page.fill("#add-vehicle input[name=clock_us]", "4000")
    page.click("#add-vehicle button[type=submit]")
    page.wait_for_timeout(300)
    said = page.eval_on_selector("#add-vehicle input[name=clock_us]", "e => e.validationMessage")
    assert "1000" in said, said
    assert posts == [], "nothing sent"
    page.fill("#add-vehicle input[name=clock_us]", "0.4")
    page.fill("#add-vehicle input[name=teeth]", "7")
    page.click("#add-vehicle button[type=submit]")
    said = page.eval_on_selector("#add-vehicle input[name=teeth]", "e => e.validationMessage")
    assert "8" in said and posts == [], (said, posts)
