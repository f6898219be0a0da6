"""The audit trail holds exactly the changes made, who made them and from where; it can be
filtered, each vehicle and drive shows its own history, and nothing can rewrite it."""

from __future__ import annotations

from datetime import UTC, datetime

import pytest
import sqlalchemy as sa

from app.core.config import Settings
from tests.service.conftest import wait_for
from tests.service.drive_files import parquet_bytes, simulated, v70


def events(api, **params) -> list[tuple]:
    """(who, action, object type, object id) of the matching events, oldest first."""
    found = api.get("/api/audit", params=params)
    assert found.status_code == 200, found.text
    return [
        (e["actor_name"], e["action"], e["object_type"], e["object_id"])
        for e in reversed(found.json())
    ]


def test_the_trail_holds_exactly_the_changes_the_test_made(fresh_service):
    fresh_service.env["TPMS_CALIBRATION_MIN_DRIVING_S"] = "10"
    fresh_service.start_server()
    admin_name, admin_password = fresh_service.user("admin")
    engineer_name, _ = fresh_service.user("engineer")
    fresh_service.user("viewer")
    admin, engineer, viewer = (fresh_service.token(r) for r in ("admin", "engineer", "viewer"))
    with fresh_service.client() as bootstrap:
        users = {
            u["name"]: u["id"] for u in bootstrap.get("/api/users", params={"limit": 1000}).json()
        }
        setup = bootstrap.get("/api/audit").json()
    started = datetime.now(UTC).replace(tzinfo=None).isoformat()
    assert [e["action"] for e in reversed(setup)] == [
        "user.create",
        "user.create",
        "user.create",
        "token.create",
        "token.create",
        "token.create",
    ], "the set-up: three users, a token each"

    with fresh_service.client(admin) as a, fresh_service.client(engineer) as e:
        vehicle = a.post("/api/vehicles", json=v70()).json()["id"]
        assert a.patch(f"/api/vehicles/{vehicle}", json={"teeth": 50}).status_code == 200
        assert a.patch(f"/api/vehicles/{vehicle}", json={"teeth": 48}).status_code == 200
        assert a.patch(f"/api/vehicles/{vehicle}", json={"tire": "Conti"}).status_code == 200
        assert a.patch(f"/api/vehicles/{vehicle}", json={"tire": "Conti"}).status_code == 200
        drives = []
        for seed in (601, 602):
            sim = simulated(seconds=30.0, seed=seed, low_rr=False)
            sent = e.post(
                f"/api/vehicles/{vehicle}/drives",
                files={"file": (f"{seed}.parquet", parquet_bytes(sim))},
            )
            assert sent.status_code == 202, sent.text
            drives.append(wait_for(e, sent.json()["id"])["id"])
        again = e.post(
            f"/api/vehicles/{vehicle}/drives",
            files={
                "file": (
                    "again.parquet",
                    parquet_bytes(simulated(seconds=30.0, seed=601, low_rr=False)),
                )
            },
        )
        assert again.status_code == 200, "the same bytes again: nothing new, nothing recorded"
        assert e.patch(f"/api/drives/{drives[0]}", json={"label": "nominal"}).status_code == 200
        assert e.post(f"/api/drives/{drives[1]}/reprocess").status_code == 202
        wait_for(e, drives[1])
        first = e.post(f"/api/vehicles/{vehicle}/calibrations", json={"drive_ids": [drives[0]]})
        assert first.status_code == 201, first.text
        second = e.post(f"/api/vehicles/{vehicle}/calibrations", json={"drive_ids": [drives[1]]})
        assert second.status_code == 201, second.text
        first_id, second_id = first.json()["id"], second.json()["id"]
        assert e.post(f"/api/calibrations/{first_id}/activate").status_code == 200
        assert e.post(f"/api/calibrations/{first_id}/activate").status_code == 200  # no change
        assert a.delete(f"/api/drives/{drives[1]}").status_code == 204
        new_user = a.post("/api/users", json={"name": "temp-1", "role": "viewer"}).json()["id"]
        assert a.patch(f"/api/users/{new_user}", json={"role": "engineer"}).status_code == 200
        assert a.patch(f"/api/users/{new_user}", json={"disabled": True}).status_code == 200
        token = a.post("/api/tokens", json={"name": "nightly"}).json()["id"]
        assert a.delete(f"/api/tokens/{token}").status_code == 204
        assert a.delete(f"/api/vehicles/{vehicle}").status_code == 204

    # Refused and failed attempts change nothing and are not changes.
    with fresh_service.client(viewer) as v:
        assert v.delete(f"/api/vehicles/{vehicle}").status_code == 403
        assert v.post("/api/vehicles", json=v70()).status_code == 403
    with fresh_service.client(engineer) as e:
        assert e.patch("/api/drives/2000000000", json={"label": "x"}).status_code == 404
        assert (
            e.post("/api/vehicles/2000000000/drives", files={"file": ("x", b"1")}).status_code
            == 404
        )
    with fresh_service.anonymous() as browser:
        assert (
            browser.post(
                "/api/auth/login", json={"name": admin_name, "password": "no-no-no"}
            ).status_code
            == 401
        )
        assert (
            browser.post(
                "/api/auth/login", json={"name": admin_name, "password": admin_password}
            ).status_code
            == 200
        )

    admin_id, engineer_id = users[admin_name], users[engineer_name]
    with fresh_service.client() as bootstrap:
        made = events(bootstrap, since=started)
        expected = [
            (admin_name, "vehicle.create", "vehicle", vehicle),
            (admin_name, "vehicle.update_abs_spec", "vehicle", vehicle),
            (admin_name, "vehicle.update_abs_spec", "vehicle", vehicle),
            (admin_name, "vehicle.update", "vehicle", vehicle),
            (engineer_name, "drive.upload", "drive", drives[0]),
            (engineer_name, "drive.upload", "drive", drives[1]),
            (engineer_name, "drive.update", "drive", drives[0]),
            (engineer_name, "drive.reprocess", "drive", drives[1]),
            (engineer_name, "calibration.create", "calibration", first_id),
            (engineer_name, "calibration.create", "calibration", second_id),
            (engineer_name, "calibration.activate", "calibration", first_id),
            (admin_name, "drive.delete", "drive", drives[1]),
            (admin_name, "user.create", "user", new_user),
            (admin_name, "user.set_role", "user", new_user),
            (admin_name, "user.disable", "user", new_user),
            (admin_name, "token.create", "token", token),
            (admin_name, "token.revoke", "token", token),
            (admin_name, "vehicle.delete", "vehicle", vehicle),
            (admin_name, "auth.login_failed", "user", admin_id),
            (admin_name, "auth.login", "user", admin_id),
        ]
        assert made == expected, "\n".join(map(str, made))

        newest_last = reversed(bootstrap.get("/api/audit", params={"since": started}).json())
        full = {e["action"]: e for e in newest_last}  # the newest event of each action
        assert full["vehicle.update_abs_spec"]["details"] == {"teeth": [50, 48]}, "before, after"
        assert full["drive.update"]["details"] == {"label": [None, "nominal"]}
        assert full["calibration.activate"]["details"] == {"active": [second_id, first_id]}
        assert full["auth.login_failed"]["details"] == {"reason": "wrong password"}
        assert full["user.set_role"]["details"] == {"role": ["viewer", "engineer"]}
        assert {e["address"] for e in full.values()} == {"127.0.0.1"}
        assert {e["via"] for e in full.values()} == {"token", "password"}
        assert full["drive.upload"]["token_id"] is not None

        # Filters: by who, by object, by kind of action, by time.
        by_engineer = events(bootstrap, actor=engineer_name, since=started)
        assert by_engineer == [x for x in expected if x[0] == engineer_name]
        assert events(bootstrap, actor=str(engineer_id), since=started) == by_engineer
        assert events(bootstrap, object_type="drive", object_id=drives[1]) == [
            x for x in expected if x[2:] == ("drive", drives[1])
        ]
        assert [x[1] for x in events(bootstrap, action="calibration")] == [
            "calibration.create",
            "calibration.create",
            "calibration.activate",
        ]
        assert events(bootstrap, until="2000-01-01T00:00:00") == []
        # Issue 22, defect 14: the action is a name, not a LIKE pattern ("%" returned all).
        for pattern in ("%", "_rive", "calibration%", "drive_upload"):
            assert events(bootstrap, action=pattern) == [], pattern
        page = bootstrap.get("/api/audit", params={"limit": 2, "since": started})
        assert page.headers["x-total-count"] == str(len(expected)) and len(page.json()) == 2

        # The vehicle's history (kept after its deletion) and the drive's, without addresses.
        with fresh_service.client(viewer) as v:
            history = v.get(f"/api/vehicles/{vehicle}/history").json()
            drive_history = v.get(f"/api/drives/{drives[0]}/history").json()
            assert v.get("/api/audit").status_code == 403, "the full log is for admins"
        assert [
            (e["actor_name"], e["action"], e["object_type"], e["object_id"])
            for e in reversed(history)
        ] == [x for x in expected if x[2] in ("vehicle", "drive", "calibration")]
        assert all(e["address"] is None for e in history)
        assert [e["action"] for e in reversed(drive_history)] == ["drive.upload", "drive.update"]


def test_the_trail_cannot_be_rewritten(fresh_service):
    fresh_service.start_server(worker=False)
    fresh_service.user("viewer")  # an event
    settings = Settings(
        data_dir=fresh_service.data_dir, database_url=fresh_service.env.get("TPMS_DATABASE_URL")
    )
    engine = sa.create_engine(settings.sqlalchemy_url)
    try:
        for statement in (
            "UPDATE audit_event SET actor_name = 'someone else'",
            "DELETE FROM audit_event",
        ):
            with pytest.raises(sa.exc.DBAPIError, match="append-only"), engine.begin() as conn:
                conn.execute(sa.text(statement))
        with engine.connect() as conn:
            assert conn.execute(sa.text("SELECT count(*) FROM audit_event")).scalar() == 1
            names = conn.execute(sa.text("SELECT actor_name FROM audit_event")).scalars().all()
        assert names == ["bootstrap"]
    finally:
        engine.dispose()
