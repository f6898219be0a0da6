"""ASAM MDF 3.x and 4.x drive logs through asammdf: a channel per wheel, in a group of its own
or shared, counters or (where the counter is absent) the group's master times; and MDF 4's
event blocks (a logger's markers) as notes on the drive's timeline."""

from __future__ import annotations

import html
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from app.core.errors import BadInputError, TooLargeError
from app.drives.ingest.common import (
    FileNote,
    IngestLimits,
    too_many_events,
    without_held,
    without_paths,
)
from app.vehicles import channels

MAX_NOTES = 1000  # a logger's markers per drive; a hostile file's millions are not read


def read_mdf(
    path: Path, limits: IngestLimits, channel_map: Mapping[str, str] | None = None
) -> tuple[str, dict[str, np.ndarray], tuple[FileNote, ...]]:
    from asammdf import MDF  # heavy import, only for MDF uploads

    # The file is ours to open and close: asammdf leaves its own handle open when a damaged
    # file fails half-way through its constructor.
    with path.open("rb") as fh:
        failure = None
        try:
            mdf = MDF(fh)
        except Exception as exc:  # asammdf raises many types for damaged files
            failure = without_paths(exc, path)
        # Raised outside the handler: the failed object (and the frames holding it) must not
        # live on in the new error's context.
        if failure is not None:
            raise BadInputError(f"not a readable MDF file: {failure}")
        try:
            return _mdf_channels(mdf, limits, channel_map)
        except (BadInputError, TooLargeError):
            raise
        except Exception as exc:  # a damaged block found while reading the samples
            failure = without_paths(exc, path)
        finally:
            mdf.close()
        raise BadInputError(f"not a readable MDF file: {failure}")


def _mdf_channels(
    mdf, limits: IngestLimits, channel_map: Mapping[str, str] | None
) -> tuple[str, dict[str, np.ndarray], tuple[FileNote, ...]]:
    """Each mapped wheel's events, MDF 3.x or 4.x, from one channel group per wheel or one for
    all. A channel of integers is the wheel's counter. Where the counter is absent, the times
    of the tooth events are the group's time master (the ECU's clock, in seconds): when the map
    names the master itself, or names a channel of non-integer values (an event marker or a
    physical value) whose master is time. Invalid samples (MDF4's invalidation bits: a wheel
    that did not fire in a record of a shared group) are left out by asammdf."""
    what = f"MDF {mdf.version} file"
    resolved = channels.resolve(list(mdf.channels_db), channel_map, what=what)
    kinds: dict[str, str] = {}
    wheels_in_group: dict[int, list[str]] = {}
    out = {}
    first_s: list[float] = []  # each wheel's first tooth event on the file's clock
    for wheel, name in resolved.items():
        about = name if name == wheel else f"{name} ({wheel})"
        if len(mdf.channels_db[name]) > 1:
            raise BadInputError(f"{what} has {len(mdf.channels_db[name])} channels named {name}")
        group_index, channel_index = mdf.channels_db[name][0]
        wheels_in_group.setdefault(group_index, []).append(wheel)
        group = mdf.groups[group_index].channel_group
        if group.cycles_nr > limits.max_events_per_wheel:
            raise too_many_events(wheel, int(group.cycles_nr), limits)
        record_bytes = group.samples_byte_nr + getattr(group, "invalidation_bytes_nr", 0)
        unpacked = group.cycles_nr * record_bytes
        if unpacked > limits.max_decompressed_bytes:
            raise TooLargeError(
                f"MDF channel {about} unpacks to {unpacked / 2**20:,.0f} MB, more than the "
                f"limit of {limits.max_decompressed_bytes / 2**20:,.0f} MB "
                "(TPMS_MAX_DECOMPRESSED_MB)"
            )
        master_index = mdf.masters_db.get(group_index)
        if channel_index == master_index:
            kinds[wheel], values = "time_s", _mdf_master_times(mdf, group_index, about)
            if values.size:
                first_s.append(float(values[0]))
        else:
            signal = mdf.get(name, group=group_index, index=channel_index, raw=True)
            samples = np.asarray(signal.samples)
            if samples.dtype.kind in "iu":
                kinds[wheel], values = "counter", samples.astype(np.int64)
                if master_index is not None and np.asarray(signal.timestamps).size:
                    first_s.append(float(signal.timestamps[0]))
            elif samples.dtype.kind in "fb" and master_index is not None:
                _mdf_master_times(mdf, group_index, about)  # a time master, not an angle
                kinds[wheel] = "time_s"
                values = np.asarray(signal.timestamps, dtype=np.float64)
                if values.size:
                    first_s.append(float(values[0]))
            else:
                raise BadInputError(
                    f"MDF channel {about} must hold integer counter values, not {samples.dtype}"
                    ", or have a time master"
                )
        if values.size > limits.max_events_per_wheel:  # an unfinalised file's counts lag
            raise too_many_events(wheel, int(values.size), limits)
        out[wheel] = values
    if len(set(kinds.values())) > 1:
        counted = ", ".join(w for w, k in kinds.items() if k == "counter")
        timed = ", ".join(w for w, k in kinds.items() if k == "time_s")
        raise BadInputError(
            f"{what}: wheels {counted} have counters but {timed} only event times; a drive's "
            "wheels must all be one or the other"
        )
    for wheels in wheels_in_group.values():
        if len(wheels) > 1 and kinds[wheels[0]] == "counter":
            # One group for several wheels, without invalidation bits (MDF 3.x, or a logger
            # that holds the last value): a record repeats the counters of the wheels that did
            # not fire, and a repeated value is no new tooth event.
            for wheel in wheels:
                out[wheel] = without_held(out[wheel])
    # The drive's time starts at each wheel's first tooth event (app.pipeline.events); the
    # logger's markers are on the file's clock. Without a time for every wheel, none is placed.
    origin_s = min(first_s) if len(first_s) == len(out) and first_s else None
    return next(iter(kinds.values())), out, _mdf_notes(mdf, origin_s)


def _mdf_notes(mdf, origin_s: float | None) -> tuple[FileNote, ...]:
    """MDF 4's event blocks on the time axis (sync type 1), as notes: a point, or a range from
    its beginning to its end (an end's link to its beginning, else the latest open one); their
    comment's text (XML `<TX>` or plain), else their name."""
    if origin_s is None or not str(mdf.version).startswith("4"):
        return ()  # MDF 3 has no event blocks (asammdf raises on asking for them)
    events = list(mdf.events or [])
    if not events:
        return ()
    spans: list[tuple[Any, Any]] = []  # (beginning or point, end or None): EventBlocks
    open_ranges: list[int] = []
    for index, event in enumerate(events):
        if event.sync_type != 1:
            continue
        if event.range_type == 1:  # a range's beginning: placed with its end
            open_ranges.append(index)
            continue
        if event.range_type == 2:
            linked = event.range_start
            if isinstance(linked, int) and linked in open_ranges:
                open_ranges.remove(linked)
            elif open_ranges:
                linked = open_ranges.pop()
            else:
                linked = None
            if linked is not None:
                spans.append((events[linked], event))
                continue
        spans.append((event, None))
    spans += [(events[i], None) for i in open_ranges]  # begun, never ended: a point
    notes = []
    for begun, ended in sorted(spans, key=lambda pair: float(pair[0].value)):
        t_s = float(begun.value) - origin_s
        end_s = None if ended is None else float(ended.value) - origin_s
        if not (np.isfinite(t_s) and t_s >= -1.0) or (end_s is not None and not end_s >= t_s):
            continue  # before the drive, or not a time: nothing to place
        text = _comment_text(begun.comment) or (begun.name or "").strip() or "logger event"
        notes.append(FileNote(max(0.0, t_s), end_s, text[:500]))
        if len(notes) >= MAX_NOTES:
            break
    return tuple(notes)


def _comment_text(comment: str | None) -> str:
    """An MDF 4 comment's text: the `<TX>` element of its XML, or the comment as it is."""
    if not comment:
        return ""
    found = re.search(r"<TX>(.*?)</TX>", comment, re.S)
    return html.unescape(found.group(1) if found else comment).strip()


def _mdf_master_times(mdf, group_index: int, about: str) -> np.ndarray:
    """A group's master channel in seconds; refused when it is not time (an angle, a count)."""
    master = mdf.groups[group_index].channels[mdf.masters_db[group_index]]
    # sync_type 1 is time in both versions; MDF 3.x has no sync type and only time masters.
    if getattr(master, "sync_type", 1) != 1:
        raise BadInputError(
            f"MDF channel {about}: its group's master {master.name!r} is not time "
            f"(sync type {master.sync_type}), so it cannot give the tooth events' times"
        )
    return np.asarray(mdf.get_master(group_index), dtype=np.float64)
