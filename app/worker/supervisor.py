"""The worker that `serve` embeds: a child process, restarted when it dies, stopped with serve.

A worker can die of things no try/except sees (the kernel's OOM killer, a segfault in a native
library, kill -9). Left alone, uploads keep getting 202 and their drives wait forever, so the
server watches it and starts another, saying why. Repeated deaths in a short time mean
something a restart will not fix: then serve stops with an error, for a service manager or an
operator to see, instead of restarting in a loop.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable

from app.core import forking

log = logging.getLogger(__name__)
PR_SET_PDEATHSIG = 1


def exit_with_parent(parent_pid: int, signum: int = signal.SIGTERM) -> None:
    """Called by an embedded worker at start: the kernel sends it `signum` when `serve` dies,
    even of kill -9, so a worker is never left running alone, holding the data directory. (Done
    in the worker, not in a `preexec_fn`: forking from a threaded server must not run Python.)
    A job's child process uses it the same way, with SIGKILL."""
    # Not Linux: no such call, but the supervisor's stop() still ends it on a normal exit.
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signum)
    if os.getppid() != parent_pid:  # serve died before the call took effect
        raise SystemExit(0)


def describe_exit(returncode: int) -> str:
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exited with status {returncode}"


class EmbeddedWorker:
    """Runs `python -m app worker` and keeps it running until `stop()`.

    The first worker is a fork of `serve`, started before serve has other threads: it begins
    with serve's imports loaded instead of a new interpreter's ~3 CPU s. A worker started
    after a death is a new interpreter (serve has threads by then), as is every worker where
    fork is not safe (`app.core.forking`).

    After `max_crashes` deaths within `window_s` it gives up and calls `on_give_up`."""

    def __init__(
        self,
        *,
        on_give_up: Callable[[], None],
        max_crashes: int = 5,
        window_s: float = 60.0,
    ) -> None:
        self._serve_pid = os.getpid()
        self.command = [sys.executable, "-m", "app", "worker", "--parent-pid", str(self._serve_pid)]
        self.on_give_up = on_give_up
        self.max_crashes = max_crashes
        self.window_s = window_s
        self.gave_up = False
        self._crashes: deque[float] = deque()
        self._stopping = threading.Event()
        self._lock = threading.Lock()
        self._proc: subprocess.Popen | forking.ForkedChild | None = None
        self._thread = threading.Thread(target=self._watch, name="worker-supervisor", daemon=True)

    def start(self) -> None:
        """Call from serve's main thread, which lives as long as serve: the worker's PDEATHSIG
        (exit_with_parent) follows the thread that forked it."""
        if forking.can_fork():
            self._proc = forking.fork(self._run_forked, name="app worker", args=self.command)
            log.info("embedded worker started (pid %d, forked)", self._proc.pid)
        self._thread.start()

    def _run_forked(self) -> int:
        # What `python -m app worker --parent-pid SERVE` does, in this copy of serve: the
        # default handlers a new interpreter has, not serve's.
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        from app.core.config import Settings
        from app.worker.runner import run_worker

        run_worker(Settings(), parent_pid=self._serve_pid)
        return 0

    def _spawn(self) -> subprocess.Popen:
        # Spawned by the watching thread, which lives as long as serve: the worker's
        # PDEATHSIG (exit_with_parent) follows the thread that forked it.
        return subprocess.Popen(self.command)

    def _watch(self) -> None:
        while not self._stopping.is_set():
            with self._lock:
                if self._stopping.is_set():
                    return
                if self._proc is None or self._proc.returncode is not None:
                    self._proc = self._spawn()
                    log.info("embedded worker started (pid %d)", self._proc.pid)
            returncode = self._proc.wait()
            if self._stopping.is_set():
                return
            now = time.monotonic()
            self._crashes.append(now)
            while self._crashes and now - self._crashes[0] > self.window_s:
                self._crashes.popleft()
            if len(self._crashes) >= self.max_crashes:
                log.critical(
                    "embedded worker %s; it died %d times within %.0f s: giving up, serve stops",
                    describe_exit(returncode),
                    len(self._crashes),
                    self.window_s,
                )
                self.gave_up = True
                self.on_give_up()
                return
            log.error("embedded worker %s; starting another", describe_exit(returncode))
            self._stopping.wait(min(0.5 * len(self._crashes), 5.0))  # no tight restart loop

    def stop(self, timeout_s: float = 30.0) -> None:
        """SIGTERM the worker and wait for it (its running job is re-queued by the reaper once
        its heartbeat goes stale); SIGKILL after `timeout_s`."""
        with self._lock:
            self._stopping.set()
            proc = self._proc
        if proc is None or proc.poll() is not None:
            return
        proc.terminate()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
