"""Imported once by the job forkserver (`app.worker.isolation`): load the pipeline and run it on
a tiny drive, so that every job's child starts with numpy, scipy and the numba kernels ready."""

from __future__ import annotations

import signal

# What the children run: `tasks`, and what `tasks.compute` imports in its body (the worker
# process never needs it). Loaded here, so a job does not grow its address space, which its
# memory limit counts, by importing it.
from app.core import logs
from app.drives import ingest  # noqa: F401
from app.pipeline import speccheck, wheel  # noqa: F401
from app.pipeline.warmup import warm_up
from app.worker import tasks  # noqa: F401

# A stop (SIGTERM from a service manager, Ctrl-C's SIGINT) reaches the whole process group.
# The worker answers it by handing its jobs back; the job server and its jobs must not die
# first, or the worker would record the drive as failed. They end with the worker instead
# (the server when its worker's pipe closes; each job by SIGKILL when the server is gone).
signal.signal(signal.SIGTERM, signal.SIG_IGN)
signal.signal(signal.SIGINT, signal.SIG_IGN)
logs.configure()  # a fresh interpreter: the jobs forked from it inherit this
warm_up()
