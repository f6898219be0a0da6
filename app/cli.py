"""Command line: ``python -m app <command>``.

* ``serve``: migrate, start the web server and (unless ``--no-worker``) an embedded worker.
* ``worker``: a worker alone (run as many as you like, here or on other machines).
* ``demo``: store the simulated demo fleet and a demo admin (idempotent); ``make run`` does
  this, then serves.
* ``users``: create users and their first API token, list them, set roles, disable, reset
  passwords.
* ``migrate``: bring the database to the newest schema.
* ``simulate``: run the pipeline offline on a simulated drive and print the results.

Every command reads its configuration from ``TPMS_*`` environment variables.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

# The pipeline (numpy, scipy, numba) is imported by the commands that run it: `users`,
# `upload` and `migrate` start in a fraction of the time.
if TYPE_CHECKING:
    from app.pipeline.simulate import DriveScenario


def demo_scenario() -> DriveScenario:
    """Ten minutes of mixed driving with a stop; the rear-left tire is at 70 % and FR deflates."""
    from app.pipeline.simulate import TESTVEHICLE_1, DriveScenario, Leg, WheelSetup

    return DriveScenario(
        legs=[Leg(120, 60), Leg(150, 100), Leg(20, 0), Leg(150, 80), Leg(160, 120)],
        wheels={
            "FL": WheelSetup(),
            "FR": WheelSetup(start_pressure=1.0, end_pressure=0.75),
            "RL": WheelSetup(start_pressure=0.7),
            "RR": WheelSetup(),
        },
        abs_spec=TESTVEHICLE_1,
    )


def run_simulation(seed: int) -> int:
    import numpy as np

    from app.pipeline import process_wheel
    from app.pipeline.simulate import simulate_drive

    scenario = demo_scenario()
    spec = scenario.abs_spec
    started = time.perf_counter()
    drive = simulate_drive(scenario, seed=seed)
    print(
        f"Simulated a {drive.speed_t_s[-1]:.0f} s drive in {time.perf_counter() - started:.1f} s "
        f"(ABS: {spec.teeth} teeth, {spec.clock_period_s * 1e6:g} us clock, "
        f"{spec.counter_bits}-bit counter)\n"
    )
    header = (
        f"{'wheel':5} {'events':>9} {'valid':>6} {'tooth err':>10} {'f first':>8} "
        f"{'f last':>8} {'f mean':>8} {'truth':>7} {'p end':>6}  dropped"
    )
    print(header)
    print("-" * len(header))
    for name, wheel in drive.wheels.items():
        res = process_wheel(
            wheel.counter,
            teeth=spec.teeth,
            clock_period_s=spec.clock_period_s,
            counter_bits=spec.counter_bits,
        )
        rel_err = np.linalg.norm(res.tooth_errors_rad - wheel.tooth_errors_rad) / np.linalg.norm(
            wheel.tooth_errors_rad
        )
        f = res.resonance_hz
        reasons: dict[str, int] = {}
        for d in res.timeline.dropped:
            reasons[d.reason] = reasons.get(d.reason, 0) + 1
        print(
            f"{name:5} {res.n_events:9d} {res.valid_fraction:6.1%} {rel_err:10.2%} "
            f"{np.mean(f[:15]):8.2f} {np.mean(f[-15:]):8.2f} {np.mean(f):8.2f} "
            f"{np.mean(wheel.resonance_hz):7.2f} {wheel.pressure_fraction[-1]:6.0%}  "
            + (", ".join(f"{k} x{v}" for k, v in sorted(reasons.items())) or "-")
        )
    print(
        "\nf first/last: mean resonance (Hz) over the first/last 30 s of valid driving; truth: "
        "mean true pole-angle frequency. A wheel at 70 % sits ~3 Hz below the others."
    )
    return 0


def default_port() -> int:
    """`serve`'s port: TPMS_PORT (`make run PORT=8001` sets it), else 8000."""
    import os

    return int(os.environ.get("TPMS_PORT") or 8000)


def write_drive_file(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """`simulate --out FILE`: a drive of the demo's V70 (its ABS spec is printed, to declare
    for the vehicle the file is uploaded to), to try an upload with."""
    from pathlib import Path

    from app.demo import logger_file
    from app.pipeline.scenarios import VEHICLES, Scenario, drive_scenario
    from app.pipeline.vehicle import WHEELS

    out = Path(args.out)
    file_format = out.suffix.lower().lstrip(".")
    if file_format not in ("parquet", "csv"):
        parser.error(f"--out: {out.name} must end in .parquet or .csv")
    if not 30 <= args.duration_s <= 4 * 3600:
        parser.error(f"--duration-s must be 30-14400 s, got {args.duration_s:g}")
    losses = {}
    for item in args.pressure:
        wheel, _, fraction = item.partition("=")
        try:
            value = float(fraction)
        except ValueError:
            value = float("nan")
        if wheel not in WHEELS or not 0.3 <= value <= 1.2:
            parser.error(f"--pressure {item}: give WHEEL=FRACTION, a wheel of {WHEELS}, 0.3-1.2")
        losses[wheel] = 1.0 - value
    vehicle = VEHICLES[0]
    scenario = Scenario(
        "simulated", losses, duration_s=args.duration_s, stop_every_s=args.stop_every_s
    )
    drive = drive_scenario(vehicle, scenario, args.seed)
    out.write_bytes(logger_file(drive, args.seed, file_format))
    spec = vehicle.spec
    print(
        f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB): {args.duration_s:g} s, "
        "pressures "
        + ", ".join(f"{w} {100 * (1 - losses.get(w, 0.0)):.0f} %" for w in WHEELS)
        + ".\n"
        f"Upload it to a vehicle with this ABS spec: {spec.teeth} teeth, clock period "
        f"{spec.clock_period_s * 1e6:g} us, {spec.counter_bits}-bit counter (the demo's V70s)."
    )
    return 0


def serve(host: str, port: int, with_worker: bool) -> int:
    import os
    import signal

    import uvicorn
    from uvicorn.supervisors import Multiprocess

    from app.core import logs, migrate
    from app.core.config import Settings
    from app.core.keepalive import SERVER_KEEP_ALIVE_S
    from app.core.memory import limit_malloc_arenas
    from app.core.slowheaders import HeaderDeadlineProtocol
    from app.main import SERVE_PID_ENV
    from app.worker.supervisor import EmbeddedWorker

    # uvicorn shuts down gracefully on SIGTERM, then raises the signal again with the handler it
    # found installed: with the default one the process dies there and never stops its worker.
    # (With several web processes, uvicorn's supervisor replaces it with its own, which ends
    # them all and returns.)
    def stop_on_term(signum: int, _frame: object) -> None:
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, stop_on_term)
    # Before uvicorn's threads, and inherited by its web processes and the embedded worker.
    limit_malloc_arenas()
    settings = Settings()
    migrate.upgrade(settings)
    # Started now, before the web server's socket and threads exist: the worker is a fork of
    # this process (app.worker.supervisor) and must inherit neither.
    worker = EmbeddedWorker(on_give_up=lambda: give_up()) if with_worker else None
    if worker is not None:
        worker.start()
    config = uvicorn.Config(
        "app.main:create_app",
        factory=True,
        http=HeaderDeadlineProtocol,  # a deadline for each request's headers
        host=host,
        port=port,
        log_config=logs.LOG_CONFIG,
        log_level="info",
        workers=settings.web_processes,
        # Behind a proxy: the client's address (audit, login limits) and scheme (Secure cookie).
        proxy_headers=True,
        forwarded_allow_ips=settings.forwarded_allow_ips,
        timeout_keep_alive=int(SERVER_KEEP_ALIVE_S),  # our clients drop theirs sooner
    )
    if settings.web_processes > 1:
        # Each web process ends with this one, even after kill -9 (app.main.create_app).
        os.environ[SERVE_PID_ENV] = str(os.getpid())
        processes = Multiprocess(config, sockets=[config.bind_socket()])
        run, give_up = processes.run, processes.should_exit.set
    else:
        server = uvicorn.Server(config)

        def stop_serving() -> None:
            server.should_exit = True

        run, give_up = server.run, stop_serving

    try:
        run()
    finally:
        if worker is not None:
            worker.stop()
    return 1 if worker is not None and worker.gave_up else 0


def build_parser() -> argparse.ArgumentParser:
    """The command line; docker-compose.yml's commands are checked against it (tests)."""
    parser = argparse.ArgumentParser(
        prog="python -m app",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p_serve = sub.add_parser("serve", help="web server (+ embedded worker)")
    p_serve.add_argument("--host", default="127.0.0.1")
    p_serve.add_argument(
        "--port", type=int, default=default_port(), help="default: TPMS_PORT, else 8000"
    )
    p_serve.add_argument("--no-worker", action="store_true", help="do not start a worker")
    p_worker = sub.add_parser("worker", help="process queued drives")
    p_worker.add_argument(
        "--parent-pid", type=int, help="exit when this process ends (serve embeds its worker so)"
    )
    sub.add_parser("demo", help="store the simulated demo fleet and a demo admin")
    sub.add_parser("migrate", help="upgrade the database schema")
    p_sim = sub.add_parser(
        "simulate",
        help="run the pipeline offline on a simulated drive, or (--out) write a drive file to "
        "upload",
    )
    p_sim.add_argument("--seed", type=int, default=7)
    p_sim.add_argument(
        "--out",
        metavar="FILE",
        help="write the drive as a logger file instead (.parquet or .csv: wheel, counter)",
    )
    p_sim.add_argument(
        "--duration-s", type=float, default=300.0, help="with --out: length (default 300)"
    )
    p_sim.add_argument(
        "--pressure",
        action="append",
        default=[],
        metavar="WHEEL=FRACTION",
        help="with --out: a tire's pressure as a fraction of nominal, e.g. RL=0.8 (repeatable)",
    )
    p_sim.add_argument(
        "--stop-every-s",
        type=float,
        help="with --out: a 10-40 s stop after about this much driving (city)",
    )
    from app.auth import commands as user_commands
    from app.campaigns import command as campaign_command
    from app.drives import upload_command
    from app.reprocessing import command as reprocess_command

    user_commands.add_parser(sub)
    upload_command.add_parser(sub)
    reprocess_command.add_parser(sub)
    campaign_command.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from app.core import logs

    logs.configure()
    parser = build_parser()
    args = parser.parse_args(argv)

    from app.core.config import Settings

    if args.command == "serve":
        return serve(args.host, args.port, not args.no_worker)
    if args.command == "simulate":
        if args.out:
            return write_drive_file(args, parser)
        return run_simulation(args.seed)
    if args.command == "upload":  # a client of a running server: no database here
        from app.drives import upload_command

        return upload_command.run(args)
    settings = Settings()
    if args.command == "worker":
        from app.worker.runner import run_worker

        run_worker(settings, parent_pid=args.parent_pid)
        return 0
    from app.core import migrate

    migrate.upgrade(settings)
    if args.command == "migrate":
        from app.core.db import Database
        from app.drives import layout

        db = Database.from_settings(settings)
        try:
            moved = layout.upgrade(db, settings)
        finally:
            db.dispose()
        print(
            f"database at the newest schema; moved to the blob store: {moved.originals} "
            f"original upload(s), {moved.wheels} wheel row(s)' events and speed; "
            f"{moved.orphans} orphaned blob(s) deleted"
        )
        return 0
    if args.command == "users":
        from app.auth import commands as user_commands

        return user_commands.run(args, settings)
    if args.command == "reprocess":
        from app.reprocessing import command as reprocess_command
        from app.worker.queue import JobQueue

        return reprocess_command.run(args, settings, JobQueue(settings).enqueue)
    if args.command == "campaign":
        from app.campaigns import command as campaign_command

        return campaign_command.run(args, settings)
    if args.command == "demo":
        from app.demo import ensure_demo_admin, seed_demo
        from app.worker.queue import JobQueue

        ids = seed_demo(settings, JobQueue(settings).enqueue)
        print(f"demo fleet stored: {len(ids)} drives, processed and calibrated")
        print(f"dashboard: http://127.0.0.1:{default_port()} - {ensure_demo_admin(settings)}")
    return 0
