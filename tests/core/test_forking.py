"""app.core.forking: a forked child ends as its interpreter would, and is waited on as Popen is.

Each case runs in a small interpreter of its own: a fork of the test process would copy
pytest, and its exit handlers with it."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def run_script(body: str) -> subprocess.CompletedProcess:
    script = "import atexit, os, signal, subprocess, sys, threading, time\n"
    script += "from app.core import forking\n" + textwrap.dedent(body)
    return subprocess.run(
        [sys.executable, "-c", script],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_a_child_ends_with_its_code_after_its_threads_and_its_exit_handlers():
    done = run_script(
        """
        def main():
            atexit.register(lambda: print("child's handler", flush=True))
            def late():
                time.sleep(0.3)
                print("thread done", flush=True)
            threading.Thread(target=late).start()
            return 3
        child = forking.fork(main, name="app test", args=["test"])
        print("code", child.wait(timeout=30), flush=True)
        """
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines == ["thread done", "child's handler", "code 3"], (
        f"the child waits for its thread, then runs its exit handlers, then ends: {lines}"
    )


def test_system_exit_and_exceptions_end_a_child_as_python_m_would():
    done = run_script(
        """
        def stop(code):
            def main():
                raise SystemExit(code)
            return main
        def fail():
            raise ValueError("broken")
        for main in (stop(None), stop(4), stop("a message"), fail, lambda: None):
            print(forking.fork(main, name="app test", args=["test"]).wait(timeout=30))
        """
    )
    assert done.stdout.split() == ["0", "4", "1", "1", "0"], done.stdout + done.stderr
    assert "a message" in done.stderr, done.stderr
    assert "ValueError: broken" in done.stderr, "a traceback for an exception: " + done.stderr


def test_wait_times_out_poll_and_kill_act_as_popens():
    done = run_script(
        """
        child = forking.fork(lambda: time.sleep(60), name="app test", args=["sleeper"])
        print("poll", child.poll())
        try:
            child.wait(timeout=0.2)
        except subprocess.TimeoutExpired as exc:
            print("timeout", exc.cmd)
        name = open(f"/proc/{child.pid}/comm").read().strip()
        print("name", name.replace(" ", "_"))
        threads = [threading.Thread(target=child.wait) for _ in range(2)]
        for t in threads:
            t.start()
        child.kill()
        for t in threads:
            t.join(10)
        print("code", child.wait(), child.poll(), child.returncode)
        child.kill()  # reaped: no signal to a pid that may be another process's now
        """
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        "poll None",
        "timeout ['sleeper']",
        "name app_test",
        f"code {-9} {-9} {-9}",
    ], done.stdout + done.stderr


def test_a_child_told_so_skips_its_parents_exit_handlers():
    done = run_script(
        """
        atexit.register(lambda: print(f"handler in {os.getpid()}", flush=True))
        child = forking.fork(lambda: 0, name="app test", args=["test"])
        child.wait(timeout=30)
        pid = os.fork()
        if pid == 0:
            forking.run_as_child(lambda: 5, exit_handlers=False)
        print("skipped", os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]), flush=True)
        print(f"parent {os.getpid()} child {child.pid}", flush=True)
        """
    )
    lines = done.stdout.splitlines()
    (ids,) = [line for line in lines if line.startswith("parent ")]
    parent, _, child = ids.removeprefix("parent ").partition(" child ")
    others = sorted(line for line in lines if line != ids)
    assert others == sorted([f"handler in {child}", "skipped 5", f"handler in {parent}"]), (
        f"the parent's handler runs in the parent and in the child that runs them, only: {lines}"
    )


def test_a_process_with_another_thread_does_not_fork():
    done = run_script(
        """
        print(forking.can_fork())
        stop = threading.Event()
        threading.Thread(target=stop.wait).start()
        print(forking.can_fork())
        try:
            forking.fork(lambda: 0, name="app test", args=["test"])
        except RuntimeError as exc:
            print("refused:", exc)
        stop.set()
        """
    )
    assert done.stdout.splitlines()[:2] == ["True", "False"], done.stdout + done.stderr
    assert "refused: this process has other threads" in done.stdout, done.stdout
