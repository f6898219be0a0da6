"""Two admins at once (issue 22, defect 13), on a real SQLite file and a real PostgreSQL: each
change of a vehicle is recorded against the value it replaced, and two admins demoting each
other at the same moment leave one admin, not none."""

from __future__ import annotations

import threading

import pytest

from app.audit import repository as audit_rows
from app.auth import service as auth
from app.auth.roles import Actor, Role, Via
from app.core.errors import ConflictError
from app.vehicles import service as vehicles
from app.vehicles.schemas import VehicleCreate, VehicleUpdate
from tests.service.drive_files import v70

CLI = Actor.local("test", Via.cli)


def at_once(*calls) -> list[BaseException | None]:
    """Run the calls in threads released together; what each raised (None: returned)."""
    start = threading.Barrier(len(calls))
    outcomes: list[BaseException | None] = [None] * len(calls)

    def run(i, call):
        start.wait()
        try:
            call()
        except BaseException as exc:  # the test reads it
            outcomes[i] = exc

    threads = [threading.Thread(target=run, args=(i, c)) for i, c in enumerate(calls)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    return outcomes


def admin(db, name: str) -> Actor:
    user = auth.create_user(db=db, actor=CLI, name=name, role=Role.admin, password="p" * 12)
    return Actor(name=user.name, role=Role.admin, via=Via.session, user_id=user.id)


def test_each_change_is_audited_against_the_value_it_replaced(db):
    first, second = admin(db, "first"), admin(db, "second")
    vehicle = vehicles.create(db=db, actor=CLI, data=VehicleCreate(**(v70() | {"tire": "t0"})))
    calls = [
        (
            lambda who=who, i=i: vehicles.update(
                db=db, actor=who, vehicle_id=vehicle.id, data=VehicleUpdate(tire=f"t{i}")
            )
        )
        for i, who in enumerate([first, second] * 5, start=1)
    ]
    assert at_once(*calls) == [None] * 10
    with db.read_session() as session:
        events, _ = audit_rows.search(
            session,
            actor=None,
            object_type="vehicle",
            object_id=vehicle.id,
            vehicle_id=None,
            action="vehicle.update",
            since=None,
            until=None,
            limit=None,
            offset=0,
        )
    chain = sorted((e.id, e.details["tire"]) for e in events)
    assert len(chain) == 10, chain
    # Each one's "before" is the one before's "after": none read a value another replaced.
    seen = ["t0"] + [after for _, (_, after) in chain]
    assert [before for _, (before, _) in chain] == seen[:-1], chain


@pytest.mark.parametrize("attempt", range(3))
def test_two_admins_demoting_each_other_at_once_leave_one(db, attempt):
    one, two = admin(db, f"one{attempt}"), admin(db, f"two{attempt}")
    outcomes = at_once(
        lambda: auth.update_user(db=db, actor=one, user_id=two.user_id, role=Role.viewer),
        lambda: auth.update_user(db=db, actor=two, user_id=one.user_id, role=Role.viewer),
    )
    refused = [o for o in outcomes if o is not None]
    assert len(refused) == 1 and isinstance(refused[0], ConflictError), outcomes
    assert "last enabled admin" in str(refused[0])
    roles = {auth.user_named(db=db, name=n).role for n in (one.name, two.name)}
    assert roles == {"admin", "viewer"}, roles


def test_the_last_admin_cannot_be_demoted_or_disabled(db):
    only, other = admin(db, "only"), admin(db, "other")
    auth.update_user(db=db, actor=only, user_id=other.user_id, disabled=True)
    for change in ({"role": Role.engineer}, {"disabled": True}):
        with pytest.raises(ConflictError, match="last enabled admin"):
            auth.update_user(db=db, actor=CLI, user_id=only.user_id, **change)
    auth.update_user(db=db, actor=CLI, user_id=other.user_id, disabled=False)
    auth.update_user(db=db, actor=CLI, user_id=only.user_id, role=Role.engineer)  # one is left
