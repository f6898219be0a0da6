"""The malloc arena cap `serve` and `worker` set (app.core.memory), counted by glibc itself."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from app.core.memory import limit_malloc_arenas

# Eight threads each make their first allocations while the others are alive: without a cap,
# glibc gives each its own arena (up to 8 per core). malloc_info then lists every arena.
COUNT_ARENAS = """
import ctypes, sys, threading
import numpy as np
from app.core.memory import limit_malloc_arenas
if sys.argv[1] == "capped":
    limit_malloc_arenas(2)
hold, go = [], threading.Barrier(8)
def allocate():
    go.wait()
    hold.append([np.ones(2000) for _ in range(50)])
threads = [threading.Thread(target=allocate) for _ in range(8)]
[t.start() for t in threads]
[t.join() for t in threads]
libc = ctypes.CDLL("libc.so.6")
libc.fflush(None)
libc.malloc_info(0, ctypes.c_void_p.in_dll(libc, "stdout"))
libc.fflush(None)
"""


def arenas_in_use(mode: str) -> int:
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_ARENA_MAX"}
    out = subprocess.run(
        [sys.executable, "-c", COUNT_ARENAS, mode],
        capture_output=True,
        text=True,
        check=True,
        env=env,
        timeout=60,
    ).stdout
    return len(re.findall(r'<heap nr="\d+">', out))


@pytest.mark.slow
def test_capped_threads_share_two_arenas_where_uncapped_ones_take_their_own():
    uncapped, capped = arenas_in_use("free"), arenas_in_use("capped")
    assert uncapped >= 5, f"8 threads uncapped should use several arenas, glibc listed {uncapped}"
    assert capped <= 2, f"capped at 2, glibc listed {capped} arenas"


def test_the_cap_is_passed_to_children_and_an_operators_own_value_wins(monkeypatch):
    monkeypatch.delenv("MALLOC_ARENA_MAX", raising=False)
    assert limit_malloc_arenas(2), "glibc accepts M_ARENA_MAX"
    assert os.environ["MALLOC_ARENA_MAX"] == "2", "children read it at their start"
    monkeypatch.setenv("MALLOC_ARENA_MAX", "4")
    limit_malloc_arenas(2)
    assert os.environ["MALLOC_ARENA_MAX"] == "4", "an operator's setting is kept"


def test_a_cap_below_one_is_refused_by_name():
    with pytest.raises(ValueError, match="arenas must be at least 1"):
        limit_malloc_arenas(0)
