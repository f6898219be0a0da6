"""What every format's parser shares: the limits an upload is held to, the parsed result, and
the checks of each wheel's events (counter range, time order, duration, held values)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Protocol

import numpy as np
from numpy.typing import NDArray

from app.core.config import Settings
from app.core.errors import BadInputError, TooLargeError
from app.pipeline.vehicle import WHEELS


@dataclass(frozen=True)
class IngestLimits:
    """What one upload may hold (settings `max_events_per_wheel`, `max_drive_duration_s`,
    `max_decompressed_mb`). Refusals name the limit and its setting."""

    max_events_per_wheel: int = 6_000_000
    max_duration_s: float = 12 * 3600.0
    max_decompressed_bytes: int = 4 << 30

    @classmethod
    def from_settings(cls, settings: Settings) -> IngestLimits:
        return cls(
            max_events_per_wheel=settings.max_events_per_wheel,
            max_duration_s=settings.max_drive_duration_s,
            max_decompressed_bytes=settings.max_decompressed_mb * 1024 * 1024,
        )


def too_many_events(wheel: str, at_least: int, limits: IngestLimits) -> TooLargeError:
    return TooLargeError(
        f"wheel {wheel} has more than {limits.max_events_per_wheel:,} tooth events"
        f" ({at_least:,} so far); that is the limit per wheel (TPMS_MAX_EVENTS_PER_WHEEL)"
    )


class Arriving(Protocol):
    """A file that is still being written (`app.drives.storage.GrowingFile`)."""

    def open(self) -> BinaryIO:
        """A reader from the start whose reads wait for the bytes to arrive."""

    def wait_complete(self) -> None:
        """Block until the whole file is there (raises if the upload broke off)."""


@dataclass(frozen=True)
class ParsedDrive:
    """Events per wheel: int64 counters (``kind == "counter"``) or float64 seconds; and the
    notes the logger wrote on the drive's timeline (MDF 4 event blocks)."""

    file_format: str
    kind: str
    wheels: dict[str, NDArray[np.int64] | NDArray[np.float64]]
    notes: tuple[FileNote, ...] = ()


@dataclass(frozen=True)
class FileNote:
    """A logger's marker (INCA writes one per key press, with a comment): seconds into the
    drive (its first tooth event is 0), the end of a range, and its text."""

    t_s: float
    end_s: float | None
    text: str


def check_duration(
    values: np.ndarray,
    wheel: str,
    kind: str,
    counter_bits: int,
    clock_period_s: float | None,
    limits: IngestLimits,
) -> None:
    """The time the events span: a few events hours apart (a wrong clock period, a hostile
    file) would make the uniform grid, which is sized by time, enormous."""
    if kind == "time_s":
        span_s = float(values[-1] - values[0])
    elif clock_period_s is None:
        return
    else:
        # Each step is the counter difference modulo the wrap (what the pipeline unwraps to).
        span_s = float(np.sum(np.diff(values) % (1 << counter_bits), dtype=np.float64))
        span_s *= clock_period_s
    if span_s > limits.max_duration_s:
        raise BadInputError(
            f"wheel {wheel} spans {span_s / 3600:,.1f} h, longer than the limit of "
            f"{limits.max_duration_s / 3600:g} h per drive (TPMS_MAX_DRIVE_DURATION_S)"
            + ("; is the vehicle's clock period right?" if kind == "counter" else "")
        )


def without_paths(exc: Exception, path: Path) -> str:
    """A library's message without the server's file names (temp paths are nobody's business)."""
    message = str(exc).replace(str(path), "the file").replace(str(path.parent), "")
    return message[:300]


def check_counter_range(
    numbers: np.ndarray, counter_bits: int, where: str, first: int, column: str
) -> None:
    """Refuse a counter outside the vehicle's range, naming ``{where} {first + i}`` (a line,
    a row, an MDF channel's sample) and the column."""
    outside = np.flatnonzero((numbers < 0) | (numbers >= (1 << counter_bits)))
    if outside.size:
        i = int(outside[0])
        raise BadInputError(
            f"{where} {first + i}, column {column}: {int(numbers[i])} is outside "
            f"[0, 2**{counter_bits}) for this vehicle's {counter_bits}-bit counter"
        )


def joined(chunks: dict[str, list[np.ndarray]]) -> dict[str, np.ndarray]:
    wheels = {}
    for name in WHEELS:
        if chunks[name]:
            parts = chunks.pop(name)
            wheels[name] = parts[0] if len(parts) == 1 else np.concatenate(parts)
            del parts
    return wheels


def without_held(values: np.ndarray, before: int | None = None) -> np.ndarray:
    """`values` without those repeating the one before (the last of the previous batch:
    `before`): in a record shared by several wheels, a held counter is no new tooth event."""
    fresh = np.empty(values.size, dtype=bool)
    if values.size:
        fresh[0] = before is None or values[0] != before
        np.not_equal(values[1:], values[:-1], out=fresh[1:])
    return values[fresh]


def check_times(values: np.ndarray, wheel: str) -> None:
    if not np.isfinite(values).all():
        i = int(np.flatnonzero(~np.isfinite(values))[0])
        raise BadInputError(f"wheel {wheel}, event {i}: time_s is not finite")
    back = np.flatnonzero(np.diff(values) < 0)
    if back.size:
        raise BadInputError(f"wheel {wheel}, event {int(back[0]) + 1}: time_s goes back in time")
