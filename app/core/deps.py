"""What a request handler can ask for; named aliases keep route signatures readable."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Request

from app.core.config import Settings
from app.core.db import Database
from app.worker.queue import JobQueue


@dataclass
class AppContext:
    settings: Settings
    db: Database
    queue: JobQueue


def get_context(request: Request) -> AppContext:
    return request.app.state.context


Context = Annotated[AppContext, Depends(get_context)]
