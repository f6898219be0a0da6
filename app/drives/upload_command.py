"""`python -m app upload --vehicle ID [--campaign NAME] [--label-from-filename] PATH...`: send
drive logs (files, folders of them, or zips of them: each member its own drive, as on the
vehicle page) to a running server, a progress bar per file, then each drive's URL and final
status. One refused or failed file does not stop the others; the exit status is 1 if any did
not end `done`. With `--campaign`, every drive it uploads (and every file uploaded before,
found by its bytes) joins that campaign, which is made if no campaign has that name yet: a
campaign of several vehicles is one upload per vehicle with the same name.

A client of the REST API like any script: it needs a token (`--token`, or `TPMS_TOKEN`) of an
engineer or admin, and the server's address (`--server`, or `TPMS_SERVER`).
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import time
import zipfile
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import BinaryIO

import httpx
from tqdm import tqdm

from app.core.keepalive import CLIENT_LIMITS

DEFAULT_SERVER = "http://127.0.0.1:8000"
MAX_DRIVES_PER_REQUEST = 1000  # app/campaigns/schemas.py: a client of the API, not its code
FINAL = ("done", "failed")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("upload", help="upload drive logs (files or folders) to a running server")
    p.add_argument("paths", nargs="+", type=Path, metavar="PATH", help="files or folders")
    p.add_argument("--vehicle", type=int, required=True, help="the vehicle's id")
    p.add_argument(
        "--label-from-filename", action="store_true", help="label each drive with its file name"
    )
    p.add_argument(
        "--campaign",
        metavar="NAME",
        help="add the drives to the campaign of this name (made if there is none)",
    )
    p.add_argument("--server", default=os.environ.get("TPMS_SERVER", DEFAULT_SERVER))
    p.add_argument("--token", default=os.environ.get("TPMS_TOKEN"), help="or TPMS_TOKEN")
    p.add_argument(
        "--no-wait", action="store_true", help="print each drive's URL without waiting for it"
    )
    p.add_argument("--timeout", type=float, default=1800.0, help="per drive, s")


@dataclass(frozen=True)
class Upload:
    """One drive log to send: `shown` as the user named it (a zip's member as
    ``campaign.zip/runs/a.csv``), `name` the file name the server records."""

    shown: str
    name: str
    size: int
    open: Callable[[], AbstractContextManager[BinaryIO]]


def files_of(paths: list[Path]) -> Iterator[Path]:
    """The files named, and the files in the folders named (sorted, recursively, without
    leftovers: a folder of a campaign's drives as a logger or a copy left it)."""
    for path in paths:
        if path.is_dir():
            yield from sorted(
                f
                for f in path.rglob("*")
                if f.is_file() and not _leftover(f.relative_to(path).as_posix())
            )
        else:
            yield path


def _leftover(member: str) -> bool:
    """A folder's file or a zip's member that is no drive: a folder, or an OS's or a copy's
    leftovers (hidden files, ``__MACOSX/``), as the vehicle page skips them."""
    parts = member.split("/")
    return member.endswith("/") or any(p.startswith(".") or p == "__MACOSX" for p in parts)


def _file(path: Path) -> BinaryIO:
    return path.open("rb")


@contextmanager
def _member(path: Path, member: zipfile.ZipInfo) -> Iterator[BinaryIO]:
    with zipfile.ZipFile(path) as archive, archive.open(member) as fh:
        yield fh  # type: ignore[misc]


def uploads_of(path: Path) -> list[Upload]:
    """A file as one upload, or a zip (by its name, as the page decides) as one per member;
    raises `zipfile.BadZipFile` for a .zip that is not one. A member is checked against its
    CRC-32 while it is read, so a damaged one breaks its own upload off, not the others."""
    if path.suffix.lower() != ".zip":
        return [Upload(str(path), path.name, path.stat().st_size, partial(_file, path))]
    with zipfile.ZipFile(path) as archive:
        members = [m for m in archive.infolist() if not _leftover(m.filename)]

    return [
        Upload(
            f"{path}/{m.filename}",
            m.filename.rsplit("/", 1)[-1],
            m.file_size,
            partial(_member, path, m),
        )
        for m in members
    ]


class _Progress(io.RawIOBase):
    """A file whose reads move a progress bar."""

    def __init__(self, fh: BinaryIO, bar: tqdm) -> None:
        self._fh, self._bar = fh, bar

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        n = self._fh.readinto(buffer)  # type: ignore[attr-defined]
        self._bar.update(n)
        if n == 0 and not self._bar.disable:
            # Sent: the server parses and checks it before it answers (seconds for a big file).
            self._bar.set_postfix_str("checking the file…")
        return n


def _detail(response: httpx.Response) -> str:
    try:
        return str(response.json().get("detail", response.text))
    except ValueError:
        return response.text[:200]


def run(args: argparse.Namespace) -> int:
    if not args.token:
        print("upload: a token is needed: --token or TPMS_TOKEN", file=sys.stderr)
        return 2
    files = list(files_of(args.paths))
    missing = [f for f in files if not f.is_file()]
    if missing:
        print(f"upload: no such file: {missing[0]}", file=sys.stderr)
        return 2
    base = args.server.rstrip("/")
    headers = {"Authorization": f"Bearer {args.token}"}
    drives: list[tuple[str, int]] = []
    failures = 0
    with httpx.Client(base_url=base, headers=headers, timeout=600.0, limits=CLIENT_LIMITS) as api:
        campaign_id = None
        if args.campaign is not None:
            campaign_id, refusal = campaign_named(api, args.campaign)
            if campaign_id is None:
                print(f"upload: campaign {args.campaign!r}: {refusal}", file=sys.stderr)
                return 2
        for path in files:
            try:
                uploads = uploads_of(path)
            except zipfile.BadZipFile as exc:
                print(f"{path}: refused: not a readable zip archive: {exc}", flush=True)
                failures += 1
                continue
            for upload in uploads:
                drive_id = _send(api, upload, args)
                if drive_id is None:
                    failures += 1
                else:
                    drives.append((upload.shown, drive_id))
        if campaign_id is not None:
            # Before the wait: the drives are the campaign's even if the wait is cut short.
            failures += not _join(api, campaign_id, [d for _, d in drives], base)
        if args.no_wait:
            return 1 if failures else 0
        for shown, drive_id in drives:
            status, error = _wait(api, drive_id, args.timeout)
            print(
                f"{shown}: drive {drive_id} {status}" + (f": {error}" if error else ""), flush=True
            )
            failures += status != "done"
    return 1 if failures else 0


def campaign_named(api: httpx.Client, name: str) -> tuple[int | None, str]:
    """The id of the campaign named `name` (any case), made if there is none; or None and the
    server's reason. Two uploads making the same campaign at once: the loser finds the
    winner's."""
    for _attempt in range(2):
        try:
            found = api.get("/api/campaigns", params={"name": name.strip(), "limit": 1})
            if found.status_code != 200:
                return None, f"{found.status_code} {_detail(found)}"
            if found.json():
                return int(found.json()[0]["id"]), ""
            made = api.post("/api/campaigns", json={"name": name})
        except httpx.HTTPError as exc:
            return None, f"the server could not be reached: {exc}"
        if made.status_code == 201:
            return int(made.json()["id"]), ""
        if made.status_code != 409:
            return None, f"{made.status_code} {_detail(made)}"
    return None, f"{made.status_code} {_detail(made)}"


def _join(api: httpx.Client, campaign_id: int, drive_ids: list[int], base: str) -> bool:
    """Add the drives to the campaign, as many a request as the API takes; says so."""
    added = 0
    for at in range(0, len(drive_ids), MAX_DRIVES_PER_REQUEST):
        batch = drive_ids[at : at + MAX_DRIVES_PER_REQUEST]
        try:
            response = api.post(f"/api/campaigns/{campaign_id}/drives", json={"drive_ids": batch})
        except httpx.HTTPError as exc:
            response, reason = None, f"the server could not be reached: {exc}"
        if response is None or response.status_code != 200:
            if response is not None:
                reason = f"{response.status_code} {_detail(response)}"
            print(f"campaign {campaign_id}: drives not added: {reason}", flush=True)
            return False
        added += response.json()["added"]
        in_all = response.json()["drive_count"]
    if drive_ids:
        print(
            f"campaign {campaign_id}: {added} drive(s) added, {in_all} in all: "
            f"{base}/campaigns/{campaign_id}",
            flush=True,
        )
    return True


def _send(api: httpx.Client, upload: Upload, args: argparse.Namespace) -> int | None:
    """Upload one drive log with a progress bar; prints its URL or why it was refused."""
    data = {"label": upload.name} if args.label_from_filename else {}
    response = None
    # A bar only on a terminal: in a log or a pipe its redraws are noise and its last state
    # (sent, being checked) is never shown; there it is a line when a file is sent.
    bar_shown = sys.stderr.isatty()
    started = time.monotonic()
    with (
        upload.open() as fh,
        tqdm(
            total=upload.size,
            desc=upload.name[:40],
            unit="B",
            unit_scale=True,
            file=sys.stderr,
            leave=False,
            disable=not bar_shown,
        ) as bar,
    ):
        try:
            response = api.post(
                f"/api/vehicles/{args.vehicle}/drives",
                files={"file": (upload.name, io.BufferedReader(_Progress(fh, bar)))},
                data=data,
            )
        except httpx.HTTPError as exc:
            reason = f"the server could not be reached: {exc}"
        except zipfile.BadZipFile as exc:  # a member's CRC-32, found at its end
            reason = f"damaged in the zip: {exc}"
    if not bar_shown:
        print(
            f"{upload.shown}: sent {upload.size / 1e6:.1f} MB; checked and answered in "
            f"{time.monotonic() - started:.1f} s",
            file=sys.stderr,
            flush=True,
        )
    if response is not None and response.status_code in (200, 202):
        drive_id = int(response.json()["id"])
        again = ""
        if response.status_code == 200:
            kept = response.json().get("label")
            asked = data.get("label")
            again = " (these bytes were uploaded before" + (
                f", labelled {kept!r}: nothing changed)" if asked and asked != kept else ")"
            )
        print(f"{upload.shown}: {args.server.rstrip('/')}/drives/{drive_id}{again}", flush=True)
        return drive_id
    if response is not None:
        reason = f"{response.status_code} {_detail(response)}"
    print(f"{upload.shown}: refused: {reason}", flush=True)
    return None


def _wait(api: httpx.Client, drive_id: int, timeout_s: float) -> tuple[str, str | None]:
    deadline = time.monotonic() + timeout_s
    while True:
        body = api.get(f"/api/drives/{drive_id}").json()
        if body["status"] in FINAL or time.monotonic() > deadline:
            return body["status"], body.get("error")
        time.sleep(0.5)
