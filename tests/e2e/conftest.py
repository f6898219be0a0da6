"""A real headless Chromium (Debian's, driven by Playwright) against a real server and worker."""

from __future__ import annotations

import json
from collections.abc import Iterator
from urllib.parse import urlsplit

import pytest
from playwright.sync_api import Browser, Page, sync_playwright

from bench.localserver import CHROMIUM, CHROMIUM_ARGS
from tests.service.conftest import REPO, RUNNING, Service, make_service, wait_for
from tests.service.drive_files import csv_bytes, parquet_bytes, simulated, v70

SCREENSHOTS = REPO / "docs" / "screenshots"


@pytest.fixture(scope="session")
def browser() -> Iterator[Browser]:
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield browser
        browser.close()


@pytest.fixture(scope="module")
def fleet(tmp_path_factory) -> Iterator[tuple[Service, dict]]:
    """A server with two vehicles and three processed drives, one with a 70 % tire."""
    svc = make_service(tmp_path_factory.mktemp("e2e"))
    svc.start_server()
    with svc.client() as api:
        hostile = api.post(
            "/api/vehicles",
            json=v70(**{"name": "<img src=x onerror=alert(1)> V70", "nominal_pressure_kpa": 220}),
        ).json()
        other = api.post(
            "/api/vehicles",
            json=v70(**{"name": "V40", "tire": "Pirelli P6000", "nominal_pressure_kpa": 230}),
        ).json()
        drives = []
        for vehicle, seed, label, low in (
            (hostile, 41, "70 % RR <b>bold</b>", True),
            (hostile, 42, "nominal", False),
            (other, 43, "nominal", False),
        ):
            sim = simulated(seconds=40.0, seed=seed, wheels=("FL", "FR", "RL", "RR"), low_rr=low)
            data = parquet_bytes(sim) if seed % 2 else csv_bytes(sim)
            pressures = {"FL": 220, "RR": 154 if low else 220}
            r = api.post(
                f"/api/vehicles/{vehicle['id']}/drives",
                files={"file": (f"{seed}.parquet", data)},
                data={"label": label, "pressures_kpa": json.dumps(pressures)},
            )
            drives.append(r.json()["id"])
        for d in drives:
            assert wait_for(api, d)["status"] == "done"
    yield svc, {"vehicle": hostile["id"], "other": other["id"], "drives": drives}
    svc.stop()


@pytest.fixture
def page(browser: Browser) -> Iterator[Page]:
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    page = context.new_page()
    page.console_errors = []  # type: ignore[attr-defined]
    page.on("console", lambda m: m.type == "error" and page.console_errors.append(m.text))
    page.on("pageerror", lambda e: page.console_errors.append(str(e)))
    yield page
    context.close()


def open_page(page: Page, url: str, role: str = "admin") -> None:
    """Open `url` as a user would: a signed-out browser lands on the login page and signs in
    there (as a user of `role`), then is sent on to `url`."""
    page.goto(url)
    if urlsplit(page.url).path == "/login":
        parts = urlsplit(url)
        sign_in(page, RUNNING[f"{parts.scheme}://{parts.netloc}"], role)
        page.wait_for_url(lambda now: urlsplit(now).path == parts.path, timeout=30_000)
    page.wait_for_selector("body[data-ready=true]", state="attached", timeout=60_000)


def sign_in(page: Page, svc: Service, role: str = "admin") -> None:
    """Fill in and send the login form the page shows."""
    name, password = svc.user(role)
    page.wait_for_selector("body[data-ready=true]", state="attached")
    page.fill("input[name=name]", name)
    page.fill("input[name=password]", password)
    page.click("form#login button[type=submit]")


def plot_data(page: Page, node_id: str) -> list[dict]:
    """The traces plotly holds in the page, as plain lists (a box's precomputed statistics
    too)."""
    script = """(id) => document.getElementById(id).data.map(t => ({
        name: t.name, type: t.type, x: Array.from(t.x || []), y: Array.from(t.y || []),
        z: t.z ? t.z.length : 0, q1: Array.from(t.q1 || []), median: Array.from(t.median || []),
        q3: Array.from(t.q3 || [])}))"""
    return page.evaluate(script, node_id)
