"""`python -m app campaign report ID --out report.pdf|html`: a campaign's report, written on
the server itself (whoever runs it can read the database anyway); the same file as
`GET /api/campaigns/{id}/report`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.core.config import Settings
from app.core.db import Database
from app.core.errors import DomainError


def add_parser(sub: argparse._SubParsersAction) -> None:
    cmd = sub.add_parser("campaign", help="a campaign's report, as HTML or PDF")
    what = cmd.add_subparsers(dest="campaign_command", required=True)
    made = what.add_parser("report", help="write a campaign's report")
    made.add_argument("campaign_id", type=int, metavar="ID")
    made.add_argument(
        "--out",
        type=Path,
        required=True,
        help="the file to write; .pdf prints it with headless Chromium, anything else is HTML",
    )


def run(args: argparse.Namespace, settings: Settings) -> int:
    from app.campaigns import report  # here: every command builds this parser
    from app.pipeline import PIPELINE_VERSION

    db = Database.from_settings(settings)
    try:
        document = report.report_html(
            db=db, campaign_id=args.campaign_id, pipeline_version=PIPELINE_VERSION
        )
        if args.out.suffix.lower() == ".pdf":
            data = report.html_to_pdf(document, chromium=settings.chromium_path)
        else:
            data = document.encode("utf-8")
    except DomainError as exc:
        print(f"error: {exc.detail}", file=sys.stderr)
        return 1
    finally:
        db.dispose()
    args.out.write_bytes(data)
    print(f"campaign {args.campaign_id}: report written to {args.out} ({len(data)} bytes)")
    return 0
