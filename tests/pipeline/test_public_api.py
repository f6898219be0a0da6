import numpy as np
import pytest

import app.pipeline as pipeline


def test_every_exported_name_exists():
    assert {"estimate_resonance", "process_wheel"} <= set(pipeline.__all__)
    missing = [name for name in pipeline.__all__ if not hasattr(pipeline, name)]
    assert missing == [], f"__all__ names what the package does not have: {missing}"


COUNTER = np.arange(2000, dtype=np.int64) * 50 % 65536


@pytest.mark.parametrize(
    ("call", "names"),
    [
        (lambda: pipeline.estimate_resonance(np.zeros(0), fs_hz=240.0), "y"),
        (lambda: pipeline.estimate_resonance(np.ones(1000), fs_hz=-1.0), "fs_hz"),
        (lambda: pipeline.estimate_resonance(np.ones(1000), method="nope"), "method"),
        (lambda: pipeline.process_wheel(COUNTER.astype(float)), "counter"),
        (lambda: pipeline.process_wheel(COUNTER, clock_period_s=-1.0), "clock_period_s"),
    ],
)
def test_the_public_functions_name_the_argument_they_refuse(call, names):
    """The package's edge: a caller several layers up must see which argument to fix."""
    with pytest.raises(ValueError, match=rf"^{names} "):
        call()


def test_readme_example_runs():
    from app.pipeline import estimate_resonance, process_wheel
    from app.pipeline.simulate import (
        M1,
        DriveScenario,
        Leg,
        WheelSetup,
        simulate_ar_model,
        simulate_drive,
    )

    y = simulate_ar_model(M1, n_samples=8192, lambda_v=20.0, seed=0)
    true_hz = M1.resonance_hz(240.0)  # 45.81 Hz, eq. (4.4)
    # A normal and a faulty tire (M1, M2) are 3.2 Hz apart: an estimator worth using lands well
    # inside that. FFT peaks have 240/8192 = 0.03 Hz bins but a noisy periodogram (~0.6 Hz).
    tolerance_hz = {
        "auto": 0.5,
        "fft_peak": 1.0,
        "ar2_bandpass": 0.5,
        "ar2_downsampled": 0.7,
        "arma22": 0.5,
    }
    for method, tol in tolerance_hz.items():
        f_hz = estimate_resonance(y, fs_hz=240.0, method=method)
        assert abs(f_hz - true_hz) < tol, f"{method}: {f_hz:.2f} Hz, true {true_hz:.2f}"
    # Raw AR(2) on noisy data is biased far upwards (Figure 4.5), which is why it is not used.
    raw = estimate_resonance(y, fs_hz=240.0, method="ar2")
    assert raw > true_hz + 5, f"raw AR(2) {raw:.2f} Hz: the measurement-noise bias is gone?"
    counter = (
        simulate_drive(DriveScenario(legs=[Leg(20, 80)], wheels={"FL": WheelSetup()}), seed=0)
        .wheels["FL"]
        .counter
    )
    res = process_wheel(counter, teeth=48, clock_period_s=0.4e-6, counter_bits=16)
    assert res.tooth_errors_rad.shape == (48,)
    assert isinstance(res.resonance_t_s, np.ndarray) and isinstance(res.resonance_hz, np.ndarray)


def test_pipeline_imports_nothing_from_the_web_or_database():
    import subprocess
    import sys

    code = (
        "import sys, app.pipeline.simulate, app.pipeline; "
        "bad = [m for m in sys.modules if m.split('.')[0] in "
        "('fastapi', 'sqlalchemy', 'pydantic', 'starlette', 'huey')]; print(bad)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
