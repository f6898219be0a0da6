"""Start a child process as a copy of this one, where that is safe, instead of a new interpreter.

A new interpreter of this app spends about 3 CPU s importing numpy, scipy, SQLAlchemy and the
pipeline before it does anything; a fork starts with all of it loaded and shares its memory
until written. `serve` forks its embedded worker so, and the worker its job server.

A fork copies only the thread that calls it: a lock another thread held stays held in the
child for ever. So a process forks only while it has one Python thread (`can_fork`), and a
caller that cannot falls back to starting a new interpreter. (The native thread pools that
numpy's OpenBLAS and pyarrow's allocator start mend themselves at fork.)
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import os
import select
import signal
import subprocess
import sys
import threading
import traceback
import weakref
from collections.abc import Callable
from typing import NoReturn

PR_SET_NAME = 15  # linux/prctl.h


def can_fork() -> bool:
    """Whether a fork of this process would be whole: Linux's fork, and no other thread."""
    return hasattr(os, "pidfd_open") and threading.active_count() == 1


def name_process(name: str) -> None:
    """Name this process in `ps` and /proc/PID/comm (15 bytes): a fork keeps its parent's
    command line, so its name is what tells them apart."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).prctl(PR_SET_NAME, name.encode()[:15])


def exit_as_interpreter(code: int) -> NoReturn:
    """End a forked child as its interpreter would end: wait for its non-daemon threads, run
    the exit handlers (logging's flush among them), then exit without running the parent's
    `finally` blocks, which are still on this copy of its stack."""
    try:
        threading._shutdown()  # type: ignore[attr-defined]  # what Py_FinalizeEx calls first
        atexit._run_exitfuncs()
    finally:
        _flush_and_exit(code)


def run_as_child(main: Callable[[], int | None], *, exit_handlers: bool = True) -> NoReturn:
    """`main()` in a forked child, ended with its return code or `SystemExit` as
    `python -m ...` would end it; a traceback on stderr and status 1 for any other exception.

    `exit_handlers=False` for a child that must not run the ones its parent registered (a
    server forked from a process whose handlers stop that process's own children)."""
    code = 1
    try:
        code = main() or 0
    except SystemExit as stop:
        if stop.code is None or isinstance(stop.code, int):
            code = stop.code or 0
        else:
            print(stop.code, file=sys.stderr)
    except BaseException:
        traceback.print_exc()
    if not exit_handlers:
        _flush_and_exit(code)
    exit_as_interpreter(code)


def _flush_and_exit(code: int) -> NoReturn:
    with contextlib.suppress(Exception):
        sys.stdout.flush()
        sys.stderr.flush()
    os._exit(code)


class ForkedChild:
    """A child forked by this process, with what callers use of `subprocess.Popen`: pid,
    returncode, poll, wait, send_signal, terminate, kill. Any thread may wait on it."""

    def __init__(self, pid: int, args: list[str]) -> None:
        self.pid = pid
        self.args = args
        self.returncode: int | None = None
        self._lock = threading.Lock()
        # Readable once the child has ended, without reaping it: waits block on it, not poll.
        self._pidfd = os.pidfd_open(pid)
        weakref.finalize(self, os.close, self._pidfd)

    def poll(self) -> int | None:
        with self._lock:
            if self.returncode is None:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
                if pid:
                    self.returncode = os.waitstatus_to_exitcode(status)
            return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:
            ended, _, _ = select.select([self._pidfd], [], [], timeout)
            if not ended:
                raise subprocess.TimeoutExpired(self.args, timeout or 0)
        code = self.poll()
        assert code is not None, "the pidfd was readable, so the child has ended"
        return code

    def send_signal(self, signum: int) -> None:
        if self.poll() is None:  # not reaped: the pid is still this child's
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signum)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def fork(main: Callable[[], int | None], *, name: str, args: list[str]) -> ForkedChild:
    """Fork a child that runs `main()` and ends with it; `args` is the command it stands for
    (what an exec'd start would have run), for messages. Only where `can_fork()`."""
    if not can_fork():
        raise RuntimeError("this process has other threads: a fork of it would not be whole")
    pid = os.fork()
    if pid == 0:
        name_process(name)
        run_as_child(main)
    return ForkedChild(pid, args)
