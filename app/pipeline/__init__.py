"""The signal-processing core: ABS tooth counters to a tire-resonance track.

Pure numpy/scipy; nothing here imports the web service, the database or pydantic, so the same
code runs in a notebook, the CLI and the worker. The chain follows Persson (2002), Figure 5.5:

    events.py        counter -> timestamps, valid segments            (section 2.2, eqs. 2.13, 2.24)
    tooth_errors.py  tooth-error auto-calibration, corrected speed      (sections 2.3-2.4)
    interpolation.py event domain -> uniform grid                       (chapter 3)
    decimation.py    Algorithm 4.2 band down-sampling                   (section 4.3.5)
    resonance.py     the thesis' resonance estimators and RLS tracker   (chapter 4)
    whittle.py       `auto`: band-limited resonance-plus-floor fit      (beyond chapter 4)
    tracking.py      resonance track over a drive
    wheel.py         process_wheel: the whole chain for one wheel
    speccheck.py     does the declared ABS spec fit the data?           (section 2.2.3)

The pressure judgement reads the stored tracks (section 5.3):

    tracks.py        what it reads of a drive; the wheel-radius comparison (eq. 5.2)
    nominal.py       learning each tire's nominal from drives at nominal pressure (5.3.4)
    detection.py     the CUSUM tests against the nominal, drive after drive
    judgement.py     the verdict and its reasons, with or without a calibration

and whether the verdicts were right, against the truth a test campaign records:

    truth.py         a tire's true pressure from readings and pressure events
    outcomes.py      each wheel's outcome class, the test procedures, false-warning bounds

and the rest:

    simulate.py      the thesis' models and whole simulated drives
    scenarios.py     simulated vehicles and the detection scenarios
    vehicle.py       wheel names, ABS specs, rolling radius
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from app.pipeline.resonance import estimate_resonance
    from app.pipeline.wheel import (
        PIPELINE_VERSION,
        WheelConfig,
        WheelResult,
        process_wheel,
        process_wheel_times,
    )
    from app.pipeline.whittle import fit_resonance

# Imported on first use (PEP 562): `import app.pipeline.nominal` (the web process, the
# migrations, `python -m app users`) then does not load scipy.signal and numba's kernels.
_HOMES = {
    "estimate_resonance": "app.pipeline.resonance",
    "fit_resonance": "app.pipeline.whittle",
    "PIPELINE_VERSION": "app.pipeline.version",
    "WheelConfig": "app.pipeline.wheel",
    "WheelResult": "app.pipeline.wheel",
    "process_wheel": "app.pipeline.wheel",
    "process_wheel_times": "app.pipeline.wheel",
}


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module 'app.pipeline' has no attribute {name!r}")
    value = getattr(importlib.import_module(_HOMES[name]), name)
    globals()[name] = value
    return value


__all__ = [
    "PIPELINE_VERSION",
    "WheelConfig",
    "WheelResult",
    "estimate_resonance",
    "fit_resonance",
    "process_wheel",
    "process_wheel_times",
]
