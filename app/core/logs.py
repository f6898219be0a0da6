"""Logging for every entry point, from one configuration.

`configure` is called once by each process that starts the app: the CLI (`python -m app ...`,
which covers `serve`, `worker` and the embedded worker), every uvicorn web process (`LOG_CONFIG`
is handed to uvicorn, which applies it in each process it starts) and the worker's job server
(whose per-drive children inherit it). Every line has one format, with the process id (several
processes write to one log) and, while a drive is being handled, ``drive=<id>``:

    2026-12-14 03:27:16,365 14138 INFO app.worker.runner drive=12: done
"""

from __future__ import annotations

import contextvars
import logging
import logging.config
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

FORMAT = "%(asctime)s %(process)d %(levelname)s %(name)s%(drive)s: %(message)s"

_drive_id: contextvars.ContextVar[int | None] = contextvars.ContextVar("drive_id", default=None)


class DriveContext(logging.Filter):
    """Puts ``drive=<id>`` on every record logged while a drive is being handled."""

    def filter(self, record: logging.LogRecord) -> bool:
        drive_id = _drive_id.get()
        record.drive = "" if drive_id is None else f" drive={drive_id}"
        return True


@contextmanager
def drive_context(drive_id: int) -> Iterator[None]:
    """Lines logged inside (in this thread, and in threads started with `in_this_context`)
    carry the drive's id."""
    token = _drive_id.set(drive_id)
    try:
        yield
    finally:
        _drive_id.reset(token)


def in_this_context(target: Any) -> Any:
    """`target` wrapped to run in a copy of the current context: a new thread starts with an
    empty one, so a heartbeat thread would otherwise lose its drive's id."""
    context = contextvars.copy_context()
    return lambda *args, **kwargs: context.run(target, *args, **kwargs)


def log_config(level: str = "INFO") -> dict[str, Any]:
    return {
        "version": 1,
        "disable_existing_loggers": False,
        "filters": {"drive": {"()": DriveContext}},
        "formatters": {"line": {"format": FORMAT}},
        "handlers": {
            "stderr": {
                "class": "logging.StreamHandler",
                "stream": "ext://sys.stderr",
                "formatter": "line",
                "filters": ["drive"],
            }
        },
        "root": {"level": level, "handlers": ["stderr"]},
        "loggers": {
            # uvicorn's loggers keep no handlers of their own: their lines take this format.
            "uvicorn": {"handlers": [], "propagate": True},
            "uvicorn.error": {"handlers": [], "propagate": True},
            "uvicorn.access": {"handlers": [], "propagate": True},
            # A line per request a client of ours makes (the upload command) is noise between
            # its own lines; their failures are reported where they happen.
            "httpx": {"level": "WARNING"},
            "httpcore": {"level": "WARNING"},
            # Alembic lists every plugin it sets up at each migration check.
            "alembic.runtime.plugins": {"level": "WARNING"},
        },
    }


LOG_CONFIG = log_config()


def configure(level: str = "INFO") -> None:
    logging.config.dictConfig(log_config(level))
