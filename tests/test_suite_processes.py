"""bench.suite_processes: a command's CPU summed by kind of process, from /proc."""

from __future__ import annotations

import sys

import pytest

from bench import suite_processes


@pytest.mark.parametrize(
    ("cmdline", "expected"),
    [
        (["/v/bin/python", "-m", "app", "serve", "--port", "1"], "python -m app serve"),
        (["/v/bin/python", "-m", "app", "worker", "--parent-pid", "7"], "python -m app worker"),
        (
            ["/v/bin/python", "-B", "-c", "from multiprocessing.forkserver import main; main()"],
            "job server and its jobs (forkserver)",
        ),
        (
            ["/v/bin/python", "-u", "-c", "import sys;exec(eval(sys.stdin.readline()))"],
            "pytest-xdist workers (the tests themselves)",
        ),
        (["/usr/lib/postgresql/15/bin/postgres", "-D", "/tmp/x"], "postgres"),
        (["/v/bin/python", "-m", "pip", "install", "uv"], "pip"),
        (["/v/bin/python", "-m", "moto.server", "-p", "1"], "moto"),
        (["/v/bin/python", "-m", "app.pipeline.warmup"], "python -m app.pipeline.warmup"),
        (["/usr/lib/chromium/chromium", "--headless"], "chromium"),
        ([], "(no command line)"),
    ],
)
def test_each_process_is_named_by_what_it_is(cmdline, expected):
    assert suite_processes.kind(cmdline) == expected


PREFORK = ["/v/bin/python", "-m", "tests.prefork", "/tmp/tpms-prefork-1/socket"]
SERVE = ["/v/bin/python", "-m", "app", "serve", "--port", "8001"]


@pytest.mark.parametrize(
    ("cmdline", "comm", "expected"),
    [
        (PREFORK, "app serve", "python -m app serve"),
        (PREFORK, "python", "prefork servers (the tests')"),
        (PREFORK, "app worker", "python -m app worker"),  # serve's worker, serve forked
        (SERVE, "app worker", "python -m app worker"),  # serve's worker, serve exec'd
        (SERVE, "python", "python -m app serve"),
        (SERVE, "app jobs", "job server and its jobs (forkserver)"),
        (PREFORK, "app jobs", "job server and its jobs (forkserver)"),
        (SERVE, "app job", "job server and its jobs (forkserver)"),  # a drive's job
    ],
)
def test_a_forked_command_is_named_by_its_name_not_its_parents_command_line(
    cmdline, comm, expected
):
    assert suite_processes.kind(cmdline, comm) == expected, (cmdline, comm)


@pytest.mark.slow
def test_a_command_that_burns_a_second_is_counted_by_its_kind(tmp_path, capsys):
    burn = "import time\nt = time.process_time()\nwhile time.process_time() - t < 1.5: pass\n"
    output = tmp_path / "cpu.md"
    code = suite_processes.main(["--output", str(output), "--", sys.executable, "-c", burn])
    assert code == 0
    rows = [
        line
        for line in output.read_text().splitlines()
        if "| python -c import time t = time.process_time()" in line
    ]
    assert len(rows) == 1, output.read_text()
    cpu_s = float(rows[0].split("|")[1])
    assert 1.0 <= cpu_s <= 3.0, f"1.5 s of CPU burnt, {cpu_s} s counted"
