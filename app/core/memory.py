"""Bound how much memory a long-running process keeps after its peaks.

glibc's malloc gives each thread that allocates concurrently an arena of its own, up to 8 per
core, and returns an arena's freed pages to the system only from its top. A web process runs
its requests on a pool of 40 threads: every large response (a spectrogram, an export) leaves
its pages in whichever arena served it, and RSS climbs arena by arena long after the requests
ended. Two arenas bound that (the main one and one the threads share), for a few per cent of
allocation speed under contention, which the web process (one Python thread at a time) and the
worker (whose heavy work runs in job processes) do not feel.
"""

from __future__ import annotations

import contextlib
import ctypes
import os

ARENA_ENV = "MALLOC_ARENA_MAX"
M_ARENA_MAX = -8  # glibc's malloc.h
DEFAULT_ARENAS = 2


def limit_malloc_arenas(arenas: int = DEFAULT_ARENAS) -> bool:
    """Cap this process's malloc arenas at `arenas` from now on, and its children's (exec'd
    children read the environment variable at start). Returns whether glibc took it: another
    libc (musl, macOS) has no such knob and needs none. An operator's own MALLOC_ARENA_MAX
    wins."""
    if arenas < 1:
        raise ValueError(f"arenas must be at least 1, got {arenas}")
    chosen = os.environ.setdefault(ARENA_ENV, str(arenas))
    with contextlib.suppress(OSError, AttributeError, ValueError):
        return bool(ctypes.CDLL("libc.so.6").mallopt(M_ARENA_MAX, int(chosen)))
    return False
