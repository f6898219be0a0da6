"""Compile (or load from numba's cache) every kernel the chain uses, before the first drive.

    python -m app.pipeline.warmup

numba compiles a kernel at its first call, ~8 s for all of them, and keeps the machine code in
`__pycache__` beside the source (``cache=True``) when that directory is writable, else in the
user's cache. The worker's job server runs `warm_up` once at start (`app.worker.warm`), so no
job pays for it; the container image runs this module while it is built, so no container does.
Prints, per kernel, whether it was loaded from the cache or compiled.
"""

from __future__ import annotations

import contextlib
import json

import numpy as np
from numba.core.registry import CPUDispatcher

from app.pipeline import _kernels
from app.pipeline.wheel import process_wheel


def warm_up() -> None:
    """Run the chain on a tiny drive: every kernel it calls is compiled or loaded."""
    teeth, clock_s = 48, 4e-7
    revolutions = np.arange(int(teeth * 200)) / teeth  # 200 revolutions at 12 rev/s
    ticks = np.round(revolutions / 12.0 / clock_s).astype(np.int64) % (1 << 16)
    # Too short to estimate anything is a ValueError: the kernels ran, which is the point.
    with contextlib.suppress(ValueError):
        process_wheel(ticks, teeth=teeth, clock_period_s=clock_s, counter_bits=16)


def kernel_cache_report() -> dict[str, dict[str, int | str | None]]:
    """For each public kernel of `app.pipeline._kernels`: signatures loaded from the cache,
    signatures compiled in this process, and where the cache is."""
    report: dict[str, dict[str, int | str | None]] = {}
    for name in dir(_kernels):
        kernel = getattr(_kernels, name)
        if isinstance(kernel, CPUDispatcher) and not name.startswith("_"):
            stats = kernel.stats
            report[name] = {
                "loaded": sum(stats.cache_hits.values()),
                "compiled": sum(stats.cache_misses.values()),
                "cache": stats.cache_path,
            }
    return report


def main() -> int:
    warm_up()
    print(json.dumps(kernel_cache_report(), indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
