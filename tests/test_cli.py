import subprocess
import sys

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
