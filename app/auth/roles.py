"""Roles and the actor a request (or a command) acts as.

Roles are ordered: each may do what the ones below it may. Grafana's three, by the lab's words:
a viewer reads everything; an engineer also uploads, edits drive metadata, reprocesses and
manages calibrations; an admin also manages users, vehicles (their ABS spec) and deletes.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Role(StrEnum):
    viewer = "viewer"
    engineer = "engineer"
    admin = "admin"

    @property
    def rank(self) -> int:
        return ROLES.index(self)

    def covers(self, needed: Role) -> bool:
        """Whether this role may do what `needed` may."""
        return self.rank >= needed.rank


ROLES = (Role.viewer, Role.engineer, Role.admin)  # lowest first


class Via(StrEnum):
    """How an actor proved who it is."""

    session = "session"  # the browser's login cookie
    token = "token"  # an API token (Authorization: Bearer)
    bootstrap = "bootstrap"  # TPMS_BOOTSTRAP_TOKEN, for automation
    password = "password"  # a login attempt
    cli = "cli"  # `python -m app users ...` on the server itself
    system = "system"  # the service's own doing (the demo fleet)


@dataclass(frozen=True)
class Actor:
    """Who does something, with which role, and from where; every write records it."""

    name: str
    role: Role
    via: Via
    user_id: int | None = None
    token_id: int | None = None
    session_id: int | None = None
    address: str | None = None

    @classmethod
    def local(cls, name: str, via: Via = Via.cli) -> Actor:
        """An admin acting on the server itself (the command line, the demo seed)."""
        return cls(name=name, role=Role.admin, via=via, address="local")
