"""Imported once by the job forkserver (`app.worker.isolation`): load the pipeline and run it on
a tiny drive, so that every job's child starts with numpy, scipy and the numba kernels ready."""

from __future__ import annotations

import contextlib
import signal

import numpy as np

from app.pipeline import process_wheel
from app.worker import tasks  # noqa: F401  (what the children run)


def _warm_up() -> None:
    teeth, clock_s = 48, 4e-7
    revolutions = np.arange(int(teeth * 200)) / teeth  # 200 revolutions at 12 rev/s
    ticks = np.round(revolutions / 12.0 / clock_s).astype(np.int64) % (1 << 16)
    # Too short to estimate anything is a ValueError: the kernels ran, which is the point.
    with contextlib.suppress(ValueError):
        process_wheel(ticks, teeth=teeth, clock_period_s=clock_s, counter_bits=16)


# A stop (SIGTERM from a service manager, Ctrl-C's SIGINT) reaches the whole process group.
# The worker answers it by handing its jobs back; the job server and its jobs must not die
# first, or the worker would record the drive as failed. They end with the worker instead
# (the server when its worker's pipe closes; each job by SIGKILL when the server is gone).
signal.signal(signal.SIGTERM, signal.SIG_IGN)
signal.signal(signal.SIGINT, signal.SIG_IGN)
_warm_up()
