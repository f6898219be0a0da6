"""Reference values from statsmodels for tests/pipeline/test_resonance.py, kept as a file as
statsmodels keeps its own results (Stata, gretl): the fast tests compare against the file, and
one slow test runs statsmodels again and checks that the file still says what it says.

    python -m tests.pipeline.references.statsmodels_reference   # rewrites statsmodels.json
"""

from __future__ import annotations

import json
from pathlib import Path

from app.pipeline.resonance import ar2_pole_frequency_hz
from app.pipeline.simulate import M1, simulate_ar_model

FILE = Path(__file__).with_name("statsmodels.json")
FS = 240.0
CASES = {
    "yule_walker": {"model": "M1", "n_samples": 8192, "lambda_v": 20.0, "seed": 3},
    "arma22": {"model": "M1", "n_samples": 4096, "lambda_v": 20.0, "seed": 5},
}


def signal(case: dict):
    assert case["model"] == "M1"
    return simulate_ar_model(
        M1, n_samples=case["n_samples"], lambda_v=case["lambda_v"], seed=case["seed"]
    )


def compute() -> dict:
    import statsmodels
    from statsmodels.regression.linear_model import yule_walker
    from statsmodels.tsa.arima.model import ARIMA

    yw = CASES["yule_walker"]
    rho, _ = yule_walker(signal(yw), order=2, method="mle", demean=False, result_object=False)
    arma = CASES["arma22"]
    y = signal(arma)
    fit = ARIMA(y - y.mean(), order=(2, 0, 2), trend="n").fit()
    return {
        "statsmodels": statsmodels.__version__,
        "yule_walker": {**yw, "rho": [float(x) for x in rho]},
        "arma22": {
            **arma,
            "arparams": [float(x) for x in fit.arparams],
            "maparams": [float(x) for x in fit.maparams],
            "resonance_hz": float(ar2_pole_frequency_hz(-fit.arparams[0], -fit.arparams[1], FS)),
        },
    }


def stored() -> dict:
    return json.loads(FILE.read_text())


if __name__ == "__main__":
    FILE.write_text(json.dumps(compute(), indent=2) + "\n")
    print(f"wrote {FILE}")
