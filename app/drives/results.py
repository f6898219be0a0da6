"""What the worker stores per wheel, as typed parts with one (de)serialiser.

A processed wheel has two blobs: the small results every view needs (`results`, in its row: the
resonance track, the speed profile, the tooth errors, the average spectra and the first view of
the spectrogram) and the corrected speed at its uniform rate (packed, in the blob store), which
only spectrograms and exports read. Each part below is a frozen dataclass whose field names are the
arrays' names in the blob; `StoredWheel` reads a part on first use and leaves the rest of the
blob unread. Nothing else in the app names those arrays.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, fields
from functools import cached_property
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from app.drives import packed, spectrogram
from app.pipeline.tracks import WheelTrack

if TYPE_CHECKING:
    from app.pipeline import WheelResult

# Spectra from the first 5 minutes of valid driving: 150 averaged 4-s windows show every
# tooth-error harmonic, and a long drive does not pay a second interpolation of all its events.
SPECTRUM_SECONDS = 300.0

Array = NDArray[Any]


@dataclass(frozen=True)
class ResonanceTrack:
    """The resonance estimates: window centres (s), Hz, standard errors (Hz), mean wheel speed
    of each window (rad/s) and the fitted bandwidth (Hz)."""

    resonance_t_s: Array
    resonance_hz: Array
    resonance_std_hz: Array
    resonance_speed_rad_s: Array
    resonance_bandwidth_hz: Array


@dataclass(frozen=True)
class SpeedProfile:
    """The corrected wheel speed at 10 Hz over the valid driving (s, rad/s)."""

    speed_t_s: Array
    speed_rad_s: Array


@dataclass(frozen=True)
class ToothErrors:
    """The ring's estimated tooth-angle errors (eq. 2.57) and their standard errors, per tooth."""

    tooth_errors_rad: Array
    tooth_error_std_rad: Array


@dataclass(frozen=True)
class Spectra:
    """Average power spectra of the uncorrected and the corrected speed (Figures 1.3, 5.6)."""

    spectrum_freqs_hz: Array
    spectrum_corrected_psd: Array
    spectrum_raw_psd: Array


@dataclass(frozen=True)
class SpectrogramView:
    """The drive page's first spectrogram view, quantized: ``db_min + DB_STEP * db_q``."""

    spectrogram_t_s: Array
    spectrogram_f_hz: Array
    spectrogram_db_min: Array  # shape (1,)
    spectrogram_db_q: Array  # uint8, shape (columns, freqs)


@dataclass(frozen=True)
class UniformSpeed:
    """The corrected speed at its uniform rate (the other blob): segment starts (s), lengths,
    the rate (shape (1,), Hz) and the samples (float32, rad/s), one segment after another."""

    uniform_t0_s: Array
    uniform_lengths: Array
    uniform_fs_hz: Array
    uniform_speed_rad_s: Array

    @property
    def fs_hz(self) -> float:
        return float(self.uniform_fs_hz[0])

    def segments(self) -> list[tuple[float, Array]]:
        """(start in s, samples) of each segment."""
        out, offset = [], 0
        for t0, n in zip(self.uniform_t0_s, self.uniform_lengths, strict=True):
            out.append((float(t0), self.uniform_speed_rad_s[offset : offset + int(n)]))
            offset += int(n)
        return out

    def t_s(self) -> Array:
        """The time of every sample (s)."""
        grid = [t0 + np.arange(v.size) / self.fs_hz for t0, v in self.segments()]
        return np.concatenate(grid) if grid else np.zeros(0)


Part = TypeVar(
    "Part", ResonanceTrack, SpeedProfile, ToothErrors, Spectra, SpectrogramView, UniformSpeed
)


def to_blob(*parts: object) -> bytes:
    """The parts' arrays as one .npz blob: how results were stored before they were packed
    (kept for the tests and benchmarks of data stored then)."""
    arrays = {f.name: getattr(p, f.name) for p in parts for f in fields(p)}  # type: ignore[arg-type]
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def to_packed_blob(*parts: object) -> bytes:
    """The parts' arrays as one packed blob (`app.drives.packed`): every stored series is
    smooth from one value to the next (a time axis, a speed, a resonance track, a spectrum, a
    spectrogram row), so each value is coded as its step from the one before. A wheel-hour's
    results take about a quarter of their .npz bytes, and a view unpacks only its parts."""
    arrays = {
        f.name: (getattr(p, f.name), packed.SMOOTH)
        for p in parts
        for f in fields(p)  # type: ignore[arg-type]
    }
    return packed.pack(arrays)


def read_part(blob: bytes, part: type[Part]) -> Part | None:
    """One part of a blob, .npz or packed (only its arrays are unpacked); None when the blob
    has none of it."""
    names = [f.name for f in fields(part)]
    if packed.is_packed(blob):
        if not set(names) <= set(packed.names(blob)):
            return None
        return part(**packed.unpack(blob, names))
    with np.load(io.BytesIO(blob)) as data:
        if not all(n in data.files for n in names):
            return None
        return part(**{n: np.asarray(data[n]) for n in names})


class StoredWheel:
    """One wheel's stored results, each part read from its blob on first use."""

    def __init__(self, results: bytes, uniform: bytes | None = None) -> None:
        self._results = results
        self._uniform = uniform

    def _required(self, part: type[Part]) -> Part:
        found = read_part(self._results, part)
        if found is None:
            raise ValueError(f"the stored results have no {part.__name__}")
        return found

    @cached_property
    def track(self) -> ResonanceTrack:
        return self._required(ResonanceTrack)

    @cached_property
    def speed(self) -> SpeedProfile:
        return self._required(SpeedProfile)

    @cached_property
    def tooth_errors(self) -> ToothErrors:
        return self._required(ToothErrors)

    @cached_property
    def spectra(self) -> Spectra:
        return self._required(Spectra)

    @cached_property
    def spectrogram_view(self) -> SpectrogramView | None:
        """The stored first view; None for results stored before it was."""
        return read_part(self._results, SpectrogramView)

    @cached_property
    def uniform(self) -> UniformSpeed:
        if self._uniform is None:
            raise ValueError("the uniform speed was not loaded with these results")
        found = read_part(self._uniform, UniformSpeed)
        if found is None:
            raise ValueError("the stored uniform speed is incomplete")
        return found

    def wheel_track(self) -> WheelTrack:
        """What the pressure judgement reads of this wheel."""
        track, speed = self.track, self.speed
        return WheelTrack(
            t_s=track.resonance_t_s,
            resonance_hz=track.resonance_hz,
            std_hz=track.resonance_std_hz,
            speed_rad_s=track.resonance_speed_rad_s,
            profile_t_s=speed.speed_t_s,
            profile_speed_rad_s=speed.speed_rad_s,
            bandwidth_hz=track.resonance_bandwidth_hz,
        )


@dataclass(frozen=True)
class WheelSummaryColumns:
    """What a processed wheel's row carries besides its blobs (the listings read only these)."""

    valid_fraction: float
    resonance_hz_mean: float | None
    resonance_hz_std: float | None
    line_estimates: int | None
    dropped: list[dict[str, Any]] | None

    @classmethod
    def unprocessed(cls) -> WheelSummaryColumns:
        """A wheel that failed: what an earlier run stored of it is cleared."""
        return cls(
            valid_fraction=0.0,
            resonance_hz_mean=None,
            resonance_hz_std=None,
            line_estimates=None,
            dropped=None,
        )

    @classmethod
    def of(cls, result: WheelResult) -> WheelSummaryColumns:
        f = result.resonance_hz
        t_s = result.timeline.t_s
        return cls(
            valid_fraction=float(result.valid_fraction),
            resonance_hz_mean=float(np.mean(f)) if f.size else None,
            resonance_hz_std=float(np.std(f)) if f.size > 1 else None,
            line_estimates=int(result.n_line_estimates),
            dropped=[
                {
                    "first_event": d.first_event,
                    "last_event": d.last_event,
                    "reason": d.reason,
                    "duration_s": round(d.duration_s, 6),
                    # Where it lies on the drive's time axis, so the plots can show it.
                    "start_s": round(float(t_s[max(d.first_event - 1, 0)]), 4),
                    "end_s": round(float(t_s[min(d.last_event, t_s.size - 1)]), 4),
                }
                for d in result.timeline.dropped
            ],
        )


def pack(result: WheelResult) -> tuple[bytes, bytes]:
    """One wheel's results as its two blobs (small results, uniform speed)."""
    # Imported here: only the worker packs, and the web, which only reads parts, then starts
    # without scipy.signal (a second of every web process's and command's start).
    from app.pipeline.spectra import first_seconds, uncorrected_signals, welch_spectrum

    fs_hz = result.uniform[0].fs_hz if result.uniform else 240.0
    corrected = welch_spectrum(first_seconds(list(result.uniform), SPECTRUM_SECONDS))
    raw = welch_spectrum(
        uncorrected_signals(
            result.timeline, teeth=result.teeth, fs_hz=fs_hz, max_duration_s=SPECTRUM_SECONDS
        )
    )
    uniform = UniformSpeed(
        uniform_t0_s=np.array([u.t0_s for u in result.uniform]),
        uniform_lengths=np.array([u.values.size for u in result.uniform], dtype=np.int64),
        uniform_fs_hz=np.array([fs_hz]),
        uniform_speed_rad_s=(
            np.concatenate([u.values for u in result.uniform]).astype(np.float32)
            if result.uniform
            else np.zeros(0, np.float32)
        ),
    )
    # The page's first view, ready.
    view_t, view_f, view_db = spectrogram.columns(
        uniform.segments(), fs_hz, t0_s=None, t1_s=None, max_columns=spectrogram.DEFAULT_COLUMNS
    )
    db_min, view_q = spectrogram.quantize_db(view_db)
    small = to_packed_blob(
        SpectrogramView(view_t, view_f, np.array([db_min]), view_q),
        ToothErrors(result.tooth_errors_rad, result.tooth_error_std_rad),
        ResonanceTrack(
            resonance_t_s=result.resonance_t_s,
            resonance_hz=result.resonance_hz,
            resonance_std_hz=result.resonance_std_hz,
            resonance_speed_rad_s=result.resonance_speed_rad_s,
            resonance_bandwidth_hz=result.resonance_bandwidth_hz,
        ),
        SpeedProfile(result.speed_t_s, result.speed_rad_s),
        Spectra(corrected.freqs_hz, corrected.psd, raw.psd),
    )
    return small, to_packed_blob(uniform)
