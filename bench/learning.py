"""Calibration without driver input, measured: issue 24's scenarios on a running server.

    python -m bench.learning [--output docs/learning.md]

Every scenario is a fresh simulated V70 (`app.pipeline.scenarios`), calibrated by hand from one
5-minute nominal drive, then driven on through the product (upload, worker, stored judgement,
change scan, learning) as its history goes: new tires, swapped tires, a low tire fitted with a
new set, a reset with a low tire, a reset followed by a slow leak. What each row reports comes
from the REST API only: the vehicle's changes, its status and learning, its calibration
records and each drive's own assessment.
"""

from __future__ import annotations

import argparse
import io
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from app.pipeline._report import emit
from app.pipeline.changes import SWAP_PATTERNS
from app.pipeline.scenarios import CALIBRATION, VEHICLES, Scenario, SimVehicle, drive_scenario
from app.pipeline.simulate import simulate_drive
from app.pipeline.vehicle import WHEELS
from bench.localserver import local_server

V70 = VEHICLES[0]
NOMINAL_KPA = 220.0
FIVE_MIN = Scenario("nominal", duration_s=300.0, speed_range_kmh=(50.0, 110.0))
DAY0 = datetime(2026, 11, 1, 8, 0)
NEW_SET = {"FL": 1.0, "FR": 0.8, "RL": 1.2, "RR": 0.9}  # a set of one type, ~1 Hz above


@dataclass
class History:
    """One vehicle on the server, and its drives so far."""

    api: httpx.Client
    vehicle_id: int
    drives: int = 0

    def drive(
        self, tires: SimVehicle, scenario: Scenario, seed: int, started: datetime | None = None
    ) -> int:
        sim = simulate_drive(drive_scenario(tires, scenario, seed), seed=seed)
        names, counters = sim.logging_order("counter")
        buffer = io.BytesIO()
        pq.write_table(pa.table({"wheel": names, "counter": counters}), buffer)
        self.drives += 1
        started = started or DAY0 + timedelta(days=self.drives)
        sent = self.api.post(
            f"/api/vehicles/{self.vehicle_id}/drives",
            files={"file": (f"{seed}.parquet", buffer.getvalue())},
            data={"started_at": started.isoformat()},
        )
        sent.raise_for_status()
        drive_id = sent.json()["id"]
        while (body := self.api.get(f"/api/drives/{drive_id}").json())["status"] != "done":
            if body["status"] == "failed":
                raise RuntimeError(body["error"])
            time.sleep(0.3)
        self.settle()
        return drive_id

    def reset(self, since: datetime | None = None) -> None:
        """The reset button, pressed after the last drive (its drives are dated), or `since`."""
        since = since or DAY0 + timedelta(days=self.drives, hours=12)
        self.api.post(
            f"/api/vehicles/{self.vehicle_id}/reset", json={"since": since.isoformat()}
        ).raise_for_status()
        self.settle()

    def settle(self) -> None:
        """Until the worker has judged, scanned and learned after the last drive."""
        deadline = time.monotonic() + 120
        last = None
        while time.monotonic() < deadline:
            status = self.status()
            now = (status["rejudging_drives"], status["calibration_id"], status["learning"])
            if not status["rejudging_drives"] and now == last:
                return
            last = now
            time.sleep(1.0)

    def status(self) -> dict:
        return self.api.get(f"/api/vehicles/{self.vehicle_id}/status").json()

    def changes(self) -> list[dict]:
        return self.api.get(f"/api/vehicles/{self.vehicle_id}/changes").json()

    def records(self) -> list[dict]:
        return self.api.get(f"/api/vehicles/{self.vehicle_id}/calibrations").json()

    def warned(self, drive_id: int) -> dict[str, float | None]:
        """Each warned wheel of the drive judged on its own, with its warning time (s)."""
        verdict = self.api.get(f"/api/drives/{drive_id}/assessment").json()
        return {
            w: v["warning_at_s"] for w, v in verdict["wheels"].items() if v["status"] == "warning"
        }


def new_history(api: httpx.Client, name: str, car: SimVehicle = V70) -> History:
    spec = car.spec
    made = api.post(
        "/api/vehicles",
        json={
            "name": name,
            "teeth": spec.teeth,
            "clock_period_s": spec.clock_period_s,
            "counter_bits": spec.counter_bits,
            "rolling_radius_m": car.wheel_radius_m,
            "nominal_pressure_kpa": NOMINAL_KPA,
        },
    )
    made.raise_for_status()
    history = History(api, made.json()["id"])
    calibration = history.drive(car, CALIBRATION, 1, DAY0)
    api.post(
        f"/api/vehicles/{history.vehicle_id}/calibrations", json={"drive_ids": [calibration]}
    ).raise_for_status()
    return history


def new_tires(
    api: httpx.Client,
    label: str = "new set, 0.8-1.2 Hz above the old",
    tires: SimVehicle | None = None,
    first_seed: int = 10,
) -> list[str]:
    tires = tires or V70.with_tires(shifts_hz=NEW_SET)
    h = new_history(api, label)
    false_warnings, driven_min, learned = 0, 0.0, None
    for seed in range(first_seed, first_seed + 4):
        drive_id = h.drive(tires, FIVE_MIN, seed)
        driven_min += FIVE_MIN.duration_s / 60
        false_warnings += len(h.warned(drive_id))
        auto = [r for r in h.records() if r["source"] == "auto" and r["active"]]
        if auto:
            learned = driven_min
            break
    return [
        label,
        ", ".join(sorted({c["kind"] for c in h.changes()})) or "none",
        "-" if learned is None else f"{learned:.0f} min (goal <= 10)",
        str(false_warnings),
        _loss_after(h, tires),
    ]


def _loss_after(h: History, tires: SimVehicle) -> str:
    """A 20 % loss of RL 60 s into the next drive: how soon it is warned."""
    loss = Scenario("RL 20 % at 60 s", {"RL": 0.2}, duration_s=300.0, loss_s=(60.0, 70.0))
    warned = h.warned(h.drive(tires, loss, 20))
    at = warned.get("RL")
    lost = "-" if at is None else f"{at - 60.0:.0f} s"
    return (
        f"RL 20 % after it: warned {lost} after the loss (goal <= 60 s); "
        f"other wheels warned: {sorted(set(warned) - {'RL'}) or 'none'}"
    )


def lower_other_compound(api: httpx.Client) -> list[str]:
    """A set 0.9-1.4 Hz lower and damped 40 % more: four tires ~10 % low look alike in
    resonance, so the damping's finding waits for an engineer, and the calibration warns."""
    label = "new set 0.9-1.4 Hz lower, damped 40 % more"
    h = new_history(api, label)
    tires = V70.with_tires(shifts_hz=LOWER_SET, damping_per_s=14.0)
    first = h.drive(tires, FIVE_MIN, 16)
    proposed = [c for c in h.changes() if c["kind"] == "new_tires" and c["status"] == "proposed"]
    warned = sorted(h.warned(first))
    driven_min, learned = 5.0, None
    if proposed:
        h.api.post(
            f"/api/vehicles/{h.vehicle_id}/changes/{proposed[0]['id']}/apply"
        ).raise_for_status()
        h.settle()
        for seed in range(17, 20):
            if any(r["source"] == "auto" and r["active"] for r in h.records()):
                learned = driven_min
                break
            h.drive(tires, FIVE_MIN, seed)
            driven_min += FIVE_MIN.duration_s / 60
        else:
            if any(r["source"] == "auto" and r["active"] for r in h.records()):
                learned = driven_min
    return [
        label,
        f"new_tires proposed ({proposed[0]['evidence']['bandwidth_change']:+.0%} damping)"
        if proposed
        else "not proposed",
        "-" if learned is None else f"{learned:.0f} min, applied after the first drive",
        "-",
        f"before it was applied, warned as a loss on all four: {', '.join(warned) or 'none'}; "
        + _loss_after(h, tires),
    ]


def swapped(api: httpx.Client, name: str) -> list[str]:
    pattern = SWAP_PATTERNS[name]
    h = new_history(api, name)
    tires = V70.with_tires(came_from=pattern)
    drive_id = h.drive(tires, FIVE_MIN, 30 + len(name))
    proposals = [c for c in h.changes() if c["kind"] == "swap"]
    found = proposals[0]["name"] if proposals else "not proposed"
    right = bool(proposals) and proposals[0]["permutation"] == pattern
    spread = max(abs(V70.nominal_hz[w] - V70.nominal_hz[pattern[w]]) for w in WHEELS)
    false_warnings = len(h.warned(drive_id))
    if proposals:
        h.api.post(
            f"/api/vehicles/{h.vehicle_id}/changes/{proposals[0]['id']}/apply"
        ).raise_for_status()
        h.settle()
    after = h.drive(tires, FIVE_MIN, 40 + len(name))
    status = h.status()
    record = next(r for r in h.records() if r["active"])
    return [
        f"{name} ({spread:.1f} Hz apart at most)",
        found + (" (right)" if right else ""),
        "5 min (one drive)" if proposals else "-",
        str(false_warnings),
        f"{'applied; ' if proposals else ''}the next drive, judged against the {record['source']} "
        f"record: {len(h.warned(after))} warning(s), vehicle {status['status']}",
    ]


def reinflated(api: httpx.Client) -> list[str]:
    h = new_history(api, "re-inflated")
    low = h.drive(V70.with_tires(shifts_hz={"RL": -2.0}), FIVE_MIN, 70)
    warned = "RL" in h.warned(low)
    h.drive(V70, FIVE_MIN, 71)
    status = h.status()
    records = h.records()
    ended = status["wheels"]["RL"]["status"] != "warning"
    return [
        "RL warned at 80 %, then re-inflated",
        ", ".join(sorted({c["kind"] for c in h.changes()})) or "none",
        f"{len(records)} record(s): {'nothing relearned' if len(records) == 1 else 'relearned'}",
        "-",
        f"RL warned first: {warned}; after one 5-min drive at nominal the warning "
        f"{'ended' if ended else 'stays'} (goal: within 5 min), vehicle {status['status']}",
    ]


def new_set_one_low(api: httpx.Client) -> list[str]:
    h = new_history(api, "new set, one at 80 %")
    tires = V70.with_tires(shifts_hz=NEW_SET | {"RL": NEW_SET["RL"] - 2.0})
    warned_after = None
    for k, seed in enumerate(range(40, 43)):
        drive_id = h.drive(tires, FIVE_MIN, seed)
        if warned_after is None and "RL" in h.warned(drive_id):
            warned_after = (k + 1) * 5
    status = h.status()
    learned = any(r["source"] == "auto" for r in h.records())
    refusal = (status["learning"] or {}).get("refusal") or "-"
    return [
        "new set with RL fitted at 80 %",
        ", ".join(sorted({c["kind"] for c in h.changes()})) or "none",
        "learned (wrong!)" if learned else "never learned",
        "-",
        f"RL warned by the end of drive {warned_after // 5 if warned_after else '-'} "
        f"(goal: within 5 min); refusal: {refusal[:90]}",
    ]


def reset_one_low(api: httpx.Client) -> list[str]:
    h = new_history(api, "reset with RL at 80 %")
    h.reset()
    low = V70.with_tires(shifts_hz={"RL": -2.0})
    first = h.drive(low, FIVE_MIN, 50)
    h.drive(low, FIVE_MIN, 51)
    learned = any(r["source"] == "auto" for r in h.records())
    refusal = (h.status()["learning"] or {}).get("refusal") or "-"
    return [
        "reset pressed with RL at 80 %",
        ", ".join(sorted({c["kind"] for c in h.changes()})) or "none",
        "learned (wrong!)" if learned else "never learned",
        "-",
        f"RL warned on the first drive: {'RL' in h.warned(first)}; refusal: {refusal[:90]}",
    ]


def reset_then_leak(api: httpx.Client) -> list[str]:
    h = new_history(api, "reset, then a slow leak")
    h.reset()
    h.drive(V70, Scenario("nominal", duration_s=200.0), 60)
    leak = Scenario("RR leak", {"RR": 0.4}, duration_s=1500.0, loss_s=(60.0, 1260.0))
    drive_id = h.drive(V70, leak, 61)
    learned = [r for r in h.records() if r["source"] == "auto"]
    warned = h.warned(drive_id)
    at_s = warned.get("RR")
    start_s, end_s = leak.loss_s or (0.0, 0.0)
    lost_pct = (
        None if at_s is None else 40.0 * min(1.0, max(0.0, at_s - start_s) / (end_s - start_s))
    )
    return [
        "reset, then RR leaks 100 -> 60 % over 20 min during learning",
        ", ".join(sorted({c["kind"] for c in h.changes()})) or "none",
        f"learned from {learned[0]['drive_ids']}" if learned else "never learned",
        "-",
        "RR not warned"
        if at_s is None
        else f"RR warned {at_s:.0f} s into the drive, {lost_pct:.0f} % lost (goal: before 20 %); "
        "wheel against wheel over each 2 minutes of driving (the mean so far: 28 %)",
    ]


# Issue 24's long run: 3 vehicles over 8 weeks of autumn, 5-minute drives every ~17 h (20 h of
# driving in all), the common mode -1.0 Hz by the end plus each day's ±0.3 Hz, and what a test
# fleet goes through meanwhile. Each event: (day, what, the tires from then on).
SEASON_DAYS = 56.0
SEASON_HZ = -1.0
LOWER_SET = {"FL": -1.2, "FR": -0.9, "RL": -1.4, "RR": -1.0}
HIGHER_SET = {"FL": 1.3, "FR": 1.0, "RL": 1.5, "RR": 1.1}
V40 = VEHICLES[1]
V70_B = V70.with_tires(shifts_hz={"FL": -0.4, "FR": -0.3, "RL": -0.6, "RR": -0.2})


def fleet_season(
    api: httpx.Client, hours: float, *, press_reset: bool = True
) -> tuple[list[list[str]], dict[str, Any]]:
    """Every drive judged as the product judges it; a false warning is any wheel a drive's own
    assessment or its vehicle's status warns (no tire is ever low here). A proposed swap is
    applied, as the engineer's click would."""
    cars: dict[str, tuple[SimVehicle, list[tuple[float, str, dict[str, float] | None]]]] = {
        "V70": (
            V70,
            [(14.0, "new tires, 0.9-1.4 Hz lower", LOWER_SET), (35.0, "FR and RL swapped", None)],
        ),
        "V40": (
            V40,
            [
                (20.0, "new tires, 1.0-1.5 Hz higher", HIGHER_SET),
                (45.0, "new tires, 0.9-1.4 Hz lower", LOWER_SET),
            ],
        ),
        "V70 #2": (V70_B, [(28.0, "front and rear swapped", None)]),
    }
    per_car = hours * 3600 / 300 / len(cars)  # 5-minute drives
    rng = np.random.default_rng(24)
    rows: list[list[str]] = []
    totals: dict[str, Any] = {"drives": 0, "hours": 0.0, "false": 0, "seasonal": []}
    for c, (name, (car, events)) in enumerate(cars.items()):
        h = new_history(api, f"season {name}", car)
        tires, pending = car, list(events)
        n = int(np.ceil(per_car))
        found: list[str] = []
        false_drives: list[str] = []
        for k in range(n):
            day = (k + 1) * SEASON_DAYS / n
            while pending and pending[0][0] <= day:
                _, what, shifts = pending.pop(0)
                tires = (
                    tires.with_tires(came_from=SWAP_PATTERNS[what])
                    if shifts is None
                    else tires.with_tires(shifts_hz=shifts)
                )
                if press_reset and shifts is not None and max(shifts.values()) < 0:
                    # A set lower on all four reads as all four losing air, which must warn
                    # (the diffusion test): the workshop presses reset, as in a car.
                    h.reset(DAY0 + timedelta(days=day, minutes=-1))
            drift = SEASON_HZ * day / SEASON_DAYS + float(rng.uniform(-0.3, 0.3))
            scenario = replace(FIVE_MIN, name=f"day {day:.1f}", drift_hz=drift)
            drive_id = h.drive(tires, scenario, 1000 * (c + 1) + k, DAY0 + timedelta(days=day))
            for change in h.changes():
                label = (  # a reset is pressed between drives: it belongs to none
                    f"reset from {change['evidence']['since'][:10]}"
                    if change["drive_id"] is None
                    else f"{change['kind']} on drive {change['drive_id']}"
                )
                if label not in found:
                    found.append(label)
                if change["kind"] == "swap" and change["status"] == "proposed":
                    api.post(
                        f"/api/vehicles/{h.vehicle_id}/changes/{change['id']}/apply"
                    ).raise_for_status()
                    h.settle()
            status = h.status()
            warned = set(h.warned(drive_id)) | {
                w for w, v in status["wheels"].items() if v["status"] == "warning"
            }
            if warned:
                false_drives.append(f"day {day:.0f}: {', '.join(sorted(warned))}")
        status = h.status()
        records = h.records()
        totals["drives"] += n
        totals["hours"] += n * FIVE_MIN.duration_s / 3600
        totals["false"] += len(false_drives)
        totals["seasonal"].append(status.get("seasonal_hz", 0.0))
        rows.append(
            [
                name,
                f"{n} ({n * FIVE_MIN.duration_s / 3600:.1f} h)",
                "; ".join(f"day {d:.0f}: {w}" for d, w, _ in events),
                "; ".join(found) or "none",
                f"{len(records)} ({', '.join(r['source'] for r in reversed(records))})",
                f"{status.get('seasonal_hz', 0.0):+.2f} Hz",
                str(len(false_drives))
                + (f" ({'; '.join(false_drives[:4])})" if false_drives else ""),
            ]
        )
    return rows, totals


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.learning", description=__doc__)
    parser.add_argument("--output")
    parser.add_argument("--fleet-hours", type=float, default=20.0, help="the long run's driving")
    parser.add_argument("--only-fleet", action="store_true", help="the long run alone")
    parser.add_argument(
        "--no-reset", action="store_true", help="nobody presses reset after a lower set"
    )
    args = parser.parse_args(argv)
    started = time.perf_counter()
    with (
        tempfile.TemporaryDirectory(prefix="tpms-learning-") as tmp,
        local_server(Path(tmp) / "data") as served,
        served.client(timeout=300) as api,
    ):
        rows = []
        if not args.only_fleet:
            rows = [
                new_tires(api),
                new_tires(
                    api,
                    "new set of another compound: resonances held, damped 30 % less",
                    V70.with_tires(damping_per_s=7.0),
                    first_seed=12,
                ),
                lower_other_compound(api),
            ]
            rows += [
                swapped(api, n)
                for n in (
                    "FR and RL swapped",
                    "front and rear swapped",
                    "left and right swapped",
                    "FL and RR swapped",
                )
            ]
            rows += [
                reinflated(api),
                new_set_one_low(api),
                reset_one_low(api),
                reset_then_leak(api),
            ]
        scenarios_s = time.perf_counter() - started
        fleet_rows, totals = fleet_season(api, args.fleet_hours, press_reset=not args.no_reset)
    elapsed = time.perf_counter() - started
    fleet = [
        "## 20 hours of a test fleet's autumn"
        if not args.only_fleet
        else "# A test fleet's autumn",
        "",
        f"`python -m bench.learning{' --only-fleet' if args.only_fleet else ''}"
        f"{'' if args.fleet_hours == 20 else f' --fleet-hours {args.fleet_hours:g}'}`: "
        f"{totals['drives']} drives, {totals['hours']:.1f} h of driving, on 3 vehicles over "
        f"{SEASON_DAYS:.0f} days ({elapsed - scenarios_s:.0f} s): every tire at nominal pressure, "
        f"the common mode drifting {SEASON_HZ:+.1f} Hz by the last day (the season) plus a "
        "uniform ±0.3 Hz each drive (the day), while the fleet has its tires changed three "
        "times and swapped twice. A false warning is a drive whose own assessment, or whose "
        "vehicle's status after it, warns any wheel. Proposed swaps are applied as they appear; "
        + (
            "nobody presses reset."
            if args.no_reset
            else "after a set lower on all four the workshop presses reset (without it, such a "
            "set reads as all four tires losing air, and warns: `--no-reset`)."
        ),
        "",
        f"**False warnings: {totals['false']}** (goal 0).",
        "",
        "| vehicle | drives | what happened | changes found | records (oldest first) "
        "| seasonal allowance at the end | drives with a false warning |",
        "|---|---|---|---|---|---|---|",
        *(f"| {' | '.join(row)} |" for row in fleet_rows),
        "",
        "The allowance at the end is the last record's: a record learned after new tires "
        "starts its own, with the season in its nominals.",
        "",
    ]
    if args.only_fleet:
        emit("\n".join(fleet), args.output)
        return 0
    lines = [
        "# Calibration without driver input",
        "",
        "`python -m bench.learning`: issue 24's scenarios on a running server, "
        f"{scenarios_s:.0f} s. "
        "Each is a fresh simulated V70 (nominals FL 45.2, FR 44.9, RL 45.5, RR 45.0 Hz) "
        "calibrated from one 5-minute nominal drive, then 5-minute drives (50-110 km/h) as "
        "its history goes; every figure is read from the REST API.",
        "",
        "| scenario | changes found | learned / proposed after | false warnings | and then |",
        "|---|---|---|---|---|",
        *(f"| {' | '.join(row)} |" for row in rows),
        "",
        "A swap of tires whose nominals differ by less than the day-to-day scatter of one wheel "
        "against the others (0.08 Hz a drive) cannot be seen, and cannot warn either: "
        "FL and RR are 0.2 Hz apart on this car.",
        "",
        *fleet,
    ]
    emit("\n".join(lines), args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
