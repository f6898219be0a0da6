import numpy as np

import app.pipeline as pipeline


def test_documented_names_are_exported():
    for name in ("estimate_resonance", "process_wheel"):
        assert callable(getattr(pipeline, name)), name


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
    for method in ("auto", "fft_peak", "ar2", "ar2_bandpass", "ar2_downsampled", "arma22"):
        f_hz = estimate_resonance(y, fs_hz=240.0, method=method)
        assert 30.0 < f_hz < 60.0, method  # raw "ar2" is far off (Figure 4.5), by design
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
