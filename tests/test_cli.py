import subprocess
import sys
from pathlib import Path

import pytest

# Each test runs a command in a process of its own: seconds, not milliseconds.
pytestmark = pytest.mark.slow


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
