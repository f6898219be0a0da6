"""The service's own commands, end to end in real processes (small sizes)."""

import sqlite3
import subprocess
import sys

import pytest
import sqlalchemy

from app.core.config import Settings
from app.drives.models import DriveStatus
from tests import prefork
from tests.conftest import SQLITE
from tests.service.conftest import REPO, seeded_demo, settled_status

# Each test runs the app's commands in processes of their own.
pytestmark = pytest.mark.service


# `make run` seeds the demo on SQLite; the scaled-out deployment (docker-compose.yml) never
# runs it, so it is not run on PostgreSQL + Redis (the service tests cover that backend).
@pytest.mark.parametrize("backend", [SQLITE], indirect=True)
def test_demo_fleet_is_calibrated_and_warns_where_a_tire_is_soft(fresh_service):
    # The first run is the run's shared one (the browser tests read it too); the second, here,
    # on its copy, must find the fleet there and store nothing twice.
    seeded_demo(fresh_service)
    again = fresh_service.command("demo")
    assert "demo fleet stored: 17 drives, processed and calibrated" in again.stdout
    fresh_service.start_server()
    with fresh_service.client() as api:
        vehicles = {v["name"]: v for v in api.get("/api/vehicles").json()}
        assert len(vehicles) == 6, "running demo twice does not duplicate the fleet"
        drives = {d["label"]: d for d in api.get("/api/drives").json()}
        assert len(api.get("/api/drives").json()) == 17
        assert {d["status"] for d in drives.values()} == {"done"}, "processed by the demo itself"
        assert all(not d["warnings"] for d in drives.values())
        low = drives["RL at 80 %"]
        assert low["pressures_kpa"]["RL"] == {"before": 176.0, "after": 176.0}
        verdict = api.get(f"/api/drives/{low['id']}/assessment").json()
        assert {w for w, v in verdict["wheels"].items() if v["status"] == "warning"} == {"RL"}
        one = api.get(f"/api/vehicles/{vehicles['Volvo V70 #1']['id']}/calibrations").json()
        assert len(one) == 1, "running demo twice does not calibrate twice"
        four = settled_status(api, vehicles["Volvo V70 #3"]["id"])
        assert {v["status"] for v in four["wheels"].values()} == {"warning"}
        leak = settled_status(api, vehicles["Volvo V40 #2"]["id"])
        assert {w for w, v in leak["wheels"].items() if v["status"] == "warning"} == {"FR"}
        none = api.get(f"/api/vehicles/{vehicles['Volvo V40 #4 (not calibrated)']['id']}/status")
        assert none.json()["basis"] == "other_wheels" and none.json()["calibration_id"] is None
        # Calibration without driver input: the rotation proposed, the new tires learned.
        rotated = vehicles["Volvo V70 #5 (tires rotated)"]["id"]
        (swap,) = api.get(f"/api/vehicles/{rotated}/changes").json()
        assert (swap["kind"], swap["name"], swap["status"]) == (
            "swap",
            "FR and RL swapped",
            "proposed",
        ), swap
        renewed = vehicles["Volvo V40 #6 (new tires)"]["id"]
        (change,) = api.get(f"/api/vehicles/{renewed}/changes").json()
        assert change["kind"] == "new_tires", change
        records = api.get(f"/api/vehicles/{renewed}/calibrations").json()
        assert [(r["source"], r["active"]) for r in records] == [("auto", True), ("manual", False)]
        assert records[0]["note"].startswith("learned by itself after new tires"), records[0]
        # The demo's campaign: every drive against its truth, the leak's from its markers.
        campaigns = api.get("/api/campaigns").json()
        assert [c["drive_count"] for c in campaigns] == [17], "one campaign, made once"
        leak_drive = drives["slow deflation FR 100 -> 60 %"]
        noted = api.get(f"/api/drives/{leak_drive['id']}/markers").json()
        assert [(m["t_s"], m["wheel"], m["pressure_kpa"]) for m in noted] == [
            (60.0, "FR", 230.0),
            (420.0, "FR", 138.0),
        ], "noted once, though the demo ran twice"
        outcomes = api.get(f"/api/campaigns/{campaigns[0]['id']}/outcomes").json()
        by_drive = {d["drive_id"]: d["wheels"] for d in outcomes["drives"]}
        fr = by_drive[leak_drive["id"]]["FR"]
        assert (fr["class"], fr["loss_start_s"], fr["true_loss_pct"]) == ("hit", 60.0, 40.0), fr
        assert by_drive[low["id"]]["RL"]["class"] == "hit"
        verdicts = {p["name"]: p["verdict"] for p in outcomes["procedures"]}
        assert verdicts["UN R141 / R64: one tire"] == "pass", outcomes["procedures"]


def test_service_benchmark_runs():
    out = subprocess.run(
        [sys.executable, "-m", "bench.service", "--minutes", "0.5", "--repeats", "1"],
        cwd=REPO,
        check=True,
        capture_output=True,
        text=True,
        timeout=600,
    ).stdout
    rows = {
        cells[0]: cells[1:]
        for line in out.splitlines()
        if line.startswith("| ") and (cells := [c.strip(" *") for c in line.strip("|").split("|")])
    }
    for what in ("second drive (a server that is running)", "first drive after the start"):
        done_s, runs, accepted_s = rows[what]
        # The 202 comes before `done`, and the one run listed is the median.
        assert 0 < float(accepted_s) < float(done_s) == float(runs), f"{what}: {rows[what]}"
    part = {
        p.split(" (")[0]: float(v[0]) for p, v in rows.items() if len(v) == 1 and v[0][0].isdigit()
    }
    upload, parse, pipeline = part["upload"], part["of which parse"], part["pipeline"]
    total = part["upload + pipeline"]
    assert 0 < parse <= upload + 0.05 and pipeline > 0, out  # parse timed alone: noise
    assert abs(total - (upload + pipeline)) < 0.015, out


def test_load_test_finds_no_errors_losses_or_duplicates():
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bench.loadtest",
            "--uploaders",
            "4",
            "--readers",
            "8",
            "--seconds",
            "8",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Errors: **0**" in proc.stdout and "lost: **0**" in proc.stdout
    assert "deduplicated re-uploads: 0" not in proc.stdout, "re-uploads must exercise dedup"


def test_migrations_are_idempotent_and_match_the_models(fresh_service, backend):
    for _ in range(2):
        fresh_service.command("migrate", timeout=120)
    on_sqlite = (fresh_service.data_dir / "tpms.sqlite3").exists()
    assert on_sqlite == (backend == SQLITE), "the schema is where TPMS_DATABASE_URL says"
    # alembic check fails if the models hold anything the migrations do not create.
    check = subprocess.run(
        [sys.executable, "-m", "alembic", "check"],
        cwd=REPO,
        env=fresh_service.env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert check.returncode == 0, check.stdout + check.stderr


def test_the_database_refuses_a_drive_status_the_code_does_not_know(fresh_service, monkeypatch):
    prefork.run(["migrate"], env=fresh_service.env, timeout=120)
    for name, value in fresh_service.env.items():
        if name.startswith("TPMS_"):
            monkeypatch.setenv(name, value)
    settings = Settings()
    engine = sqlalchemy.create_engine(settings.sqlalchemy_url)
    insert = sqlalchemy.text(
        "INSERT INTO drive (vehicle_id, original_filename, file_format, file_size, "
        "content_sha256, status, attempts, claim_generation, created_at) "
        "VALUES (1, 'x.csv', 'csv', 1, :sha, :status, 0, 0, '2026-12-01')"
    )
    try:
        with engine.begin() as db:
            db.execute(
                sqlalchemy.text(
                    "INSERT INTO vehicle (id, name, teeth, clock_period_s, counter_bits, "
                    "created_at) VALUES (1, 'a', 48, 4e-7, 16, '2026-12-01')"
                )
            )
            for n, status in enumerate(DriveStatus):
                db.execute(insert, {"sha": str(n), "status": status.value})
        refused = pytest.raises(sqlalchemy.exc.IntegrityError, match="ck_drive_status_known")
        with refused, engine.begin() as db:
            db.execute(insert, {"sha": "x", "status": "finished"})
        with engine.connect() as db:
            count = db.execute(sqlalchemy.text("SELECT count(*) FROM drive")).scalar_one()
        assert count == len(DriveStatus), "each known status stored, the unknown one not"
    finally:
        engine.dispose()


@pytest.mark.parametrize("backend", [SQLITE], indirect=True)  # SQLite's table rebuilds
def test_upgrading_a_database_with_drives_keeps_them_and_never_reuses_ids(fresh_service):
    env = fresh_service.env

    def alembic(*args):
        subprocess.run(
            [sys.executable, "-m", "alembic", *args],
            cwd=REPO,
            env=env,
            check=True,
            capture_output=True,
            timeout=120,
        )

    fresh_service.data_dir.mkdir(parents=True, exist_ok=True)
    alembic("upgrade", "0002")
    path = fresh_service.data_dir / "tpms.sqlite3"
    with sqlite3.connect(path) as db:
        db.execute(
            "INSERT INTO vehicle (id, name, teeth, clock_period_s, counter_bits, created_at) "
            "VALUES (1, 'a', 48, 4e-7, 16, '2026-12-01'), (2, 'b', 48, 4e-7, 16, '2026-12-01')"
        )
        db.execute(
            "INSERT INTO drive (id, vehicle_id, original_filename, file_format, file_size, "
            "content_sha256, status, attempts, created_at) "
            "VALUES (5, 2, 'x.csv', 'csv', 1, 'ab', 'done', 1, '2026-12-01')"
        )
        db.execute(
            "INSERT INTO drive_wheel (drive_id, wheel, events, raw_kind, raw, valid_fraction) "
            "VALUES (5, 'FL', 3, 'counter', x'00ff', 0.5)"
        )
        db.execute("DELETE FROM vehicle WHERE id = 2")  # the highest id, gone before upgrading
        db.execute("PRAGMA foreign_keys=OFF")
    alembic("upgrade", "head")
    with sqlite3.connect(path) as db:
        db.execute("PRAGMA foreign_keys=ON")
        assert db.execute("SELECT id, name FROM vehicle").fetchall() == [(1, "a")]
        row = db.execute("SELECT drive_id, wheel, raw, valid_fraction FROM drive_wheel").fetchone()
        assert row == (5, "FL", b"\x00\xff", 0.5), "rows and blobs survive the rebuild"
        columns = [r[1] for r in db.execute("PRAGMA table_info(drive_wheel)")]
        assert columns[-5:] == ["raw_key", "uniform_key", "results", "uniform", "raw"], (
            "blobs last (SQLite reads in order), the keys naming the blob store's just before"
        )
        db.execute(
            "INSERT INTO vehicle (name, teeth, clock_period_s, counter_bits, created_at) "
            "VALUES ('c', 48, 4e-7, 16, '2026-12-02')"
        )
        db.execute("DELETE FROM vehicle WHERE name = 'c'")
        db.execute(
            "INSERT INTO vehicle (name, teeth, clock_period_s, counter_bits, created_at) "
            "VALUES ('d', 48, 4e-7, 16, '2026-12-02')"
        )
        ids = [r[0] for r in db.execute("SELECT id FROM vehicle ORDER BY id")]
        assert ids[-1] == 3, f"a deleted id is never handed out again: {ids}"
        (drive_sql,) = db.execute("SELECT sql FROM sqlite_master WHERE name = 'drive'").fetchone()
        assert "AUTOINCREMENT" in drive_sql, "the status constraint's rebuild kept it"
        assert "ck_drive_status_known" in drive_sql, drive_sql
