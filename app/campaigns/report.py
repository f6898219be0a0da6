"""A campaign's report to attach: one self-contained HTML file (its style and charts inline, no
script, nothing fetched from anywhere), and the same as a PDF printed by headless Chromium.

It holds everything the report page shows, plus what a reader needs to trust it: the drives,
the calibration records and detection settings they were judged with, the procedures as
defined, and the pipeline version.
"""

from __future__ import annotations

import html
import subprocess
import tempfile
import threading
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

from app.calibrations import repository as calibrations
from app.campaigns import repository
from app.campaigns.evaluation import campaign_outcomes
from app.campaigns.models import TestProcedure
from app.campaigns.schemas import OutcomesRead
from app.campaigns.service import as_procedure
from app.core.db import Database
from app.core.errors import ServiceUnavailableError, found
from app.drives import repository as drives
from app.judgements import settings as detection_settings
from app.pipeline.outcomes import OutcomeClass
from app.vehicles import repository as vehicles

PDF_TIMEOUT_S = 120.0
# A print is a Chromium of ~200 MB for a second or two: a few at a time per process, the rest
# told to come back, so a burst of downloads cannot take the server's memory.
_PRINTING = threading.BoundedSemaphore(2)
CLASS_TEXT = {
    OutcomeClass.HIT: "hit",
    OutcomeClass.MISS: "miss",
    OutcomeClass.FALSE_WARNING: "false warning",
    OutcomeClass.CORRECT_SILENCE: "correct silence",
    OutcomeClass.WRONG_WHEEL: "wrong wheel",
    OutcomeClass.NO_TRUTH: "no truth",
}
STYLE = """
body { font-family: system-ui, sans-serif; color: #1d2733; margin: 2rem; font-size: 10.5pt; }
h1 { font-size: 1.5rem; } h2 { font-size: 1.15rem; margin-top: 1.6rem; break-after: avoid; }
table { border-collapse: collapse; width: 100%; margin: .4rem 0; }
th, td { border-bottom: 1px solid #dde3ea; padding: .2rem .4rem; text-align: left;
         vertical-align: top; }
thead { display: table-header-group; } tr { break-inside: avoid; }
.muted { color: #5a6472; } .pass, .hit, .correct_silence { color: #17622f; }
.fail, .miss, .false_warning, .wrong_wheel { color: #a3261b; font-weight: 600; }
ul { margin: 0; padding-left: 1.1rem; } svg { max-width: 100%; }
"""


def report_html(*, db: Database, campaign_id: int, pipeline_version: str) -> str:
    outcomes = campaign_outcomes(db=db, campaign_id=campaign_id)
    with db.read_session() as session:
        campaign = found(repository.get(session, campaign_id), "campaign", campaign_id)
        procedures = repository.procedures(session)
        ids = repository.drive_ids(session, campaign_id)
        rows = drives.get_many(session, ids)
        vehicle_ids = sorted({d.vehicle_id for d in rows.values()})
        by_vehicle = {v.id: v for v in vehicles.get_many(session, vehicle_ids)}
        records = calibrations.active_records(session, vehicle_ids)
        active = detection_settings.active_for(session, vehicle_ids)
    e = html.escape
    generated = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    parts = [
        f"<h1>{e(campaign.name)}</h1>",
        f"<p>{e(campaign.description)}</p>" if campaign.description else "",
        f'<p class="muted">Generated {generated} · pipeline {e(pipeline_version)} · a tire is '
        f"lossy from {campaign.loss_threshold_pct:g} % below its nominal.</p>",
        '<h2 id="summary">Summary</h2>',
        _summary(outcomes),
        '<h2 id="procedures">Test procedures</h2>',
        _table(
            ["Procedure", "Definition", "Verdict", "Why"],
            [
                [
                    e(v.name),
                    e(_definition(p)),
                    f'<span class="{e(v.verdict)}">{e(v.verdict.replace("_", " "))}</span>',
                    "<ul>" + "".join(f"<li>{e(r)}</li>" for r in v.reasons) + "</ul>",
                ]
                for v, p in zip(outcomes.procedures, procedures, strict=True)
            ],
        ),
        '<h2 id="detection">Detection by loss and tires</h2>',
        _table(
            ["Loss", "Tires low", "Lossy tires", "Hits", "Rate", "Median detection (driving)"],
            [
                [
                    e(d.loss_level),
                    str(d.tires),
                    str(d.lossy_wheels),
                    str(d.hits),
                    "—" if d.detection_rate is None else f"{100 * d.detection_rate:.0f} %",
                    _seconds(d.median_detection_driving_s),
                ]
                for d in outcomes.detection
            ],
        )
        if outcomes.detection
        else '<p class="muted">No tire of these drives lost pressure.</p>',
        '<h2 id="detection-times">Detection times against the procedures\' limits</h2>',
        _ecdf_svg(
            [
                o.detection_driving_s
                for d in outcomes.drives
                for o in d.wheels.values()
                if o.outcome_class is OutcomeClass.HIT and o.detection_driving_s is not None
            ],
            [(p.name, p.time_limit_s) for p in procedures],
        ),
        '<h2 id="outcomes">Each drive\'s outcome</h2>',
        _table(
            [
                "Drive",
                "Wheel",
                "Outcome",
                "True loss",
                "Loss from",
                "Warned at",
                "Detection (log)",
                "Detection (driving)",
                "Lost when warned",
            ],
            [
                [
                    f"#{d.drive_id} {e(d.label or '')}",
                    w,
                    f'<span class="{o.outcome_class}">{CLASS_TEXT[o.outcome_class]}</span>',
                    _pct(o.true_loss_pct),
                    _seconds(o.loss_start_s),
                    _seconds(o.warning_at_s),
                    _seconds(o.detection_time_s),
                    _seconds(o.detection_driving_s),
                    _pct(o.lost_pct_when_warned),
                ]
                for d in outcomes.drives
                for w, o in d.wheels.items()
            ],
        ),
        (
            "<p>Not judged: "
            + "; ".join(f"drive {n.drive_id} ({e(n.reason)})" for n in outcomes.not_judged)
            + "</p>"
        )
        if outcomes.not_judged
        else "",
        '<h2 id="drives">The drives</h2>',
        _table(
            ["Drive", "Vehicle", "Label", "Started", "Duration", "Pipeline", "Status"],
            [
                [
                    str(d.id),
                    e(by_vehicle[d.vehicle_id].name),
                    e(d.label or ""),
                    d.started_at.strftime("%Y-%m-%d %H:%M") if d.started_at else "—",
                    _seconds(d.duration_s),
                    e(d.pipeline_version or "—"),
                    e(d.status),
                ]
                for d in (rows[i] for i in ids)
            ],
        ),
        '<h2 id="calibrations">Calibration records and detection settings used</h2>',
        _table(
            ["Vehicle", "Calibration", "Learned", "From drives", "Note", "Detection settings"],
            [
                [
                    e(v.name),
                    str(records[v.id].id) if v.id in records else "none: wheel against wheel",
                    records[v.id].created_at.strftime("%Y-%m-%d %H:%M") if v.id in records else "",
                    ", ".join(str(i) for i in records[v.id].drive_ids) if v.id in records else "",
                    e(records[v.id].note or "") if v.id in records else "",
                    (
                        f"record {active[v.id].settings_id}"
                        if active[v.id].settings_id is not None
                        else "the code's defaults"
                    )
                    + f" ({e(active[v.id].config.key)})",
                ]
                for v in by_vehicle.values()
            ],
        ),
    ]
    return (
        '<!doctype html><html lang="en"><head><meta charset="utf-8">'
        f"<title>{e(campaign.name)}: campaign report</title><style>{STYLE}</style></head>"
        f"<body>{''.join(parts)}</body></html>"
    )


def html_to_pdf(document: str, *, chromium: str) -> bytes:
    """`document` printed by headless Chromium (the same engine the pages are checked in)."""
    if not _PRINTING.acquire(blocking=False):
        raise ServiceUnavailableError("two reports are being printed already; try again shortly")
    try:
        return _print(document, chromium=chromium)
    finally:
        _PRINTING.release()


def _print(document: str, *, chromium: str) -> bytes:
    with tempfile.TemporaryDirectory(prefix="tpms-report-") as tmp:
        source, target = Path(tmp) / "report.html", Path(tmp) / "report.pdf"
        source.write_text(document, encoding="utf-8")
        command = [
            chromium,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-pdf-header-footer",
            f"--user-data-dir={tmp}/profile",
            f"--print-to-pdf={target}",
            source.as_uri(),
        ]
        try:
            subprocess.run(command, capture_output=True, timeout=PDF_TIMEOUT_S, check=False)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise ServiceUnavailableError(
                f"the PDF could not be printed ({exc}); try format=html"
            ) from None
        if not target.exists() or target.stat().st_size == 0:
            raise ServiceUnavailableError("the PDF could not be printed; try format=html")
        return target.read_bytes()


def _summary(outcomes: OutcomesRead) -> str:
    counts = ", ".join(
        f"{CLASS_TEXT[OutcomeClass(c)]} {n}" for c, n in outcomes.classes.items() if n
    )
    upper = outcomes.false_warnings_per_hour_upper_95
    rate = (
        "no nominal driving with a truth to count on"
        if upper is None
        else f"{outcomes.false_warnings} in {outcomes.nominal_hours:.2f} h of nominal driving: "
        f"at most {upper:.1f} per hour (one-sided 95 %)"
    )
    judged = f"{len(outcomes.drives)} drive(s) judged: {counts or 'no wheel'}."
    return f"<p>{judged}</p><p>False warnings: {rate}.</p>"


def _definition(row: TestProcedure) -> str:
    procedure = as_procedure(row)
    return (
        f"{procedure.tires_text} tire(s) {procedure.loss_pct:g} % low, warned within "
        f"{procedure.time_limit_s / 60:g} min at {procedure.speed_min_kmh:g}-"
        f"{procedure.speed_max_kmh:g} km/h"
    )


def _table(heads: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    head = "".join(f"<th>{h}</th>" for h in heads)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _seconds(value: float | None) -> str:
    if value is None:
        return "—"
    whole = round(value)
    return f"{whole // 60} min {whole % 60:02d} s" if whole >= 60 else f"{value:.1f} s"


def _pct(value: float | None) -> str:
    return "—" if value is None else f"{value:.1f} %"


def _ecdf_svg(times_s: Sequence[float], limits: Sequence[tuple[str, float]]) -> str:
    """The share of hits warned within t seconds of driving, as a step line, with each
    procedure's time limit drawn where it falls inside the plot."""
    if not times_s:
        return '<p class="muted">No hit with a detection time.</p>'
    width, height, left, bottom = 640, 260, 50, 36
    ordered = sorted(times_s)
    span = max(ordered[-1], min((s for _, s in limits), default=ordered[-1])) * 1.1 or 1.0
    x = lambda t: left + (width - left - 10) * t / span  # noqa: E731
    y = lambda share: 10 + (height - bottom - 10) * (1 - share)  # noqa: E731
    points = [(x(0), y(0))]
    for i, t in enumerate(ordered):
        points += [(x(t), y(i / len(ordered))), (x(t), y((i + 1) / len(ordered)))]
    points.append((x(span), y(1)))
    path = " ".join(f"{px:.1f},{py:.1f}" for px, py in points)
    marks = []
    for name, limit_s in limits:
        if limit_s <= span:
            marks.append(
                f'<line x1="{x(limit_s):.1f}" x2="{x(limit_s):.1f}" '
                f'y1="{y(1):.1f}" y2="{y(0):.1f}" '
                'stroke="#a3261b" stroke-dasharray="4 3"/>'
                f'<text x="{x(limit_s) + 3:.1f}" y="{y(0.97):.1f}" font-size="10" fill="#a3261b">'
                f"{html.escape(name)} ({limit_s / 60:g} min)</text>"
            )
    ticks = "".join(
        f'<text x="{x(span * f):.1f}" y="{height - bottom + 14}" font-size="10" '
        f'text-anchor="middle">{span * f:.0f}</text>'
        for f in (0, 0.25, 0.5, 0.75, 1.0)
    )
    return (
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width} {height}" role="img" '
        'aria-label="share of hits warned within a driving time">'
        f'<rect x="{left}" y="10" width="{width - left - 10}" height="{height - bottom - 10}" '
        'fill="none" stroke="#dde3ea"/>'
        f'<polyline fill="none" stroke="#1558c9" stroke-width="2" points="{path}"/>'
        f"{''.join(marks)}{ticks}"
        f'<text x="{left - 6}" y="{y(1) + 4:.1f}" font-size="10" text-anchor="end">100 %</text>'
        f'<text x="{left - 6}" y="{y(0) + 4:.1f}" font-size="10" text-anchor="end">0</text>'
        f'<text x="{(width + left) / 2:.0f}" y="{height - 4}" font-size="11" text-anchor="middle">'
        f"seconds of driving from the loss's start to the warning ({len(ordered)} hits)"
        "</text></svg>"
    )
