"""Routes for campaigns and their measurements (uploads, pages, close, simulation); ISO 9283 and
verification are `accuracy`.

Uploads are read from the request stream by `backend.api.uploads` (HTTP plumbing: the CSV
part spooled chunk by chunk, 413 as soon as it passes `settings.upload_limit_bytes`). The
service has robocal read the file and stores it, in a worker thread (never in the event
loop). The preview of a CSV upload is `backend.api.routes.previews`.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request, Response, status
from fastapi.concurrency import run_in_threadpool
from sqlalchemy.orm import Session

from ...errors import BadInput
from ...schemas.campaigns import (
    CampaignCreate,
    CampaignList,
    CampaignRead,
    MeasurementList,
    SimulateCreate,
    SimulateStarted,
    UploadResult,
)
from ...schemas.common import MAX_ID
from ...schemas.jobs import JobRead
from ...services import campaigns as service
from ...services import simulate as simulation
from ...services import uploads, verification
from ..deps import SessionDep, SettingsDep, WriteGuard
from ..openapi import Responses
from ..params import CampaignIdPath, RobotIdQuery
from ..routing import IdRoute
from ..uploads import CSV_FORM_FIELDS, CSV_FORM_SCHEMA, csv_form, display_name, read_form, read_json
from .reads import json_read

router = APIRouter(route_class=IdRoute, tags=["campaigns"])

_NOT_FOUND: Responses = {404: {"description": "unknown campaign id"}}

_UPLOAD_BODY = {"requestBody": {"required": True, "content": {
    "multipart/form-data": CSV_FORM_SCHEMA,
    "application/json": {"schema": {"type": "object", "required": ["units", "poses"], "properties": {
        "units": {"type": "object", "example": {"length": "mm", "angle": "deg"}},
        "poses": {"type": "array", "items": {"type": "object"}}}}}}}}


# --- routes ----------------------------------------------------------------------------------
@router.post("/api/campaigns/simulate", summary="Simulate a campaign", status_code=status.HTTP_202_ACCEPTED,
             response_model=SimulateStarted, dependencies=[WriteGuard],
             responses={404: {"description": "unknown robot id"}})
def simulate_campaign(body: SimulateCreate, session: SessionDep, settings: SettingsDep) -> SimulateStarted:
    """Create a simulated campaign (and optionally a validation campaign) and queue the
    `simulate` job that measures a virtual, perturbed copy of the robot and closes them."""
    campaign, validation, job = simulation.start_simulation(session, settings=settings, body=body)
    return SimulateStarted(campaign=CampaignRead.model_validate(campaign), job=JobRead.model_validate(job),
                           validation_campaign=None if validation is None else CampaignRead.model_validate(validation))


@router.post("/api/campaigns", summary="Create a campaign", status_code=status.HTTP_201_CREATED,
             response_model=CampaignRead, dependencies=[WriteGuard],
             responses={404: {"description": "unknown robot or run id"},
                        409: {"description": "the verified run has no result"},
                        422: {"description": "a verified run of another robot"}})
def create_campaign(body: CampaignCreate, session: SessionDep) -> CampaignRead:
    """An open, empty measurement campaign of one robot version and one instrument set-up;
    with `verifies_run_id`, a verification campaign of that run."""
    return verification.create_campaign(session, body=body)


@router.get("/api/campaigns", summary="List campaigns", response_model=CampaignList)
async def list_campaigns(request: Request, robot_id: RobotIdQuery = None) -> Response:
    """All campaigns, oldest first (optionally of one robot version)."""
    def read(session: Session) -> CampaignList:
        items = service.list_campaigns(session, robot_id=robot_id)
        return CampaignList(items=items, count=len(items))

    return await json_read(request, read)


@router.get("/api/campaigns/{campaign_id}", summary="Read a campaign", response_model=CampaignRead,
            responses=_NOT_FOUND)
async def get_campaign(campaign_id: CampaignIdPath, request: Request) -> Response:
    """One campaign: status, pose count, declared units, metadata (a simulated one holds its truth)."""
    return await json_read(request, lambda session: service.get_campaign(session, campaign_id=campaign_id))


@router.post("/api/campaigns/{campaign_id}/measurements", summary="Upload measurements",
             status_code=status.HTTP_201_CREATED, response_model=UploadResult, dependencies=[WriteGuard],
             openapi_extra=_UPLOAD_BODY,
             responses={**_NOT_FOUND, 409: {"description": "closed (or simulated) campaign"},
                        413: {"description": "upload over the limit"},
                        422: {"description": "bad content: names the line and column, or the field"}})
async def upload_measurements(campaign_id: CampaignIdPath, request: Request, session: SessionDep,
                              settings: SettingsDep) -> UploadResult:
    """Append poses to an open campaign: a multipart CSV (`file` plus optional column map and
    units; the shared datasets' layouts are recognised from the header) or a robocal JSON
    payload. All poses are stored, or none; pose ids stay unique across uploads."""
    await run_in_threadpool(lambda: service.check_writable(session, campaign_id=campaign_id))  # 404/409 first
    limit = settings.upload_limit_bytes
    content_type = request.headers.get("content-type", "").lower()
    if content_type.startswith("application/json"):
        payload = await read_json(request, limit)
        return await run_in_threadpool(lambda: uploads.upload_json(session, campaign_id=campaign_id, payload=payload))
    if not content_type.startswith("multipart/form-data"):
        raise BadInput(f"Content-Type: expected multipart/form-data (CSV file) or application/json, "
                       f"got {content_type or 'none'!r}")
    form = await read_form(request, limit, max_fields=len(CSV_FORM_FIELDS))
    try:
        file, options = csv_form(form)
        return await run_in_threadpool(lambda: uploads.upload_csv(
            session, campaign_id=campaign_id, file=file.file, filename=display_name(file.filename), options=options))
    finally:
        await form.close()


@router.get("/api/campaigns/{campaign_id}/measurements", summary="Page through measurements",
            response_model=MeasurementList, responses=_NOT_FOUND)
async def list_measurements(campaign_id: CampaignIdPath, request: Request,
                            offset: Annotated[int, Query(ge=0, le=MAX_ID, description="skip this many poses")] = 0,
                            limit: Annotated[int, Query(ge=1, le=1000)] = 100,
                            after_seq: Annotated[int | None, Query(
                                ge=-1, le=MAX_ID, description="keyset cursor: the poses after this seq (the "
                                "previous page's `next_after_seq`; -1: from the start); not with offset")
                            ] = None) -> Response:
    """Poses in upload order: joints in deg (mm for prismatic joints), positions in mm.
    Deep pages are as fast by `after_seq` as the first; `offset` stays for random access."""
    return await json_read(request, lambda session: service.list_measurements(
        session, campaign_id=campaign_id, offset=offset, limit=limit, after_seq=after_seq))


@router.post("/api/campaigns/{campaign_id}/close", summary="Close a campaign", response_model=CampaignRead,
             dependencies=[WriteGuard], responses={**_NOT_FOUND, 409: {"description": "already closed, or simulated"}})
def close_campaign(campaign_id: CampaignIdPath, session: SessionDep) -> CampaignRead:
    """Close the campaign: its measurements are immutable from then on."""
    return service.close_campaign(session, campaign_id=campaign_id)
