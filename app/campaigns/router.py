from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Response, status
from fastapi.concurrency import run_in_threadpool

from app.auth.deps import Admin, Engineer, Viewer
from app.campaigns import evaluation, report, service
from app.campaigns.models import NAME_MAX_CHARS, Campaign
from app.campaigns.schemas import (
    CampaignCreate,
    CampaignDrives,
    CampaignRead,
    CampaignUpdate,
    CurvePointRead,
    DrivesAdded,
    OperatingCurveRead,
    OutcomesRead,
    ProcedureCreate,
    ProcedureLimit,
    ProcedureRead,
)
from app.core.deps import TOTAL_HEADER, Context, DefaultPaging, Id
from app.core.types import NO_NUL
from app.judgements import settings as detection_settings
from app.pipeline import PIPELINE_VERSION
from app.pipeline.outcomes import false_warnings_per_hour_upper

router = APIRouter(tags=["campaigns"])


def _read(campaign: Campaign, drive_count: int) -> CampaignRead:
    return CampaignRead(
        id=campaign.id,
        name=campaign.name,
        description=campaign.description,
        loss_threshold_pct=campaign.loss_threshold_pct,
        drive_count=drive_count,
        created_at=campaign.created_at,
    )


@router.post("/api/campaigns", status_code=status.HTTP_201_CREATED, response_model=CampaignRead)
def create_campaign(data: CampaignCreate, ctx: Context, actor: Engineer) -> CampaignRead:
    """A named set of drives, of any vehicles, to judge against their truth."""
    return _read(*service.create(db=ctx.db, actor=actor, data=data.model_dump()))


@router.get(
    "/api/campaigns", response_model=list[CampaignRead], responses={200: {"headers": TOTAL_HEADER}}
)
def list_campaigns(
    ctx: Context,
    response: Response,
    page: DefaultPaging,
    _: Viewer,
    name: Annotated[
        str | None,
        Query(
            min_length=1,
            max_length=NAME_MAX_CHARS,
            pattern=NO_NUL,
            description="only the campaign of this name (any case)",
        ),
    ] = None,
) -> list[CampaignRead]:
    """Campaigns, newest first; a page with `limit`/`offset` (100 unless asked). A script
    or an upload that names its campaign finds it with `?name=`."""
    found, total = service.list_all(db=ctx.db, limit=page.limit, offset=page.offset, name=name)
    response.headers["X-Total-Count"] = str(total)
    return [_read(c, n) for c, n in found]


@router.get("/api/campaigns/{campaign_id}", response_model=CampaignRead)
def get_campaign(campaign_id: Id, ctx: Context, _: Viewer) -> CampaignRead:
    return _read(*service.read(db=ctx.db, campaign_id=campaign_id))


@router.patch("/api/campaigns/{campaign_id}", response_model=CampaignRead)
def update_campaign(
    campaign_id: Id, data: CampaignUpdate, ctx: Context, actor: Engineer
) -> CampaignRead:
    changes = data.model_dump(exclude_unset=True)
    return _read(*service.update(db=ctx.db, actor=actor, campaign_id=campaign_id, changes=changes))


@router.delete("/api/campaigns/{campaign_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_campaign(campaign_id: Id, ctx: Context, actor: Admin) -> Response:
    """The campaign; its drives stay."""
    service.delete(db=ctx.db, actor=actor, campaign_id=campaign_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post("/api/campaigns/{campaign_id}/drives", response_model=DrivesAdded)
def add_campaign_drives(
    campaign_id: Id, data: CampaignDrives, ctx: Context, actor: Engineer
) -> DrivesAdded:
    """Add drives (up to 1000 a request; those already in stay). All must exist, or none is
    added."""
    added, count = service.add_drives(
        db=ctx.db, actor=actor, campaign_id=campaign_id, drive_ids=data.drive_ids
    )
    return DrivesAdded(added=added, drive_count=count)


@router.get(
    "/api/campaigns/{campaign_id}/drives",
    response_model=list[int],
    responses={200: {"headers": TOTAL_HEADER}},
)
def list_campaign_drives(
    campaign_id: Id, ctx: Context, response: Response, page: DefaultPaging, _: Viewer
) -> list[int]:
    """The campaign's drive ids in order; a page with `limit`/`offset`."""
    ids, total = service.drive_page(
        db=ctx.db, campaign_id=campaign_id, limit=page.limit, offset=page.offset
    )
    response.headers["X-Total-Count"] = str(total)
    return ids


@router.delete(
    "/api/campaigns/{campaign_id}/drives/{drive_id}", status_code=status.HTTP_204_NO_CONTENT
)
def remove_campaign_drive(campaign_id: Id, drive_id: Id, ctx: Context, actor: Engineer) -> Response:
    """Take a drive out of the campaign (the drive stays)."""
    service.remove_drive(db=ctx.db, actor=actor, campaign_id=campaign_id, drive_id=drive_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/api/campaigns/{campaign_id}/outcomes", response_model=OutcomesRead)
def campaign_outcomes(campaign_id: Id, ctx: Context, _: Viewer) -> OutcomesRead:
    """Each drive's outcome per wheel against its truth, the procedures' verdicts, the
    detection table and the false warnings per hour of nominal driving (README: "Outcome
    rules")."""
    return evaluation.campaign_outcomes(db=ctx.db, campaign_id=campaign_id)


@router.get("/api/campaigns/{campaign_id}/operating-curve", response_model=OperatingCurveRead)
def campaign_operating_curve(campaign_id: Id, ctx: Context, _: Viewer) -> OperatingCurveRead:
    """The campaign judged again under 25 other detection settings (thresholds x allowances),
    from stored tracks only: detection rate, median detection time and false warnings per
    hour for each, the current settings marked, the procedures' limits to draw."""
    points, limits = evaluation.operating_curve(db=ctx.db, campaign_id=campaign_id)
    return OperatingCurveRead(
        campaign_id=campaign_id,
        points=[
            CurvePointRead(
                threshold=p.threshold,
                allowance_scale=p.allowance_scale,
                common_drift_hz=round(p.config.common_drift_hz, 4),
                wheel_drift_hz=round(p.config.wheel_drift_hz, 4),
                settings_key=p.config.key,
                values=detection_settings.as_dict(p.config),
                current=p.current,
                lossy_wheels=p.lossy_wheels,
                hits=p.hits,
                detection_rate=p.detection_rate,
                median_detection_driving_s=p.median_detection_driving_s,
                false_warnings=p.false_warnings,
                nominal_hours=round(p.nominal_hours, 4),
                false_warnings_per_hour=p.false_warnings_per_hour,
                false_warnings_per_hour_upper_95=false_warnings_per_hour_upper(
                    p.false_warnings, p.nominal_hours
                ),
            )
            for p in points
        ],
        limits=[ProcedureLimit(name=n, time_limit_s=s) for n, s in limits],
    )


@router.get(
    "/api/campaigns/{campaign_id}/report",
    response_class=Response,
    responses={
        200: {
            "content": {"text/html": {}, "application/pdf": {}},
            "description": "the report as one self-contained file, to attach",
        }
    },
)
async def campaign_report(
    campaign_id: Id,
    ctx: Context,
    _: Viewer,
    format: Annotated[Literal["html", "pdf"], Query()] = "html",
) -> Response:
    """Everything the report page shows, with the drives, the calibration records and
    detection settings used, the procedures' definitions and the pipeline version."""
    document = await run_in_threadpool(
        report.report_html, db=ctx.db, campaign_id=campaign_id, pipeline_version=PIPELINE_VERSION
    )
    name = f"campaign-{campaign_id}-report.{format}"
    headers = {"Content-Disposition": f'attachment; filename="{name}"'}
    if format == "html":
        return Response(document, media_type="text/html; charset=utf-8", headers=headers)
    pdf = await run_in_threadpool(report.html_to_pdf, document, chromium=ctx.settings.chromium_path)
    return Response(pdf, media_type="application/pdf", headers=headers)


@router.get("/api/procedures", response_model=list[ProcedureRead])
def list_procedures(ctx: Context, _: Viewer) -> list[ProcedureRead]:
    """The test procedures every campaign is judged by."""
    return [ProcedureRead.model_validate(p) for p in service.procedures(db=ctx.db)]


@router.post("/api/procedures", status_code=status.HTTP_201_CREATED, response_model=ProcedureRead)
def create_procedure(data: ProcedureCreate, ctx: Context, actor: Engineer) -> ProcedureRead:
    """A team's own procedure, e.g. 15 % in one tire within 60 s at 30-200 km/h."""
    procedure = service.create_procedure(db=ctx.db, actor=actor, data=data.model_dump())
    return ProcedureRead.model_validate(procedure)


@router.delete("/api/procedures/{procedure_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_procedure(procedure_id: Id, ctx: Context, actor: Admin) -> Response:
    service.delete_procedure(db=ctx.db, actor=actor, procedure_id=procedure_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
