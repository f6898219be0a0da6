"""tests/prefork.py: a command forked from the tests' prefork server is the command, as exec'd:
its arguments, environment, working directory, input, output and exit status are its own."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from pathlib import Path

import httpx
import pytest

from bench.localbackends import free_port
from tests import prefork

pytestmark = pytest.mark.service


def test_a_forked_command_has_its_own_environment_and_exit_status(tmp_path):
    env = os.environ | {"TPMS_DATA_DIR": str(tmp_path / "data")}
    done = prefork.run(["migrate"], env=env, cwd=tmp_path, timeout=120)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "data" / "tpms.sqlite3").exists(), "migrated the data dir its env names"
    refused = prefork.run(["users", "nonsense"], env=env, check=False, timeout=60)
    assert refused.returncode == 2, refused
    assert "invalid choice: 'nonsense'" in refused.stderr, refused.stderr
    with pytest.raises(subprocess.CalledProcessError) as failed:
        prefork.run(["users", "nonsense"], env=env, timeout=60)
    assert failed.value.returncode == 2


def test_a_forked_command_reads_its_input(tmp_path):
    """`users create --password-stdin`: the password comes from the stdin it was given."""
    env = os.environ | {"TPMS_DATA_DIR": str(tmp_path / "data")}
    prefork.run(["migrate"], env=env, timeout=120)
    made = prefork.run(
        ["users", "create", "dana", "--role", "viewer", "--password-stdin"],
        env=env,
        input="a-password-of-dana\n",
        check=False,
        timeout=60,
    )
    assert made.returncode == 0, made.stderr
    listed = prefork.run(["users", "list"], env=env, timeout=60).stdout
    assert "dana" in listed and "viewer" in listed, listed


def test_a_forked_server_serves_is_named_leads_its_session_and_reports_its_signal(tmp_path):
    port = free_port()
    env = os.environ | {"TPMS_DATA_DIR": str(tmp_path / "data"), "PYTHONUNBUFFERED": "1"}
    with (tmp_path / "serve.log").open("ab") as log:
        proc = prefork.popen(
            ["serve", "--no-worker", "--port", str(port)], env=env, cwd=prefork.REPO, log=log
        )
    try:
        deadline = time.monotonic() + 120
        while True:
            assert proc.poll() is None, (tmp_path / "serve.log").read_text()
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200:
                    break
            assert time.monotonic() < deadline, "no answer from the forked server"
            time.sleep(0.1)
        assert Path(f"/proc/{proc.pid}/comm").read_text().strip() == "app serve"
        assert os.getpgid(proc.pid) == proc.pid, "a session of its own, as start_new_session"
        assert "Uvicorn running" in (tmp_path / "serve.log").read_text(), "its output in its log"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
    assert proc.wait(timeout=30) == -signal.SIGKILL, "its status, as Popen gives it"


def test_an_ended_command_stays_in_proc_until_its_client_has_seen_it_end(tmp_path):
    """As with Popen, whose caller reaps: a test that polls, then reads /proc/PID, must not find
    the process gone in between (a fresh-clone run lost test_worker's give-up test so)."""
    with (tmp_path / "out.log").open("ab") as log:
        proc = prefork.popen(["users", "nonsense"], env=dict(os.environ), cwd=prefork.REPO, log=log)
    deadline = time.monotonic() + 60
    while (state := Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()[0]) != "Z":
        assert time.monotonic() < deadline, f"still {state}"
        time.sleep(0.02)
    time.sleep(0.2)  # the prefork server's loop has looked at it a few times by now
    assert Path(f"/proc/{proc.pid}").exists(), "ended, but not reaped before its client knows"
    assert proc.wait(timeout=10) == 2, "argparse's status"
    while Path(f"/proc/{proc.pid}").exists():  # reaped once its client has read the end
        assert time.monotonic() < deadline, "never reaped"
        time.sleep(0.02)


def test_a_forked_command_ends_with_its_prefork_server(tmp_path):
    """A pytest worker killed (by -x, Ctrl-C or a crash) takes its prefork server down: the
    servers forked from it must not run on (one was found an hour later, with its worker)."""
    server = prefork.PreforkServer()  # of its own: the shared one serves the other tests
    env = os.environ | {"TPMS_DATA_DIR": str(tmp_path / "data")}
    with (tmp_path / "serve.log").open("ab") as log, open(os.devnull, "rb") as devnull:
        proc = server.spawn(
            ["serve", "--no-worker", "--port", str(free_port())],
            env=env,
            stdin=devnull.fileno(),
            stdout=log.fileno(),
            stderr=log.fileno(),
        )
    try:
        assert proc.poll() is None, (tmp_path / "serve.log").read_text()
        server.close()  # SIGKILL, as its pytest process's death gives it (PDEATHSIG)
        deadline = time.monotonic() + 30
        while Path(f"/proc/{proc.pid}").exists() and "Z" not in state(proc.pid):
            assert time.monotonic() < deadline, "the forked server outlived its prefork server"
            time.sleep(0.05)
        assert proc.wait(timeout=10) == -signal.SIGKILL, "its server gone, its end unknown"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGKILL)


def state(pid: int) -> str:
    with contextlib.suppress(FileNotFoundError):
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    return "gone"
