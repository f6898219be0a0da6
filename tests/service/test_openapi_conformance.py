"""The OpenAPI schema tells the truth (issue 9, defect 12): schemathesis runs every check in
every phase (examples, coverage, fuzzing, stateful) against a service of its own, and finds
nothing: no server error, no response outside the schema, no undocumented status code, no
wrong `Allow`, no schema-valid request refused (but an upload's file content, .ci/schemathesis.
toml), no schema-violating request accepted."""

from __future__ import annotations

import subprocess
import sys

from tests.service.conftest import REPO


def test_schemathesis_finds_no_failure_of_any_kind(fresh_service):
    fresh_service.start_server()
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "schemathesis.cli",
            "--config-file",
            str(REPO / ".ci" / "schemathesis.toml"),
            "run",
            f"{fresh_service.url}/openapi.json",
            # As an admin (the bootstrap token: no user, so nothing the run does can lock it
            # out); the `ignored_auth` check also sends each operation without it.
            "--header",
            f"Authorization: Bearer {fresh_service.admin_token}",
            "--checks",
            "all",
            "--max-examples",
            "10",
            # Per backend, so the API is fuzzed for a minute in all (the suite's CPU budget:
            # at 60 s each this test was a 7th of it).
            "--max-time",
            "30",
            # One worker: with two, CPython 3.11 fails compiling in threads ("AST constructor
            # recursion depth mismatch" in schemathesis' coverage phase).
            "--workers",
            "1",
            "--seed",
            "9",
            "--no-color",
        ],
        cwd=fresh_service.data_dir,
        capture_output=True,
        text=True,
        timeout=600,
    )
    summary = run.stdout
    assert run.returncode == 0, summary[-6000:] + run.stderr[-2000:]
    assert "Stateful" in summary, "the stateful phase ran"
