"""Developer tools, not the app: benchmarks, the load and fault tests, and the throwaway local
servers the tests and benchmarks start. Run from the repository root (``python -m bench.X``);
they need the dev extra (``pip install -e '.[dev]'``), which the app itself never imports.

    bench.pipeline     process_wheel on a 1-hour drive against a per-event loop  docs/benchmark.md
    bench.service      upload to done over HTTP                          docs/service-benchmark.md
    bench.memory       peak memory of serve and worker                          docs/memory.md
    bench.pages        the dashboard's pages in headless Chromium     docs/dashboard-benchmark.md
    bench.access       what authentication costs per request            docs/access-benchmark.md
    bench.detection    detection time and false alarms on simulated drives     docs/detection.md
    bench.loadtest     many uploaders and readers at once              docs/loadtest*.md
    bench.faults       races and killed processes                               docs/faults.md
    bench.localserver  a served app for tests and benchmarks
    bench.localbackends  throwaway PostgreSQL and Redis servers
"""
