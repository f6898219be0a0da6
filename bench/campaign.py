"""A campaign's outcomes and operating curve at a real campaign's size, on a running server.

    python -m bench.campaign [--hours 100] [--small-hours 10] [--drive-minutes 60]
                             [--repeats 5] [--output docs/campaign.md]

One calibrated vehicle and one simulated drive of `--drive-minutes`, processed for real, then
copied in the database (bench.scale's copies: new ids, the same stored results) until the
vehicle holds `--hours` drive-hours; every copy has its readings before and after, and every
fourth a pressure event, so each has a truth. The worker stores every drive's judgement
before timing. Then two campaigns, of `--small-hours` and of `--hours`, and per campaign the
median of `--repeats` requests of `GET /api/campaigns/{id}/outcomes` and of
`GET /api/campaigns/{id}/operating-curve` (25 settings), against `GET /api/campaigns/{id}`
in the same run as the baseline. Issue 23's goals: outcomes <= 2 s and the curve <= 15 s at
100 drive-hours.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

import httpx
import sqlalchemy as sa

from app.core.config import Settings
from app.core.db import Database
from app.pipeline._report import emit
from bench.localserver import local_server, wait_idle
from bench.scale import _calibrated_vehicle, _copy_drives, _timed, _wait_judged

NOMINAL_KPA = 220.0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.campaign", description=__doc__)
    parser.add_argument("--hours", type=float, default=100.0)
    parser.add_argument("--small-hours", type=float, default=10.0)
    parser.add_argument("--drive-minutes", type=float, default=60.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--output")
    args = parser.parse_args(argv)
    drives = max(2, round(args.hours * 60 / args.drive_minutes))
    small = max(1, round(args.small_hours * 60 / args.drive_minutes))
    with tempfile.TemporaryDirectory(prefix="tpms-campaign-") as tmp:
        data_dir = Path(tmp) / "data"
        with local_server(data_dir) as served, served.client(timeout=900) as api:
            db = Database.from_settings(Settings(data_dir=data_dir))
            try:
                vehicle_id, template = _calibrated_vehicle(api, data_dir, args.drive_minutes)
                _copy_drives(db, template, vehicle_id, drives - 1, start_index=1)
                ids = _with_truth(api, db, vehicle_id)
                _wait_judged(api, db, vehicle_id, len(ids), True, table="single_judgement")
                wait_idle(int((data_dir / "server.pid").read_text()))  # the change scans too
            finally:
                db.dispose()
            rows = []
            for hours, n in ((args.small_hours, small), (args.hours, drives)):
                made = api.post("/api/campaigns", json={"name": f"bench {n}"}).json()
                for start in range(0, n, 1000):
                    chunk = ids[start : min(n, start + 1000)]
                    api.post(f"/api/campaigns/{made['id']}/drives", json={"drive_ids": chunk})
                url = f"/api/campaigns/{made['id']}"
                api.get(f"{url}/outcomes")  # the first: imports, caches
                rows.append(
                    (
                        hours,
                        n,
                        _median(api, url, args.repeats),
                        _median(api, f"{url}/outcomes", args.repeats),
                        _median(api, f"{url}/operating-curve", max(1, args.repeats // 2)),
                    )
                )
    lines = [
        "# A campaign's outcomes and operating curve at size",
        "",
        f"`python -m bench.campaign --hours {args.hours:g} --small-hours {args.small_hours:g} "
        f"--drive-minutes {args.drive_minutes:g} --repeats {args.repeats}` on this 2-core "
        f"machine, {datetime.now():%Y-%m-%d}: campaigns of {args.drive_minutes:g}-min drives "
        "of one calibrated vehicle, each with a truth, their judgements stored. Medians of "
        f"{args.repeats} requests (the curve: {max(1, args.repeats // 2)}); the baseline is "
        "`GET /api/campaigns/{id}` in the same run.",
        "",
        "| drive-hours | drives | baseline, s | outcomes, s | x baseline | operating curve "
        "(25 settings), s |",
        "|---|---|---|---|---|---|",
    ]
    for hours, n, base, outcomes, curve in rows:
        lines.append(
            f"| {hours:g} | {n} | {base:.3f} | {outcomes:.2f} | {outcomes / base:.0f} | "
            f"{curve:.1f} |"
        )
    (_, _, _, small_out, small_curve), (_, _, _, big_out, big_curve) = rows
    lines += [
        "",
        f"From {args.small_hours:g} to {args.hours:g} drive-hours the outcomes take "
        f"{big_out / small_out:.1f} x as long and the curve {big_curve / small_curve:.1f} x: "
        "both read every drive's speed profile (the curve every wheel's track too) and judge "
        "it, so they grow with the campaign, as they must; the goals are 2 s and 15 s at 100 "
        "drive-hours.",
    ]
    emit("\n".join(lines) + "\n", args.output)
    return 0


def _with_truth(api: httpx.Client, db: Database, vehicle_id: int) -> list[int]:
    """Every drive of the vehicle but its calibration drive, measured at nominal before and
    after; every fourth with a pressure event at its middle (a loss the data do not have: its
    outcome is a miss, which costs the same to find)."""
    drives = api.get("/api/drives", params={"vehicle_id": vehicle_id, "limit": 1000}).json()
    ids = [d["id"] for d in drives][1:]
    pressures = {w: {"before": NOMINAL_KPA, "after": NOMINAL_KPA} for w in ("FL", "FR", "RL", "RR")}
    meta = sa.MetaData()
    drive = sa.Table("drive", meta, autoload_with=db.write_engine)
    with db.write_session() as session:
        session.execute(drive.update().where(drive.c.id.in_(ids)).values(pressures_kpa=pressures))
    for k, drive_id in enumerate(ids):
        if k % 4 == 0:
            duration = drives[k + 1]["duration_s"] or 60.0
            made = api.post(
                f"/api/drives/{drive_id}/markers",
                json={"t_s": duration / 2, "kind": "pressure", "wheel": "RL", "pressure_kpa": 170},
            )
            assert made.status_code == 201, made.text
    return ids


def _median(api: httpx.Client, path: str, repeats: int) -> float:
    return statistics.median(_timed(lambda: api.get(path)) for _ in range(repeats))


if __name__ == "__main__":
    raise SystemExit(main())
