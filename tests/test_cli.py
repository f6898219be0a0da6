import subprocess
import sys
from pathlib import Path

import pytest

# Each test runs a command in a process of its own: seconds, not milliseconds.
pytestmark = pytest.mark.slow

SIMULATE = [sys.executable, "-m", "app", "simulate"]


def test_simulate_prints_every_wheel_and_the_under_inflated_one_sits_low():
    out = subprocess.run(
        [sys.executable, "-m", "app", "simulate"],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout
    rows = {
        line.split()[0]: line.split()
        for line in out.splitlines()
        if line[:2] in ("FL", "FR", "RL", "RR")
    }
    assert set(rows) == {"FL", "FR", "RL", "RR"}, out
    mean_hz = {wheel: float(cols[6]) for wheel, cols in rows.items()}
    # RL runs at 70 % pressure: about 3 Hz below the nominal wheels.
    assert mean_hz["FL"] - mean_hz["RL"] > 2.0, out
    assert mean_hz["RR"] - mean_hz["RL"] > 2.0, out


def test_unknown_command_exits_with_usage():
    proc = subprocess.run([sys.executable, "-m", "app", "fly"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "invalid choice: 'fly'" in proc.stderr


def test_our_http_clients_drop_an_idle_connection_before_the_server_closes_it():
    # Otherwise a request sent as the server closes an idle connection is lost ("Server
    # disconnected without sending a response": seen in CI, after a test simulated a drive
    # for 5 s between two requests).
    from app.core.keepalive import CLIENT_LIMITS, SERVER_KEEP_ALIVE_S

    assert CLIENT_LIMITS.keepalive_expiry is not None
    assert CLIENT_LIMITS.keepalive_expiry <= SERVER_KEEP_ALIVE_S / 2, CLIENT_LIMITS
    source = (Path(__file__).resolve().parents[1] / "app" / "cli.py").read_text()
    assert "timeout_keep_alive=int(SERVER_KEEP_ALIVE_S)" in source, "the server states it"


@pytest.mark.parametrize("suffix", ["csv", "parquet"])
def test_simulate_writes_a_drive_file_an_upload_takes_with_the_soft_tire_low(tmp_path, suffix):
    """Issue 25: a newcomer had no documented way to make a drive file to try an upload."""
    import numpy as np

    from app.drives import ingest
    from app.pipeline import process_wheel
    from app.pipeline.simulate import TESTVEHICLE_1

    out = tmp_path / f"try.{suffix}"
    printed = subprocess.run(
        [*SIMULATE, "--out", str(out), "--duration-s", "90", "--pressure", "RL=0.8", "--seed", "3"],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout
    assert "48 teeth, clock period 0.4 us, 16-bit counter" in printed, printed
    assert "RL 80 %" in printed and "FL 100 %" in printed, printed
    parsed = ingest.parse_drive_file(out, counter_bits=16, min_events=192)
    assert parsed.file_format == suffix and parsed.kind == "counter"
    assert sorted(parsed.wheels) == ["FL", "FR", "RL", "RR"]
    spec = TESTVEHICLE_1
    mean_hz = {
        w: float(
            np.mean(
                process_wheel(
                    c,
                    teeth=spec.teeth,
                    clock_period_s=spec.clock_period_s,
                    counter_bits=spec.counter_bits,
                ).resonance_hz
            )
        )
        for w, c in parsed.wheels.items()
    }
    others = np.median([mean_hz[w] for w in ("FL", "FR", "RR")])
    # 20 % lost at 10 Hz per unit pressure fraction: 2 Hz, less the tires' own scatter.
    assert 1.0 < others - mean_hz["RL"] < 3.0, mean_hz


def test_simulate_refuses_a_bad_option_naming_it(tmp_path):
    proc = subprocess.run(
        [*SIMULATE, "--out", str(tmp_path / "x.parquet"), "--pressure", "XX=0.8"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "--pressure XX=0.8" in proc.stderr, proc.stderr
    assert not (tmp_path / "x.parquet").exists()


def test_serve_takes_its_port_from_tpms_port(monkeypatch):
    """`make run PORT=8001` (issue 25: make run took no port)."""
    from app.cli import build_parser

    monkeypatch.setenv("TPMS_PORT", "8001")
    assert build_parser().parse_args(["serve"]).port == 8001
    monkeypatch.delenv("TPMS_PORT")
    assert build_parser().parse_args(["serve"]).port == 8000
    makefile = (Path(__file__).resolve().parents[1] / "Makefile").read_text()
    assert "TPMS_PORT=$(PORT) $(PY) -m app serve" in makefile
