"""The signal-processing core: ABS tooth counters to a tire-resonance track.

Pure numpy/scipy; nothing here imports the web service, the database or pydantic, so the same
code runs in a notebook, the CLI and the worker. The chain follows Persson (2002), Figure 5.5:

    events.py        counter -> timestamps, valid segments            (section 2.2, eqs. 2.13, 2.24)
    calibration.py   tooth-error estimation, corrected speed            (sections 2.3-2.4)
    interpolation.py event domain -> uniform grid                       (chapter 3)
    decimation.py    Algorithm 4.2 band down-sampling                   (section 4.3.5)
    resonance.py     the thesis' resonance estimators and RLS tracker   (chapter 4)
    whittle.py       `auto`: band-limited resonance-plus-floor fit      (beyond chapter 4)
    tracking.py      resonance track over a drive
    wheel.py         process_wheel: the whole chain for one wheel
    simulate.py      the thesis' models and whole simulated drives
"""

from app.pipeline.resonance import estimate_resonance
from app.pipeline.wheel import (
    PIPELINE_VERSION,
    WheelConfig,
    WheelResult,
    process_wheel,
    process_wheel_times,
)
from app.pipeline.whittle import fit_resonance

__all__ = [
    "PIPELINE_VERSION",
    "WheelConfig",
    "WheelResult",
    "estimate_resonance",
    "fit_resonance",
    "process_wheel",
    "process_wheel_times",
]
