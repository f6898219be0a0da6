"""numba's cache works from a fresh checkout: the first process compiles, the next loads."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import app

# Each test runs a command in a process of its own: seconds, not milliseconds.
pytestmark = pytest.mark.slow

SOURCE = Path(app.__file__).parent


def warm_up_in(root: Path) -> dict:
    # A process of its own with `root` first on the path: the copy, not the checkout, is used.
    env = {**os.environ, "PYTHONPATH": str(root)}
    env.pop("NUMBA_CACHE_DIR", None)
    done = subprocess.run(
        [sys.executable, "-m", "app.pipeline.warmup"],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return json.loads(done.stdout)


def test_the_second_process_loads_every_kernel_the_first_compiled(tmp_path):
    # The package as a fresh clone has it: sources only, no __pycache__.
    shutil.copytree(SOURCE, tmp_path / "app", ignore=shutil.ignore_patterns("__pycache__"))
    first = warm_up_in(tmp_path)
    used = {name for name, k in first.items() if k["compiled"] + k["loaded"] > 0}
    assert {"whittle_fit", "speed_kernel_sums", "unwrap_counter"} <= used, first
    for name in used:
        assert first[name]["compiled"] >= 1 and first[name]["loaded"] == 0, (name, first[name])
        assert first[name]["cache"] == str(tmp_path / "app" / "pipeline" / "__pycache__"), first
    second = warm_up_in(tmp_path)
    for name in used:
        assert second[name]["compiled"] == 0, f"{name} compiled again: {second[name]}"
        assert second[name]["loaded"] >= 1, f"{name} not loaded from the cache: {second[name]}"
