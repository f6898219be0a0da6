"""bench.fork_starts: the job server forked and exec'd, each in fresh interpreters."""

import pytest

from bench import fork_starts


@pytest.mark.slow
def test_the_benchmark_starts_the_job_server_both_ways_and_reports_them(tmp_path, capsys):
    output = tmp_path / "fork-starts.md"
    assert fork_starts.main(["--repeats", "1", "--output", str(output)]) == 0
    report = output.read_text()
    assert report == capsys.readouterr().out
    # Forked, the job server names itself; exec'd, it is a new interpreter's "python".
    assert "the forked job server is `app jobs`, the exec'd one `python`" in report, report
    rows = [line for line in report.splitlines() if line.startswith("| job server")]
    assert len(rows) == 2 and "| worker imports: CPU s" in report, report


def test_a_repeat_count_below_one_is_refused(capsys):
    with pytest.raises(SystemExit):
        fork_starts.main(["--repeats", "0"])
    assert "--repeats must be at least 1" in capsys.readouterr().err
