"""The simulated demo fleet, stored through the same service as real uploads."""

from __future__ import annotations

import io
from dataclasses import dataclass

import pyarrow as pa
import pyarrow.parquet as pq

from app.core.config import Settings
from app.core.db import Database
from app.drives import service as drives
from app.pipeline.simulate import (
    TESTVEHICLE_1,
    TESTVEHICLE_2,
    AbsSpec,
    DriveScenario,
    Leg,
    WheelSetup,
    simulate_drive,
)
from app.vehicles import repository as vehicle_repo
from app.vehicles import service as vehicles
from app.vehicles.schemas import VehicleCreate


@dataclass(frozen=True)
class DemoDrive:
    label: str
    legs: tuple[Leg, ...]
    pressures: dict[str, tuple[float, float]]  # wheel -> (start, end) fraction of nominal


@dataclass(frozen=True)
class DemoVehicle:
    name: str
    spec: AbsSpec
    tire: str
    nominal_kpa: float
    nominal_hz: float
    drives: tuple[DemoDrive, ...]


NOMINAL = {w: (1.0, 1.0) for w in ("FL", "FR", "RL", "RR")}
CITY = (Leg(60, 50), Leg(90, 70), Leg(25, 0), Leg(120, 60))
HIGHWAY = (Leg(60, 90), Leg(180, 110), Leg(60, 100))

FLEET = (
    DemoVehicle(
        "Volvo V70 #1",
        TESTVEHICLE_1,
        "Conti Premium Contact 195/65 R15",
        220.0,
        45.0,
        (
            DemoDrive("nominal, highway", HIGHWAY, NOMINAL),
            DemoDrive("RL at 70 %", HIGHWAY, NOMINAL | {"RL": (0.7, 0.7)}),
            DemoDrive("nominal, city with a stop", CITY, NOMINAL),
        ),
    ),
    DemoVehicle(
        "Volvo V40 #2",
        TESTVEHICLE_2,
        "Pirelli P6000 205/55 R15",
        230.0,
        47.0,
        (
            DemoDrive("nominal", (Leg(120, 75), Leg(120, 85)), NOMINAL),
            DemoDrive(
                "slow deflation FR 100 -> 60 %", (Leg(300, 75),), NOMINAL | {"FR": (1.0, 0.6)}
            ),
        ),
    ),
    DemoVehicle(
        "Volvo V70 #3",
        TESTVEHICLE_1,
        "Conti Premium Contact 195/65 R15",
        220.0,
        44.5,
        (
            DemoDrive("nominal", HIGHWAY, NOMINAL),
            DemoDrive(
                "FL and FR at 75 %", HIGHWAY, NOMINAL | {"FL": (0.75, 0.75), "FR": (0.75, 0.75)}
            ),
        ),
    ),
)


def drive_parquet(vehicle: DemoVehicle, drive: DemoDrive, seed: int) -> bytes:
    """The drive as a logger would write it: rows by time, wheels interleaved."""
    wheels = {
        w: WheelSetup(start_pressure=a, end_pressure=b, nominal_resonance_hz=vehicle.nominal_hz)
        for w, (a, b) in drive.pressures.items()
    }
    sim = simulate_drive(
        DriveScenario(legs=drive.legs, wheels=wheels, abs_spec=vehicle.spec), seed=seed
    )
    names, counters = sim.logging_order("counter")
    table = pa.table(
        {
            "wheel": pa.array(names).dictionary_encode(),
            "counter": pa.array(counters, type=pa.int32()),
        }
    )
    buffer = io.BytesIO()
    pq.write_table(table, buffer, compression="zstd")
    return buffer.getvalue()


def seed_demo(settings: Settings, enqueue) -> list[int]:
    """Create the fleet (idempotent: existing vehicles and identical drives are kept)."""
    db = Database.from_settings(settings)
    drive_ids = []
    try:
        for v_index, vehicle in enumerate(FLEET):
            with db.write_session() as session:
                existing = {v.name: v.id for v in vehicle_repo.list_all(session)}
                vehicle_id = existing.get(vehicle.name)
                if vehicle_id is None:
                    vehicle_id = vehicles.create(
                        session=session,
                        data=VehicleCreate(
                            name=vehicle.name,
                            teeth=vehicle.spec.teeth,
                            clock_period_s=vehicle.spec.clock_period_s,
                            counter_bits=vehicle.spec.counter_bits,
                            tire=vehicle.tire,
                            nominal_pressure_kpa=vehicle.nominal_kpa,
                        ),
                    ).id
            for d_index, drive in enumerate(vehicle.drives):
                data = drive_parquet(vehicle, drive, seed=100 * v_index + d_index)
                pressures = {
                    w: {
                        "before": round(vehicle.nominal_kpa * a),
                        "after": round(vehicle.nominal_kpa * b),
                    }
                    for w, (a, b) in drive.pressures.items()
                }
                row, _ = drives.upload(
                    db=db,
                    settings=settings,
                    enqueue=enqueue,
                    vehicle_id=vehicle_id,
                    source=io.BytesIO(data),
                    filename=f"demo-{v_index + 1}-{d_index + 1}.parquet",
                    label=drive.label,
                    started_at=None,
                    pressures_kpa=pressures,
                )
                drive_ids.append(row.id)
    finally:
        db.dispose()
    return drive_ids
