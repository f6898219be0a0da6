"""Drive use cases: upload, read, reprocess, delete, and the result views.

Services never commit (the `Database` session blocks do): each use case opens one session, and
one transaction where it writes, so it reads one snapshot. Every write goes through here and is
recorded in the audit trail inside the transaction of the change it records.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any, BinaryIO, Literal

import numpy as np
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.audit import service as audit
from app.auth.roles import Actor
from app.core.config import Settings
from app.core.db import Database, as_stored_time, utcnow
from app.core.errors import BadInputError, ConflictError, NotFoundError, found
from app.drives import export, ingest, repository, storage
from app.drives import spectrogram as spectrogram_views
from app.drives.models import Drive, DriveStatus, DriveWheel
from app.drives.references import references_locked
from app.drives.results import StoredWheel
from app.markers import repository as markers
from app.pipeline.events import SegmentationConfig
from app.vehicles import service as vehicles
from app.vehicles.models import Vehicle

Enqueue = Callable[[int], object]  # a wake-up; what it returns is the queue's business


def check_pressures(value: Any) -> dict[str, Any] | None:
    """Measured pressures per wheel as an upload gives them, normalised to
    ``{"FL": {"before": kPa, "after": kPa}}`` (a bare number is "before")."""
    return merge_pressures(None, value)


def merge_pressures(current: dict[str, Any] | None, patch: Any) -> dict[str, Any] | None:
    """`current` with `patch` merged in per wheel and per reading, as a JSON merge patch
    (RFC 7396) does: a reading given is set, a reading (or a wheel) given as null is deleted,
    everything not named stays; a bare number is the "before" reading. None: no readings."""
    if patch is None:
        return None
    if not isinstance(patch, dict):
        raise BadInputError("pressures_kpa must be a JSON object of wheel -> kPa")
    out = {wheel: dict(readings) for wheel, readings in (current or {}).items()}
    for wheel, entry in patch.items():
        if wheel not in ingest.WHEELS:
            raise BadInputError(f"pressures_kpa: unknown wheel {wheel!r} (expected FL, FR, RL, RR)")
        if entry is None:
            out.pop(wheel, None)
            continue
        parts = entry if isinstance(entry, dict) else {"before": entry}
        readings = out.setdefault(wheel, {})
        for key, kpa in parts.items():
            if key not in ("before", "after"):
                raise BadInputError(f"pressures_kpa.{wheel}: unknown key {key!r} (before, after)")
            if kpa is None and isinstance(entry, dict):
                readings.pop(key, None)  # {"after": null}: not measured (any more)
                continue
            if isinstance(kpa, bool) or not isinstance(kpa, int | float) or not 0 < kpa < 2000:
                raise BadInputError(
                    f"pressures_kpa.{wheel}.{key} must be a number of kPa in (0, 2000)"
                )
            readings[key] = float(kpa)
        if not readings:
            del out[wheel]
    return out or None


@dataclass(frozen=True)
class UploadParser:
    """How an upload to one vehicle is parsed, with the vehicle's ABS spec as it was read
    before the body arrived (the body may be parsed while it streams in)."""

    vehicle_id: int
    spec: tuple[int, int, float]  # teeth, counter_bits, clock_period_s
    limits: ingest.IngestLimits
    channel_map: dict[str, str] | None = None  # the vehicle's, or the upload's own

    def __call__(self, path: Path, arriving: ingest.Arriving | None = None) -> ingest.ParsedDrive:
        teeth, bits, clock_s = self.spec
        return ingest.parse_drive_file(
            path,
            counter_bits=bits,
            min_events=int(np.ceil(SegmentationConfig().min_segment_revolutions * teeth)),
            clock_period_s=clock_s,
            limits=self.limits,
            arriving=arriving,
            channel_map=self.channel_map,
        )


class ParseInProgress:
    """An upload's parse in a thread of its own, begun while the body is still arriving: on a
    large CSV it overlaps the transfer (most of the request's time) instead of following it."""

    def __init__(self, parser: UploadParser, path: Path, arriving: ingest.Arriving) -> None:
        self.parser = parser
        self._result: Future[ingest.ParsedDrive] = Future()
        self._thread = threading.Thread(
            target=self._run, args=(path, arriving), name="parse-upload", daemon=True
        )
        self._thread.start()

    def _run(self, path: Path, arriving: ingest.Arriving) -> None:
        try:
            self._result.set_result(self.parser(path, arriving))
        except BaseException as exc:  # handed to whoever asks for the result
            self._result.set_exception(exc)

    def result(self) -> ingest.ParsedDrive:
        """The parsed drive, or the parse's error (`BadInputError`, `TooLargeError`, ...)."""
        return self._result.result()

    def failed(self) -> BaseException | None:
        """The parse's error if it has already ended with one (the upload can stop there)."""
        return self._result.exception() if self._result.done() else None

    def wait(self) -> None:
        """Until the thread has ended (its upload abandoned, it ends at its next read)."""
        self._thread.join()


def upload_parser(*, db: Database, settings: Settings, vehicle_id: int) -> UploadParser:
    """The parser for uploads to a vehicle; 404 for an unknown vehicle, so an upload to one is
    refused before its body is read."""
    with db.read_session() as session:
        return _upload_parser(session, settings, vehicle_id)


def _upload_parser(session: Session, settings: Settings, vehicle_id: int) -> UploadParser:
    vehicle = vehicles.get(session=session, vehicle_id=vehicle_id)
    spec = (vehicle.teeth, vehicle.counter_bits, vehicle.clock_period_s)
    limits = ingest.IngestLimits.from_settings(settings)
    return UploadParser(vehicle_id, spec, limits, vehicle.channel_map)


def upload(
    *,
    db: Database,
    settings: Settings,
    enqueue: Enqueue,
    actor: Actor,
    vehicle_id: int,
    source: BinaryIO,
    filename: str,
    label: str | None,
    started_at: datetime | None,
    pressures_kpa: dict[str, Any] | None,
) -> tuple[Drive, bool]:
    """Store an upload read from `source` and queue it (`store_received`)."""
    upload_parser(db=db, settings=settings, vehicle_id=vehicle_id)  # 404 before reading
    received = storage.receive(source, settings)
    return store_received(
        db=db,
        settings=settings,
        enqueue=enqueue,
        actor=actor,
        vehicle_id=vehicle_id,
        received=received,
        filename=filename,
        label=label,
        started_at=started_at,
        pressures_kpa=pressures_kpa,
    )


def store_received(
    *,
    db: Database,
    settings: Settings,
    enqueue: Enqueue,
    actor: Actor,
    vehicle_id: int,
    received: storage.ReceivedFile,
    filename: str,
    label: str | None,
    started_at: datetime | None,
    pressures_kpa: dict[str, Any] | None,
    parsing: ParseInProgress | None = None,
    channel_map: dict[str, str] | None = None,
) -> tuple[Drive, bool]:
    """Parse a received upload, store it and queue it; returns (drive, created). The same bytes
    uploaded again for the same vehicle return the existing drive. The received temp file is
    kept or removed; bad input leaves nothing behind.

    `parsing`: the parse begun while the body streamed in; used when the vehicle's spec is
    still the one it was begun with, else the file is parsed again. `channel_map`: this
    upload's own, instead of the vehicle's."""
    staged = stage_upload(
        db=db,
        settings=settings,
        vehicle_id=vehicle_id,
        received=received,
        filename=filename,
        label=label,
        started_at=started_at,
        pressures_kpa=pressures_kpa,
        parsing=parsing,
        channel_map=channel_map,
    )
    if isinstance(staged, Drive):
        return staged, False
    drive, created = commit_upload(db=db, settings=settings, actor=actor, staged=staged)
    if created:
        enqueue(drive.id)  # after commit; a lost wake-up is re-sent by the reaper
    return drive, created


@dataclass
class StagedUpload:
    """An upload parsed, its blobs put, its drive not yet inserted (`commit_upload`)."""

    drive: Drive
    rows: list[DriveWheel]
    received: storage.ReceivedFile
    wheel_blobs: dict[str, bytes]  # each wheel's packed events by key, to put again if taken
    notes: tuple[ingest.FileNote, ...] = ()  # the logger's markers, stored with the drive


def stage_upload(
    *,
    db: Database,
    settings: Settings,
    vehicle_id: int,
    received: storage.ReceivedFile,
    filename: str,
    label: str | None,
    started_at: datetime | None,
    pressures_kpa: dict[str, Any] | None,
    parsing: ParseInProgress | None = None,
    channel_map: dict[str, str] | None = None,
) -> StagedUpload | Drive:
    """The first half of `store_received`: parse, put the original and the wheels' events in
    the blob store; or the existing drive of these bytes on this vehicle (the temp file then
    removed). On bad input nothing is left behind."""
    # One snapshot before the parse (the vehicle as it is now, and whether these bytes are
    # stored already), one transaction after it; none is held while the file is parsed.
    try:
        with db.read_session() as session:
            parser = _upload_parser(session, settings, vehicle_id)
            existing = repository.by_hash(session, vehicle_id, received.sha256)
    except BaseException:
        storage.discard(received)
        raise
    if channel_map is not None:
        parser = dataclasses.replace(parser, channel_map=channel_map)
    if existing is not None:
        storage.discard(received)
        return existing
    bits = parser.spec[1]
    wheel_blobs: dict[str, bytes] = {}
    try:
        if parsing is not None and parsing.parser == parser:
            parsed = parsing.result()
        else:
            parsed = parser(received.temp_path)
        rows, wheel_blobs, failure = _put_blobs(parsed, received, settings, counter_bits=bits)
        if failure is not None:
            raise failure
    except BaseException:
        storage.discard(received)
        _forget_file_if_unused(db, settings, received.sha256)
        forget_unused_blobs(db, settings, list(wheel_blobs))
        raise
    drive = Drive(
        vehicle_id=vehicle_id,
        label=label,
        started_at=as_stored_time(started_at),
        pressures_kpa=pressures_kpa,
        original_filename=Path(filename or "upload").name[:500],
        file_format=parsed.file_format,
        file_size=received.size,
        content_sha256=received.sha256,
        status=DriveStatus.queued,
        queued_at=utcnow(),
    )
    return StagedUpload(drive, rows, received, wheel_blobs, parsed.notes)


def commit_upload(
    *, db: Database, settings: Settings, actor: Actor, staged: StagedUpload
) -> tuple[Drive, bool]:
    """The second half: insert the drive and its wheel rows, having made sure (under the lock
    deletes take, `app.drives.references`) that every blob they name is still there; a delete
    of another drive of the same bytes may have taken them since they were put. Returns
    (drive, created): not created when an identical upload was committed meanwhile."""
    received, drive = staged.received, staged.drive
    blobs = storage.wheel_blobs(settings)
    try:
        with references_locked(db, settings):
            storage.originals(settings).keep(received)  # again, if a delete took it
            for key, blob in staged.wheel_blobs.items():
                blobs.ensure(key, blob)
            try:
                _insert(db, actor, drive, staged.rows, staged.notes)
                outcome = (drive, True)
            except IntegrityError:
                # The same bytes arrived twice at once; the other request stored them.
                with db.read_session() as session:
                    existing = repository.by_hash(session, drive.vehicle_id, received.sha256)
                if existing is None:
                    raise
                outcome = (existing, False)
        if not outcome[1]:
            forget_unused_blobs(db, settings, list(staged.wheel_blobs))
        return outcome
    except BaseException:
        _forget_file_if_unused(db, settings, received.sha256)
        forget_unused_blobs(db, settings, list(staged.wheel_blobs))
        raise
    finally:
        storage.discard(received)


def _put_blobs(
    parsed: ingest.ParsedDrive,
    received: storage.ReceivedFile,
    settings: Settings,
    *,
    counter_bits: int,
) -> tuple[list[DriveWheel], dict[str, bytes], BaseException | None]:
    """Put the original and each wheel's packed events in the blob store, at once (packing and
    zstd release the GIL: a 1-hour drive's four wheels and its original take the time of the
    longest, not of all of them). Returns the wheel rows whose events are stored, their
    packed events by key, and the first failure (the caller forgets what was stored, then
    raises)."""
    bits = counter_bits if parsed.kind == "counter" else None
    blobs = storage.wheel_blobs(settings)

    def wheel_row(wheel: str, values: np.ndarray) -> tuple[DriveWheel, bytes]:
        encoded = ingest.encode_events(values, counter_bits=bits)
        row = DriveWheel(wheel=wheel, events=int(values.size), raw_kind=parsed.kind, raw=None)
        row.raw_key = blobs.put(storage.EVENTS_PREFIX, encoded)
        return row, encoded

    wheels = sorted(parsed.wheels.items())
    with ThreadPoolExecutor(max_workers=1 + len(wheels)) as pool:
        keeping = pool.submit(storage.originals(settings).keep, received)
        packing = [pool.submit(wheel_row, wheel, values) for wheel, values in wheels]
    every: list[Future[Any]] = [keeping, *packing]
    failures = [f.exception() for f in every if f.exception() is not None]
    done = [f.result() for f in packing if f.exception() is None]
    rows = [row for row, _ in done]
    encoded = {row.raw_key: blob for row, blob in done if row.raw_key}
    return rows, encoded, failures[0] if failures else None


def forget_unused_blobs(db: Database, settings: Settings, keys: Sequence[str | None]) -> None:
    """Delete those of the wheel blobs no row names (any longer); after the commit that dropped
    them, so a failed change keeps its blobs."""
    wanted = {k for k in keys if k}
    if not wanted:
        return
    blobs = storage.wheel_blobs(settings)
    with references_locked(db, settings):  # no upload names them between the check and here
        with db.read_session() as session:
            unused = wanted - repository.blob_keys_in_use(session, sorted(wanted))
        for key in sorted(unused):
            blobs.discard(key)


def _insert(
    db: Database,
    actor: Actor,
    drive: Drive,
    rows: list[DriveWheel],
    notes: Sequence[ingest.FileNote] = (),
) -> None:
    """The new drive, its wheels, the logger's markers and its audit record, in one
    transaction."""
    with db.write_session() as session:
        repository.add(session, drive, rows)
        markers.add_from_file(session, drive.id, notes)
        audit.record(
            session,
            actor,
            "drive.upload",
            object_type="drive",
            object_id=drive.id,
            vehicle_id=drive.vehicle_id,
            details={
                "file": drive.original_filename,
                "bytes": drive.file_size,
                "sha256": drive.content_sha256,
                "label": drive.label,
                "started_at": drive.started_at,
                "pressures_kpa": drive.pressures_kpa,
            },
        )


def delete_vehicle(*, db: Database, settings: Settings, actor: Actor, vehicle_id: int) -> None:
    """Delete a vehicle with its drives and calibrations, then the uploaded files no other
    vehicle's drive has too (after the commit, so a failed delete keeps its files)."""
    with db.write_session() as session:
        hashes = repository.hashes_for_vehicle(session, vehicle_id)
        keys = repository.blob_keys_of_vehicle(session, vehicle_id)
        vehicles.delete_in(session, actor=actor, vehicle_id=vehicle_id, drives=len(hashes))
    for sha in set(hashes):
        _forget_file_if_unused(db, settings, sha)
    forget_unused_blobs(db, settings, keys)


def _forget_file_if_unused(db: Database, settings: Settings, sha256: str) -> None:
    with references_locked(db, settings):  # no upload names it between the check and here
        with db.read_session() as session:
            if repository.hash_in_use(session, sha256):
                return
        storage.originals(settings).delete(sha256)


def get(*, db: Database, drive_id: int) -> Drive:
    """The drive with its wheel rows, or NotFound."""
    with db.read_session() as session:
        drive = found(repository.get(session, drive_id, with_wheels=True), "drive", drive_id)
        return drive


def list_drives(
    *,
    db: Database,
    vehicle_id: int | None,
    limit: int | None = None,
    offset: int = 0,
    which: repository.DriveFilter | None = None,
) -> tuple[Sequence[Drive], int]:
    """A page of all drives, or of one vehicle's, oldest first, of those `which` lets
    through; and how many it lets through."""
    with db.read_session() as session:
        if vehicle_id is not None:
            vehicles.get(session=session, vehicle_id=vehicle_id)
        return repository.list_drives(session, vehicle_id, limit=limit, offset=offset, which=which)


def update(
    *,
    db: Database,
    actor: Actor,
    drive_id: int,
    changes: dict[str, Any],
    rejudge: Enqueue | None = None,
) -> Drive:
    """Change a drive's metadata (label, start time, measured pressures). Pressures are often
    measured after the drive, so they merge per wheel and reading (`merge_pressures`). The
    results do not depend on them; nothing is reprocessed. A new start time moves the drive
    among the vehicle's: `rejudge` has its judgement redone."""
    if "label" in changes and changes["label"] is not None:
        changes = changes | {"label": changes["label"].strip() or None}
    if "started_at" in changes:
        changes = changes | {"started_at": as_stored_time(changes["started_at"])}
    with db.write_session() as session:
        drive = found(repository.get(session, drive_id), "drive", drive_id)
        if "pressures_kpa" in changes:  # merged into what was measured, not replacing it
            merged = merge_pressures(drive.pressures_kpa, changes["pressures_kpa"])
            changes = changes | {"pressures_kpa": merged}
        before = {key: getattr(drive, key) for key in changes}
        for key, value in changes.items():
            setattr(drive, key, value)
        if changed := audit.changes(before, changes):
            audit.record(
                session,
                actor,
                "drive.update",
                object_type="drive",
                object_id=drive_id,
                vehicle_id=drive.vehicle_id,
                details=changed,
            )
        vehicle_id = drive.vehicle_id
    if rejudge is not None and "started_at" in changes:
        rejudge(vehicle_id)
    return get(db=db, drive_id=drive_id)


def reprocess(*, db: Database, enqueue: Enqueue, actor: Actor, drive_id: int) -> Drive:
    """Queue the drive again from its stored raw events (e.g. after a pipeline upgrade)."""
    with db.write_session() as session:
        drive = found(repository.get(session, drive_id), "drive", drive_id)
        before_status = drive.status
        drive.status = DriveStatus.queued
        drive.error = None
        drive.attempts = 0
        # A worker still running the old claim can no longer write its results.
        drive.claim_generation += 1
        drive.queued_at = utcnow()
        audit.record(
            session,
            actor,
            "drive.reprocess",
            object_type="drive",
            object_id=drive_id,
            vehicle_id=drive.vehicle_id,
            details={"status": [before_status, DriveStatus.queued]},
        )
    enqueue(drive_id)
    return drive


def delete(
    *,
    db: Database,
    settings: Settings,
    actor: Actor,
    drive_id: int,
    rejudge: Enqueue | None = None,
) -> None:
    """Delete the drive and, if no other drive has the same bytes, its original file and its
    wheels' blobs; `rejudge` has the vehicle's judgement redone without it."""
    with db.write_session() as session:
        drive = found(repository.get(session, drive_id), "drive", drive_id)
        sha = drive.content_sha256
        vehicle_id = drive.vehicle_id
        audit.record(
            session,
            actor,
            "drive.delete",
            object_type="drive",
            object_id=drive_id,
            vehicle_id=drive.vehicle_id,
            details={"file": drive.original_filename, "label": drive.label, "sha256": sha},
        )
        keys = repository.blob_keys_of_drive(session, drive_id)
        repository.remove(session, drive)
    _forget_file_if_unused(db, settings, sha)
    forget_unused_blobs(db, settings, keys)
    if rejudge is not None:
        rejudge(vehicle_id)


def original_file(*, db: Database, settings: Settings, drive_id: int) -> OriginalFile:
    """The drive's upload as it was sent, streamed from the blob store; NotFound when the
    store has lost it."""
    drive = get(db=db, drive_id=drive_id)
    reader = storage.originals(settings).open(drive.content_sha256)
    if reader is None:
        raise NotFoundError(f"the original file of drive {drive_id} is missing from storage")
    return OriginalFile(reader, drive.original_filename, drive.file_size)


@dataclass(frozen=True)
class OriginalFile:
    reader: BinaryIO
    filename: str
    size: int

    def chunks(self) -> Iterator[bytes]:
        """The bytes a chunk at a time; the reader is closed at the end (or when abandoned)."""
        try:
            while chunk := self.reader.read(storage.CHUNK_BYTES):
                yield chunk
        finally:
            self.reader.close()


@dataclass(frozen=True)
class DriveResults:
    """A done drive's stored results per wheel, read in one snapshot with what shows them."""

    drive: Drive
    vehicle: Vehicle
    wheels: dict[str, StoredWheel]

    @property
    def rolling_radius_m(self) -> float:
        """The radius its speeds are shown in km/h with (its vehicle's)."""
        return self.vehicle.effective_rolling_radius()[0]


def drive_results(
    *,
    db: Database,
    drive_id: int,
    wheel: str | None = None,
    uniform_from: Settings | None = None,
) -> DriveResults:
    """The drive's stored results (one wheel if given; with the uniform corrected speed, read
    from the blob store `uniform_from` names, when given); ConflictError while the drive is not
    done."""
    if wheel is not None and wheel not in ingest.WHEELS:
        raise BadInputError(f"wheel must be one of {', '.join(ingest.WHEELS)}, got {wheel!r}")
    with_uniform = uniform_from is not None
    with db.read_session() as session:
        drive = found(repository.get(session, drive_id), "drive", drive_id)
        require_done(drive, "results exist once it is done")
        vehicle = vehicles.get(session=session, vehicle_id=drive.vehicle_id)
        rows = [
            (row.wheel, row.results, row.uniform_key, row.uniform if with_uniform else None)
            for row in repository.wheels(session, drive_id, wheel=wheel, with_uniform=with_uniform)
            if row.results is not None
        ]
    blobs = storage.wheel_blobs(uniform_from) if uniform_from is not None else None
    stored = {}
    for name, results_blob, uniform_key, legacy_uniform in rows:
        speed = legacy_uniform
        if blobs is not None and uniform_key is not None:
            speed = blobs.get(uniform_key)  # outside the transaction: megabytes, maybe remote
        stored[name] = StoredWheel(results_blob, speed)
    if wheel is not None and wheel not in stored:
        raise NotFoundError(f"drive {drive_id} has no results for wheel {wheel}")
    return DriveResults(drive, vehicle, stored)


def spectrogram(
    *,
    db: Database,
    settings: Settings,
    drive_id: int,
    wheel: str,
    t0_s: float | None,
    t1_s: float | None,
    max_columns: int,
    encoding: Literal["json", "u8"],
) -> dict[str, Any]:
    """A wheel's spectrogram body: the view stored with the results when that is the one asked
    for, else computed from the 240 Hz speed (read only then: it is most of the row)."""
    if t0_s is None and t1_s is None and max_columns == spectrogram_views.DEFAULT_COLUMNS:
        view = drive_results(db=db, drive_id=drive_id, wheel=wheel).wheels[wheel].spectrogram_view
        if view is not None:  # drives processed before it was stored have none
            quantized = (float(view.spectrogram_db_min[0]), view.spectrogram_db_q)
            return spectrogram_views.body(
                view.spectrogram_t_s, view.spectrogram_f_hz, quantized=quantized, encoding=encoding
            )
    stored = drive_results(db=db, drive_id=drive_id, wheel=wheel, uniform_from=settings)
    uniform = stored.wheels[wheel]
    t, f, power_db = spectrogram_views.columns(
        uniform.uniform.segments(),
        uniform.uniform.fs_hz,
        t0_s=t0_s,
        t1_s=t1_s,
        max_columns=max_columns,
    )
    return spectrogram_views.body(t, f, power_db=power_db, encoding=encoding)


def require_done(drive: Drive, what: str) -> None:
    """ConflictError, saying why, unless the drive is done."""
    if drive.status != DriveStatus.done:
        detail = f"drive {drive.id} is {drive.status}; {what}"
        if drive.status == DriveStatus.failed:
            detail += f" (it failed: {drive.error})"
        raise ConflictError(detail)


def export_file(
    *, db: Database, settings: Settings, drive_id: int, file_format: str
) -> tuple[bytes, str, str]:
    """The drive's results as one file (`app.drives.export`): content, file name, media type."""
    stored = drive_results(db=db, drive_id=drive_id, uniform_from=settings)
    radius_m = stored.rolling_radius_m
    fs_hz = next((s.uniform.fs_hz for s in stored.wheels.values()), None)
    about = export.about(stored.drive, stored.vehicle, radius_m, fs_hz)
    content = export.render(export.collect(drive_id, about, stored.wheels, radius_m), file_format)
    extension, media_type = export.FORMATS[file_format]
    return content, f"drive-{drive_id}.{extension}", media_type
