"""How the pages a fleet uses daily cost as its history grows, on a real server on 127.0.0.1.

    python -m bench.scale [--drives 10,100,1000] [--drive-minutes 35] [--vehicles 5,50,500]
                          [--rounds 7] [--output docs/scale.md]

Fleets are grown cheaply, as issue 21's measurement did: a few drives are simulated, uploaded
and processed for real, then copied in the database (drive and wheel rows, with their results;
without the raw events and the 240 Hz speed, which judging never reads) under new ids, hashes
and start times. The worker judges the copies as it would real drives.

1. **One vehicle's history**: its status (`GET /api/vehicles/{id}/status`, from the stored
   judgement) and the vehicle page's drive table (its newest page of drives and their
   verdicts) at each size of `--drives`, and the vehicle page in headless Chromium until its
   table, status and plot are drawn (with its requests), median of `--rounds`, with the web
   process' RSS; and,
   in the same run, the detector run again over every track as every status request did
   before (`assessment.reference_status`, in this process): the baseline, as a ratio. Then
   the time the worker takes to judge the whole history again (its chain dropped).
2. **A fleet** of each size of `--vehicles` x 20 five-minute drives: `GET /api/fleet` (a page
   of 100) and the fleet page in headless Chromium until its table is filled, with the number
   of requests it made; /compare's boxes over the whole fleet (`GET /api/fleet/spread`); and
   /compare in Chromium until its boxes, picker and overlay are drawn, with its requests and
   the web process' RSS after.
"""

from __future__ import annotations

import argparse
import secrets
import statistics
import tempfile
import time
from collections.abc import Sequence
from datetime import datetime, timedelta
from pathlib import Path
from typing import cast

import httpx
import sqlalchemy as sa
from sqlalchemy.engine import CursorResult

from app.calibrations import assessment
from app.core.config import Settings
from app.core.db import Database
from app.pipeline._report import emit
from bench.localserver import (
    CHROMIUM,
    CHROMIUM_ARGS,
    Served,
    local_server,
    wait_for_js,
    wait_idle,
)
from bench.memory import _rss_mb
from bench.service import write_drive_csv

T0 = datetime(2026, 1, 5, 8)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.scale", description=__doc__)
    parser.add_argument("--drives", default="10,100,1000")
    parser.add_argument("--drive-minutes", type=float, default=35.0)
    parser.add_argument("--vehicles", default="5,50,500")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--output")
    args = parser.parse_args(argv)
    sizes = [int(n) for n in args.drives.split(",")]
    fleets = [int(n) for n in args.vehicles.split(",") if n]
    lines = [
        "# Scale: the daily pages against the size of the history",
        "",
        f"`python -m bench.scale --drives {args.drives} --drive-minutes {args.drive_minutes:g} "
        f"--vehicles {args.vehicles} --rounds {args.rounds}` on this 2-core machine, "
        f"{datetime.now():%Y-%m-%d}. Medians of {args.rounds} rounds; the baseline in the same "
        "run. Every size is timed once the server and its worker have gone idle after the "
        "copies (judging, change scans): timed before, /compare at 500 vehicles took 2.2 s of "
        "contention.",
        "",
    ]
    with tempfile.TemporaryDirectory(prefix="tpms-scale-") as tmp:
        root = Path(tmp)
        lines += _history(root / "history", sizes, args.drive_minutes, args.rounds)
        if fleets:
            lines += _fleet(root / "fleet", fleets, args.rounds)
    emit("\n".join(lines) + "\n", args.output)
    return 0


def _history(data_dir: Path, sizes: list[int], minutes: float, rounds: int) -> list[str]:
    out = [
        f"## One vehicle's history ({minutes:g}-min drives)",
        "",
        "| drives | drive-hours | status (stored judgement) | the drive table's newest page "
        "(drives + verdicts) | vehicle page, table, status and plot drawn | its requests | "
        "web RSS after | detector over every track (before) | ratio |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    from playwright.sync_api import sync_playwright

    with (
        local_server(data_dir) as served,
        served.client(timeout=600) as api,
        sync_playwright() as p,
    ):
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        vehicle_id, template = _calibrated_vehicle(api, data_dir, minutes)
        pid = int((data_dir / "server.pid").read_text())
        settings = Settings(data_dir=data_dir)
        db = Database.from_settings(settings)
        stored_s: dict[int, float] = {}
        have = 1
        for size in sizes:
            _copy_drives(db, template, vehicle_id, size - have, start_index=have)
            have = size
            _wait_judged(api, db, vehicle_id, size)
            wait_idle(pid)
            fast: list[float] = []
            slow: list[float] = []
            table: list[float] = []
            newest = {"vehicle_id": vehicle_id, "limit": 100, "offset": max(0, size - 100)}
            window = {"limit": 100, "offset": newest["offset"]}
            for _ in range(rounds):
                fast.append(_timed(lambda: api.get(f"/api/vehicles/{vehicle_id}/status")))
                table.append(
                    _timed(lambda p=newest: api.get("/api/drives", params=p))
                    + _timed(
                        lambda p=window: api.get(
                            f"/api/vehicles/{vehicle_id}/assessments", params=p
                        )
                    )
                )
                if size <= 100 or len(slow) < 2:  # the baseline is seconds at 1000 drives
                    slow.append(
                        _timed(lambda: assessment.reference_status(db=db, vehicle_id=vehicle_id))
                    )
            shown = [
                _page(browser, served, f"/vehicles/{vehicle_id}", VEHICLE_READY)
                for _ in range(rounds)
            ]
            stored_s[size] = statistics.median(fast)
            base = statistics.median(slow)
            out.append(
                f"| {size} | {size * minutes / 60:.0f} | {1000 * stored_s[size]:.1f} ms | "
                f"{1000 * statistics.median(table):.0f} ms | "
                f"{statistics.median(s for s, _ in shown):.2f} s | {max(n for _, n in shown)} | "
                f"{_rss_mb(pid):.0f} MB | {base:.2f} s | {base / stored_s[size]:.0f}x |"
            )
        first, last = sizes[0], sizes[-1]
        out += [
            "",
            f"Status at {last} drives / at {first}: **{stored_s[last] / stored_s[first]:.2f}** "
            "(goal ≤ 2); at "
            f"{last} drives **{1000 * stored_s[last]:.0f} ms** (goal ≤ 50 ms).",
        ]
        with db.write_session() as session:
            session.execute(sa.text("DELETE FROM drive_judgement"))
        started = time.monotonic()
        _wait_judged(api, db, vehicle_id, last, remind=True)
        took = time.monotonic() - started
        out += [
            "",
            f"Judging all {last} drives again in the worker (its stored chain dropped, as after "
            f"a change of settings): **{took:.0f} s**, {1000 * took / last:.0f} ms per drive.",
            "",
        ]
        browser.close()
        db.dispose()
    return out


def _fleet(data_dir: Path, sizes: list[int], rounds: int) -> list[str]:
    from playwright.sync_api import sync_playwright

    out = [
        "## A fleet (vehicles x 20 five-minute drives)",
        "",
        "| vehicles | drives | `GET /api/fleet` (100 a page) | fleet page, table filled | "
        "its requests | `GET /api/fleet/spread` (/compare's boxes) | /compare, boxes, picker "
        "and overlay drawn | its requests | web RSS after |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    with local_server(data_dir) as served, served.client(timeout=600) as api:
        vehicle_id, template = _calibrated_vehicle(api, data_dir, 5.0)
        pid = int((data_dir / "server.pid").read_text())
        db = Database.from_settings(Settings(data_dir=data_dir))
        _copy_drives(db, template, vehicle_id, 19, start_index=1)
        have = 1
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            for size in sizes:
                _copy_vehicles(db, vehicle_id, size - have)
                have = size
                _wait_fleet_judged(api, db, size * 20)
                wait_idle(pid)
                api_s = [
                    _timed(lambda: api.get("/api/fleet", params={"limit": 100}))
                    for _ in range(rounds)
                ]
                fleet_page = [_page(browser, served, "/", FLEET_READY) for _ in range(rounds)]
                spread_s = [
                    _timed(lambda: api.get("/api/fleet/spread", params={"group_by": "pressure"}))
                    for _ in range(rounds)
                ]
                compare = [_page(browser, served, "/compare", COMPARE_READY) for _ in range(rounds)]
                out.append(
                    f"| {size} | {20 * size} | {statistics.median(api_s):.2f} s | "
                    f"{statistics.median(s for s, _ in fleet_page):.2f} s | "
                    f"{max(n for _, n in fleet_page)} | {statistics.median(spread_s):.2f} s | "
                    f"{statistics.median(s for s, _ in compare):.2f} s | "
                    f"{max(n for _, n in compare)} | {_rss_mb(pid):.0f} MB |"
                )
            browser.close()
        db.dispose()
    out += [
        "",
        "Each verdict is its vehicle's stored judgement; the copies were judged by the worker "
        "before the timings (a copied vehicle's first view finds no judgement and shows "
        '"re-judging 20 drives…" until then).',
        "",
    ]
    return out


# When each page a user waits for is ready: its tables filled and its plots drawn.
FLEET_READY = "document.querySelectorAll('#fleet tbody tr').length > 0"
VEHICLE_READY = (
    "document.querySelectorAll('#drives-table tbody tr').length > 0"
    " && document.getElementById('vehicle-summary')"
    " && document.getElementById('vehicle-resonance')?.data"
)
COMPARE_READY = (
    "document.getElementById('plot-spread')?.data"
    " && document.querySelectorAll('#drive-picker option').length > 0"
    " && document.getElementById('plot-overlay')?.data"
)


def _page(browser, served: Served, path: str, ready_js: str) -> tuple[float, int]:
    """Seconds from navigation until `ready_js` holds, and the API requests it made."""
    context = browser.new_context(extra_http_headers=served.headers)
    page = context.new_page()
    seen: list[str] = []
    page.on("request", lambda request: seen.append(request.url))
    started = time.monotonic()
    page.goto(served.url + path)
    wait_for_js(page, ready_js, 120_000)
    seconds = time.monotonic() - started
    api_requests = sum("/api/" in url for url in seen)
    context.close()
    return seconds, api_requests


def _calibrated_vehicle(api: httpx.Client, data_dir: Path, minutes: float) -> tuple[int, int]:
    """A vehicle calibrated from a 4-min nominal drive, and one processed `minutes` drive a
    day later (the template of the copies), both of one simulated car (one seed: the same
    ring and tires)."""
    vehicle = api.post(
        "/api/vehicles",
        json={"name": f"scale {secrets.token_hex(2)}", "teeth": 48, "clock_period_s": 4e-7},
    ).json()
    ids = []
    for n, (length, when) in enumerate([(4.0, T0 - timedelta(days=1)), (minutes, T0)]):
        path = data_dir / f"drive-{n}.csv"
        write_drive_csv(path, length, seed=100)
        with path.open("rb") as fh:
            made = api.post(
                f"/api/vehicles/{vehicle['id']}/drives",
                files={"file": (path.name, fh)},
                data={"started_at": when.isoformat()},
            )
        assert made.status_code == 202, made.text
        ids.append(made.json()["id"])
    for drive_id in ids:
        while (status := api.get(f"/api/drives/{drive_id}").json()["status"]) not in (
            "done",
            "failed",
        ):
            time.sleep(0.5)
        assert status == "done", drive_id
    made = api.post(f"/api/vehicles/{vehicle['id']}/calibrations", json={"drive_ids": ids[:1]})
    assert made.status_code == 201, made.text
    return vehicle["id"], ids[1]


def _copy_drives(db: Database, template: int, vehicle_id: int, n: int, *, start_index: int) -> None:
    """`n` copies of the template drive on the vehicle, a day apart after it."""
    if n <= 0:
        return
    meta = sa.MetaData()
    drive = sa.Table("drive", meta, autoload_with=db.write_engine)
    wheel = sa.Table("drive_wheel", meta, autoload_with=db.write_engine)
    with db.write_session() as session:
        row = dict(session.execute(sa.select(drive).where(drive.c.id == template)).mappings().one())
        wheels = [
            dict(w)
            for w in session.execute(
                sa.select(wheel).where(wheel.c.drive_id == template)
            ).mappings()
        ]
        for k in range(start_index, start_index + n):
            copy = row | {
                "vehicle_id": vehicle_id,
                "label": f"copy {k}",
                "content_sha256": secrets.token_hex(32),
                "started_at": row["started_at"] + timedelta(days=k),
            }
            del copy["id"]
            new_id = _insert(session, drive, copy)
            session.execute(
                wheel.insert(),
                [
                    w | {"drive_id": new_id, "raw": None, "uniform": None}
                    for w in ({k2: v for k2, v in w.items() if k2 != "id"} for w in wheels)
                ],
            )


def _copy_vehicles(db: Database, source: int, n: int) -> None:
    """`n` copies of the source vehicle with its active calibration and its drives."""
    if n <= 0:
        return
    meta = sa.MetaData()
    tables = {
        name: sa.Table(name, meta, autoload_with=db.write_engine)
        for name in ("vehicle", "calibration", "calibration_activation", "drive")
    }
    with db.write_session() as session:
        vehicle = dict(
            session.execute(sa.select(tables["vehicle"]).where(tables["vehicle"].c.id == source))
            .mappings()
            .one()
        )
        calibration = dict(
            session.execute(
                sa.select(tables["calibration"]).where(tables["calibration"].c.vehicle_id == source)
            )
            .mappings()
            .one()
        )
        drive_ids = list(
            session.scalars(
                sa.select(tables["drive"].c.id).where(
                    tables["drive"].c.vehicle_id == source, tables["drive"].c.label.like("copy %")
                )
            )
        )
        template = session.scalar(
            sa.select(tables["drive"].c.id)
            .where(tables["drive"].c.vehicle_id == source)
            .order_by(tables["drive"].c.id.desc())
            .limit(1)
        )
    for _ in range(n):
        with db.write_session() as session:
            v = {k: val for k, val in vehicle.items() if k != "id"} | {
                "name": f"scale {secrets.token_hex(4)}"
            }
            vid = _insert(session, tables["vehicle"], v)
            c = {k: val for k, val in calibration.items() if k != "id"} | {"vehicle_id": vid}
            cid = _insert(session, tables["calibration"], c)
            session.execute(
                tables["calibration_activation"]
                .insert()
                .values(vehicle_id=vid, calibration_id=cid, activated_at=datetime.now())
            )
        assert template is not None  # the source vehicle has its drives
        _copy_drives(db, template, vid, len(drive_ids) + 1, start_index=1)


def _wait_judged(
    api: httpx.Client,
    db: Database,
    vehicle_id: int,
    drives: int,
    remind: bool = False,
    *,
    table: str = "drive_judgement",
) -> None:
    """Until the worker has stored the vehicle's judgement of `drives` drives (a status view
    asks it to): its chain, or (`table="single_judgement"`) each drive's own."""
    deadline = time.monotonic() + 3600
    while True:
        api.get(f"/api/vehicles/{vehicle_id}/status")
        with db.read_session() as session:
            stored = session.scalar(
                sa.text(f"SELECT count(*) FROM {table} WHERE vehicle_id = :v"),
                {"v": vehicle_id},
            )
        if stored >= drives:
            return
        if time.monotonic() > deadline:
            raise TimeoutError(f"vehicle {vehicle_id}: {stored} of {drives} drives judged")
        time.sleep(1.0 if remind else 0.5)


def _wait_fleet_judged(api: httpx.Client, db: Database, drives: int) -> None:
    """Until every vehicle's judgement is stored (one status view each asks for it)."""
    vehicles = api.get("/api/vehicles", params={"limit": 1000}).json()
    for vehicle in vehicles:
        api.get(f"/api/vehicles/{vehicle['id']}/status")
    deadline = time.monotonic() + 3600
    while True:
        with db.read_session() as session:
            stored = session.scalar(sa.text("SELECT count(*) FROM drive_judgement"))
        if stored >= drives:
            return
        if time.monotonic() > deadline:
            raise TimeoutError(f"{stored} of {drives} drives judged")
        time.sleep(1.0)
        for vehicle in vehicles:  # a reminder per vehicle, throttled by the server
            api.get(f"/api/vehicles/{vehicle['id']}/status")


def _insert(session, table: sa.Table, values: dict) -> int:
    """Insert one row; its new id."""
    result = cast(CursorResult, session.execute(table.insert().values(**values)))
    key = result.inserted_primary_key
    assert key is not None  # an INSERT of one row
    return int(key[0])


def _timed(call) -> float:
    started = time.perf_counter()
    result = call()
    seconds = time.perf_counter() - started
    if isinstance(result, httpx.Response):
        assert result.status_code == 200, result.text[:300]
    return seconds


if __name__ == "__main__":
    raise SystemExit(main())
