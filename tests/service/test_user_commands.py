"""`python -m app users ...` on the server's machine, then the API with what it printed."""

from __future__ import annotations

import subprocess

from tests import prefork


def users(svc, *args: str, stdin: str | None = None) -> subprocess.CompletedProcess:
    return prefork.run(["users", *args], env=svc.env, input=stdin, check=False, timeout=120)


def login(svc, name: str, password: str) -> int:
    with svc.anonymous() as client:
        return client.post("/api/auth/login", json={"name": name, "password": password}).status_code


def test_create_prints_a_password_and_the_first_token_on_the_last_line(fresh_service):
    fresh_service.start_server(worker=False)
    made = users(fresh_service, "create", "Carla", "--role", "engineer")
    assert made.returncode == 0, made.stderr
    lines = made.stdout.strip().splitlines()
    token = lines[-1]
    assert token.startswith("tpms_") and " " not in token, "the token alone on the last line"
    password = next(line.split(": ", 1)[1] for line in lines if line.startswith("password: "))
    with fresh_service.client(token) as script:
        me = script.get("/api/auth/me").json()
        assert (me["name"], me["role"], me["via"]) == ("carla", "engineer", "token")
    assert login(fresh_service, "carla", password) == 200

    listed = users(fresh_service, "list")
    assert any(
        line.split()[1:4] == ["carla", "engineer", "active"] for line in listed.stdout.splitlines()
    )

    assert users(fresh_service, "set-role", "carla", "viewer").returncode == 0
    with fresh_service.client(token) as script:
        assert script.get("/api/auth/me").json()["role"] == "viewer"

    reset = users(fresh_service, "reset-password", "carla")
    new_password = reset.stdout.strip().rsplit(": ", 1)[1]
    assert login(fresh_service, "carla", password) == 401, "the old password is gone"
    assert login(fresh_service, "carla", new_password) == 200
    chosen = users(
        fresh_service,
        "reset-password",
        "carla",
        "--password-stdin",
        stdin="correct horse battery\n",
    )
    assert chosen.returncode == 0 and "correct horse" not in chosen.stdout, "not echoed"
    assert login(fresh_service, "carla", "correct horse battery") == 200

    assert users(fresh_service, "disable", "carla").returncode == 0
    with fresh_service.client(token) as script:
        assert script.get("/api/vehicles").status_code == 401
    assert users(fresh_service, "enable", "carla").returncode == 0
    with fresh_service.client(token) as script:
        assert script.get("/api/vehicles").status_code == 200

    with fresh_service.client() as admin:
        actions = [(e["actor_name"], e["action"]) for e in reversed(admin.get("/api/audit").json())]
    cli = [a for a in actions if a[0].startswith("cli:")]
    # Each change that ends a session says so: the login after `create` ended with the role
    # change; the logins after each password were ended by the next change.
    assert [a[1] for a in cli] == [
        "user.create",
        "token.create",
        "user.set_role",
        "session.end_all",
        "user.set_password",
        "user.set_password",
        "session.end_all",
        "user.disable",
        "session.end_all",
        "user.enable",
    ], cli


def test_bad_commands_say_what_is_wrong_and_change_nothing(fresh_service):
    fresh_service.start_server(worker=False)
    assert users(fresh_service, "create", "dora", "--role", "viewer").returncode == 0
    again = users(fresh_service, "create", "Dora", "--role", "admin")
    assert again.returncode == 2 and "already exists" in again.stderr
    bad_name = users(fresh_service, "create", "no spaces please", "--role", "viewer")
    assert bad_name.returncode == 2 and "name:" in bad_name.stderr
    short = users(fresh_service, "reset-password", "dora", "--password-stdin", stdin="short\n")
    assert short.returncode == 2 and "password: must be 8-1024 characters" in short.stderr
    nobody = users(fresh_service, "disable", "nobody")
    assert nobody.returncode == 2 and "no user is named 'nobody'" in nobody.stderr
    listed = users(fresh_service, "list").stdout
    assert listed.count("dora") == 1 and "admin" not in listed
