"""The reproduction and benchmark commands run end to end (tiny sizes; real processes)."""

import subprocess
import sys

import numpy as np
import pytest

from app.pipeline.resonance import ar2_downsampled_hz, estimate_resonance
from app.pipeline.simulate import M1, simulate_ar_model

# Each test runs a command in a process of its own: seconds, not milliseconds.
pytestmark = pytest.mark.slow


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", *args], capture_output=True, text=True, timeout=600, check=True
    ).stdout


def test_reproduce_prints_every_table(tmp_path):
    out_file = tmp_path / "repro.md"
    out = run("app.pipeline.reproduce", "--realizations", "3", "--output", str(out_file))
    for heading in (
        "Table 3.1",
        "Tables 4.1-4.4",
        "Figures 4.5, 4.6, 4.8",
        "Figure 4.4",
        "Simulated drives",
    ):
        assert heading in out, heading
    assert out_file.read_text() == out
    # The printed numbers are the estimators' on the realisations the report names: the same
    # three M1 records (seeds [1, i]) through the public functions give them to the digit.
    records = [simulate_ar_model(M1, n_samples=8192, lambda_v=20.0, seed=[1, i]) for i in range(3)]
    for method, estimate in (
        ("ar2_downsampled", lambda y: ar2_downsampled_hz(y, fs_hz=240.0)),
        ("auto", lambda y: estimate_resonance(y, fs_hz=240.0, method="auto")),
    ):
        row = [line for line in out.splitlines() if line.startswith(f"| {method} |")]
        assert row, out
        cells = [c.strip() for c in row[0].split("|")]
        assert cells[3] == "M1", row[0]
        expected = np.mean([estimate(y) for y in records])
        assert cells[5] == f"{expected:.3f}", (method, row[0], expected)


def test_bench_reports_rate_ratio_and_memory():
    out = run("bench.pipeline", "--minutes", "1", "--loop-minutes", "0.3", "--repeats", "1")
    rows = {}
    for line in out.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if line.startswith("| `process_wheel`") or line.startswith("| per-event"):
            events, seconds, rate = int(cells[1].replace(",", "")), cells[2], cells[3]
            rows[cells[0]] = (events, float(seconds.rstrip(" s")), float(rate.rstrip(" M")) * 1e6)
    assert len(rows) == 2, out
    (vec_events, _, vec_rate), (loop_events, _, loop_rate) = rows.values()
    # A minute at 40-130 km/h, 48 teeth, 1.95 m circumference: 48 x (11.1-36.1 m/s) / 1.95 m
    # = 273-889 tooth events per second, 16.4k-53.3k in the minute.
    assert 16_400 < vec_events < 53_300 and 0 < loop_events <= vec_events, rows
    ratio = int(out.split("Speed-up: **")[1].split("x")[0])
    assert ratio == round(vec_rate / loop_rate) or abs(ratio - vec_rate / loop_rate) < 1, (
        f"speed-up {ratio} vs rates {vec_rate:.3g} / {loop_rate:.3g}"
    )
    per_event = int(out.split("MiB, **")[1].split(" bytes")[0])
    assert 0 < per_event < 1000, f"{per_event} bytes per event"
    stages = [line for line in out.splitlines() if line.startswith("| ") and " ms | " in line]
    assert [row.split("(")[1].split(")")[0] for row in stages] == [
        "events.py",
        "tooth_errors.py",
        "interpolation.py",
        "tracking.py",
    ], out
    assert all(float(row.split("|")[2].split()[0]) > 0 for row in stages), stages


def test_detection_benchmark_finds_every_loss_and_raises_no_false_alarm(tmp_path):
    out_file = tmp_path / "detection.md"
    out = run(
        "bench.detection",
        "--seeds",
        "1",
        "--nominal-drives",
        "1",
        "--no-service",
        "--output",
        str(out_file),
    )
    assert out_file.read_text() == out
    rows = [line.split("|") for line in out.splitlines() if line.startswith("| ")]
    losses = [r for r in rows if "%" in r[2] and r[1].strip() != "scenario"]
    assert len(losses) == 10, out
    for row in losses:
        assert row[6].strip() == "2 / 2", f"exactly the right wheels on both vehicles: {row}"
        assert float(row[7]) == 0.0, row
    nominal = next(r for r in rows if "all nominal" in r[1])
    assert nominal[4].strip() == "0", f"no false warning: {nominal}"


def test_damping_benchmark_tells_another_compound_from_the_calibrated_set():
    from bench.damping import CASES, _one

    same = _one((0, 0, 31, *CASES[0][1:]))[3]
    other = _one((0, 2, 31, *CASES[2][1:]))[3]
    assert same["kind"] is None and abs(same["change"]) < 0.1, same
    assert max(abs(m) for m in same["wheel_moves"]) < 0.12, same
    assert other["kind"] == "new_tires" and not other["confirm"], other
    assert other["change"] > 0.2, "damped 40 % more: every wheel's bandwidth 20 % up at least"
    assert 0.1 < same["estimate_spread"] < 0.25, "a single estimate scatters by ~15 %"
