"""`python -m app reprocess ...`: start, follow or cancel a bulk reprocess on the server itself
(whoever runs it can read the database anyway). The workers do the work, wherever they run; this
command only records the run and sends its first drives. Audited as `cli:<os user>`."""

from __future__ import annotations

import argparse
import getpass
import sys
import time

from app.auth.roles import Actor, Via
from app.core.config import Settings
from app.core.db import Database
from app.core.errors import DomainError
from app.reprocessing import service
from app.reprocessing.models import RunScope
from app.reprocessing.service import RunProgress


def add_parser(sub: argparse._SubParsersAction) -> None:
    cmd = sub.add_parser(
        "reprocess",
        help="reprocess a vehicle's drives, the fleet's, or those of an older pipeline",
        description="Start a reprocess run (the workers take its drives a few at a time), "
        "follow one, or cancel one. Prints the run's progress.",
    )
    what = cmd.add_mutually_exclusive_group(required=True)
    what.add_argument("--vehicle", type=int, metavar="ID", help="every drive of one vehicle")
    what.add_argument("--all", action="store_true", help="every drive of the fleet")
    what.add_argument(
        "--older-than", metavar="VERSION", help="drives processed by a pipeline before VERSION"
    )
    what.add_argument("--status", type=int, metavar="RUN", help="a run's progress")
    what.add_argument("--cancel", type=int, metavar="RUN", help="send no more of a run's drives")
    cmd.add_argument(
        "--wait", action="store_true", help="print the progress every few seconds until it ends"
    )


def run(args: argparse.Namespace, settings: Settings, enqueue) -> int:
    db = Database.from_settings(settings)
    actor = Actor.local(f"cli:{getpass.getuser()}"[:64], Via.cli)
    try:
        if args.status is not None:
            progress = service.progress(db=db, run_id=args.status)
        elif args.cancel is not None:
            progress = service.cancel(db=db, actor=actor, run_id=args.cancel, rejudge=None)
        else:
            scope = (
                RunScope.vehicle
                if args.vehicle is not None
                else RunScope.all
                if args.all
                else RunScope.older_than
            )
            progress = service.start(
                db=db,
                actor=actor,
                enqueue=enqueue,
                scope=scope,
                vehicle_id=args.vehicle,
                older_than=args.older_than,
            )
        print(describe(progress), flush=True)
        while args.wait and progress.finished_at is None:
            time.sleep(3.0)
            progress = service.progress(db=db, run_id=progress.id)
            print(describe(progress), flush=True)
        return 0
    except DomainError as exc:
        print(f"error: {exc.detail}", file=sys.stderr)
        return 2
    finally:
        db.dispose()


def describe(run: RunProgress) -> str:
    """One line: ``run 3 (vehicle 2) running: 40/120 done, 0 failed, 4 in flight, ~5 min left``."""
    what = {
        RunScope.vehicle: f"vehicle {run.vehicle_id}",
        RunScope.all: "all drives",
        RunScope.older_than: f"drives before {run.older_than}",
    }[RunScope(run.scope)]
    line = (
        f"run {run.id} ({what}) {run.state}: {run.done}/{run.total} done, {run.failed} failed, "
        f"{run.in_flight} in flight"
    )
    if run.cancelled:
        line += f", {run.cancelled} cancelled"
    if run.remaining_s is not None:
        line += f", ~{max(1, round(run.remaining_s / 60))} min left"
    return line
