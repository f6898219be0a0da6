"""Drive logs in every accepted format, made from one simulated drive."""

from __future__ import annotations

import io
import itertools
import uuid

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from app.pipeline.simulate import DriveScenario, Leg, WheelSetup, simulate_drive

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
    setups = {w: WheelSetup() for w in wheels}
    if low_rr and "RR" in setups:
        setups["RR"] = WheelSetup(start_pressure=0.7)
    return simulate_drive(DriveScenario(legs=[Leg(seconds, speed_kmh)], wheels=setups), seed=seed)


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


def mdf_bytes(drive, tmp_path, names: dict[str, str] | None = None) -> bytes:
    """An MDF4 file as a logger writes it: a channel group per wheel, each on its own event
    times; channels named as `names` says (wheel -> channel name), by default FL, FR, ..."""
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    for wheel_name, wheel in drive.wheels.items():
        channel = (names or {}).get(wheel_name, wheel_name)
        # One channel group per wheel, with that wheel's own event times as its master.
        mdf.append(
            [Signal(wheel.counter.astype(np.uint16), wheel.event_t_s, name=channel)],
            comment=f"wheel {wheel_name}",
        )
    path = tmp_path / "drive.mf4"
    mdf.save(path, overwrite=True)
    mdf.close()
    return path.read_bytes()


def scenario_parquet(vehicle, scenario, seed: int) -> bytes:
    """A drive of `app.pipeline.scenarios` on a simulated vehicle, as a logger's Parquet."""
    from app.pipeline.scenarios import drive_scenario

    return parquet_bytes(simulate_drive(drive_scenario(vehicle, scenario, seed), seed=seed))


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
