"""The simulated demo fleet, stored through the same services as real uploads.

Five calibrated vehicles and one that is not (which also has a crawling stop-and-go drive of
two wheels). Each calibrated one has a 5-minute nominal calibration drive and later drives on
other days (one at -0.3 Hz of drift), some with a soft tire - one tire at 80 %, a slow
deflation, all four tires at 80 % (which only the calibration can see). One had its tires
rotated in a workshop (the swap is proposed), and one got new tires (it learned them by
itself). The drives are
processed here, in this process, so the calibrations can be learned before the server starts;
`make run` is ready to browse at once.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, replace
from datetime import datetime

import pyarrow as pa
import pyarrow.parquet as pq

from app.auth.roles import Actor, Via
from app.calibrations import repository as calibration_repo
from app.calibrations import service as calibrations
from app.calibrations.schemas import CalibrationCreate
from app.campaigns import repository as campaign_repo
from app.campaigns import service as campaigns
from app.core.config import Settings
from app.core.db import Database
from app.drives import service as drives
from app.markers import repository as marker_repo
from app.markers import service as markers
from app.pipeline.scenarios import CALIBRATION, VEHICLES, Scenario, SimVehicle, drive_scenario
from app.pipeline.simulate import DriveScenario, Leg, simulate_drive
from app.pipeline.vehicle import WHEELS
from app.vehicles import service as vehicles
from app.vehicles.schemas import VehicleCreate
from app.worker.tasks import process_drive

DEMO = Actor.local("demo", Via.system)  # the actor its changes are recorded as
DEMO_CAMPAIGN = "Demo fleet against its truth"


@dataclass(frozen=True)
class DemoDrive:
    label: str
    scenario: Scenario
    started_at: datetime
    calibrate: bool = False
    legs: tuple[Leg, ...] = ()  # fixed legs instead of the scenario's random ones
    wheels: tuple[str, ...] = WHEELS  # a logger that records only some wheels
    tires: SimVehicle | None = None  # the car with other tires (swapped, new); its rings stay


@dataclass(frozen=True)
class DemoVehicle:
    name: str
    sim: SimVehicle
    tire: str
    nominal_kpa: float
    drives: tuple[DemoDrive, ...]


def day(d: int, hour: int = 9) -> datetime:
    return datetime(2026, 12, d, hour, 0)


CITY = (Leg(60, 50), Leg(90, 70), Leg(25, 0), Leg(120, 60))
V70, V40 = VEHICLES
FOUR = dict.fromkeys(WHEELS, 0.2)
V70_5 = replace(V70, ring_seeds={w: s + 30 for w, s in V70.ring_seeds.items()})
V40_6 = replace(V40, ring_seeds={w: s + 40 for w, s in V40.ring_seeds.items()})
ROTATED = {"FL": "FL", "FR": "RL", "RL": "FR", "RR": "RR"}  # FR and RL swapped


# A new set of one type: about 1 Hz above the old, scattering by tenths.
NEW_SET = V40_6.with_tires(shifts_hz={"FL": 1.0, "FR": 0.8, "RL": 1.2, "RR": 0.9})

FLEET = (
    DemoVehicle(
        "Volvo V70 #1",
        V70,
        "Conti Premium Contact 195/65 R15",
        220.0,
        (
            DemoDrive("calibration, nominal", CALIBRATION, day(1), calibrate=True),
            DemoDrive("nominal, highway", Scenario("highway", speed_range_kmh=(90, 120)), day(2)),
            DemoDrive(
                "nominal, city with a stop", Scenario("city", drift_hz=-0.3), day(3), legs=CITY
            ),
            DemoDrive("RL at 80 %", Scenario("RL", {"RL": 0.2}), day(4)),
        ),
    ),
    DemoVehicle(
        "Volvo V40 #2",
        replace(V40, name="Volvo V40 #2"),
        "Pirelli P6000 205/55 R15",
        230.0,
        (
            DemoDrive("calibration, nominal", CALIBRATION, day(1), calibrate=True),
            DemoDrive("nominal, another day", Scenario("day", drift_hz=0.3), day(5)),
            DemoDrive(
                "slow deflation FR 100 -> 60 %",
                Scenario("leak", {"FR": 0.4}, duration_s=420.0, loss_s=(60.0, 420.0)),
                day(6),
            ),
        ),
    ),
    DemoVehicle(
        "Volvo V70 #3",
        replace(V70, nominal_hz={w: f - 0.5 for w, f in V70.nominal_hz.items()}),
        "Conti Premium Contact 195/65 R15",
        220.0,
        (
            DemoDrive("calibration, nominal", CALIBRATION, day(2), calibrate=True),
            DemoDrive("all four at 80 %", Scenario("four", FOUR), day(7)),
        ),
    ),
    DemoVehicle(
        "Volvo V40 #4 (not calibrated)",
        replace(V40, ring_seeds={w: s + 10 for w, s in V40.ring_seeds.items()}),
        "Pirelli P6000 205/55 R15",
        230.0,
        (
            DemoDrive("FL at 75 %", Scenario("FL", {"FL": 0.25}), day(8)),
            DemoDrive(
                "stop and go in a car park, FL and RR only",
                Scenario("park"),
                day(9),
                legs=tuple(Leg(12, v) for v in (8, 0, 25, 0, 15, 4, 30)),
                wheels=("FL", "RR"),
            ),
        ),
    ),
    DemoVehicle(
        "Volvo V70 #5 (tires rotated)",
        V70_5,
        "Conti Premium Contact 195/65 R15",
        220.0,
        (
            DemoDrive("calibration, nominal", CALIBRATION, day(1), calibrate=True),
            DemoDrive("nominal", Scenario("nominal", duration_s=240.0), day(3)),
            DemoDrive(
                "after the workshop (FR and RL swapped)",
                Scenario("rotated", duration_s=240.0),
                day(10),
                tires=V70_5.with_tires(came_from=ROTATED),
            ),
        ),
    ),
    DemoVehicle(
        "Volvo V40 #6 (new tires)",
        V40_6,
        "Pirelli P6000 205/55 R15, then Nokian WR 205/55 R16",
        230.0,
        (
            DemoDrive("calibration, nominal", CALIBRATION, day(1), calibrate=True),
            DemoDrive("new winter tires, first drive", CALIBRATION, day(11), tires=NEW_SET),
            DemoDrive("new winter tires, second drive", CALIBRATION, day(12), tires=NEW_SET),
        ),
    ),
)


def drive_parquet(vehicle: DemoVehicle, drive: DemoDrive, seed: int) -> bytes:
    """The drive as a logger would write it: rows by time, wheels interleaved."""
    scenario = drive_scenario(drive.tires or vehicle.sim, drive.scenario, seed)
    if drive.legs:
        scenario = replace(scenario, legs=drive.legs)
    if drive.wheels != WHEELS:
        scenario = replace(scenario, wheels={w: scenario.wheels[w] for w in drive.wheels})
    return logger_file(scenario, seed, "parquet")


def logger_file(scenario: DriveScenario, seed: int, file_format: str) -> bytes:
    """A simulated drive as an upload takes it: Parquet or CSV, one row per tooth event with
    its wheel and raw counter value, rows by time and the wheels interleaved."""
    names, counters = simulate_drive(scenario, seed=seed).logging_order("counter")
    if file_format == "csv":
        rows = "\n".join(f"{w},{c}" for w, c in zip(names, counters, strict=True))
        return f"wheel,counter\n{rows}\n".encode()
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
    """Create, process and calibrate the fleet (idempotent: existing vehicles, their demo drives
    (by file name) and existing calibrations are kept)."""
    db = Database.from_settings(settings)
    drive_ids = []
    try:
        for v_index, vehicle in enumerate(FLEET):
            vehicle_id = _vehicle(db, vehicle)
            learn_from: list[int] = []
            # A drive stored by an earlier run is not simulated again (a second of CPU each):
            # every `make run` seeds, and only the first should wait for it.
            stored = {
                d.original_filename: d.id
                for d in drives.list_drives(db=db, vehicle_id=vehicle_id)[0]
            }
            for d_index, drive in enumerate(vehicle.drives):
                if not drive.calibrate and learn_from:
                    # Calibrated before the later drives come in, as a test engineer does:
                    # what the history shows changed is found in the drives after it.
                    _calibrate_once(db, settings, vehicle_id, learn_from)
                filename = f"demo-{v_index + 1}-{d_index + 1}.parquet"
                drive_id = stored.get(filename)
                if drive_id is None:
                    seed = 100 * v_index + d_index
                    drive_id = drives.upload(
                        db=db,
                        settings=settings,
                        actor=DEMO,
                        enqueue=enqueue,
                        vehicle_id=vehicle_id,
                        source=io.BytesIO(drive_parquet(vehicle, drive, seed=seed)),
                        filename=filename,
                        label=drive.label,
                        started_at=drive.started_at,
                        pressures_kpa=_measured_kpa(vehicle, drive.scenario),
                    )[0].id
                # Here, so calibrations can follow (a drive already done is skipped; one an
                # interrupted run left queued is processed now). Its worker steps follow it:
                # changes found, learning, judging.
                process_drive(db, settings, drive_id)
                _note_pressure_events(db, vehicle, drive, drive_id)
                drive_ids.append(drive_id)
                if drive.calibrate:
                    learn_from.append(drive_id)
            if learn_from:
                _calibrate_once(db, settings, vehicle_id, learn_from)
        _campaign(db, drive_ids)
    finally:
        db.dispose()
    return drive_ids


def _calibrate_once(
    db: Database, settings: Settings, vehicle_id: int, learn_from: list[int]
) -> None:
    """The vehicle's manual calibration from its calibration drives, unless it has a record."""
    with db.read_session() as session:
        if calibration_repo.list_for_vehicle(session, vehicle_id, limit=1)[1]:
            return
    calibrations.create(
        db=db,
        settings=settings,
        actor=DEMO,
        vehicle_id=vehicle_id,
        data=CalibrationCreate(drive_ids=learn_from, note="demo: 5 min at nominal"),
    )


def _note_pressure_events(
    db: Database, vehicle: DemoVehicle, drive: DemoDrive, drive_id: int
) -> None:
    """A loss during the drive, as the engineer notes it: the valve opened at nominal, and
    the pressure where it ended (the truth between them is a ramp)."""
    if not drive.scenario.loss_s:
        return
    with db.read_session() as session:
        if marker_repo.of_drive(session, drive_id, limit=1)[1]:
            return
    start_s, end_s = drive.scenario.loss_s
    for wheel, lost in drive.scenario.losses.items():
        for t_s, kpa in ((start_s, vehicle.nominal_kpa), (end_s, vehicle.nominal_kpa * (1 - lost))):
            markers.create(
                db=db,
                actor=DEMO,
                drive_id=drive_id,
                data={"t_s": t_s, "kind": "pressure", "wheel": wheel, "pressure_kpa": round(kpa)},
            )


def _campaign(db: Database, drive_ids: list[int]) -> None:
    """Every demo drive in one campaign, so its outcomes show at once."""
    with db.read_session() as session:
        if campaign_repo.by_name(session, DEMO_CAMPAIGN) is not None:
            return
    campaign, _ = campaigns.create(
        db=db,
        actor=DEMO,
        data={
            "name": DEMO_CAMPAIGN,
            "description": "The simulated fleet's drives; their truth is the simulation's.",
            "loss_threshold_pct": 10.0,
        },
    )
    campaigns.add_drives(db=db, actor=DEMO, campaign_id=campaign.id, drive_ids=drive_ids)


def _measured_kpa(vehicle: DemoVehicle, scenario: Scenario) -> dict[str, dict[str, float]]:
    """What the test engineer's gauge read before and after the drive."""
    out: dict[str, dict[str, float]] = {}
    for wheel in WHEELS:
        lost = scenario.losses.get(wheel, 0.0)
        before = 1.0 if scenario.loss_s else 1.0 - lost  # a leak starts during the drive
        out[wheel] = {
            "before": round(vehicle.nominal_kpa * before),
            "after": round(vehicle.nominal_kpa * (1.0 - lost)),
        }
    return out


def _vehicle(db: Database, vehicle: DemoVehicle) -> int:
    existing = {v.name: v.id for v in vehicles.list_all(db=db)[0]}
    if vehicle.name in existing:
        return existing[vehicle.name]
    spec = vehicle.sim.spec
    return vehicles.create(
        db=db,
        actor=DEMO,
        data=VehicleCreate(
            name=vehicle.name,
            teeth=spec.teeth,
            clock_period_s=spec.clock_period_s,
            counter_bits=spec.counter_bits,
            tire=vehicle.tire,
            nominal_pressure_kpa=vehicle.nominal_kpa,
            rolling_radius_m=vehicle.sim.wheel_radius_m,
        ),
    ).id


DEMO_ADMIN = "admin"


def ensure_demo_admin(settings: Settings) -> str:
    """The demo's admin user and how to sign in as them. The generated password is kept in the
    data directory (owner-readable only), so every `make run` can say it again; once it has
    been changed, the file no longer matches and it is not shown."""
    from app.auth import passwords
    from app.auth import service as auth
    from app.auth.roles import Role
    from app.core.errors import NotFoundError

    kept = settings.data_dir / "demo-admin-password.txt"
    db = Database.from_settings(settings)
    try:
        try:
            user = auth.user_named(db=db, name=DEMO_ADMIN)
        except NotFoundError:
            password = passwords.generate_password()
            auth.create_user(db=db, actor=DEMO, name=DEMO_ADMIN, role=Role.admin, password=password)
            kept.touch(mode=0o600)
            kept.write_text(password + "\n")
            return f"sign in as {DEMO_ADMIN} with password {password}"
        password = kept.read_text().strip() if kept.exists() else ""
        if password and passwords.verify(user.password_hash, password):
            return f"sign in as {DEMO_ADMIN} with password {password}"
        return (
            f"sign in as {DEMO_ADMIN} (its password was changed; "
            f"`python -m app users reset-password {DEMO_ADMIN}` prints a new one)"
        )
    finally:
        db.dispose()
