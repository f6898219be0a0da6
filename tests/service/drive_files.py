"""Drive logs in every accepted format, made from one simulated drive."""

from __future__ import annotations

import hashlib
import io
import itertools
import os
import pickle
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from app.pipeline.simulate import DriveScenario, Leg, WheelSetup, simulate_drive
from tests.conftest import DRIVE_CACHE_ENV

V70 = {"name": "V70 test", "teeth": 48, "clock_period_s": 4e-7, "counter_bits": 16}
_names = itertools.count(1)


def v70(**fields) -> dict:
    """The V70's ABS spec under a fresh name: vehicle names are unique."""
    return V70 | {"name": f"V70 test {next(_names)} {uuid.uuid4().hex[:6]}"} | fields


def simulated(
    seconds: float = 30.0,
    seed: int = 1,
    wheels=("FL", "RR"),
    low_rr: bool = True,
    speed_kmh: float = 80.0,
):
    """A seeded simulated drive at one speed (made once per test run: `_made_once`)."""
    setups = {w: WheelSetup() for w in wheels}
    if low_rr and "RR" in setups:
        setups["RR"] = WheelSetup(start_pressure=0.7)
    scenario = DriveScenario(legs=[Leg(seconds, speed_kmh)], wheels=setups)
    made = _made_once(
        ("simulated", scenario, seed), lambda: pickle.dumps(simulate_drive(scenario, seed=seed))
    )
    return pickle.loads(made)


def interleaved(drive, column: str):
    return drive.logging_order(column)


def csv_bytes(drive, column: str = "counter") -> bytes:
    names, values = interleaved(drive, column)
    fmt = "{},{}" if column == "counter" else "{},{:.9f}"
    lines = [f"wheel,{column}"] + [fmt.format(n, v) for n, v in zip(names, values, strict=True)]
    return ("\n".join(lines) + "\n").encode()


def parquet_bytes(drive, column: str = "counter") -> bytes:
    names, values = interleaved(drive, column)
    buffer = io.BytesIO()
    pq.write_table(pa.table({"wheel": names, column: values}), buffer)
    return buffer.getvalue()


def mdf_bytes(
    drive,
    tmp_path,
    names: dict[str, str] | None = None,
    *,
    version: str = "4.10",
    one_group: bool = False,
    compression: int = 0,
    events: Sequence[tuple[float, float | None, str]] = (),
) -> bytes:
    """An MDF file as a logger writes it, built by asammdf: by default MDF 4.10 with a channel
    group per wheel, each on its own event times; channels named as `names` says (wheel ->
    channel name), by default FL, FR, ... `one_group`: every wheel in one group on the merged
    event times; in MDF 4 a record marks the wheels that did not fire with invalidation bits,
    MDF 3 has none and holds their last value. `compression`: asammdf's data-block
    compression (0 none, 1 deflate, 2 transposed deflate; MDF 4 only)."""
    from asammdf import MDF, Signal

    mdf = MDF(version=version)
    channel = {wheel: (names or {}).get(wheel, wheel) for wheel in drive.wheels}
    if one_group:
        fired = np.concatenate([np.full(w.counter.size, n) for n, w in drive.wheels.items()])
        t_s = np.concatenate([w.event_t_s for w in drive.wheels.values()])
        order = np.argsort(t_s, kind="stable")
        fired, t_s = fired[order], t_s[order]
        signals = []
        for wheel_name, wheel in drive.wheels.items():
            mine = fired == wheel_name
            # Each record holds the wheel's latest counter (its first before it has fired).
            latest = np.maximum(np.cumsum(mine) - 1, 0)
            counter = wheel.counter.astype(np.uint16)[latest]
            invalid = None if version < "4" else ~mine
            signals.append(
                Signal(counter, t_s, name=channel[wheel_name], invalidation_bits=invalid)
            )
        mdf.append(signals, comment="all wheels")
    else:
        for wheel_name, wheel in drive.wheels.items():
            # One channel group per wheel, with that wheel's own event times as its master.
            mdf.append(
                [
                    Signal(
                        wheel.counter.astype(np.uint16), wheel.event_t_s, name=channel[wheel_name]
                    )
                ],
                comment=f"wheel {wheel_name}",
            )
    for t_s, end_s, text in events:  # markers on the file's clock, as INCA writes them
        mdf.events.extend(_event_blocks(mdf, t_s, end_s, text))
    saved = mdf.save(
        tmp_path / ("drive.mdf" if version < "4" else "drive.mf4"),
        overwrite=True,
        compression=compression,
    )
    mdf.close()
    return saved.read_bytes()


def _event_blocks(mdf, t_s: float, end_s: float | None, text: str) -> list:
    """An MDF 4 marker (a point), or a range's beginning and end blocks."""
    from asammdf.blocks import v4_constants as v4c
    from asammdf.blocks.v4_blocks import EventBlock

    def block(at_s: float, range_type: int) -> EventBlock:
        made = EventBlock(
            event_type=v4c.EVENT_TYPE_MARKER,
            sync_type=v4c.EVENT_SYNC_TYPE_S,
            range_type=range_type,
            sync_base=round(at_s * 1e6),
            sync_factor=1e-6,
            cause=v4c.EVENT_CAUSE_USER,
        )
        made.comment = f"<EVcomment><TX>{text}</TX></EVcomment>"
        made.name = "marker"
        return made

    if end_s is None:
        return [block(t_s, v4c.EVENT_RANGE_TYPE_POINT)]
    begin, end = block(t_s, v4c.EVENT_RANGE_TYPE_BEGINNING), block(end_s, v4c.EVENT_RANGE_TYPE_END)
    end.range_start = len(mdf.events)  # the index its beginning will have
    return [begin, end]


def mdf_time_master_bytes(drive, tmp_path, *, version: str = "4.10") -> bytes:
    """An MDF file without counters: a group per wheel whose master is the ECU's time of each
    tooth event (``ECU_time_FL``, s), beside a physical channel (``ToothPeriod_FL``, s)."""
    from asammdf import MDF, Signal

    mdf = MDF(version=version)
    for wheel_name, wheel in drive.wheels.items():
        period_s = np.diff(wheel.event_t_s, prepend=wheel.event_t_s[0]).astype(np.float32)
        mdf.append(
            [
                Signal(
                    period_s,
                    wheel.event_t_s,
                    name=f"ToothPeriod_{wheel_name}",
                    unit="s",
                    master_metadata=(f"ECU_time_{wheel_name}", 1),
                )
            ],
            comment=f"wheel {wheel_name}",
        )
    saved = mdf.save(tmp_path / ("ecu.mdf" if version < "4" else "ecu.mf4"), overwrite=True)
    mdf.close()
    return saved.read_bytes()


def scenario_parquet(vehicle, scenario, seed: int) -> bytes:
    """A drive of `app.pipeline.scenarios` on a simulated vehicle, as a logger's Parquet (made
    once per test run: `_made_once`)."""
    from app.pipeline.scenarios import drive_scenario

    return _made_once(
        ("scenario_parquet", vehicle, scenario, seed),
        lambda: parquet_bytes(simulate_drive(drive_scenario(vehicle, scenario, seed), seed=seed)),
    )


def _made_once(inputs: tuple, make: Callable[[], bytes]) -> bytes:
    """`make()`, or what it made before in this test run. Simulating a 5-minute drive costs
    about a second of CPU, and the suite asks for the same drives again and again (each test
    on both backends, modules sharing scenarios and seeds), so each is kept in a directory the
    run's pytest-xdist workers share (tests/conftest.py). The simulation is seeded: the same
    inputs make the same bytes, and their repr (every field of each) names the file."""
    cache = os.environ.get(DRIVE_CACHE_ENV)
    if not cache:
        return make()
    path = Path(cache) / hashlib.sha256(repr(inputs).encode()).hexdigest()[:40]
    if path.exists():
        return path.read_bytes()
    data = make()
    partial = path.with_name(f"{path.name}.{os.getpid()}.partial")  # two workers may race
    partial.write_bytes(data)
    os.replace(partial, path)
    return data


def vehicle_body(vehicle, **extra) -> dict:
    """The API's vehicle record for a simulated vehicle."""
    spec = vehicle.spec
    return {
        "name": vehicle.name,
        "teeth": spec.teeth,
        "clock_period_s": spec.clock_period_s,
        "counter_bits": spec.counter_bits,
        "rolling_radius_m": vehicle.wheel_radius_m,
        "nominal_pressure_kpa": 220,
    } | extra


def compressed(data: bytes, codec: str) -> bytes:
    """`data` as gzip, bz2 or zstd writes it (through pyarrow, which has all three)."""
    sink = pa.BufferOutputStream()
    with pa.CompressedOutputStream(sink, codec) as stream:
        stream.write(data)
    return sink.getvalue().to_pybytes()
