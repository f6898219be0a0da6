"""Tables of tooth events, from CSV blocks or Parquet batches: the long layout (a `wheel` column
and a `counter` or `time_s` column) and the wide one (a counter column per wheel), split into
each wheel's events as they arrive, with the vehicle's `channel_map` applied to labels and
columns."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from app.core.errors import BadInputError
from app.drives.ingest.common import (
    IngestLimits,
    check_counter_range,
    joined,
    too_many_events,
    without_held,
)
from app.pipeline.vehicle import WHEELS
from app.vehicles import channels

# pyarrow imports pandas (asammdf's dependency) the first time it builds an array from a Python
# list or converts one to numpy: done once here, at import, so that the first upload after every
# start does not pay 0.3 s for it (tests/service/test_upload_stream.py).
pa.array(list(WHEELS), type=pa.string()).to_numpy(zero_copy_only=False)


@dataclass
class Table:
    """A CSV's or Parquet file's events as batches. Long: columns ``wheel`` and the value
    column (`value_column`, counter or time_s). Wide (`wide`: wheel -> the file's column): a
    counter column per wheel, as a logger's export writes one, renamed to the wheels."""

    batches: Iterator[pa.RecordBatch]
    value_column: str
    wide: dict[str, str]


def renamed(batch: pa.RecordBatch, wide: dict[str, str]) -> pa.RecordBatch:
    if not wide:
        return batch
    return pa.RecordBatch.from_arrays(batch.columns, names=list(wide))


def layout(
    names: list[str], where: str, channel_map: Mapping[str, str] | None
) -> tuple[str, dict[str, str]]:
    """Long (``wheel`` and ``counter`` or ``time_s``: the value column, no wide map) or wide
    (no ``wheel`` column, and columns the channel map names: "counter" and wheel -> column)."""
    if "wheel" in names:
        return _value_column(names, where), {}
    mapping = channel_map or channels.DEFAULT_CHANNEL_MAP
    if not any(channels.matches(pattern, names) for pattern in mapping.values()):
        shown = ", ".join(f"{w}: {p!r}" for w, p in mapping.items())
        message = (
            f"{where} needs a 'wheel' column beside 'counter' or 'time_s', or a counter column "
            f"per wheel named as the vehicle's channel_map says ({shown}); found "
            f"{_quote_names(names)}"
        )
        likely = channels.likely_channels(names)
        if likely:
            guess = ", ".join(f'"{w}": "{n}"' for w, n in likely.items())
            message += f". Likely wheels: set the vehicle's channel_map to {{{guess}}}"
        raise BadInputError(message)
    return "counter", channels.resolve(names, channel_map, what=where)


def _value_column(names: list[str], where: str) -> str:
    if "wheel" not in names:
        raise BadInputError(f"{where} needs a 'wheel' column; found {_quote_names(names)}")
    present = [c for c in ("counter", "time_s") if c in names]
    if len(present) != 1:
        raise BadInputError(
            f"{where} needs exactly one of 'counter' or 'time_s' besides 'wheel'; "
            f"found {_quote_names(names)}"
        )
    return present[0]


def _quote_names(names: list[str], max_names: int = 10, max_chars: int = 40) -> str:
    """Column names for a message, shortened: a file's header is not echoed back whole."""
    shown = [n if len(n) <= max_chars else n[:max_chars] + "..." for n in names[:max_names]]
    more = f" and {len(names) - max_names} more" if len(names) > max_names else ""
    return (", ".join(shown) or "none") + more


class Labels:
    """Which wheel each distinct label of a ``wheel`` column is: the one whose channel_map
    entry names it (``WhlCntr_FL`` by name or ``.*_FL$``), else a label that is a wheel's own
    name. Learnt as the labels appear, batch by batch, and held to one label per wheel."""

    def __init__(self, channel_map: Mapping[str, str] | None) -> None:
        self._map = {w: p for w, p in (channel_map or {}).items() if p != w}
        self._code: dict[str, int] = {}
        self._label_of: dict[int, str] = {}

    def codes(self, labels: list[str]) -> np.ndarray:
        """Each label's index into `WHEELS` (int8), -1 for an unknown one."""
        for label in labels:
            if label not in self._code:
                self._code[label] = code = self._learn(label)
                if code >= 0:
                    if code in self._label_of:
                        raise BadInputError(
                            f"column wheel: labels {self._label_of[code]!r} and {label!r} are "
                            f"both wheel {WHEELS[code]}"
                        )
                    self._label_of[code] = label
        return np.array([self._code[label] for label in labels], dtype=np.int8)

    def _learn(self, label: str) -> int:
        named = [w for w, pattern in self._map.items() if channels.matches(pattern, [label])]
        if len(named) > 1:
            raise BadInputError(
                f"column wheel: label {label[:40]!r} matches the channel_map of "
                f"{' and '.join(named)}; it must name one wheel"
            )
        if named:
            return WHEELS.index(named[0])
        return WHEELS.index(label) if label in WHEELS else -1

    def unknown(self, label: str, labels: list[str]) -> str:
        """Why `label` is refused, with the map the column's wheel-like `labels` suggest."""
        shown = label if len(label) <= 20 else label[:20] + "..."
        expected = ", ".join(WHEELS)
        if self._map:
            named = ", ".join(f"{w}: {p!r}" for w, p in self._map.items())
            expected += f" or a label the channel_map names ({named})"
        message = f"unknown wheel {shown!r} (expected one of {expected})"
        likely = channels.likely_channels(labels)
        if label in likely.values():
            guess = ", ".join(f'"{w}": "{n}"' for w, n in likely.items())
            message += f"; set the vehicle's channel_map to {{{guess}}}"
        return message


def _wheel_codes(wheel: pa.Array, labels: Labels) -> tuple[np.ndarray, int | None, list[str]]:
    """Each row's index into `WHEELS` (int8), the first row whose wheel is unknown, and the
    batch's distinct labels."""
    encoded = wheel if pa.types.is_dictionary(wheel.type) else pc.dictionary_encode(wheel)
    names = pc.utf8_trim_whitespace(encoded.dictionary).to_pylist()
    lookup = labels.codes(names)  # a few distinct labels, however many rows
    codes = lookup[encoded.indices.to_numpy(zero_copy_only=False)]
    unknown = np.flatnonzero(codes < 0)
    return codes, (int(unknown[0]) if unknown.size else None), names


def split_batches(
    table: Table,
    is_csv: bool,
    counter_bits: int,
    limits: IngestLimits,
    channel_map: Mapping[str, str] | None = None,
) -> tuple[str, dict[str, np.ndarray]]:
    """Per-wheel values of a long table, in each wheel's logging order, checked batch by batch:
    errors name the file's line (CSV, plain or compressed) or row (Parquet), and a wheel over
    the event limit stops the reading."""
    offset, where = (2, "line") if is_csv else (1, "row")  # CSV: header is line 1
    labels = Labels(channel_map)
    chunks: dict[str, list[np.ndarray]] = {name: [] for name in WHEELS}
    counts = np.zeros(len(WHEELS), dtype=np.int64)
    first_row = 0
    kind = "counter" if table.value_column == "counter" else "time_s"
    for batch in table.batches:
        value_column = table.value_column
        wheel, values = batch.column(0), batch.column(1)
        if wheel.null_count or values.null_count:
            col, column = ("wheel", wheel) if wheel.null_count else (value_column, values)
            first = int(np.flatnonzero(pc.is_null(column).to_numpy(zero_copy_only=False))[0])
            raise BadInputError(f"{where} {first_row + first + offset}, column {col}: empty value")
        codes, unknown, names = _wheel_codes(wheel, labels)
        if unknown is not None:
            bad = str(wheel[unknown].as_py()).strip()
            why = labels.unknown(bad, names)
            raise BadInputError(f"{where} {first_row + unknown + offset}, column wheel: {why}")
        numbers = values.to_numpy(zero_copy_only=False)
        numbers = numbers.astype(np.int64 if kind == "counter" else np.float64, copy=False)
        if kind == "counter":
            check_counter_range(numbers, counter_bits, where, first_row + offset, "counter")
        counts += np.bincount(codes, minlength=len(WHEELS))
        over = np.flatnonzero(counts > limits.max_events_per_wheel)
        if over.size:
            raise too_many_events(WHEELS[int(over[0])], int(counts[over[0]]), limits)
        for i, name in enumerate(WHEELS):
            picked = numbers[codes == i]
            if picked.size:
                chunks[name].append(picked)
        first_row += batch.num_rows
    if first_row == 0:
        raise BadInputError("file has a header but no events")
    return kind, joined(chunks)


def split_wide(
    table: Table, is_csv: bool, counter_bits: int, limits: IngestLimits
) -> dict[str, np.ndarray]:
    """Per-wheel counters of a wide table (a column per wheel). An empty cell is no event; a
    value repeating the wheel's previous one is none either: an export onto one time base
    (asammdf's "single time base", a logger's shared record) holds the last value of the
    wheels that did not fire."""
    offset, where = (2, "line") if is_csv else (1, "row")
    chunks: dict[str, list[np.ndarray]] = {name: [] for name in WHEELS}
    counts = dict.fromkeys(table.wide, 0)
    previous: dict[str, int | None] = dict.fromkeys(table.wide, None)
    first_row = 0
    for batch in table.batches:
        for wheel, column in zip(table.wide, batch.columns, strict=True):
            valid = pc.is_valid(column).to_numpy(zero_copy_only=False)
            numbers = column.fill_null(0).to_numpy(zero_copy_only=False).astype(np.int64)
            check_counter_range(numbers, counter_bits, where, first_row + offset, table.wide[wheel])
            values = numbers[valid]
            if values.size:
                values, previous[wheel] = without_held(values, previous[wheel]), int(values[-1])
            counts[wheel] += values.size
            if counts[wheel] > limits.max_events_per_wheel:
                raise too_many_events(wheel, counts[wheel], limits)
            if values.size:
                chunks[wheel].append(values)
        first_row += batch.num_rows
    if first_row == 0:
        raise BadInputError("file has a header but no events")
    wheels = joined(chunks)
    if not wheels:
        raise BadInputError(
            "every counter cell is empty: " + ", ".join(table.wide.values()) + " hold no events"
        )
    return wheels
