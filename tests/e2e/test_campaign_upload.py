"""A campaign through the vehicle page: a folder or a zip of drives, a row and a status per
drive, one bad file stopping nothing, and a summary naming what failed and why."""

from __future__ import annotations

import zipfile

from tests.e2e.conftest import SCREENSHOTS, open_page
from tests.service.drive_files import compressed, csv_bytes, parquet_bytes, simulated, v70


def new_vehicle(svc) -> int:
    with svc.client() as api:
        return api.post("/api/vehicles", json=v70()).json()["id"]


def drive_labels(svc, vehicle_id: int) -> dict[str, str]:
    with svc.client() as api:
        drives = api.get("/api/drives", params={"vehicle_id": vehicle_id}).json()
    return {d["original_filename"]: d["label"] for d in drives}


def wait_until_settled(page, count: int) -> str:
    """The summary once every row has ended; returns its text. A zip's rows all appear at once
    (when its directory is read), a folder's at once when it is chosen."""
    page.wait_for_function(
        """() => {
            const rows = [...document.querySelectorAll('#uploads .upload-row')];
            return rows.length > 0 && rows.every(r => ['done', 'failed', 'rejected']
                .includes(r.dataset.state));
        }""",
        timeout=240_000,
    )
    rows = page.locator("#uploads .upload-row").count()
    summary = page.locator("#upload-summary").inner_text()
    assert rows == count, f"{rows} rows, not {count}: {summary}"
    return summary


def test_a_folder_with_one_bad_file_uploads_the_rest_and_names_the_bad_one(fleet, page, tmp_path):
    svc, _ = fleet
    vehicle_id = new_vehicle(svc)
    campaign = tmp_path / "campaign"
    (campaign / "day1").mkdir(parents=True)
    (campaign / "day2").mkdir()
    (campaign / "day1" / "a.csv").write_bytes(csv_bytes(simulated(seconds=15.0, seed=131)))
    (campaign / "day1" / "b.csv").write_bytes(b"wheel,counter\nFL,12\nFL,banana\n")
    (campaign / "day2" / "c.parquet").write_bytes(parquet_bytes(simulated(seconds=15.0, seed=132)))
    (campaign / ".DS_Store").write_bytes(b"\x00\x00\x00\x01Bud1")  # a copy's leftover
    open_page(page, svc.url + f"/vehicles/{vehicle_id}")
    page.check("#upload-label-from-name")
    page.set_input_files("#folder-input", str(campaign))

    summary = wait_until_settled(page, 3)
    assert summary.startswith("3 files: 2 done, 0 in progress, 1 failed"), summary
    assert "campaign/day1/b.csv: line 3, column counter: 'banana' is not an integer" in summary
    rows = page.locator("#uploads .upload-row")
    files = {rows.nth(i).get_attribute("data-file") for i in range(rows.count())}
    assert files == {"campaign/day1/a.csv", "campaign/day1/b.csv", "campaign/day2/c.parquet"}
    assert page.get_attribute("[data-file='campaign/day2/c.parquet']", "data-state") == "done"
    assert drive_labels(svc, vehicle_id) == {"a.csv": "a.csv", "c.parquet": "c.parquet"}
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.locator("#upload-summary").scroll_into_view_if_needed()
    page.screenshot(path=str(SCREENSHOTS / "campaign-upload.png"))
    unexpected = [e for e in page.console_errors if "status of 422" not in e]
    assert unexpected == [], page.console_errors


def test_a_zip_of_drives_goes_up_entry_by_entry_and_a_damaged_entry_is_named(
    fleet, page, tmp_path, monkeypatch
):
    svc, _ = fleet
    vehicle_id = new_vehicle(svc)
    archive = tmp_path / "campaign.zip"
    # zip64 as an archiver writes it past 4 GB or 65535 entries: every size and offset over
    # these limits moves to the zip64 extra fields and the directory's end to a zip64 record.
    monkeypatch.setattr(zipfile, "ZIP64_LIMIT", 1000)
    monkeypatch.setattr(zipfile, "ZIP_FILECOUNT_LIMIT", 2)
    damaged_text = csv_bytes(simulated(seconds=15.0, seed=135))
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr(
            "runs/d.csv", csv_bytes(simulated(seconds=15.0, seed=133)), zipfile.ZIP_DEFLATED
        )
        # Stored, with a zip64 local header too.
        with zf.open("runs/e.csv.gz", "w", force_zip64=True) as member:
            member.write(compressed(csv_bytes(simulated(seconds=15.0, seed=134)), "gzip"))
        zf.writestr("runs/f.csv", damaged_text, zipfile.ZIP_STORED)
        zf.writestr("runs/notes.txt", b"tire pressures checked cold\n", zipfile.ZIP_DEFLATED)
        zf.writestr("__MACOSX/runs/._d.csv", b"\x00\x05\x16\x07", zipfile.ZIP_STORED)
    # One flipped byte inside f.csv's stored data: only the zip's CRC-32 can tell.
    data = bytearray(archive.read_bytes())
    at = data.index(damaged_text[:64]) + 5000
    data[at] ^= 0x01
    archive.write_bytes(bytes(data))
    with zipfile.ZipFile(archive) as zf:
        assert zf.testzip() == "runs/f.csv", "the flipped byte is in f.csv"
    assert b"PK\x06\x06" in data[-200:], "the archive ends with a zip64 directory record"

    open_page(page, svc.url + f"/vehicles/{vehicle_id}")
    page.set_input_files("#file-input", str(archive))

    summary = wait_until_settled(page, 4)
    assert summary.startswith("4 files: 2 done, 0 in progress, 2 failed"), summary
    assert "campaign.zip/runs/f.csv: damaged in the zip (its size or CRC-32 does not match)" in (
        summary
    )
    assert "campaign.zip/runs/notes.txt: " in summary, summary
    for name in ("d.csv", "e.csv.gz"):
        state = page.get_attribute(f"[data-file='campaign.zip/runs/{name}']", "data-state")
        assert state == "done", (name, state)
    assert set(drive_labels(svc, vehicle_id)) == {"d.csv", "e.csv.gz"}


def test_a_file_named_zip_that_is_none_is_refused_on_its_row(fleet, page, tmp_path):
    svc, _ = fleet
    vehicle_id = new_vehicle(svc)
    fake = tmp_path / "export.zip"
    fake.write_bytes(b"wheel,counter\nFL,1\n")
    open_page(page, svc.url + f"/vehicles/{vehicle_id}")
    page.set_input_files("#file-input", str(fake))
    page.wait_for_selector("[data-file='export.zip'][data-state=rejected]", timeout=30_000)
    reason = page.locator("[data-file='export.zip'] .error").inner_text()
    assert reason == "not a zip archive (no end of central directory)", reason


def campaign_drives(svc, name: str) -> tuple[int, set[int]]:
    with svc.client() as api:
        (campaign,) = api.get("/api/campaigns", params={"name": name}).json()
        return campaign["id"], set(api.get(f"/api/campaigns/{campaign['id']}/drives").json())


def test_a_zip_uploaded_into_a_named_campaign_puts_each_stored_drive_in_it(fleet, page, tmp_path):
    svc, _ = fleet
    vehicle_id = new_vehicle(svc)
    archive = tmp_path / "runs.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("g.csv", csv_bytes(simulated(seconds=12.0, seed=136)))
        zf.writestr("h.csv", csv_bytes(simulated(seconds=12.0, seed=137)))
        zf.writestr("bad.csv", b"wheel,counter\nFL,12\nFL,banana\n")
    open_page(page, svc.url + f"/vehicles/{vehicle_id}")
    page.click("#upload-meta summary")
    page.fill("#upload-campaign", "Zip campaign E2E")
    page.set_input_files("#file-input", str(archive))

    summary = wait_until_settled(page, 3)
    assert summary.startswith("3 files: 2 done, 0 in progress, 1 failed"), summary
    page.wait_for_function(
        "() => document.querySelectorAll('#uploads .campaign-note a').length === 2",
        timeout=30_000,
    )
    campaign_id, ids = campaign_drives(svc, "zip campaign e2e")
    with svc.client() as api:
        stored = {d["id"] for d in api.get("/api/drives", params={"vehicle_id": vehicle_id}).json()}
    assert ids == stored and len(ids) == 2, (ids, stored)
    note = page.locator("[data-file='runs.zip/g.csv'] .campaign-note a")
    assert note.get_attribute("href") == f"/campaigns/{campaign_id}", note.inner_text()
    assert page.locator("[data-file='runs.zip/bad.csv'] .campaign-note").count() == 0, (
        "a refused file joins nothing"
    )


def test_drives_ticked_on_the_vehicle_page_join_a_campaign_made_on_the_campaigns_page(fleet, page):
    svc, ids = fleet
    open_page(page, svc.url + "/campaigns")
    page.fill("#campaign-name", "Ticked E2E")
    page.fill("#campaign-threshold", "15")
    page.click("#new-campaign button[type=submit]")
    page.wait_for_url("**/campaigns/*")
    made_id, before = campaign_drives(svc, "Ticked E2E")
    assert before == set() and page.url.endswith(f"/campaigns/{made_id}"), page.url

    open_page(page, svc.url + f"/vehicles/{ids['vehicle']}")
    assert page.locator("#add-to-campaign").is_disabled(), "nothing ticked: nothing to add"
    for drive_id in ids["drives"][:2]:
        page.check(f"[data-select='{drive_id}']")
    page.fill("#campaign-for-selected", "ticked e2e")  # any case: the same campaign
    page.click("#add-to-campaign")
    page.wait_for_selector("#campaign-message a")
    message = page.locator("#campaign-message").inner_text()
    assert message == "2 drive(s) added, 2 in all: ticked e2e", message
    assert campaign_drives(svc, "Ticked E2E") == (made_id, set(ids["drives"][:2]))
    with svc.client() as api:
        threshold = api.get(f"/api/campaigns/{made_id}").json()["loss_threshold_pct"]
    assert threshold == 15.0, threshold
    assert page.console_errors == [], page.console_errors
