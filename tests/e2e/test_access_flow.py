"""Signing in, working, signing out, in real Chromium; what each role sees; the audit view."""

from __future__ import annotations

from urllib.parse import urlsplit

import pytest

from bench.localserver import wait_for_js
from tests.e2e.conftest import SCREENSHOTS, open_page, sign_in
from tests.service.drive_files import csv_bytes, simulated


def path_of(page) -> str:
    return urlsplit(page.url).path


def test_log_in_upload_log_out_and_a_protected_page_after_it(fleet, page, tmp_path):
    svc, ids = fleet
    name, _ = svc.user("engineer")
    page.goto(svc.url + f"/vehicles/{ids['other']}")
    assert path_of(page) == "/login", "signed out: the login page"
    page.wait_for_selector("body[data-ready=true]", state="attached")
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SCREENSHOTS / "login.png"))
    page.fill("input[name=name]", name)
    page.fill("input[name=password]", "not the password")
    page.click("form#login button[type=submit]")
    page.wait_for_selector("#login-error:has-text('wrong name or password')")
    assert path_of(page) == "/login"
    sign_in(page, svc, "engineer")
    page.wait_for_url(f"**/vehicles/{ids['other']}")  # back where it was sent from
    page.wait_for_selector("body[data-ready=true]", state="attached")
    assert f"{name} · engineer" in page.locator("#who").inner_text()
    cookie = next(c for c in page.context.cookies() if c["name"] == "tpms_session")
    assert cookie["httpOnly"] and cookie["sameSite"] == "Lax"
    assert page.evaluate("document.cookie") == "", "the session cookie is out of scripts' reach"

    upload = tmp_path / "signed-in.csv"
    upload.write_bytes(csv_bytes(simulated(seconds=20.0, seed=451)))
    page.set_input_files("#file-input", [str(upload)])
    page.wait_for_selector("[data-file='signed-in.csv'][data-state=done]", timeout=120_000)
    drive_link = page.locator("[data-file='signed-in.csv'] a").first.get_attribute("href")

    # The drive page shows who uploaded it.
    page.goto(svc.url + drive_link)
    page.wait_for_selector("#history tr[data-action='drive.upload']")
    assert name in page.locator("#history tr[data-action='drive.upload']").inner_text()

    page.click("#who button")  # sign out
    page.wait_for_url("**/login")
    page.goto(svc.url + drive_link)
    assert path_of(page) == "/login", "after logout a protected page sends to the login page"
    status = page.evaluate("fetch('/api/vehicles').then(r => r.status)")
    assert status == 401, "and the API refuses the browser"
    assert page.console_errors == [] or all("401" in e for e in page.console_errors), (
        page.console_errors
    )


def test_a_viewer_sees_no_controls_it_may_not_use(fleet, page):
    svc, ids = fleet
    open_page(page, svc.url + f"/vehicles/{ids['vehicle']}", role="viewer")
    assert "· viewer" in page.locator("#who").inner_text()
    for selector in ("#file-input", "#calibrate", "#vehicle-edit", "a[href='/audit']"):
        # In the page (so a renamed id cannot make this pass), and hidden.
        assert page.locator(selector).count() == 1, f"{selector} is not on the page at all"
        assert not page.locator(selector).is_visible(), f"{selector} shown to a viewer"
    open_page(page, svc.url + f"/drives/{ids['drives'][0]}", role="viewer")
    assert page.locator("#drive-edit").count() == 1
    assert not page.locator("#drive-edit").is_visible()
    assert page.locator("#plot-resonance").is_visible(), "but it reads everything"
    # Issue 25: a viewer saw drive checkboxes that did nothing, and /audit as a 403 under a
    # filter form.
    open_page(page, svc.url + f"/vehicles/{ids['vehicle']}", role="viewer")
    page.wait_for_selector("#drives-table [data-select]", state="attached")
    boxes = page.locator("#drives-table [data-select]")
    assert boxes.count() >= 1 and not any(b.is_visible() for b in boxes.all()), "no boxes"
    page.goto(svc.url + "/audit")
    page.wait_for_selector("#audit-denied")
    assert "for admins" in page.locator("#audit-denied").inner_text()
    assert page.locator("#audit-filter").count() == 0, "no form that can only fail"


def test_the_audit_view_and_the_tokens_page(fleet, page):
    svc, _ = fleet
    open_page(page, svc.url + "/account")
    page.fill("#token-name", "nightly export")
    page.click("#token-create button[type=submit]")
    page.wait_for_selector("#new-token .secret")
    secret = page.locator("#new-token .secret").inner_text()
    assert secret.startswith("tpms_")
    with svc.client(secret) as script:
        assert script.get("/api/vehicles").status_code == 200, "the token shown works"
    page.wait_for_selector("#tokens tr[data-token]")
    page.once("dialog", lambda dialog: dialog.accept())
    page.locator("#tokens tr[data-token] button").last.click()
    page.wait_for_selector("#tokens td:has-text('revoked')")
    with svc.client(secret) as script:
        assert script.get("/api/vehicles").status_code == 401, "revoked from the page"
    # Issue 25: the revoked token's secret stayed on screen under "Copy the token now".
    assert page.locator("#new-token .secret").count() == 0, "a revoked secret leaves the screen"

    open_page(page, svc.url + "/audit")
    page.wait_for_selector("#audit-log tr[data-action='token.revoke']")
    actions = page.locator("#audit-log tr[data-action]").evaluate_all(
        "rows => rows.map(r => r.dataset.action)"
    )
    assert actions[:2] == ["token.revoke", "token.create"], actions[:5]
    assert "drive.upload" in actions and "vehicle.create" in actions
    page.screenshot(path=str(SCREENSHOTS / "audit.png"), full_page=True)
    page.fill("#audit-action", "token")
    page.click("#audit-filter button[type=submit]")
    only_tokens = (
        "[...document.querySelectorAll('#audit-log tr[data-action]')]"
        ".every(r => r.dataset.action.startsWith('token.'))"
    )
    wait_for_js(page, only_tokens)
    # The filter is in the URL (issue 25): a reload, or the link sent on, shows the same.
    assert "action=token" in page.url, page.url
    page.reload()
    page.wait_for_selector("#audit-log tr[data-action]")
    assert page.input_value("#audit-action") == "token"
    wait_for_js(page, only_tokens)
    assert page.console_errors == [], page.console_errors


@pytest.mark.parametrize(
    "sent", ["%2F%09%2Fevil.example%2F", "%2F%0A%2Fevil.example%2F", "%2F%0D%5Cevil.example"]
)
def test_signing_in_with_a_next_to_another_site_stays_on_this_one(fleet, page, sent):
    """Issue 22, defect 3: each of the probe's forms took the browser to evil.example."""
    svc, _ = fleet
    page.goto(svc.url + f"/login?next={sent}")
    sign_in(page, svc, "viewer")
    page.wait_for_url(svc.url + "/")
    assert urlsplit(page.url).netloc == urlsplit(svc.url).netloc, page.url
