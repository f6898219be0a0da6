"""The README's hand-picked screenshots of pages the demo has no drive for, made again from the
current pages: a 1-hour drive with stops (whole, zoomed on the clock, on a phone) and a drive
whose declared ABS spec does not fit it.

    python -m bench.screenshots [--out docs/screenshots]

Starts `python -m app serve` on 127.0.0.1 with a fresh data directory, uploads the drives as a
user would, and opens their pages in headless Chromium (1400 and 390 px wide). The demo's own
pages (fleet, vehicle, the stop, the crawl, all four low, compare) are made by the end-to-end
tests (tests/e2e/test_pages_say.py).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from playwright.sync_api import sync_playwright

from app.demo import logger_file
from app.pipeline.scenarios import VEHICLES, Scenario, drive_scenario
from bench.localserver import CHROMIUM, CHROMIUM_ARGS, local_server, wait_for_js

V70 = VEHICLES[0]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.screenshots", description=__doc__)
    parser.add_argument("--out", default="docs/screenshots")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    hour = logger_file(
        drive_scenario(V70, Scenario("hour", {"RL": 0.2}, duration_s=3600, stop_every_s=900), 5),
        5,
        "parquet",
    )
    short = logger_file(drive_scenario(V70, Scenario("short", duration_s=120), 6), 6, "parquet")
    with (
        tempfile.TemporaryDirectory(prefix="tpms-shots-") as tmp,
        local_server(Path(tmp) / "data") as served,
        served.client(timeout=600) as api,
    ):
        spec = V70.spec
        right = {"teeth": spec.teeth, "clock_period_s": spec.clock_period_s}
        vehicle = api.post("/api/vehicles", json={"name": "V70 (1-hour drive)", **right}).json()
        wrong = api.post(
            "/api/vehicles", json={**right, "name": "V70 declared with 50 teeth", "teeth": 50}
        ).json()
        hour_id = _upload(api, vehicle["id"], hour, "1 hour, RL at 80 %, stops")
        wrong_id = _upload(api, wrong["id"], short, "2 minutes, a 48-tooth ring")
        shots = [
            ("drive-1-hour.png", f"/drives/{hour_id}", 1400),
            ("drive-1-hour-phone.png", f"/drives/{hour_id}", 390),
            ("drive-1-hour-zoomed-clock.png", f"/drives/{hour_id}?clock=1&t0=600&t1=1200", 1400),
            ("drive-wrong-abs-spec.png", f"/drives/{wrong_id}", 1400),
        ]
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            for name, path, width in shots:
                context = browser.new_context(
                    viewport={"width": width, "height": 1000}, extra_http_headers=served.headers
                )
                page = context.new_page()
                errors: list[str] = []
                page.on("pageerror", lambda e: errors.append(str(e)))  # noqa: B023 (used at once)
                page.goto(served.url + path)
                wait_for_js(page, "document.getElementById('plot-spectrogram')?.data", 60_000)
                page.wait_for_timeout(1500)
                page.screenshot(path=str(out / name), full_page=True)
                context.close()
                if errors:
                    raise RuntimeError(f"{name}: {errors}")
                print(f"wrote {out / name}")
            browser.close()
    return 0


def _upload(api, vehicle_id: int, data: bytes, label: str) -> int:
    drive_id = api.post(
        f"/api/vehicles/{vehicle_id}/drives",
        files={"file": (f"{label}.parquet", data)},
        data={"label": label, "started_at": "2026-12-03T08:00:00Z"},
    ).json()["id"]
    while (status := api.get(f"/api/drives/{drive_id}").json()["status"]) not in ("done", "failed"):
        time.sleep(0.5)
    if status != "done":
        raise RuntimeError(f"drive {drive_id} {status}")
    return drive_id


if __name__ == "__main__":
    raise SystemExit(main())
