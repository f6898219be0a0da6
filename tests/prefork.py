"""`python -m app ...` for the tests, forked from an interpreter that has imported the app already.

A fresh interpreter of this app spends 1-2.5 CPU s importing numpy, SQLAlchemy, FastAPI,
pandas and the numba kernels before it does anything, and the suite starts a few hundred of
them (servers, workers, commands) on two cores: a fifth of its CPU (docs/suite-cpu.md). So each
pytest process keeps one *prefork server* that imported them once and forks a child per
command. The child is the real command: `app.cli.main` with the command's arguments,
environment, working directory and output files, in a session of its own, ended the way an
interpreter ends (its threads joined, its atexit handlers run). Only its parent differs (the
prefork server, which reports its exit status), and its /proc/PID/cmdline, which names the
prefork server.

Not for a command that must start in a fresh interpreter (what a start imports, a compile
cache) or under another program (`Service.launcher`): those exec. `TPMS_TEST_PREFORK=0` makes
every command exec, to rule this module out.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import json
import os
import runpy
import selectors
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import IO, NoReturn

from app.core import forking

REPO = Path(__file__).resolve().parents[1]
ENABLED_ENV = "TPMS_TEST_PREFORK"
# What the commands import, once. Importing runs no command and reads no TPMS_* setting
# (Settings() is built by each command), so a child sees only its own environment's.
PRELOAD = (
    "app.cli",
    "app.main",
    "app.worker.runner",
    "app.worker.tasks",
    "app.demo",
    "app.drives.ingest",
    "app.pipeline.speccheck",
    "app.pipeline.simulate",
    "uvicorn",
    "httpx",
)
STATUS = struct.Struct("!i")  # the child's return code, as Popen gives it (-N: signal N)
MAX_REQUEST_BYTES = 1 << 20
PR_SET_PDEATHSIG = 1  # linux/prctl.h


def enabled() -> bool:
    return os.environ.get(ENABLED_ENV, "1") != "0"


# --- the prefork server (python -m tests.prefork SOCKET) ---------------------------------------


def _run_child(request: dict, fds: list[int], keep_closed: list[socket.socket]) -> NoReturn:
    """In the forked child: become the command, then end as its interpreter would."""

    def become_the_command() -> None:
        for sock in keep_closed:
            sock.close()
        os.setsid()
        # Ends with the prefork server, which ends with its pytest process: a pytest worker
        # killed (-x, Ctrl-C, a crash) must not leave its servers running on the machine. An
        # exec'd command would outlive it; nothing tests that.
        ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        # Named by its command ("app serve" in ps and bench.suite_processes), since its command
        # line stays the prefork server's.
        forking.name_process(f"app {request['args'][0]}")
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
            os.close(fd)
        os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        sys.argv = [str(REPO / "app" / "__main__.py"), *request["args"]]
        runpy.run_module("app", run_name="__main__", alter_sys=True)

    forking.run_as_child(become_the_command)


def serve_forever(socket_path: str) -> None:
    # Ends with the pytest process that started it, even after kill -9.
    ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    for module in PRELOAD:
        __import__(module)
    # The numba kernels loaded too: a worker's job server (a fork of a fork of this) and the
    # pipeline commands start with them, as each job starts from its warmed job server.
    from app.pipeline.warmup import warm_up

    warm_up()
    # A Python thread an import started would be missing in every child (app.core.forking).
    if not forking.can_fork():
        raise RuntimeError("an import started a thread: the prefork server cannot fork safely")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    listener.bind(socket_path)
    listener.listen(64)
    print("ready", flush=True)
    running: dict[int, socket.socket] = {}  # child pid -> the connection that asked for it
    # Told of its end, and left a zombie until its client has read that and hung up: as with
    # Popen, whose caller reaps, a process its client still thinks alive keeps its /proc entry.
    ended: dict[socket.socket, int] = {}
    selector = selectors.DefaultSelector()
    selector.register(listener, selectors.EVENT_READ)
    while True:
        for key, _ in selector.select(timeout=0.05):
            if key.fileobj is not listener:  # a client hung up after reading an end: reap
                conn = key.fileobj
                selector.unregister(conn)
                os.waitpid(ended.pop(conn), 0)
                conn.close()
                continue
            conn, _ = listener.accept()
            try:
                data, fds, _flags, _addr = socket.recv_fds(conn, MAX_REQUEST_BYTES, 3)
                request = json.loads(data)
            except (OSError, ValueError):
                conn.close()
                continue
            pid = os.fork()
            if pid == 0:
                selector.close()
                _run_child(request, fds, [listener, conn, *running.values(), *ended])
            for fd in fds:
                os.close(fd)
            conn.sendall(STATUS.pack(pid))
            running[pid] = conn
        for pid in list(running):
            info = os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT)
            if info is None:
                continue
            conn = running.pop(pid)
            code = -info.si_status if info.si_code != os.CLD_EXITED else info.si_status
            try:
                conn.sendall(STATUS.pack(code))
            except OSError:  # its client is gone
                os.waitpid(pid, 0)
                conn.close()
                continue
            ended[conn] = pid
            selector.register(conn, selectors.EVENT_READ)


# --- the client (in the tests' process) ----------------------------------------------------------


class ForkedProcess:
    """A forked command, with what the tests use of `subprocess.Popen`: pid, poll, wait,
    returncode (its process group is its pid: `os.killpg(proc.pid, ...)` as with
    ``start_new_session=True``)."""

    def __init__(self, args: list[str], conn: socket.socket, pid: int) -> None:
        self.args = args
        self.pid = pid
        self.returncode: int | None = None
        self._conn = conn

    def _read_status(self, timeout: float | None) -> int | None:
        if self.returncode is None:
            self._conn.settimeout(timeout)
            try:
                data = self._conn.recv(STATUS.size)
            except (TimeoutError, BlockingIOError):
                return None
            self.returncode = STATUS.unpack(data)[0] if data else -signal.SIGKILL
            self._conn.close()
        return self.returncode

    def poll(self) -> int | None:
        return self._read_status(0)

    def wait(self, timeout: float | None = None) -> int:
        code = self._read_status(timeout)
        if code is None:
            raise subprocess.TimeoutExpired(self.args, timeout or 0)
        return code

    def send_signal(self, signum: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, signum)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class PreforkServer:
    def __init__(self) -> None:
        self._dir = tempfile.mkdtemp(prefix="tpms-prefork-")
        self.socket_path = os.path.join(self._dir, "socket")
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "tests.prefork", self.socket_path],
            cwd=REPO,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            env=os.environ | {"PYTHONUNBUFFERED": "1"},
        )
        assert self._proc.stdout is not None
        if self._proc.stdout.readline().strip() != b"ready":
            raise RuntimeError("the prefork server did not start")
        atexit.register(self.close)

    def close(self) -> None:
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        with contextlib.suppress(OSError):
            os.unlink(self.socket_path)
            os.rmdir(self._dir)

    def spawn(
        self,
        args: list[str],
        *,
        env: dict[str, str],
        cwd: Path | str = REPO,
        stdin: int,
        stdout: int,
        stderr: int,
    ) -> ForkedProcess:
        """`python -m app ARGS` with these open file descriptors as its 0, 1 and 2."""
        conn = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        conn.connect(self.socket_path)
        request = json.dumps({"args": args, "env": dict(env), "cwd": str(cwd)}).encode()
        socket.send_fds(conn, [request], [stdin, stdout, stderr])
        (pid,) = STATUS.unpack(conn.recv(STATUS.size))
        return ForkedProcess([sys.executable, "-m", "app", *args], conn, pid)


_server: PreforkServer | None = None
_server_lock = threading.Lock()


def server() -> PreforkServer:
    """This process's prefork server, started on first use (about 3 CPU s, once)."""
    global _server
    with _server_lock:
        if _server is None or _server._proc.poll() is not None:
            _server = PreforkServer()
        return _server


def popen(args: list[str], *, env: dict[str, str], cwd: Path | str, log: IO[bytes]):
    """`python -m app ARGS` in a session of its own, its output appended to `log`."""
    with open(os.devnull, "rb") as devnull:
        return server().spawn(
            args,
            env=env,
            cwd=cwd,
            stdin=devnull.fileno(),
            stdout=log.fileno(),
            stderr=log.fileno(),
        )


def run(
    args: list[str],
    *,
    env: dict[str, str],
    cwd: Path | str = REPO,
    timeout: float,
    input: str | None = None,
    check: bool = True,
) -> subprocess.CompletedProcess:
    """`subprocess.run([python, -m, app, *args], input=input, check=check, capture_output=True,
    text=True, timeout=timeout)`: forked, or exec'd where prefork is off."""
    command = [sys.executable, "-m", "app", *args]
    if not enabled():
        return subprocess.run(
            command,
            cwd=cwd,
            env=env,
            input=input,
            check=check,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    data = (input or "").encode()
    if len(data) > 60_000:  # written whole before the command reads: it must fit the pipe
        raise ValueError(f"input of {len(data)} bytes: more than a pipe holds")
    in_r, in_w = os.pipe()
    out_r, out_w = os.pipe()
    err_r, err_w = os.pipe()
    try:
        os.write(in_w, data)
        os.close(in_w)
        proc = server().spawn(args, env=env, cwd=cwd, stdin=in_r, stdout=out_w, stderr=err_w)
    finally:
        for fd in (in_r, out_w, err_w):
            os.close(fd)
    chunks: dict[int, list[bytes]] = {out_r: [], err_r: []}
    deadline = time.monotonic() + timeout
    with selectors.DefaultSelector() as selector:
        for fd in chunks:
            selector.register(fd, selectors.EVENT_READ)
        while selector.get_map():
            left = deadline - time.monotonic()
            if left <= 0:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                for fd in selector.get_map():
                    os.close(fd)
                raise subprocess.TimeoutExpired(command, timeout)
            for key, _ in selector.select(timeout=left):
                chunk = os.read(key.fd, 65536)
                if chunk:
                    chunks[key.fd].append(chunk)
                else:
                    selector.unregister(key.fd)
                    os.close(key.fd)
    code = proc.wait(max(deadline - time.monotonic(), 1.0))
    stdout, stderr = (b"".join(chunks[fd]).decode() for fd in (out_r, err_r))
    if check and code != 0:
        raise subprocess.CalledProcessError(code, command, stdout, stderr)
    return subprocess.CompletedProcess(command, code, stdout, stderr)


if __name__ == "__main__":
    serve_forever(sys.argv[1])
