"""Benchmark of the drive page for a simulated 1-hour 4-wheel drive, in headless Chromium.

    python -m bench.pages [--minutes 60] [--repeats 5] [--output docs/dashboard-benchmark.md]

Starts `python -m app serve` on 127.0.0.1, uploads the drive, waits until it is done, then opens
its page in a fresh browser context each time (empty cache) and measures, with the page's own
clock (`performance.mark` after each plot is drawn, from the start of navigation), when the
first plot and when the last plot was drawn, and the bytes transferred, split into the plot data
(the API calls) and the page's code (HTML, scripts, plotly.js). Then it zooms the resonance plot
to 10 minutes and times, the same way, until the three time panels are redrawn.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from playwright.sync_api import sync_playwright

from app.pipeline._report import emit
from bench.localserver import CHROMIUM, CHROMIUM_ARGS, local_server, wait_for_js, wait_idle
from bench.service import write_drive_csv

PLOTS = ("plot-speed", "plot-resonance", "plot-spectrogram", "plot-periodogram", "plot-teeth")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.pages", description=__doc__)
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--output")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="tpms-page-") as tmp:
        root = Path(tmp)
        csv_path = root / "drive.csv"
        write_drive_csv(csv_path, args.minutes)
        with (
            local_server(root / "data") as served,
            served.client(timeout=300) as client,
        ):
            vehicle = client.post(
                "/api/vehicles", json={"name": "bench", "teeth": 48, "clock_period_s": 4e-7}
            ).json()
            with csv_path.open("rb") as fh:
                drive_id = client.post(
                    f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("drive.csv", fh)}
                ).json()["id"]
            while client.get(f"/api/drives/{drive_id}").json()["status"] != "done":
                time.sleep(0.2)
            # "done" comes before the judging and the move of the original to its columns.
            wait_idle(int((root / "data" / "server.pid").read_text()))
            renders, firsts, zooms, data_bytes, code_bytes, shells = [], [], [], [], [], []
            slowest: list[dict] = []
            drawn = "performance.getEntriesByName('plot-drawn:{}')"
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
                for _ in range(args.repeats):
                    # Baseline, in the same moment of the machine: the app's shell alone (the
                    # not-found page loads the same code and draws no plot).
                    context = browser.new_context(
                        viewport={"width": 1400, "height": 1000}, extra_http_headers=served.headers
                    )
                    page = context.new_page()
                    page.goto(f"{served.url}/no/such/page", wait_until="commit")
                    wait_for_js(page, "performance.getEntriesByName('page-ready').length")
                    shells.append(
                        page.evaluate("performance.getEntriesByName('page-ready')[0].startTime")
                        / 1e3
                    )
                    context.close()
                    context = browser.new_context(
                        viewport={"width": 1400, "height": 1000}, extra_http_headers=served.headers
                    )
                    page = context.new_page()
                    page.goto(f"{served.url}/drives/{drive_id}", wait_until="commit")
                    for node in PLOTS:
                        wait_for_js(page, f"{drawn.format(node)}.length", timeout_ms=60_000)
                    times_ms = page.evaluate(
                        "[" + ", ".join(f"{drawn.format(n)}[0].startTime" for n in PLOTS) + "]"
                    )
                    firsts.append(min(times_ms) / 1e3)
                    renders.append(max(times_ms) / 1e3)
                    # Bytes on the wire as the browser counts them (compressed), per resource.
                    entries = page.evaluate(
                        "performance.getEntriesByType('resource').map(e => "
                        "({name: e.name, size: e.transferSize, ms: e.duration}))"
                        ".concat(performance.getEntriesByType('navigation').map(e => "
                        "({name: e.name, size: e.transferSize, ms: e.duration})))"
                    )
                    data_bytes.append(sum(e["size"] for e in entries if "/api/" in e["name"]))
                    code_bytes.append(sum(e["size"] for e in entries if "/api/" not in e["name"]))
                    slowest = sorted(entries, key=lambda e: -e["ms"])[:8]
                    # A zoom: from the relayout to the three time panels redrawn with the range.
                    page.evaluate(
                        "performance.mark('zoom-start');"
                        "Plotly.relayout('plot-resonance', {'xaxis.range': [600, 1200]})"
                    )
                    page.wait_for_selector("body[data-zoomed=true]", timeout=60_000)
                    zooms.append(
                        page.evaluate(
                            "performance.getEntriesByName('zoom-drawn')[0].startTime - "
                            "performance.getEntriesByName('zoom-start')[0].startTime"
                        )
                        / 1e3
                    )
                    context.close()
                browser.close()
    report = "\n".join(
        [
            "# Benchmark: the drive page",
            "",
            f"Generated by `python -m bench.pages --minutes {args.minutes:g}`: a simulated "
            f"{args.minutes:g}-minute 4-wheel drive, its page opened {args.repeats} times in "
            "headless Chromium on this machine, each time with an empty cache.",
            "",
            "| measure | median | all runs |",
            "|---|---:|---|",
            f"| baseline: the app's shell alone, cold (not-found page ready) | "
            f"{np.median(shells):.2f} s | " + ", ".join(f"{r:.2f}" for r in shells) + " |",
            f"| first plot drawn (navigation -> first plot drawn) | "
            f"{np.median(firsts):.2f} s | " + ", ".join(f"{r:.2f}" for r in firsts) + " |",
            f"| all plots drawn (navigation -> the last of the 5 plots drawn) | "
            f"{np.median(renders):.2f} s | " + ", ".join(f"{r:.2f}" for r in renders) + " |",
            f"| zoom to 10 minutes: refetch and redraw speed, resonance, spectrogram | "
            f"{np.median(zooms):.2f} s | " + ", ".join(f"{r:.2f}" for r in zooms) + " |",
            f"| plot data transferred (API, gzip) | {np.median(data_bytes) / 2**20:.2f} MiB | "
            + ", ".join(f"{b / 2**20:.2f}" for b in data_bytes)
            + " |",
            f"| page code transferred (HTML, JS incl. plotly.js, CSS; gzip) | "
            f"{np.median(code_bytes) / 2**20:.2f} MiB | cached after the first visit |",
            "",
            f"Against the baseline: first plot {np.median(firsts) / np.median(shells):.1f}x, "
            f"all plots {np.median(renders) / np.median(shells):.1f}x the shell's time. "
            "Goals (issue 8): first plot <= 0.8 s, all plots <= 1.5 s, zoom <= 0.3 s, "
            "<= 1 MB of data.",
            "",
            "Slowest resources of the last run (ms): "
            + ", ".join(f"{e['name'].split('/', 3)[-1]} {e['ms']:.0f}" for e in slowest),
            "",
        ]
    )
    emit(report, args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
