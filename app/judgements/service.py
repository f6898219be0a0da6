"""A vehicle's judgement kept, not recomputed: the detector's state after each of its drives
since the active calibration, stored per (calibration, detection settings) as a chain in drive
order (`DriveJudgement`).

* Which drives are judged, and in what order, is decided here once (`judged_drives`), from the
  drives' columns alone.
* `standings` reads the verdict's state: the last stored row that is still valid, plus at most
  `INLINE_DRIVES` drives after it folded in memory (a drive just processed, before the worker
  has stored its row). Further behind, it says how many drives wait to be judged again.
* `rejudge` (the worker's) stores the chain from its first invalid row on, in chunks of
  `CHUNK_DRIVES` drives, so memory stays bounded and the pages can show progress.

A row is valid while the drives before it, and it, are still the judged drives in that order,
each on the processing it was judged on. Any change (a new drive, one dated before others, a
delete, a reprocess, a new start time, a recalibration, a rollback, new settings) therefore
invalidates exactly the rows it affects, and nothing has to announce it: the next `standings`
finds the chain behind, and the worker is woken to catch up. Only the active pair is kept:
once its chain is written, the rows of the vehicle's other calibrations and settings go
(`repository.forget_other_pairs`), so a rollback is judged again like a new calibration.
"""

from __future__ import annotations

import hashlib
import json
import logging
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime

import numpy as np
from sqlalchemy.orm import Session

from app.calibrations import repository as calibrations
from app.calibrations.models import Calibration
from app.core.db import Database
from app.drives import repository as drives
from app.drives.models import Drive, DriveStatus
from app.drives.repository import DriveRef
from app.judgements import repository, settings
from app.judgements.repository import ChainLink
from app.pipeline.detection import DetectionConfig, DetectorState, calendar_day
from app.pipeline.judgement import (
    Judgement,
    judge_wheels_against_each_other,
    time_relative_warnings,
)

log = logging.getLogger(__name__)

# The code's defaults: what judges a vehicle without a settings record (`settings`).
DETECTION = DetectionConfig()
# A request folds at most this many drives past the stored chain itself (~20 ms each per
# drive-hour); further behind, it shows the verdict so far and the worker catches up.
INLINE_DRIVES = 4
# The worker stores the chain this many drives at a time: bounded memory, visible progress.
CHUNK_DRIVES = 25


@dataclass(frozen=True)
class JudgedDrives:
    """A vehicle's drives since its active calibration, in time order: those the detector
    judges (`usable`), done drives whose declared ABS spec does not fit (`skipped`), and those
    still queued or processing (`pending`)."""

    usable: list[DriveRef]
    skipped: list[DriveRef]
    pending: list[int]

    @property
    def ids(self) -> list[int]:
        """Every judged or skipped drive, in time order."""
        return [ref.id for ref in sorted(self.usable + self.skipped, key=_order)]


@dataclass(frozen=True)
class Standing:
    """The detector's state over the first `judged` of the usable drives; `behind` more wait
    to be judged again by the worker; `unstored` of the judged ones were folded in memory,
    past the stored chain (the worker should store them)."""

    state: DetectorState
    judged: int
    behind: int
    unstored: int = 0


_LOOK_IT_UP = object()


def judged_drives(
    session: Session,
    record: Calibration,
    refs: Sequence[DriveRef] | None = None,
    restart: object = _LOOK_IT_UP,
) -> JudgedDrives:
    """The drives after the calibration's own (as they were when it was made: its sources fix
    where "since" starts, even after one of them is deleted), from its latest re-inflation's
    drive on where a tire was re-inflated (its warning ended there); `refs`: the vehicle's
    drives, and `restart` (`calibrations.repository.restarts`), when the caller has read them
    already."""
    sources = {s["drive_id"]: s for s in record.sources}
    since = max(
        datetime.fromisoformat(s["started_at"] or s["created_at"]) for s in sources.values()
    )
    if restart is _LOOK_IT_UP:
        restart = calibrations.restarts(session, [record.id]).get(record.id)
    later = [
        ref
        for ref in (drives.drive_refs(session, record.vehicle_id) if refs is None else refs)
        if ref.id not in sources
        and ref.when > since
        and (restart is None or (ref.when, ref.id) >= (restart[1], restart[0]))  # type: ignore[index]
    ]
    done = [ref for ref in later if ref.status == DriveStatus.done]
    return JudgedDrives(
        usable=[ref for ref in done if ref.spec_fits],
        skipped=[ref for ref in done if not ref.spec_fits],
        pending=[
            ref.id for ref in later if ref.status in (DriveStatus.queued, DriveStatus.processing)
        ],
    )


def valid_prefix(links: Sequence[ChainLink], usable: Sequence[DriveRef]) -> int:
    """How many stored rows, from the first, still describe the drives judged now."""
    for position, (link, ref) in enumerate(zip(links, usable, strict=False)):
        if (link.position, link.drive_id, link.drive_generation) != (
            position,
            ref.id,
            ref.generation,
        ):
            return position
    return min(len(links), len(usable))


def prefix_digests(usable: Sequence[DriveRef]) -> list[str]:
    """For each position, a digest of the judged drives up to and including it (ids and
    processing generations, in order): a stored row whose digest equals the one at its
    position has a valid chain up to it.

    >>> from datetime import datetime
    >>> a, b = (DriveRef(i, datetime(2026, 1, i), "done", True, 1) for i in (1, 2))
    >>> prefix_digests([a, b])[0] == prefix_digests([a])[0] != prefix_digests([b, a])[1]
    True
    """
    digests, running = [], hashlib.sha256()
    for ref in usable:
        running.update(f"{ref.id}:{ref.generation};".encode())
        digests.append(running.copy().hexdigest()[:32])
    return digests


def standings(
    session: Session,
    judged: Mapping[int, tuple[Calibration, JudgedDrives]],
    *,
    config: DetectionConfig = DETECTION,
    inline: int = INLINE_DRIVES,
) -> dict[int, Standing]:
    """The state behind each vehicle's verdict now (by calibration id; see the module's
    docstring). Each chain's last row says by its
    digest whether the whole chain is still valid (the common case, read in one query for all
    vehicles); only a chain that is not is read row by row to find where it stops being so."""
    last = repository.last_links(session, list(judged), config.key)
    found: dict[int, ChainLink | None] = {}
    for cid, (_, drives_) in judged.items():
        if cid not in last:
            found[cid] = None
            continue
        link, digest = last[cid]
        digests = prefix_digests(drives_.usable[: link.position + 1])
        if len(digests) == link.position + 1 and digests[-1] == digest:
            found[cid] = link
    stale = [cid for cid in judged if cid not in found]
    for cid, links in repository.chains(session, stale, config.key).items():
        valid = valid_prefix(links, judged[cid][1].usable)
        found[cid] = links[valid - 1] if valid else None
    blobs = repository.states_of(session, [link for link in found.values() if link is not None])
    out = {}
    for cid, (record, drives_) in judged.items():
        kept = found[cid]
        if kept is None:
            state, valid = DetectorState(), 0
        elif kept.id in blobs:
            state, valid = state_from_blob(blobs[kept.id]), kept.position + 1
        else:  # replaced since it was read: the worker is re-judging; judge from the start
            state, valid = DetectorState(), 0
        out[cid] = _caught_up(session, record, drives_, state, valid, config, inline)
    return out


def _caught_up(
    session: Session,
    record: Calibration,
    judged: JudgedDrives,
    state: DetectorState,
    valid: int,
    config: DetectionConfig,
    inline: int,
) -> Standing:
    """The standing from the stored state after `valid` drives, folding up to `inline` more."""
    usable = judged.usable
    behind = len(usable) - valid
    if 0 < behind <= inline:
        state = _fold(session, record, state, usable[valid:], config)
        return Standing(state, len(usable), 0, unstored=behind)
    return Standing(state, valid, behind, unstored=behind)


def rejudge(db: Database, vehicle_id: int, *, config: DetectionConfig | None = None) -> int:
    """Bring the vehicle's stored judgements under its active calibration and its active
    detection settings (`settings`) up to date: its chain, then each drive's own; how many
    drives were judged."""
    if config is None:
        with db.read_session() as session:
            config = settings.active(session, vehicle_id).config
    return _rejudge_chain(db, vehicle_id, config) + _judge_singles(db, vehicle_id, config)


def single_states(
    session: Session,
    record: Calibration,
    refs: Sequence[DriveRef],
    *,
    config: DetectionConfig = DETECTION,
) -> tuple[dict[int, DetectorState], int]:
    """Each of these done drives judged on its own (those whose spec fits): the stored state
    where it is valid, else judged now (the caller bounds `refs`: a page); and how many had
    to be judged now (the worker should store them)."""
    usable = [ref for ref in refs if ref.status == DriveStatus.done and ref.spec_fits]
    stored = repository.singles(session, record.id, config.key, [ref.id for ref in usable])
    valid = {
        ref.id: stored[ref.id].id
        for ref in usable
        if ref.id in stored and stored[ref.id].drive_generation == ref.generation
    }
    blobs = repository.single_states(session, list(valid.values()))
    states = {
        drive_id: state_from_blob(blobs[row_id])
        for drive_id, row_id in valid.items()
        if row_id in blobs
    }
    missing = [ref for ref in usable if ref.id not in states]
    if missing:
        tracks = drives.stored_results(session, [ref.id for ref in missing])
        nominal = record.learned_nominal()
        season = seasonal_before(session, record, config, [ref.id for ref in missing])
        for ref in missing:
            drive = {w: s.wheel_track() for w, s in tracks.get(ref.id, {}).items()}
            start = DetectorState(seasonal_hz=season.get(ref.id, 0.0))
            states[ref.id] = start.after(drive, nominal, config)
    return states, len(missing)


def seasonal_before(
    session: Session, record: Calibration, config: DetectionConfig, drive_ids: Sequence[int]
) -> dict[int, float]:
    """The seasonal allowance the vehicle's chain had reached just before each of these drives
    (those in it after its first): a drive judged on its own is judged with it, so its page
    does not warn of a season the vehicle's status follows. A drive done since the chain was
    last stored (no row of its own yet) gets the season the status folds it with
    (`_season_behind`)."""
    before = repository.links_before(session, record.id, config.key, drive_ids)
    blobs = repository.states_of(session, list(before.values()))
    season = {
        d: state_from_blob(blobs[link.id]).seasonal_hz
        for d, link in before.items()
        if link.id in blobs
    }
    unlinked = set(drive_ids) - set(before)
    if unlinked:
        unlinked -= repository.in_chain(session, record.id, config.key, list(unlinked))
    if unlinked:
        season |= _season_behind(session, record, config, unlinked)
    return season


def _season_behind(
    session: Session, record: Calibration, config: DetectionConfig, drive_ids: set[int]
) -> dict[int, float]:
    """For drives with no row in the chain yet: the season after the chain's last valid row
    and the drives between it and each (at most `INLINE_DRIVES`, as `standings` folds them).
    The worker stores their rows a moment later; until then the drive's page and the
    vehicle's status judge it from the same season (a fresh-clone run read a drive's page in
    between, judged with no season, and it warned of one its vehicle followed)."""
    judged = judged_drives(session, record)
    links = repository.chain(session, record.id, config.key)
    valid = valid_prefix(links, judged.usable)
    state = DetectorState()
    if valid:
        blob = repository.state_of(session, links[valid - 1])
        if blob is None:  # replaced since it was read: the worker is writing the chain now
            return {}
        state = state_from_blob(blob)
    out: dict[int, float] = {}
    for ref in judged.usable[valid : valid + INLINE_DRIVES + 1]:
        if ref.id in drive_ids:
            out[ref.id] = state.seasonal_hz
            if len(out) == len(drive_ids):
                break
        state = _fold(session, record, state, [ref], config)
    return out


def _judge_singles(db: Database, vehicle_id: int, config: DetectionConfig) -> int:
    """Store each done drive's own judgement where it is missing or out of date, a chunk at a
    time; a drive reprocessed meanwhile is stored on the next wake-up."""
    judged_total = 0
    while True:
        with db.read_session() as session:
            record = calibrations.active(session, vehicle_id)
            if record is None:
                return judged_total
            refs = drives.drive_refs(session, vehicle_id)
            usable = [ref for ref in refs if ref.status == DriveStatus.done and ref.spec_fits]
            stored = repository.singles(session, record.id, config.key, [r.id for r in usable])
            # A drive the chain has not judged yet would start from no season at all (its row
            # before is not there): it waits for the chain, whose catching up wakes this again.
            judged = judged_drives(session, record, refs)
            links = repository.chain(session, record.id, config.key)
            behind = {ref.id for ref in judged.usable[valid_prefix(links, judged.usable) :]}
            batch = [
                ref
                for ref in usable
                if ref.id not in behind
                and (ref.id not in stored or stored[ref.id].drive_generation != ref.generation)
            ][:CHUNK_DRIVES]
            if not batch:
                return judged_total
            tracks = drives.stored_results(session, [ref.id for ref in batch])
            season = seasonal_before(session, record, config, [ref.id for ref in batch])
            chain_read = [link.id for link in links]
        nominal = record.learned_nominal()
        rows = []
        for ref in batch:
            drive = {w: s.wheel_track() for w, s in tracks.get(ref.id, {}).items()}
            state = DetectorState(seasonal_hz=season.get(ref.id, 0.0)).after(drive, nominal, config)
            verdicts = state.assessment(nominal, config).wheels
            deviations = {w: v.deviation_hz for w, v in verdicts.items()}
            rows.append((ref.id, ref.generation, deviations, state_to_blob(state)))
        with db.write_session() as session:
            repository.lock_vehicle(session, vehicle_id)
            now = {r.id: r for r in drives.drive_refs(session, vehicle_id)}
            # Only drives still on the processing that was read, under the same calibration.
            still = [row for row, ref in zip(rows, batch, strict=True) if now.get(ref.id) == ref]
            if calibrations.active_id(session, vehicle_id) != record.id:
                still = []
            # Each start came from the chain as it was read. A worker that rewrote it since (a
            # drive done out of order, before these in time) forgot these singles and judges
            # them again from the new chain; writing ours now would put the old season back,
            # and the drive's page would warn of a season its vehicle follows.
            if [link.id for link in repository.chain(session, record.id, config.key)] != (
                chain_read
            ):
                still = []
            if still:
                repository.replace_singles(
                    session,
                    vehicle_id=vehicle_id,
                    calibration_id=record.id,
                    settings_key=config.key,
                    judged=still,
                )
        if not still:
            return judged_total
        judged_total += len(still)


def _rejudge_chain(db: Database, vehicle_id: int, config: DetectionConfig) -> int:
    """Store the vehicle's chain under its active calibration from its first invalid row on;
    how many drives were judged. Safe to run in many workers at once: each chunk is written
    only if the drives and rows it continues from are still what it read."""
    judged_total = 0
    conflicts = 0
    while conflicts < 5:
        with db.read_session() as session:
            record = calibrations.active(session, vehicle_id)
            if record is None:
                return judged_total
            judged = judged_drives(session, record)
            links = repository.chain(session, record.id, config.key)
            valid = valid_prefix(links, judged.usable)
            if valid == len(judged.usable) and len(links) == valid:
                return judged_total
            state = DetectorState()
            if valid:
                blob = repository.state_of(session, links[valid - 1])
                if blob is None:
                    conflicts += 1
                    continue
                state = state_from_blob(blob)
            batch = judged.usable[valid : valid + CHUNK_DRIVES]
            stored = drives.stored_results(session, [ref.id for ref in batch])
        nominal = record.learned_nominal()
        digests = prefix_digests(judged.usable[: valid + len(batch)])
        rows = []
        for position, ref in enumerate(batch, start=valid):
            tracks = {w: s.wheel_track() for w, s in stored.get(ref.id, {}).items()}
            state = state.after(tracks, nominal, config, driven_day=calendar_day(ref.when))
            rows.append((position, ref.id, ref.generation, digests[position], state_to_blob(state)))
        with db.write_session() as session:
            repository.lock_vehicle(session, vehicle_id)
            now_active = calibrations.active_id(session, vehicle_id)
            now_judged = judged_drives(session, record) if now_active == record.id else None
            now_links = repository.chain(session, record.id, config.key)
            unchanged = (
                now_judged is not None
                and [link.id for link in now_links[:valid]] == [link.id for link in links[:valid]]
                and valid_prefix(now_links, now_judged.usable) >= valid
                and now_judged.usable[valid : valid + len(batch)] == batch
            )
            if unchanged:
                repository.replace_from(
                    session,
                    vehicle_id=vehicle_id,
                    calibration_id=record.id,
                    settings_key=config.key,
                    position=valid,
                    links=rows,
                )
                # Under the vehicle's lock, and only while these are still its settings: a
                # pass of settings changed meanwhile must not drop the new ones' rows.
                if settings.active(session, vehicle_id).config.key == config.key:
                    repository.forget_other_pairs(
                        session,
                        vehicle_id=vehicle_id,
                        calibration_id=record.id,
                        settings_key=config.key,
                    )
                # Each drive judged on its own starts from the chain's state before it: after
                # the first of the batch, that state is new.
                repository.forget_singles(
                    session,
                    calibration_id=record.id,
                    settings_key=config.key,
                    drive_ids=[ref.id for ref in batch[1:]]
                    + (
                        []
                        if valid + len(batch) >= len(judged.usable)
                        else [judged.usable[valid + len(batch)].id]
                    ),
                )
        if unchanged:
            judged_total += len(batch)
            conflicts = 0
        else:
            conflicts += 1
    log.warning(
        "vehicle %s: its drives kept changing while judged; left for the next wake-up", vehicle_id
    )
    return judged_total


# A stored state: this magic, the length of a JSON index (4 bytes, little-endian), the index
# ({name: shape}, in order), then every array's float64 values, zlib-compressed. One buffer,
# not an .npz: a status reads one state on every view, and np.load of 37 zipped arrays (their
# CRCs and literal_eval'd headers) took 7 ms of a 15-ms status.
STATE_FORMAT = b"TPMSDS1"


def state_to_blob(state: DetectorState) -> bytes:
    arrays = {name: np.asarray(a, dtype=np.float64) for name, a in state.to_arrays().items()}
    index = json.dumps({name: list(a.shape) for name, a in arrays.items()}).encode()
    body = b"".join(np.ascontiguousarray(a).tobytes() for a in arrays.values())
    return STATE_FORMAT + len(index).to_bytes(4, "little") + index + zlib.compress(body, 6)


def state_from_blob(blob: bytes) -> DetectorState:
    if not blob.startswith(STATE_FORMAT):
        raise ValueError("not a stored detector state")
    at = len(STATE_FORMAT)
    size = int.from_bytes(blob[at : at + 4], "little")
    index = json.loads(blob[at + 4 : at + 4 + size])
    values = np.frombuffer(zlib.decompress(blob[at + 4 + size :]), dtype=np.float64)
    arrays, start = {}, 0
    for name, shape in index.items():
        count = int(np.prod(shape, dtype=np.int64))
        arrays[name] = values[start : start + count].reshape(shape)
        start += count
    return DetectorState.from_arrays(arrays)


def _fold(
    session: Session,
    record: Calibration,
    state: DetectorState,
    refs: Sequence[DriveRef],
    config: DetectionConfig,
) -> DetectorState:
    stored = drives.stored_results(session, [ref.id for ref in refs])
    nominal = record.learned_nominal()
    for ref in refs:
        state = state.after(
            {w: s.wheel_track() for w, s in stored.get(ref.id, {}).items()},
            nominal,
            config,
            driven_day=calendar_day(ref.when),
        )
    return state


def _order(ref: DriveRef) -> tuple[datetime, int]:
    return (ref.when, ref.id)


def against_each_other(session: Session, done: Sequence[Drive]) -> dict[int, Judgement]:
    """Each drive's wheels against each other (a vehicle without a calibration, or learning),
    from their means and the stretches the worker found too low; a warning is timed within its
    drive from the wheels' tracks, which are read (one query) only for the drives that warn."""
    verdicts = {
        d.id: judge_wheels_against_each_other(
            {w.wheel: w.resonance_hz_mean for w in d.wheels},
            spec_fits=not d.warnings,
            recent_low_at_s=d.recent_relative_lows,
        )
        for d in done
    }
    warned = [drive_id for drive_id, v in verdicts.items() if v.low_wheels]
    stored = drives.stored_results(session, warned) if warned else {}
    for drive_id in warned:
        tracks = {
            wheel: (part.track.resonance_t_s, part.track.resonance_hz)
            for wheel, part in stored.get(drive_id, {}).items()
        }
        verdicts[drive_id] = time_relative_warnings(verdicts[drive_id], tracks)
    return verdicts
