"""The worker's jobs: process a drive by id (idempotent), and re-queue jobs of dead workers."""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from datetime import timedelta
from typing import TYPE_CHECKING, TypeVar

import numpy as np
from sqlalchemy.exc import InterfaceError, OperationalError

from app.calibrations import changes, learning
from app.calibrations import repository as calibrations
from app.core.config import Settings
from app.core.db import Database, utcnow
from app.core.errors import ServiceUnavailableError
from app.core.logs import drive_context, in_this_context
from app.drives import repository, results, storage
from app.drives.models import DriveStatus
from app.drives.references import references_locked
from app.drives.results import WheelSummaryColumns
from app.judgements import service as judgements
from app.pipeline.judgement import recent_relative_lows
from app.pipeline.tooth_errors import ToothErrorPrior
from app.pipeline.vehicle import DEFAULT_ROLLING_RADIUS_M, KNOWN_SPECS, AbsSpec
from app.pipeline.version import PIPELINE_VERSION
from app.reprocessing import service as reprocessing
from app.vehicles import repository as vehicles
from app.worker.isolation import JobLimitError, run_limited

if TYPE_CHECKING:
    from app.pipeline import WheelResult
    from app.pipeline.speccheck import SpecCheck

log = logging.getLogger(__name__)
T = TypeVar("T")


def with_retries(settings: Settings, what: str, operation: Callable[[], T]) -> T:
    """Run a database operation, retrying connection-level errors (a PostgreSQL restart, a
    locked SQLite file) with backoff for up to `settings.db_retry_s`. Each attempt is its own
    transaction, so a retry never sees half of the one before."""
    deadline = time.monotonic() + settings.db_retry_s
    delay_s = 0.2
    while True:
        try:
            return operation()
        except (OperationalError, InterfaceError, ServiceUnavailableError) as exc:
            # Only errors of the connection or the server's state (the database's, the object
            # store's) are worth another try; a constraint violation would fail the same way.
            if time.monotonic() + delay_s > deadline:
                raise
            reason = getattr(exc, "orig", None) or exc
            log.warning("%s: storage error, retrying in %.1f s: %s", what, delay_s, reason)
            time.sleep(delay_s)
            delay_s = min(2 * delay_s, 5.0)


class HeldClaims:
    """The claims this process holds now, to hand back when it is told to stop."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._claims: dict[int, Claim] = {}

    def add(self, claim_: Claim) -> None:
        with self._lock:
            self._claims[claim_.drive_id] = claim_

    def remove(self, claim_: Claim) -> None:
        with self._lock:
            if self._claims.get(claim_.drive_id) is claim_:
                del self._claims[claim_.drive_id]

    def take_all(self) -> list[Claim]:
        with self._lock:
            claims, self._claims = list(self._claims.values()), {}
        return claims


HELD = HeldClaims()


@dataclass(frozen=True)
class Claim:
    """What a worker took: the drive, the vehicle's spec and what to start from.

    `priors` are the active calibration's tooth errors per wheel (when it was learned with the
    same tooth count); `candidates` the specs to try when the declared one does not fit: Table
    5.2's and the lab's other vehicles'.
    """

    drive_id: int
    generation: int  # the claim token: results are written only while it is still current
    teeth: int
    clock_period_s: float
    counter_bits: int
    rolling_radius_m: float = DEFAULT_ROLLING_RADIUS_M
    calibration_id: int | None = None
    priors: dict[str, ToothErrorPrior] = field(default_factory=dict)
    candidates: dict[str, AbsSpec] = field(default_factory=dict)
    content_sha256: str = ""  # the original upload's, to compact it once the drive is done


@dataclass(frozen=True)
class WheelOutcome:
    """What a job found for one wheel: its results, the key of its speed in the blob store
    (put there by the job) and its summary; or why it failed."""

    error: str | None = None
    results: bytes | None = None
    uniform_key: str | None = None
    summary: WheelSummaryColumns | None = None
    pattern_teeth: int | None = None

    def columns(self) -> dict[str, object]:
        """The wheel row's columns (a failed wheel clears what an earlier run stored; a speed
        stored in the row before the blob store goes)."""
        summary = self.summary or WheelSummaryColumns.unprocessed()
        return {
            "error": self.error,
            "results": self.results,
            "uniform_key": self.uniform_key,
            "uniform": None,
            "pattern_teeth": self.pattern_teeth,
            **asdict(summary),
        }


@dataclass(frozen=True)
class Outcome:
    """What became of a job: the drive's status, its error, each wheel, the duration (s) and
    the ABS-spec warnings."""

    status: DriveStatus
    error: str | None
    wheels: dict[str, WheelOutcome] = field(default_factory=dict)
    duration_s: float | None = None
    warnings: tuple[str, ...] = ()
    # `app.pipeline.judgement.recent_relative_lows` of the processed wheels: only those that
    # sat too low, and when.
    recent_relative_lows: dict[str, float] = field(default_factory=dict)

    @classmethod
    def failed(cls, error: str) -> Outcome:
        return cls(DriveStatus.failed, error)


def claim(db: Database, settings: Settings, drive_id: int) -> Claim | None:
    """Take the drive if nobody live holds it; None when there is nothing to do."""
    now = utcnow()
    with db.write_session() as session:
        taken = repository.claim(
            session, drive_id, now=now, stale_before=now - timedelta(seconds=settings.stale_after_s)
        )
        if taken is None:
            return None  # done, failed, deleted, or a live worker has it
        vehicle = vehicles.get(session, taken.vehicle_id)
        assert vehicle is not None  # foreign key
        record = calibrations.active(session, vehicle.id)
        priors = {}
        if record is not None and record.teeth == vehicle.teeth:
            priors = record.tooth_error_priors()
        # The lab's own vehicles first: "like Volvo V70 #1" says what to do (upload it there).
        candidates: dict[str, AbsSpec] = {}
        for other in vehicles.others(session, vehicle.id):
            spec = AbsSpec(other.teeth, other.clock_period_s, other.counter_bits)
            if spec not in candidates.values():
                candidates[f"like {other.name}"] = spec
        for label, spec in KNOWN_SPECS.items():
            if spec not in candidates.values():
                candidates[label] = spec
        return Claim(
            drive_id,
            taken.generation,
            vehicle.teeth,
            vehicle.clock_period_s,
            vehicle.counter_bits,
            rolling_radius_m=vehicle.effective_rolling_radius()[0],
            calibration_id=record.id if record is not None and priors else None,
            priors=priors,
            candidates=candidates,
            content_sha256=taken.content_sha256,
        )


def _heartbeat(db: Database, claim_: Claim, every_s: float, stop: threading.Event) -> None:
    failing = False
    while not stop.wait(every_s):
        try:
            with db.write_session() as session:
                repository.heartbeat(session, claim_.drive_id, claim_.generation, now=utcnow())
        except Exception as exc:  # keep beating: a database restart is not the job's end
            if not failing:
                log.warning("heartbeat failed, still trying: %s", exc)
            failing = True
        else:
            if failing:
                log.info("heartbeat written again")
            failing = False


def process_drive(db: Database, settings: Settings, drive_id: int) -> str:
    """Run the pipeline on every wheel of a drive and store the results in one transaction;
    what became of it ("done", "failed", "skipped", "superseded"). Every line logged meanwhile
    carries the drive's id."""
    with drive_context(drive_id):
        return _process_drive(db, settings, drive_id)


def _process_drive(db: Database, settings: Settings, drive_id: int) -> str:
    claimed = with_retries(settings, "claim", lambda: claim(db, settings, drive_id))
    if claimed is None:
        return "skipped"
    HELD.add(claimed)
    stop = threading.Event()
    beat = threading.Thread(
        target=in_this_context(_heartbeat),
        args=(db, claimed, settings.heartbeat_s, stop),
        daemon=True,
    )
    beat.start()
    try:
        try:
            outcome = with_retries(  # an object store that is down for a while: wait for it
                settings,
                "pipeline",
                lambda: run_limited(
                    compute_alone,
                    (settings, claimed),
                    timeout_s=settings.job_timeout_s,
                    memory_mb=settings.job_memory_mb,
                ),
            )
        except ServiceUnavailableError as exc:
            log.warning("failed: %s", exc.detail)
            what = exc.detail.split(";")[0]  # "the object store cannot be reached"
            outcome = Outcome.failed(
                f"{what} (tried for {settings.db_retry_s:g} s); reprocess the drive once it is back"
            )
        except JobLimitError as exc:
            log.warning("failed: %s", exc)
            outcome = Outcome.failed(str(exc))
        except Exception as exc:  # anything unexpected still ends the job as failed, never stuck
            log.exception("failed")
            outcome = Outcome.failed(f"internal error: {exc}")
        # The heartbeat goes on while the results are written: a write retried through a
        # database restart must not look like a dead worker.
        result = with_retries(
            settings, "storing results", lambda: store(db, claimed, outcome, settings=settings)
        )
    finally:
        stop.set()
        beat.join()
        HELD.remove(claimed)
    if result != "superseded" and not _judging_waits(db, drive_id):
        # The drive joins (or leaves) the vehicle's judgement now, not at the next view.
        rejudge_vehicle(db, settings, drive_id=drive_id)
    return result


def compact_drive_original(db: Database, settings: Settings, drive_id: int) -> None:
    """`compact_original` for a drive that is done (the runner calls it once it has logged
    the outcome: the drive's line comes first, the compaction after it)."""
    try:
        with db.read_session() as session:
            drive = repository.get(session, drive_id)
            sha256 = drive.content_sha256 if drive is not None else None
    except Exception:
        log.exception("could not look up the original to compact")
        return
    if sha256 is not None:
        compact_original(db, settings, sha256)


def compact_original(db: Database, settings: Settings, sha256: str) -> None:
    """Keep the drive's original as columns, now that it is done (`Originals.compact`): off
    the upload's path, which keeps it as zstd as it arrives. A failure leaves the zstd blob,
    which serves as well, and `python -m app migrate` or the next worker start tries again."""
    try:
        storage.compact(db, settings, sha256)
    except Exception:
        log.exception("could not compact the original upload; it stays zstd-compressed")


def _judging_waits(db: Database, drive_id: int) -> bool:
    """Whether a reprocess run has more of this vehicle's drives to do: the last of them
    judges the vehicle, once (each would invalidate the chain from its place on)."""
    try:
        return reprocessing.judging_deferred(db, drive_id)
    except Exception:  # judging at once is never wrong, only slower
        log.exception("could not tell whether a reprocess run waits; judging now")
        return False


def rejudge_vehicle(
    db: Database, settings: Settings, vehicle_id: int | None = None, *, drive_id: int = 0
) -> int:
    """Bring the stored judgement of the vehicle (or of the drive's vehicle) up to date; how
    many drives were judged. A failure is logged, not raised: the drive's own job is done, the
    judgement stays behind, and the next status view asks for it again."""

    def work() -> int:
        target = vehicle_id
        if target is None:
            with db.read_session() as session:
                target = repository.vehicle_of(session, drive_id)
        if target is None:
            return 0
        # A vehicle learning its tires learns first, so that its drives are judged under
        # the record it may have learned now.
        learning.advance(db=db, settings=settings, vehicle_id=target)
        changes.scan(db=db, settings=settings, vehicle_id=target)
        judged = judgements.rejudge(db, target)
        if changes.check_reinflation(db=db, settings=settings, vehicle_id=target):
            judged += judgements.rejudge(db, target)  # from the re-inflated drive on
        return judged

    try:
        return with_retries(settings, "judging", work)
    except Exception:
        log.exception("re-judging failed (vehicle %s, drive %s)", vehicle_id, drive_id or "-")
        return 0


def hand_back(db: Database, enqueue: Callable[[int], object]) -> int:
    """Give up the claims this process holds (it is stopping): each drive is queued again at
    once under a new generation, so the stopped job can never write and nobody waits for its
    heartbeat to go stale. Returns how many drives were handed back."""
    handed = []
    for held in HELD.take_all():
        with db.write_session() as session:
            if repository.hand_back(session, held.drive_id, held.generation, now=utcnow()):
                handed.append(held.drive_id)
    for drive_id in handed:
        enqueue(drive_id)
    return len(handed)


def store(
    db: Database, claimed: Claim, outcome: Outcome, *, settings: Settings | None = None
) -> str:
    """Write a job's results; "superseded" (and nothing written) unless `claimed` is still the
    drive's current claim. With `settings`, under the lock deletes take
    (`app.drives.references`): the speed blobs the results name are checked to be there (a
    delete of a drive with identical speed may have taken them since the job put them; the
    drive then fails with a reason instead of being done without them), and the ones no row
    names after it (the replaced ones, or this job's own when superseded) are deleted."""
    blobs = storage.wheel_blobs(settings) if settings is not None else None
    locked = references_locked(db, settings) if settings is not None else contextlib.nullcontext()
    with locked:
        own = [w.uniform_key for w in outcome.wheels.values() if w.uniform_key]
        if blobs is not None and any(not blobs.blobs.exists(key) for key in own):
            log.warning("a speed blob of this drive was deleted while it was processed")
            outcome = Outcome.failed(
                "its speed was deleted while it was processed (by the delete of a drive with "
                "the same data); reprocess it"
            )
        done = outcome.status == DriveStatus.done
        with db.write_session() as session:
            replaced = repository.store_outcome(
                session,
                claimed.drive_id,
                claimed.generation,
                drive_values={
                    "status": outcome.status,
                    "error": outcome.error,
                    "duration_s": outcome.duration_s,
                    "warnings": list(outcome.warnings) or None,
                    "recent_relative_lows": dict(outcome.recent_relative_lows) if done else None,
                    "tooth_error_calibration_id": claimed.calibration_id if done else None,
                    "pipeline_version": PIPELINE_VERSION,
                    "heartbeat_at": utcnow(),
                },
                wheel_values={w: row.columns() for w, row in outcome.wheels.items()},
            )
        if blobs is not None:
            _forget_unused(db, blobs, own if replaced is None else replaced)
    return outcome.status if replaced is not None else "superseded"


def _forget_unused(db: Database, blobs: storage.WheelBlobs, keys: list[str]) -> None:
    if not keys:
        return
    try:
        with db.read_session() as session:
            unused = set(keys) - repository.blob_keys_in_use(session, keys)
        for key in sorted(unused):
            blobs.discard(key)
    except Exception:  # the results are stored; an orphan blob costs only space
        log.exception("could not delete %d replaced blob(s)", len(keys))


def compute_alone(settings: Settings, claimed: Claim) -> Outcome:
    """`compute` in a process of its own (`app.worker.isolation`), on its own connections."""
    db = Database.from_settings(settings)
    try:
        with drive_context(claimed.drive_id):
            return compute(db, claimed, settings)
    finally:
        db.dispose()


def compute(db: Database, claimed: Claim, settings: Settings) -> Outcome:
    """The pipeline on every wheel of a claimed drive. Reads the database only (the read
    retries through an outage as the claim and the write do); puts each wheel's speed in the
    blob store, which `store` names in the rows."""
    # Here, not at the top: a job's process (forked from app.worker.warm) has them loaded, and
    # the worker process itself never runs the pipeline (scipy.signal: a second per start).
    from app.drives import ingest
    from app.pipeline import process_wheel, process_wheel_times

    def read() -> list[tuple[str, str, bytes | None, str | None]]:
        with db.read_session() as session:
            wheels = repository.wheels(session, claimed.drive_id)
            return [(w.wheel, w.raw_kind, w.raw, w.raw_key) for w in wheels]

    found = with_retries(settings, "reading its events", read)
    blobs = storage.wheel_blobs(settings)
    # Rows stored before the blob store hold their events themselves.
    rows = [
        (w, kind, raw if raw is not None else blobs.get(str(key))) for w, kind, raw, key in found
    ]
    counters: dict[str, np.ndarray] = {}

    def one(wheel: str, kind: str, raw: bytes) -> tuple[WheelResult, tuple[bytes, str]]:
        events = ingest.decode_events(raw)
        prior = claimed.priors.get(wheel)
        if kind == "counter":
            counters[wheel] = events.astype(np.int64, copy=False)
            res = process_wheel(
                counters[wheel],
                teeth=claimed.teeth,
                clock_period_s=claimed.clock_period_s,
                counter_bits=claimed.counter_bits,
                tooth_error_prior=prior,
            )
        else:
            res = process_wheel_times(events, teeth=claimed.teeth, tooth_error_prior=prior)
        # Packing (spectra, the stored spectrogram view) is FFT work too: in the same thread.
        small, uniform = results.pack(res)
        return res, (small, blobs.put(storage.UNIFORM_PREFIX, uniform))

    # Wheels are independent and the heavy kernels release the GIL: use both cores.
    with ThreadPoolExecutor(max_workers=min(len(rows), os.cpu_count() or 1) or 1) as pool:
        futures = {wheel: pool.submit(one, wheel, kind, raw) for wheel, kind, raw in rows}
    wheels: dict[str, WheelOutcome] = {}
    processed: dict[str, WheelResult] = {}
    failures = []
    for wheel, future in futures.items():
        try:
            res, (small, uniform_key) = future.result()
        except ValueError as exc:
            failures.append(f"{wheel}: {exc}")
            wheels[wheel] = WheelOutcome(error=str(exc))
            continue
        processed[wheel] = res
        wheels[wheel] = WheelOutcome(
            results=small, uniform_key=uniform_key, summary=WheelSummaryColumns.of(res)
        )
    if not processed:
        return Outcome(DriveStatus.failed, "; ".join(failures), wheels)
    check = _check_spec(claimed, processed, counters)
    for wheel, teeth in check.pattern_teeth.items():
        wheels[wheel] = replace(wheels[wheel], pattern_teeth=teeth)
    error = ("some wheels could not be processed: " + "; ".join(failures)) if failures else None
    duration = max(r.duration_s for r in processed.values())
    lows = recent_relative_lows(
        {w: (r.resonance_t_s, r.resonance_hz) for w, r in processed.items()}
    )
    return Outcome(
        DriveStatus.done,
        error,
        wheels,
        duration,
        tuple(check.warnings),
        recent_relative_lows={w: at_s for w, at_s in lows.items() if at_s is not None},
    )


def _check_spec(
    claimed: Claim, processed: dict[str, WheelResult], counters: dict[str, np.ndarray]
) -> SpecCheck:
    """Does the declared ABS spec fit what the wheels show?"""
    from app.pipeline.speccheck import check_drive_spec  # as `compute`'s imports

    return check_drive_spec(
        processed,
        declared=AbsSpec(claimed.teeth, claimed.clock_period_s, claimed.counter_bits),
        rolling_radius_m=claimed.rolling_radius_m,
        counters={w: c for w, c in counters.items() if w in processed} or None,
        candidates=claimed.candidates,
    )
