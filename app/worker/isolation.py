"""Each drive's pipeline runs in a child process with a memory and a wall-clock limit.

A hostile or pathological drive (one that needs more memory than the machine has, or runs for
hours) must end `failed` with a reason, once, and never take the worker down: a thread cannot
be stopped, and a worker killed by the kernel for memory would be restarted only to take the
same drive again. So the work runs in a child under ``RLIMIT_AS`` (an allocation beyond it is a
`MemoryError` there, not the OOM killer here) and is killed when it runs out of time.

Children fork from a forkserver that has imported and warmed the pipeline (numba kernels
loaded), so a job starts in milliseconds, not the second a fresh interpreter needs. The
forkserver itself is a fork of the worker where that is safe (`prepare`, at the worker's start,
while it has one thread): it begins with the worker's imports loaded and adds the pipeline's,
instead of a new interpreter's ~3 CPU s.

The limit is what a job may add to the address space it is born with. That inherited space is
mostly reservations, not memory: pyarrow's mimalloc reserves 1 GiB at its first allocation, and
LLVM, OpenBLAS and the thread stacks add more, ~1.8 GB in all against ~0.2 GB resident. An
absolute limit would have been eaten by whichever library reserved most.
"""

from __future__ import annotations

import multiprocessing
import os
import resource
import signal
import socket
import sys
import threading
from collections.abc import Callable
from typing import Any

from app.core import forking
from app.core.errors import ServiceUnavailableError
from app.worker.supervisor import describe_exit, exit_with_parent

_context_lock = threading.Lock()
_context: Any = None


# What `ps` calls the job server and each job: a fork keeps its parent's command line.
JOB_SERVER_NAME, JOB_NAME = "app jobs", "app job"
# What the job server imports (and so warms) before its first job, forked or exec'd.
JOB_SERVER_PRELOAD = ["app.worker.warm"]


class JobLimitError(Exception):
    """The job passed its memory or time limit; `str(exc)` says which, for the drive's error."""


def _get_context() -> Any:
    global _context
    with _context_lock:
        if _context is None:
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(JOB_SERVER_PRELOAD)
            _context = ctx
        return _context


def _child(conn: Any, memory_bytes: int, target: Callable, args: tuple) -> None:
    # The forkserver ends with its worker (even after kill -9); the job ends with the server.
    # SIGKILL: the job ignores SIGTERM and SIGINT (app.worker.warm), which a service manager or
    # a terminal sends to the whole process group, because its worker decides what to do with
    # a stopped job (hand it back) and must not find it dead first.
    exit_with_parent(os.getppid(), signal.SIGKILL)
    forking.name_process(JOB_NAME)
    limit = address_space_bytes() + memory_bytes
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    # Each outcome is decided inside a handler but sent after it: out of memory, the frames the
    # traceback holds (and their arrays) must be freed before there is room to say so.
    try:
        message: tuple = ("ok", target(*args))
    except MemoryError:
        message = ("memory", None)
    except ServiceUnavailableError as exc:  # the object store is down: worth another try
        message = ("unavailable", exc.detail)
    except Exception as exc:  # reported to the parent, which fails the drive with it
        message = ("error", f"{type(exc).__name__}: {exc}")
    try:
        conn.send(message)
    except MemoryError:  # the result itself did not fit in what was left to pickle it
        message = ("memory", None)
        conn.send(message)
    finally:
        conn.close()


def address_space_bytes() -> int:
    """This process's virtual size (what ``RLIMIT_AS`` counts); 0 where /proc is missing."""
    try:
        with open("/proc/self/statm") as fh:
            pages = int(fh.read().split()[0])
    except OSError:
        return 0
    return pages * resource.getpagesize()


def _fork_job_server() -> None:
    """Start multiprocessing's forkserver as a fork of this process, where it can.

    What `ForkServer.ensure_running` does, with `os.fork` in place of its exec of a new
    interpreter, and its state filled in so that it finds the server running. That state is
    private: this knows its form up to Python 3.12 (3.13 adds an authentication key), and
    elsewhere, or with other threads running, lets multiprocessing exec its server as before.
    """
    from multiprocessing import connection, forkserver, resource_tracker, util

    server: Any = forkserver._forkserver
    if sys.version_info >= (3, 13) or not forking.can_fork():
        return
    with server._lock:
        if server._forkserver_pid is not None:
            return
        resource_tracker.ensure_running()  # its fd is handed to each job, as multiprocessing does
        with socket.socket(socket.AF_UNIX) as listener:
            address = connection.arbitrary_address("AF_UNIX")  # type: ignore[attr-defined]
            listener.bind(address)
            if not util.is_abstract_socket_namespace(address):
                os.chmod(address, 0o600)
            listener.listen()
            # Every client holds the write end: the server ends at EOF, when its worker has.
            alive_r, alive_w = os.pipe()
            pid = os.fork()
            if pid == 0:
                os.close(alive_w)
                forking.name_process(JOB_SERVER_NAME)
                # Not the worker's exit handlers: they are for the worker's own resources
                # (and in-process callers, a test run's). A job server ends at its worker's EOF.
                forking.run_as_child(
                    lambda: forkserver.main(listener.fileno(), alive_r, JOB_SERVER_PRELOAD),
                    exit_handlers=False,
                )
            os.close(alive_r)
        server._forkserver_address = address
        server._forkserver_alive_fd = alive_w
        server._forkserver_pid = pid


def prepare(memory_mb: int) -> None:
    """Start the forkserver now (it imports and warms the pipeline, about a second), not
    when the first drive arrives. Called first thing in the worker, to fork it while that is
    safe; the worker's later threads and connections are not in it."""
    _get_context()
    _fork_job_server()
    run_limited(os.getpid, (), timeout_s=120, memory_mb=memory_mb)


def run_limited(target: Callable, args: tuple, *, timeout_s: float, memory_mb: int) -> Any:
    """`target(*args)` in a child process; its return value, or `JobLimitError`.

    `target` and its arguments and result must pickle. Other exceptions in the child come back
    as a `RuntimeError` with their text, a storage outage as `ServiceUnavailableError`.
    """
    ctx = _get_context()
    receiver, sender = ctx.Pipe(duplex=False)
    proc = ctx.Process(
        target=_child, args=(sender, memory_mb * 1024 * 1024, target, args), daemon=True
    )
    proc.start()
    sender.close()  # the child has its own end: EOF here once it exits
    try:
        if not receiver.poll(timeout_s):
            raise JobLimitError(
                f"the pipeline took longer than the limit of {timeout_s:g} s per drive "
                "(TPMS_JOB_TIMEOUT_S)"
            )
        try:
            kind, payload = receiver.recv()
        except EOFError:
            proc.join(5)
            # Python's own allocations raise MemoryError (below); native code that cannot
            # allocate (OpenBLAS) exits instead, and the kernel's OOM killer sends SIGKILL.
            raise JobLimitError(
                f"the pipeline process ended without a result ({describe_exit(proc.exitcode)}), "
                f"most likely out of memory: the limit of {memory_mb} MB per drive "
                "(TPMS_JOB_MEMORY_MB)"
            ) from None
    finally:
        receiver.close()
        if proc.is_alive():
            proc.kill()
        proc.join()
    if kind == "memory":
        raise JobLimitError(
            f"the pipeline needed more than the limit of {memory_mb} MB per drive "
            "(TPMS_JOB_MEMORY_MB)"
        )
    if kind == "unavailable":
        raise ServiceUnavailableError(payload)
    if kind == "error":
        raise RuntimeError(payload)
    return payload
