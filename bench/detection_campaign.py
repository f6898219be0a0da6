"""bench.detection's drives once more, through the product: uploaded to a running server,
their truth noted as a test engineer would, put in a campaign, and judged by
`GET /api/campaigns/{id}/outcomes`. Each wheel's class and detection time is compared with the
direct computation's (bench.detection's `Run`), which knows the truth from the simulator.

The direct classes are bench.detection's own reading of a run, not the campaign code's:
a lossy wheel warned from its loss's start on is a hit, before it a false warning, never a
miss (or a wrong wheel where another, nominal wheel was warned); a nominal wheel warned is a
false warning (or a wrong wheel where a lossy one was missed), else a correct silence. The two
paths share the pipeline and the detector, and nothing else: the API's go through the file
parser, the worker, the stored tracks and judgement, the markers and the campaign's rules.

The truth the engineer notes: every wheel's pressure measured before and after the drive
(nominal 220 kPa times the simulator's pressure fraction), and for a loss during the drive
(the puncture, the slow leak) two pressure events, at its start and at its end; the
simulator's loss is linear between them, as the truth's rule says. The campaign's loss
threshold is 5 %, below the smallest simulated loss (10 %), so that no loss sits on it.
"""

from __future__ import annotations

import io
import statistics
import tempfile
import time
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import httpx
import pyarrow as pa
import pyarrow.parquet as pq

from app.pipeline.scenarios import CALIBRATION, VEHICLES, Scenario, drive_scenario
from app.pipeline.simulate import simulate_drive

NOMINAL_KPA = 220.0
LOSS_THRESHOLD_PCT = 5.0
# A warning's time is a resonance estimate's; the two paths' clocks start at the wheel's and
# at the drive's first tooth event, a tooth apart (< 10 ms at any speed driven here).
SAME_TIME_S = 0.05
UPLOADS_AT_ONCE = 2


@dataclass(frozen=True)
class Case:
    """One simulated drive of bench.detection: what to upload and what its truth is."""

    key: str  # "V70 | 20 % in one tire | 100"
    v_index: int
    scenario: Scenario
    seed: int


def parquet_of(case: Case) -> bytes:
    """The drive's counters as a logger writes them (the same simulation as the direct run:
    the same scenario and seed)."""
    vehicle = VEHICLES[case.v_index]
    sim = simulate_drive(drive_scenario(vehicle, case.scenario, case.seed), seed=case.seed)
    names, counters = sim.logging_order("counter")
    buffer = io.BytesIO()
    pq.write_table(pa.table({"wheel": names, "counter": counters}), buffer)
    return buffer.getvalue()


def truth_of(scenario: Scenario) -> tuple[dict, list[dict]]:
    """The gauge readings before and after, and the pressure events of a loss during the
    drive (its start and its end)."""
    pressures, events = {}, []
    for wheel in ("FL", "FR", "RL", "RR"):
        loss = scenario.losses.get(wheel, 0.0)
        during = scenario.loss_s is not None and loss > 0
        before = NOMINAL_KPA if during else NOMINAL_KPA * (1 - loss)
        after = NOMINAL_KPA * (1 - loss)
        pressures[wheel] = {"before": round(before, 3), "after": round(after, 3)}
        if during:
            start_s, end_s = scenario.loss_s  # type: ignore[misc]
            for t_s, kpa in ((start_s, before), (end_s, after)):
                events.append({"t_s": t_s, "kind": "pressure", "wheel": wheel, "pressure_kpa": kpa})
    return pressures, events


def direct_classes(run) -> dict[str, tuple[str, float | None]]:
    """bench.detection's run read as outcome classes, with each hit's detection time (s of
    the log from the loss's start)."""
    lossy = set(run.expected)
    missed = [w for w in lossy if w not in run.warned]
    nominal_warned = [w for w in run.warned if w not in lossy]
    read: dict[str, tuple[str, float | None]] = {}
    for wheel in ("FL", "FR", "RL", "RR"):
        at = run.warned.get(wheel)
        if wheel in lossy:
            if at is None:
                read[wheel] = ("wrong_wheel" if nominal_warned else "miss", None)
            elif at < run.loss_start_s:
                read[wheel] = ("false_warning", None)
            else:
                read[wheel] = ("hit", at - run.loss_start_s)
        elif at is None:
            read[wheel] = ("correct_silence", None)
        else:
            read[wheel] = ("wrong_wheel" if missed else "false_warning", None)
    return read


def run_through_campaign(cases: Sequence[Case], workers: int) -> dict[str, dict]:
    """Every case uploaded, noted and judged in one campaign on a fresh server; the outcome
    per case key: {wheel: (class, detection_time_s)}, and the wall time in `elapsed_s`."""
    from bench.localserver import local_server

    started = time.perf_counter()
    with (
        tempfile.TemporaryDirectory(prefix="tpms-detection-campaign-") as tmp,
        local_server(Path(tmp) / "data", workers=workers) as served,
        served.client(timeout=900) as api,
    ):
        vehicle_ids = [_calibrated(api, v) for v in range(len(VEHICLES))]
        campaign = api.post(
            "/api/campaigns",
            json={"name": "bench.detection", "loss_threshold_pct": LOSS_THRESHOLD_PCT},
        ).json()
        with ThreadPoolExecutor(UPLOADS_AT_ONCE) as pool:
            drive_of = dict(
                zip(
                    [c.key for c in cases],
                    pool.map(lambda c: _upload(api, vehicle_ids[c.v_index], c), cases),
                    strict=True,
                )
            )
        ids = list(drive_of.values())
        for at in range(0, len(ids), 1000):
            added = api.post(
                f"/api/campaigns/{campaign['id']}/drives", json={"drive_ids": ids[at : at + 1000]}
            )
            added.raise_for_status()
        for drive_id in ids:
            _wait_done(api, drive_id)
        outcomes = _outcomes_when_judged(api, campaign["id"], len(ids))
    by_drive = {d["drive_id"]: d["wheels"] for d in outcomes["drives"]}
    result: dict[str, dict] = {
        key: {wheel: (o["class"], o["detection_time_s"]) for wheel, o in by_drive[drive_id].items()}
        for key, drive_id in drive_of.items()
    }
    result["elapsed_s"] = time.perf_counter() - started  # type: ignore[assignment]
    return result


def _calibrated(api: httpx.Client, v_index: int) -> int:
    """bench.detection's vehicle: its ABS spec, calibrated from the same 5-minute drive."""
    vehicle = VEHICLES[v_index]
    made = api.post(
        "/api/vehicles",
        json={
            "name": vehicle.name,
            "teeth": vehicle.spec.teeth,
            "clock_period_s": vehicle.spec.clock_period_s,
            "counter_bits": vehicle.spec.counter_bits,
            "rolling_radius_m": vehicle.wheel_radius_m,
            "nominal_pressure_kpa": NOMINAL_KPA,
        },
    )
    made.raise_for_status()
    vehicle_id = made.json()["id"]
    calibration = Case("calibration", v_index, CALIBRATION, 1)
    drive_id = _send(api, vehicle_id, calibration)
    _wait_done(api, drive_id)
    record = api.post(f"/api/vehicles/{vehicle_id}/calibrations", json={"drive_ids": [drive_id]})
    record.raise_for_status()
    return vehicle_id


def _send(api: httpx.Client, vehicle_id: int, case: Case) -> int:
    sent = api.post(
        f"/api/vehicles/{vehicle_id}/drives",
        files={"file": (f"{case.seed}.parquet", parquet_of(case))},
        data={"label": case.key},
    )
    sent.raise_for_status()
    return int(sent.json()["id"])


def _upload(api: httpx.Client, vehicle_id: int, case: Case) -> int:
    drive_id = _send(api, vehicle_id, case)
    pressures, events = truth_of(case.scenario)
    api.patch(f"/api/drives/{drive_id}", json={"pressures_kpa": pressures}).raise_for_status()
    for event in events:
        api.post(f"/api/drives/{drive_id}/markers", json=event).raise_for_status()
    return drive_id


def _wait_done(api: httpx.Client, drive_id: int) -> None:
    deadline = time.monotonic() + 3600
    while (drive := api.get(f"/api/drives/{drive_id}").json())["status"] != "done":
        if drive["status"] == "failed" or time.monotonic() > deadline:
            raise RuntimeError(f"drive {drive_id}: {drive['status']} {drive.get('error')}")
        time.sleep(0.5)


def _outcomes_when_judged(api: httpx.Client, campaign_id: int, drives: int) -> dict:
    """The outcomes once every drive is judged (the worker stores each drive's judgement)."""
    deadline = time.monotonic() + 3600
    while True:
        outcomes = api.get(f"/api/campaigns/{campaign_id}/outcomes")
        outcomes.raise_for_status()
        body = outcomes.json()
        if len(body["drives"]) == drives or time.monotonic() > deadline:
            return body
        time.sleep(1.0)


def comparison(runs: Sequence, via_api: dict[str, dict]) -> tuple[list[str], int]:
    """The table of both paths per scenario, and how many wheels disagree."""
    keys = {f"{r.vehicle} | {r.scenario} | {r.seed}": r for r in runs}
    by_scenario: dict[str, list[tuple[dict, dict]]] = {}
    for key, run in keys.items():
        by_scenario.setdefault(run.scenario, []).append((direct_classes(run), via_api[key]))
    lines = [
        "| scenario | wheels | classes, direct | classes, through the campaign API | "
        "detection time, s: median direct / API | largest time difference, s | agree |",
        "|---|---|---|---|---|---|---|",
    ]
    disagreements = 0
    for scenario, pairs in by_scenario.items():
        direct_n: Counter[str] = Counter()
        api_n: Counter[str] = Counter()
        direct_t, api_t, gaps, agree, wheels = [], [], [], 0, 0
        for direct, through in pairs:
            for wheel, (cls, t_s) in direct.items():
                api_cls, api_s = through[wheel]
                wheels += 1
                direct_n[cls] += 1
                api_n[api_cls] += 1
                same_time = (t_s is None) == (api_s is None)
                if t_s is not None and api_s is not None:
                    direct_t.append(t_s)
                    api_t.append(api_s)
                    gaps.append(abs(t_s - api_s))
                    same_time = abs(t_s - api_s) <= SAME_TIME_S
                agree += cls == api_cls and same_time
        disagreements += wheels - agree

        def shown(counts: Counter) -> str:
            return ", ".join(f"{n} {c.replace('_', ' ')}" for c, n in sorted(counts.items()))

        median = (
            f"{statistics.median(direct_t):.2f} / {statistics.median(api_t):.2f}"
            if direct_t
            else "-"
        )
        lines.append(
            f"| {scenario} | {wheels} | {shown(direct_n)} | {shown(api_n)} | {median} | "
            f"{max(gaps):.3f} | {agree} / {wheels} |"
            if gaps
            else f"| {scenario} | {wheels} | {shown(direct_n)} | {shown(api_n)} | - | - | "
            f"{agree} / {wheels} |"
        )
    return lines, disagreements
