"""Rerun the thesis' Monte Carlo studies and print them beside the thesis' numbers.

    python -m app.pipeline.reproduce [--realizations 1000] [--output docs/reproduction.md]

Covers Table 3.1 (interpolation, eq. 3.24), Tables 4.1-4.4 (each estimator on M1/M2 at
lambda_v = 20, N = 8192), the trend over lambda_v of Figures 4.5, 4.6 and 4.8, Figure 4.4's
forgetting filter, and the `auto` estimator on the same data. Every realisation is seeded, so the
output is reproducible bit for bit.

Note on the thesis' "RMSE": its notation section defines RMSE(x) as
``sqrt(1/(N-1) sum (x_k - Mean(x))^2)``, the sample standard deviation about the *mean*, not about
the truth. Columns headed "std" compare with it; "RMSE" here is about the true value.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.signal

from app.pipeline._report import emit
from app.pipeline.interpolation import METHODS as INTERPOLATION_METHODS
from app.pipeline.interpolation import interpolate
from app.pipeline.resonance import (
    ar2_bandpass_hz,
    ar2_downsampled_hz,
    ar2_pole_frequency_hz,
    estimate_resonance,
    fft_peak_hz,
    fit_arma22,
    forgetting_filter,
)
from app.pipeline.simulate import (
    M1,
    M2,
    ArModel,
    InterpolationSignal,
    simulate_ar_model,
    simulate_interpolation_signal,
)

FS_HZ = 240.0
N_SAMPLES = 8192

Estimator = Callable[[np.ndarray], float]

ESTIMATORS: dict[str, Estimator] = {
    "fft_peak": lambda y: fft_peak_hz(y, fs_hz=FS_HZ),
    "arma22": lambda y: fit_arma22(y, fs_hz=FS_HZ).resonance_hz,
    "ar2_bandpass": lambda y: ar2_bandpass_hz(y, fs_hz=FS_HZ),
    "ar2_downsampled": lambda y: ar2_downsampled_hz(y, fs_hz=FS_HZ),
    "auto": lambda y: estimate_resonance(y, fs_hz=FS_HZ, method="auto"),
}

# (table, mean M1, std M1, mean M2, std M2) as printed in the thesis; std is its "RMSE" column.
THESIS_TABLES = {
    "fft_peak": ("4.1", 45.81, 0.59, 42.56, 0.58),
    "arma22": ("4.2", 45.81, 0.15, 42.57, 0.15),
    "ar2_bandpass": ("4.3", 45.68, 0.13, 43.76, 0.14),
    "ar2_downsampled": ("4.4", 45.33, 0.15, 43.52, 0.14),
}

THESIS_TABLE_3_1 = {
    "linear": (4.14, 0),
    "oversampled_linear": (1.34, 1),
    "kernel": (0.81, 0),
    "filter": (0.65, 2),
}


@dataclass(frozen=True)
class Summary:
    mean: float
    std: float
    rmse: float
    low: float
    high: float
    failures: int


def summarise(estimates: Sequence[float], truth: float) -> Summary:
    x = np.asarray(estimates, dtype=np.float64)
    ok = x[np.isfinite(x)]
    return Summary(
        mean=float(ok.mean()),
        std=float(ok.std(ddof=1)),
        rmse=float(np.sqrt(np.mean((ok - truth) ** 2))),
        low=float(ok.min()),
        high=float(ok.max()),
        failures=int(x.size - ok.size),
    )


def monte_carlo(
    estimator: Estimator, model: ArModel, *, lambda_v: float, count: int, seed: int
) -> list[float]:
    return [
        estimator(simulate_ar_model(model, n_samples=N_SAMPLES, lambda_v=lambda_v, seed=[seed, i]))
        for i in range(count)
    ]


def table_3_1(realizations: int) -> list[str]:
    """Eq. (3.24) for Example 3.2: 20 realisations of N = 2400 samples at T_int = 1/120 s."""
    lines = [
        "## Table 3.1 — interpolation performance V (eq. 3.24)",
        "",
        f"Example 3.2's signal (3.25), 48 teeth, {realizations} realisations of N = 2400 "
        "samples at 120 Hz; tau is the lag (in samples) that minimises V.",
        "",
        "| method | V (thesis) | tau (thesis) | V (here) | tau (here) | ratio |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for method in INTERPOLATION_METHODS:
        per_tau = np.zeros(4)
        for r in range(realizations):
            sig = simulate_interpolation_signal(duration_s=2400 / 120 + 0.5, seed=r)
            out = interpolate(sig.t_s, sig.x, fs_hz=120.0, method=method)
            desired = InterpolationSignal.desired(out.t_s)
            for tau in range(4):
                d, y = desired[: desired.size - tau], out.values[tau:]
                ok = np.isfinite(y)
                per_tau[tau] += np.mean((d[ok][:2400] - y[ok][:2400]) ** 2) / realizations
        tau = int(np.argmin(per_tau))
        v_thesis, tau_thesis = THESIS_TABLE_3_1[method]
        lines.append(
            f"| {method} | {v_thesis:.2f} | {tau_thesis} | {per_tau[tau]:.2f} | {tau} | "
            f"{per_tau[tau] / v_thesis:.2f} |"
        )
    return lines


def tables_4(realizations: int, arma_realizations: int) -> list[str]:
    lines = [
        "## Tables 4.1-4.4 — resonance estimators on M1/M2, lambda_v = 20, N = 8192",
        "",
        f"{realizations} realisations per model ({arma_realizations} for ARMA(2,2)). "
        "True resonances: M1 45.81 Hz, M2 42.57 Hz, separation 3.24 Hz. "
        "'std' is what the thesis calls RMSE; 'RMSE' here is about the truth.",
        "",
        "| method | table | model | mean (thesis) | mean (here) | std (thesis) | std (here) "
        "| RMSE (here) | min | max | M1-M2 (here) |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, estimator in ESTIMATORS.items():
        count = arma_realizations if name == "arma22" else realizations
        results = {}
        for label, model, seed in (("M1", M1, 1), ("M2", M2, 2)):
            estimates = monte_carlo(estimator, model, lambda_v=20.0, count=count, seed=seed)
            results[label] = summarise(estimates, model.resonance_hz(FS_HZ))
        separation = results["M1"].mean - results["M2"].mean
        thesis = THESIS_TABLES.get(name)
        for i, label in enumerate(("M1", "M2")):
            s = results[label]
            t_mean = f"{thesis[1 + 2 * i]:.2f}" if thesis else "—"
            t_std = f"{thesis[2 + 2 * i]:.2f}" if thesis else "—"
            table = thesis[0] if thesis else "new"
            lines.append(
                f"| {name} | {table} | {label} | {t_mean} | {s.mean:.3f} | {t_std} | {s.std:.3f} "
                f"| {s.rmse:.3f} | {s.low:.2f} | {s.high:.2f} | "
                + (f"{separation:.3f} ({separation / 3.2447:.0%}) |" if i == 0 else " |")
            )
    return lines


def analytic_raw_ar2(model: ArModel, lambda_v: float) -> float:
    """Asymptotic AR(2) estimate from the true covariance of e/A + v (Figure 4.5)."""
    impulse = scipy.signal.lfilter([1.0], [1.0, model.a1, model.a2], np.r_[1.0, np.zeros(5000)])
    r = [float(np.dot(impulse[: impulse.size - i], impulse[i:])) for i in range(3)]
    r[0] += lambda_v
    det = r[0] ** 2 - r[1] ** 2
    a1, a2 = r[1] * (r[2] - r[0]) / det, (r[1] ** 2 - r[0] * r[2]) / det
    return float(ar2_pole_frequency_hz(a1, a2, FS_HZ))


def trend_over_noise(realizations: int) -> list[str]:
    levels = (1.0, 5.0, 10.0, 20.0, 50.0, 100.0)
    lines = [
        "## Figures 4.5, 4.6, 4.8 — mean estimate against the noise floor lambda_v",
        "",
        f"{realizations} realisations per point. Raw AR(2) is the analytic asymptote of "
        "Figure 4.5. Separation = mean(M1) - mean(M2); the truth is 3.24 Hz.",
        "",
        "| lambda_v | raw AR(2) M1/M2 | band-pass M1/M2 (sep.) | down-sampled M1/M2 (sep.) "
        "| auto M1/M2 (sep.) | auto bias M1/M2 |",
        "|---:|---|---|---|---|---|",
    ]
    for lambda_v in levels:
        cells = [f"{analytic_raw_ar2(M1, lambda_v):.2f} / {analytic_raw_ar2(M2, lambda_v):.2f}"]
        bias = ""
        for name in ("ar2_bandpass", "ar2_downsampled", "auto"):
            means = []
            for model, seed in ((M1, 3), (M2, 4)):
                est = monte_carlo(
                    ESTIMATORS[name], model, lambda_v=lambda_v, count=realizations, seed=seed
                )
                means.append(float(np.nanmean(est)))
            cells.append(f"{means[0]:.2f} / {means[1]:.2f} ({means[0] - means[1]:.2f})")
            if name == "auto":
                bias = (
                    f"{means[0] - M1.resonance_hz(FS_HZ):+.3f} / "
                    f"{means[1] - M2.resonance_hz(FS_HZ):+.3f}"
                )
        lines.append(f"| {lambda_v:g} | " + " | ".join(cells) + f" | {bias} |")
    return lines


def forgetting_filter_check(realizations: int) -> list[str]:
    """Figure 4.4: Algorithm 4.1 with gamma = 0.97 over successive records of M1."""
    gamma = 0.97
    raw = np.array(
        monte_carlo(ESTIMATORS["fft_peak"], M1, lambda_v=20.0, count=realizations, seed=5)
    )
    smooth = forgetting_filter(raw, gamma=gamma)
    settled = smooth[min(100, realizations // 2) :]
    ratio = raw.std(ddof=1) / settled.std(ddof=1)
    predicted = 1 / np.sqrt((1 - gamma) / (1 + gamma))
    return [
        "## Figure 4.4 — forgetting filter (4.10) on FFT-peak estimates, gamma = 0.97",
        "",
        f"{realizations} successive M1 records: std {raw.std(ddof=1):.3f} Hz raw, "
        f"{settled.std(ddof=1):.4f} Hz filtered (after settling), a factor {ratio:.1f}; "
        f"eq. (4.11) predicts {predicted:.1f} and the thesis measured ~9 (its '0.0051 Hz' can "
        "only be 0.051: 0.59 / 9 = 0.066). "
        f"Mean {settled.mean():.3f} Hz (truth 45.81).",
    ]


def simulated_drives() -> list[str]:
    """The product-level goals on simulated drives: tooth errors, harmonics, track bias."""
    from app.pipeline.interpolation import interpolate_kernel
    from app.pipeline.simulate import DriveScenario, Leg, WheelSetup, simulate_drive
    from app.pipeline.spectra import periodogram
    from app.pipeline.tooth_errors import corrected_speed_rad_s
    from app.pipeline.wheel import process_wheel

    lines = [
        "## Simulated drives - the chain end to end (`process_wheel`)",
        "",
        "Two-minute constant-speed drives, test vehicle 1 (48 teeth, 0.4 us, 16 bit), seeded. "
        "Tooth error: |estimate - truth| / |truth| (2-norm). Harmonics: power of the periodic "
        "speed error at the revolution harmonics up to 110 Hz, before / after correction. "
        "Track bias and std: the 2-s estimates against the true pole-angle frequency.",
        "",
        "| speed km/h | true f Hz | tooth error | harmonics removed | estimates | track bias Hz "
        "| track std Hz | mean reported std Hz |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for kmh in (40.0, 80.0, 130.0):
        for f_true in (38.0, 44.0, 50.0):
            scenario = DriveScenario(
                legs=[Leg(120.0, kmh)], wheels={"FL": WheelSetup(nominal_resonance_hz=f_true)}
            )
            wheel = simulate_drive(scenario, seed=int(kmh + f_true)).wheels["FL"]
            res = process_wheel(wheel.counter, teeth=48, clock_period_s=0.4e-6, counter_bits=16)
            truth = wheel.resonance_at(res.resonance_t_s + wheel.event_t_s[0])
            err = res.resonance_hz - truth
            rel = np.linalg.norm(res.tooth_errors_rad - wheel.tooth_errors_rad) / np.linalg.norm(
                wheel.tooth_errors_rad
            )
            seg = res.timeline.segments[0]
            t = res.timeline.t_s[seg.start : seg.stop]
            first = (seg.start + 1) % 48
            ideal = corrected_speed_rad_s(t, wheel.tooth_errors_rad, first_tooth=first)
            mid = t[:-1] + 0.5 * np.diff(t)
            rev_hz = float(np.median(ideal)) / (2 * np.pi)
            powers = []
            for delta in (np.zeros(48), res.tooth_errors_rad):
                error = corrected_speed_rad_s(t, delta, first_tooth=first) - ideal
                f, p = periodogram(interpolate_kernel(mid, error, fs_hz=240.0).values, 240.0)
                lines_mask = np.zeros(f.size, dtype=bool)
                for m in range(1, int(110 / rev_hz) + 1):
                    lines_mask |= np.abs(f - m * rev_hz) < 0.1
                powers.append(p[lines_mask].sum())
            removed_db = 10 * np.log10(powers[0] / powers[1])
            lines.append(
                f"| {kmh:g} | {f_true:g} | {rel:.2%} | {removed_db:.0f} dB "
                f"| {err.size} | {err.mean():+.3f} | {err.std():.3f} "
                f"| {res.resonance_std_hz.mean():.3f} |"
            )
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.pipeline.reproduce", description=__doc__)
    parser.add_argument(
        "--realizations",
        type=int,
        default=1000,
        help="Monte Carlo realisations per table cell (default 1000)",
    )
    parser.add_argument("--output", help="also write the report to this Markdown file")
    args = parser.parse_args(argv)
    if args.realizations < 3:
        parser.error("--realizations must be at least 3")
    started = time.perf_counter()
    n = args.realizations
    sections = [
        [
            "# Reproduction of the thesis' Monte Carlo studies",
            "",
            "Generated by `python -m app.pipeline.reproduce "
            f"--realizations {n}`; every number below comes from that run.",
        ],
        table_3_1(min(n, 20)),
        tables_4(n, max(3, min(n, 300))),
        trend_over_noise(max(3, min(n, 200))),
        forgetting_filter_check(max(10, min(n, 500))),
        simulated_drives(),
    ]
    report = "\n\n".join("\n".join(s) for s in sections)
    report += f"\n\nRun time: {time.perf_counter() - started:.0f} s.\n"
    emit(report, args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
