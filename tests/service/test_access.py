"""Who may do what, over real HTTP against a real server: the route x role matrix generated from
the route table, and each way in that must be refused."""

from __future__ import annotations

import re
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from app.auth import service as auth
from app.auth.deps import CSRF_HEADER, SESSION_COOKIE, route_table
from app.auth.redirects import login_url
from app.auth.roles import ROLES, Actor, Role, Via
from app.core.config import Settings
from app.core.db import Database
from app.core.errors import ConflictError
from app.core.security import CONTENT_SECURITY_POLICY
from app.main import create_app
from tests.conftest import SQLITE
from tests.service.conftest import wait_for
from tests.service.drive_files import parquet_bytes, simulated, v70

# The only routes anyone may reach without a credential.
PUBLIC = {
    ("/healthz", "GET"),
    ("/api/auth/login", "POST"),
    ("/login", "GET"),
    ("/static/style.css", "GET"),
    ("/static/js/login.js", "GET"),
    ("/static/js/next.js", "GET"),  # login.js imports it
}
SAFE = {"GET", "HEAD", "OPTIONS"}
MISSING_ID = 2_000_000_000  # an id no test makes: changes that are allowed touch nothing


def routes() -> list[tuple[str, str, Role | str | None]]:
    return route_table(create_app(Settings(data_dir="/nonexistent")))


def test_every_route_declares_its_access_and_only_the_login_and_health_are_public():
    table = routes()
    undeclared = [(path, method) for path, method, access in table if access is None]
    assert not undeclared, f"routes that declare no role: {undeclared}"
    public = {(path, method) for path, method, access in table if access == "public"}
    assert public == PUBLIC, f"public routes differ: {public ^ PUBLIC}"


def policy(path: str, method: str) -> Role:
    """The issue's roles as rules (not a list of routes): a viewer reads everything; an engineer
    also uploads, edits drive metadata, reprocesses and manages calibrations; an admin also
    manages users, vehicles (their ABS spec), deletes, reprocesses the whole fleet, and reads
    the audit log. Everyone manages their own tokens and session."""
    if path.startswith(("/api/users", "/api/audit", "/audit")):
        return Role.admin
    if path.startswith(("/api/tokens", "/api/auth/")):
        return Role.viewer
    if re.fullmatch(r"/api/markers/\{marker_id\}", path):
        return Role.engineer  # an engineer's notes on a drive, as its label: theirs to delete
    if re.fullmatch(r"/api/campaigns/\{campaign_id\}/drives/\{drive_id\}", path):
        return Role.engineer  # a drive taken out of a campaign stays: nothing is deleted
    if method == "POST" and path.startswith("/api/detection-settings"):
        return Role.admin  # they change every verdict of the fleet
    if method == "DELETE":
        return Role.admin
    if method == "POST" and path == "/api/reprocess":  # every drive of the fleet
        return Role.admin
    if method in ("POST", "PATCH") and re.fullmatch(r"/api/vehicles(/\{vehicle_id\})?", path):
        return Role.admin
    if method in ("POST", "PATCH", "PUT"):
        return Role.engineer
    return Role.viewer


def test_the_declared_roles_follow_the_policy():
    """The matrix below checks that routes enforce what they declare; this checks that what
    they declare is the policy (a delete declared `Viewer` would pass the matrix)."""
    wrong = [
        f"{method} {path}: declares {access}, the policy says {policy(path, method)}"
        for path, method, access in routes()
        if access not in (None, "public") and access != policy(path, method)
    ]
    assert not wrong, "\n".join(wrong)


def test_the_schema_states_each_operations_role_as_the_route_table_does(api):
    schema = api.get("/openapi.json").json()
    stated = {
        (path, method.upper()): operation.get("x-required-role")
        for path, operations in schema["paths"].items()
        for method, operation in operations.items()
    }
    declared = {(p, m): str(a) for p, m, a in routes() if (p, m) in stated}
    assert stated == declared, "the schema's x-required-role differs from the route table"
    for (path, method), role in stated.items():
        if role != "public":
            responses = schema["paths"][path][method.lower()]["responses"]
            assert {"401", "403", "429"} <= set(responses), f"{method} {path} documents refusals"


@pytest.fixture(scope="module")
def objects(service):
    """One of each object a path can name, and a token per role."""
    with service.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
        upload = api.post(
            f"/api/vehicles/{vehicle['id']}/drives",
            files={"file": ("m.parquet", parquet_bytes(simulated(seconds=20.0, seed=501)))},
        )
        drive = wait_for(api, upload.json()["id"])
        user_id = api.get("/api/auth/me").json()["id"]
        tokens = {str(role): service.token(str(role)) for role in ROLES}
        users = {u["name"]: u["id"] for u in api.get("/api/users", params={"limit": 1000}).json()}
        token_id = api.get("/api/tokens", params={"user_id": 0}).json()[0]["id"]
    assert user_id is None, "the set-up acts as the bootstrap token"
    return {
        "vehicle_id": vehicle["id"],
        "drive_id": drive["id"],
        # A calibration needs minutes of driving; the refusals come before any lookup anyway.
        "calibration_id": MISSING_ID,
        "run_id": MISSING_ID,  # likewise: a reprocess run would re-queue the drive above
        "marker_id": MISSING_ID,
        "campaign_id": MISSING_ID,
        "procedure_id": MISSING_ID,
        "settings_id": MISSING_ID,  # changes go to missing objects; markers have no GET by id
        "change_id": MISSING_ID,  # a swap is found from minutes of driving
        "user_id": users[service.user("viewer")[0]],
        "token_id": token_id,
        "path": "js/app.js",
        "tokens": tokens,
    }


def concrete(path: str, ids: dict, *, missing: bool) -> str:
    def fill(match: re.Match) -> str:
        name = match.group(1)
        if name == "path":
            return ids["path"]
        return str(MISSING_ID if missing else ids[name])

    return re.sub(r"\{(\w+)(?::\w+)?\}", fill, path)


def request(client: httpx.Client, method: str, url: str) -> httpx.Response:
    body = {"json": {}} if method in ("POST", "PATCH", "PUT") else {}
    return client.request(method, url, follow_redirects=False, **body)


GUARDED = [(p, m, a) for p, m, a in routes() if a not in (None, "public")]


# On SQLite only: who may call a route is decided by the app before any query of the route
# runs, the same on either backend; tokens, sessions and users on PostgreSQL have the tests
# below. (The matrix is ~700 requests a backend; the suite's cost is CPU.)
@pytest.mark.parametrize("backend", [SQLITE], indirect=True)
@pytest.mark.parametrize(
    ("path", "method", "needed"), GUARDED, ids=[f"{m} {p}" for p, m, _ in GUARDED]
)
def test_each_role_against_each_route(service, objects, path, method, needed):
    needed = Role(needed)
    existing = concrete(path, objects, missing=False)
    is_page = not path.startswith(("/api/", "/static/", "/vendor/", "/openapi.json"))
    with service.anonymous() as anonymous:
        response = request(anonymous, method, existing)
    if is_page:
        assert response.status_code == 303, f"anonymous {method} {existing}: {response.status_code}"
        # Back to the page after sign-in (home needs no `next`).
        assert response.headers["location"] == login_url(existing), response.headers
    else:
        assert response.status_code == 401, f"anonymous {method} {existing}: {response.text}"
    for role in ROLES:
        with service.client(objects["tokens"][str(role)]) as caller:
            if not role.covers(needed):
                response = request(caller, method, existing)  # a real object: still refused
                assert response.status_code == 403, (
                    f"{role} {method} {existing} needs {needed}: {response.status_code}"
                )
                assert needed in response.json()["detail"], response.text
            else:
                # Changes go to objects that do not exist: the answer shows the role passed.
                url = existing if method in SAFE else concrete(path, objects, missing=True)
                response = request(caller, method, url)
                assert response.status_code not in (401, 403), (
                    f"{role} {method} {url} (needs {needed}) refused: {response.text}"
                )


def test_the_matrix_changed_nothing(service, objects):
    """The refused requests above were aimed at real objects: they are all still there."""
    with service.client() as api:
        assert api.get(f"/api/vehicles/{objects['vehicle_id']}").status_code == 200
        assert api.get(f"/api/drives/{objects['drive_id']}").json()["status"] == "done"
        assert api.get(f"/api/users/{objects['user_id']}").json()["disabled"] is False


# --- each way in that must be refused --------------------------------------------------------


def login(svc, name: str, password: str) -> httpx.Response:
    with svc.anonymous() as client:
        return client.post("/api/auth/login", json={"name": name, "password": password})


def cookie_client(svc, response: httpx.Response) -> httpx.Client:
    client = svc.anonymous()
    client.cookies.set(SESSION_COOKIE, response.cookies[SESSION_COOKIE])
    return client


def test_anonymous_wrong_and_malformed_credentials_are_401(service):
    with service.anonymous() as client:
        bare = client.get("/api/vehicles")
        assert bare.status_code == 401 and bare.headers["www-authenticate"] == "Bearer"
        for header, detail in (
            ("Bearer tpms_not-a-token", "unknown API token"),
            ("Basic dXNlcjpwYXNz", "Authorization must be 'Bearer <API token>'"),
            ("Bearer", "Authorization must be 'Bearer <API token>'"),
        ):
            response = client.get("/api/vehicles", headers={"Authorization": header})
            assert response.status_code == 401, header
            assert response.json()["detail"] == detail
        client.cookies.set(SESSION_COOKIE, "made-up")
        forged = client.get("/api/vehicles")
        assert forged.status_code == 401, "a cookie the server never issued"


def test_a_revoked_token_is_refused_at_once_and_its_use_was_recorded(service):
    token = service.token("viewer")
    with service.client(token) as script:
        assert script.get("/api/vehicles").status_code == 200
        mine = script.get("/api/tokens").json()
        used = next(t for t in mine if token.startswith(t["prefix"]))
        assert used["last_used_at"] is not None, "a used token says when"
        assert "token" not in used and "token_hash" not in used, "lists never hold secrets"
        assert script.delete(f"/api/tokens/{used['id']}").status_code == 204
        refused = script.get("/api/vehicles")
    assert refused.status_code == 401 and refused.json()["detail"] == "this API token was revoked"


def test_a_token_never_acts_above_its_owner(service):
    with service.client(service.token("viewer")) as viewer:
        higher = viewer.post("/api/tokens", json={"name": "escalate", "role": "admin"})
        assert higher.status_code == 403, higher.text
        same = viewer.post("/api/tokens", json={"name": "fine", "role": "viewer"})
        assert same.status_code == 201 and same.json()["token"].startswith("tpms_")
        others = viewer.get("/api/tokens", params={"user_id": 0})
        assert others.status_code == 403, "only admins list everyone's tokens"
    with service.client() as admin:
        someone_elses = admin.get("/api/tokens", params={"user_id": 0}).json()[0]["id"]
    with service.client(service.token("engineer")) as engineer:
        gone = engineer.delete(f"/api/tokens/{someone_elses}")
        assert gone.status_code == 404, "another user's token is not even found"


def test_a_session_cookie_needs_csrf_for_changes_and_belongs_to_its_user(service):
    name, password = service.user("admin")
    signed_in = login(service, name, password)
    assert signed_in.status_code == 200, signed_in.text
    cookie = signed_in.headers["set-cookie"]
    for flag in ("HttpOnly", "SameSite=lax", "Path=/", "Max-Age="):
        assert flag.lower() in cookie.lower(), f"{flag} missing from {cookie}"
    assert "secure" not in cookie.lower(), "plain HTTP here; Secure only over HTTPS"
    csrf = signed_in.json()["csrf_token"]
    with cookie_client(service, signed_in) as browser:
        assert browser.get("/api/vehicles").status_code == 200, "reads need no CSRF token"
        me = browser.get("/api/auth/me").json()
        assert me["name"] == name and me["csrf_token"] == csrf and me["via"] == "session"
        no_csrf = browser.post("/api/vehicles", json=v70())
        assert no_csrf.status_code == 403 and CSRF_HEADER in no_csrf.json()["detail"]
        wrong = browser.post("/api/vehicles", json=v70(), headers={CSRF_HEADER: "x" * 43})
        assert wrong.status_code == 403
        # Another user's CSRF token with this cookie: refused too.
        other_name, other_password = service.user("engineer")
        other = login(service, other_name, other_password)
        theirs = browser.post(
            "/api/vehicles", json=v70(), headers={CSRF_HEADER: other.json()["csrf_token"]}
        )
        assert theirs.status_code == 403
        with cookie_client(service, other) as other_browser:
            assert other_browser.get("/api/auth/me").json()["name"] == other_name
        ok = browser.post("/api/vehicles", json=v70(), headers={CSRF_HEADER: csrf})
        assert ok.status_code == 201, ok.text
        out = browser.post("/api/auth/logout", headers={CSRF_HEADER: csrf})
        assert out.status_code == 204
        assert 'tpms_session=""' in out.headers["set-cookie"], "logout clears the cookie"
    with cookie_client(service, signed_in) as copied:  # the cookie, kept after logout
        after = copied.get("/api/vehicles")
    assert after.status_code == 401 and "ended" in after.json()["detail"]


def test_behind_an_https_proxy_the_cookie_is_secure_and_hsts_is_sent(service):
    """The proxy (nginx in docker-compose.yml) says the scheme in X-Forwarded-Proto; loopback
    is a trusted proxy by default (TPMS_FORWARDED_ALLOW_IPS)."""
    name, password = service.user("viewer")
    with service.anonymous() as client:
        response = client.post(
            "/api/auth/login",
            json={"name": name, "password": password},
            headers={"X-Forwarded-Proto": "https"},
        )
    assert response.status_code == 200, response.text
    assert "; secure" in response.headers["set-cookie"].lower()
    assert response.headers["strict-transport-security"] == "max-age=31536000"


def test_a_wrong_password_a_disabled_user_and_a_changed_role(service):
    name, password = service.user("engineer")
    assert login(service, name, password + "x").status_code == 401
    assert login(service, "nobody-" + name, password).json()["detail"] == "wrong name or password"
    with service.client() as admin:
        new = admin.post(
            "/api/users", json={"name": f"leaver-{name}", "role": "engineer", "password": password}
        ).json()
        session = login(service, new["name"], password)
        token = admin.post("/api/tokens", json={"name": "t", "user_id": new["id"]}).json()["token"]
        demoted = admin.patch(f"/api/users/{new['id']}", json={"role": "viewer"})
        assert demoted.json()["role"] == "viewer"
        with service.client(token) as script:
            refused = script.post(f"/api/drives/{MISSING_ID}/reprocess")
            assert refused.status_code == 403, "the token follows its owner's role down"
        with cookie_client(service, session) as browser:
            assert browser.get("/api/vehicles").status_code == 401, "a role change ends sessions"
        assert admin.patch(f"/api/users/{new['id']}", json={"disabled": True}).status_code == 200
        with service.client(token) as script:
            assert (
                script.get("/api/vehicles").json()["detail"] == "this API token's user is disabled"
            )
        assert login(service, new["name"], password).status_code == 401


def test_an_expired_session_is_refused(fresh_service):
    fresh_service.env["TPMS_SESSION_TTL_S"] = "2"
    fresh_service.start_server(worker=False)
    name, password = fresh_service.user("viewer")
    signed_in = login(fresh_service, name, password)
    with cookie_client(fresh_service, signed_in) as browser:
        assert browser.get("/api/vehicles").status_code == 200
        time.sleep(2.5)
        expired = browser.get("/api/vehicles")
    assert expired.status_code == 401 and "expired" in expired.json()["detail"]


def test_brute_force_login_is_throttled_per_account_and_per_address(fresh_service):
    fresh_service.env |= {
        "TPMS_LOGIN_MAX_FAILURES_PER_ACCOUNT": "3",
        "TPMS_LOGIN_MAX_FAILURES_PER_ADDRESS": "5",
        "TPMS_LOGIN_WINDOW_S": "60",
    }
    fresh_service.start_server(worker=False)
    name, password = fresh_service.user("viewer")
    for _ in range(3):
        assert login(fresh_service, name, "guess-guess").status_code == 401
    locked = login(fresh_service, name, password)
    assert locked.status_code == 429, "the right password too, once the account is locked"
    assert 1 <= int(locked.headers["retry-after"]) <= 60
    other, other_password = fresh_service.user("engineer")
    assert login(fresh_service, other, other_password).status_code == 200, "others are not"
    for _ in range(2):  # five failures from this address in all
        assert login(fresh_service, other, "guess-guess").status_code == 401
    from_here = login(fresh_service, other, other_password)
    assert from_here.status_code == 429 and "address" in from_here.json()["detail"]
    with fresh_service.client() as admin:
        events = admin.get("/api/audit", params={"action": "auth"}).json()
    actions = [e["action"] for e in reversed(events)]
    assert actions == [
        *["auth.login_failed"] * 3,
        "auth.login_throttled",
        "auth.login",
        *["auth.login_failed"] * 2,
        "auth.login_throttled",
    ], actions
    assert all(e["address"] == "127.0.0.1" for e in events)


def test_parallel_guesses_get_no_more_tries_than_the_limit(fresh_service):
    """Issue 22, defect 2: 60 logins at once for one account, 59 wrong and 1 right, got 43
    answers of 401 (43 guesses checked) against a limit of 5: each counted before any was
    recorded. Two web processes, so the count is shared through the database."""
    fresh_service.env |= {"TPMS_WEB_PROCESSES": "2"}
    fresh_service.start_server(worker=False)
    name, password = fresh_service.user("viewer")
    tries = ["guess-guess"] * 59 + [password]
    start = threading.Barrier(len(tries))

    def attempt(given: str) -> int:
        with fresh_service.anonymous() as client:
            start.wait()
            return client.post(
                "/api/auth/login", json={"name": name, "password": given}
            ).status_code

    with ThreadPoolExecutor(len(tries)) as pool:
        codes = list(pool.map(attempt, tries))
    counted = Counter(codes)
    assert set(counted) <= {200, 401, 429}, counted
    # The limit is on failures: the right password, admitted among the first five and found
    # right, counts as none, so one more guess may be checked after it (a CI run saw 5 + 1).
    assert counted[401] <= 5, f"more wrong guesses than the limit were checked: {counted}"
    assert counted[401] + counted[200] <= 6, counted
    assert counted[401] >= 1 and counted[429] >= 54, counted
    with fresh_service.client() as admin:
        failed = admin.get("/api/audit", params={"action": "auth.login_failed", "limit": 100})
    assert len(failed.json()) == counted[401], "each checked guess audited, no more"


def test_requests_past_the_rate_limit_get_429_with_retry_after(fresh_service):
    fresh_service.env |= {"TPMS_RATE_LIMIT_PER_S": "0.5", "TPMS_RATE_LIMIT_BURST": "3"}
    fresh_service.start_server(worker=False)
    with fresh_service.client() as admin:
        codes = [admin.get("/api/vehicles").status_code for _ in range(4)]
        assert codes == [200, 200, 200, 429], codes
        limited = admin.get("/api/vehicles")
        assert limited.status_code == 429 and 1 <= int(limited.headers["retry-after"]) <= 2
    with fresh_service.anonymous() as anonymous:
        assert anonymous.get("/healthz").status_code == 200, "the health check is not limited"


def test_a_users_tokens_share_one_allowance_and_a_user_holds_at_most_so_many(fresh_service):
    """Issue 22, defect 4: a viewer created 100 tokens, each with an allowance of its own."""
    # A refill too slow to matter however long the requests take on a loaded machine (at 0.5
    # per second a slow run got a fourth request in).
    fresh_service.env |= {"TPMS_RATE_LIMIT_PER_S": "0.001", "TPMS_RATE_LIMIT_BURST": "3"}
    fresh_service.start_server(worker=False)
    name, _ = fresh_service.user("viewer")
    settings = Settings(
        data_dir=fresh_service.data_dir, database_url=fresh_service.env.get("TPMS_DATABASE_URL")
    )
    db = Database.from_settings(settings)
    try:
        viewer = auth.user_named(db=db, name=name)
        as_viewer = Actor(name=name, role=Role.viewer, via=Via.session, user_id=viewer.id)
        made = [
            auth.create_token(db=db, actor=as_viewer, name=f"script {i}")
            for i in range(auth.MAX_TOKENS_PER_USER)
        ]
        with pytest.raises(ConflictError, match="revoke one first"):
            auth.create_token(db=db, actor=as_viewer, name="one too many")
        auth.revoke_token(db=db, actor=as_viewer, token_id=made[0].token.id)
        auth.create_token(db=db, actor=as_viewer, name="in its place")
    finally:
        db.dispose()
    codes = []
    for new in made[1:5]:  # four tokens, one request each
        with fresh_service.client(new.secret) as script:
            codes.append(script.get("/api/vehicles").status_code)
    assert codes == [200, 200, 200, 429], codes


# --- headers ---------------------------------------------------------------------------------


@pytest.mark.parametrize("path", ["/api/vehicles", "/", "/static/js/app.js", "/login", "/nope"])
def test_security_headers_on_every_kind_of_response(service, path):
    with service.anonymous() as client:
        anonymous = client.get(path, follow_redirects=False)
    with service.client() as client:
        signed_in = client.get(path)
    for response in (anonymous, signed_in):
        headers = response.headers
        assert headers["content-security-policy"] == CONTENT_SECURITY_POLICY
        assert "script-src 'self'" in headers["content-security-policy"]
        assert "frame-ancestors 'none'" in headers["content-security-policy"]
        assert headers["x-content-type-options"] == "nosniff"
        assert headers["referrer-policy"] == "same-origin"
        assert "strict-transport-security" not in headers, "HSTS only over HTTPS"


def test_cors_is_off(service):
    origin = {"Origin": "https://elsewhere.example"}
    with service.client() as client:
        preflight = client.options(
            "/api/vehicles", headers=origin | {"Access-Control-Request-Method": "DELETE"}
        )
        simple = client.get("/api/vehicles", headers=origin)
    assert "access-control-allow-origin" not in preflight.headers
    assert "access-control-allow-origin" not in simple.headers


def test_the_login_page_drops_a_next_that_leaves_the_site(service):
    """Issue 22, defect 3: `/login?next=%2F%09%2Fevil.example%2F` took the browser to
    http://evil.example/ after sign-in (a browser drops the tab). The page's script checks too
    (tests/js/next.test.mjs); tests/e2e/test_access_flow.py signs in through each form."""
    with service.anonymous() as client:
        for sent in (
            "%2F%09%2Fevil.example%2F",
            "%2F%0A%2Fevil.example%2F",
            "%2F%0D%5Cevil.example",
        ):
            response = client.get(f"/login?next={sent}")
            assert response.status_code == 303, sent
            assert response.headers["location"] == "/login", sent
        kept = client.get("/login?next=%2Fvehicles%2F3")
        assert kept.status_code == 200 and "Sign in" in kept.text
        sent_away = client.get("//evil.example/")  # a page path that is another site's URL
        assert sent_away.status_code == 303
        assert sent_away.headers["location"] == "/login", "not /login?next=//evil.example/"
        assert client.get("/static/js/next.js").status_code == 200, "the login page loads it"


def test_the_pages_run_no_inline_script(service):
    """The CSP would block it; the shell and the login page must not need any."""
    with service.client() as client:
        for path in ("/", "/login"):
            html = client.get(path).text
            assert not re.search(r"<script(?![^>]*\bsrc=)[^>]*>", html), (
                f"inline <script> in {path}"
            )
            assert not re.search(r"\son[a-z]+=", html), f"inline event handler in {path}"


@pytest.mark.parametrize(
    "content",
    [b"PAR1" + b"\x00" * 64 + b"PAR1", b"MDF     4.10    " + b"\x00" * 200, b"\x89\xff" * 300],
    ids=["broken parquet", "broken mdf", "binary junk"],
)
def test_no_error_names_a_file_or_shows_a_trace(service, content):
    with service.client() as api:
        vehicle = api.post("/api/vehicles", json=v70()).json()
        response = api.post(
            f"/api/vehicles/{vehicle['id']}/drives", files={"file": ("x.bin", content)}
        )
    assert 400 <= response.status_code < 500, response.text
    text = response.text
    for leak in (str(service.data_dir), "Traceback", "site-packages", ".py", "/tmp/"):
        assert leak not in text, f"{leak!r} in {text}"
