"""The preview of a measurement-CSV upload: what `POST /api/campaigns/{id}/measurements`
would do with the same multipart body, storing nothing.

The body is read as the upload's is (`backend.api.uploads`: streamed, 413 past the limit);
robocal reads the file and the service runs the upload's checks in a worker thread. A refusal
is the upload's 422 message, plus the file's header when it could be read (so that the
dashboard can offer its columns for a column map).
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from ...errors import BadInput
from ...schemas.campaigns import MeasurementPreview
from ...schemas.common import ErrorBody
from ...services import campaigns as service
from ...services import uploads
from ..deps import SessionDep, SettingsDep, WriteGuard
from ..params import CampaignIdPath
from ..routing import IdRoute
from ..uploads import CSV_FORM_FIELDS, CSV_FORM_SCHEMA, csv_form, display_name, read_form

router = APIRouter(route_class=IdRoute, tags=["campaigns"])

_PREVIEW_BODY = {"requestBody": {"required": True, "content": {"multipart/form-data": CSV_FORM_SCHEMA}}}


@router.post("/api/campaigns/{campaign_id}/measurements/preview", summary="Preview a measurement upload",
             response_model=MeasurementPreview, dependencies=[WriteGuard], openapi_extra=_PREVIEW_BODY,
             responses={404: {"description": "unknown campaign id"},
                        409: {"description": "closed (or simulated) campaign: the upload would be refused"},
                        413: {"description": "upload over the limit"},
                        422: {"description": "the upload's refusal (naming the line and column, or the field), "
                                             "with the CSV's header fields when they could be read"}})
async def preview_measurements(campaign_id: CampaignIdPath, request: Request, session: SessionDep,
                               settings: SettingsDep) -> MeasurementPreview | JSONResponse:
    """The layout an upload of this CSV would be read in (and what it means), its delimiter,
    header and units, its number of poses, whether ids would be generated, and its first 20
    poses as they would be stored (joints in deg, mm for prismatic joints; positions in mm) —
    or the refusal the upload would give. Nothing is stored. Same multipart body as the upload."""
    await run_in_threadpool(lambda: service.check_writable(session, campaign_id=campaign_id))  # 404/409 first
    content_type = request.headers.get("content-type", "").lower()
    if not content_type.startswith("multipart/form-data"):
        raise BadInput(f"Content-Type: expected multipart/form-data (a CSV file part named 'file'), "
                       f"got {content_type or 'none'!r}")
    form = await read_form(request, settings.upload_limit_bytes, max_fields=len(CSV_FORM_FIELDS))
    try:
        file, options = csv_form(form)
        return await run_in_threadpool(lambda: uploads.preview_csv(
            session, campaign_id=campaign_id, file=file.file, filename=display_name(file.filename), options=options))
    except uploads.CsvRefused as exc:
        body = ErrorBody(detail=str(exc), header=exc.header)
        return JSONResponse(status_code=422, content=body.model_dump(exclude_none=True))
    finally:
        await form.close()
