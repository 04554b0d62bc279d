"""Routes for camera campaigns: upload images (a `camera_import` job) and read the per-image report.

The multipart body is read from the request stream here, with `backend.api.uploads` as for
CSV uploads (the size limit, the 413, the display names): each file part goes chunk by
chunk straight into a fresh staging directory under `<data_dir>/jobs/`, under a fixed name
per part (never the client's file name), and the request stops with 413 as soon as the
parts together pass `settings.upload_limit_bytes`. Checking, unpacking and queueing run in
the service, in a worker thread; any refusal removes the staging directory.
"""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path
from tempfile import SpooledTemporaryFile

from fastapi import APIRouter, Request, status
from fastapi.concurrency import run_in_threadpool
from starlette.datastructures import FormData, UploadFile

from ...errors import BadInput
from ...schemas.camera import ImageList, ImportStarted
from ...schemas.campaigns import CampaignRead
from ...schemas.jobs import JobRead
from ...services import camera as service
from ..deps import SessionDep, SettingsDep, WriteGuard
from ..openapi import Responses
from ..params import CampaignIdPath
from ..routing import IdRoute
from ..uploads import LimitedMultiPart, display_name, parse_multipart

router = APIRouter(route_class=IdRoute, tags=["camera"])

_NOT_FOUND: Responses = {404: {"description": "unknown campaign id"}}
_JSON_HELP = "JSON text (or a small .json file part)"
_UPLOAD_BODY = {"requestBody": {"required": True, "content": {
    "multipart/form-data": {"schema": {
        "type": "object", "additionalProperties": False, "required": ["images", "joints", "board"], "properties": {
        "images": {"type": "string", "format": "binary", "description": "zip of the campaign's image files"},
        "joints": {"type": "string", "format": "binary",
                   "description": "joint table CSV: image,q1_deg,…,qN_deg (or plain q1..qN with joint_unit)"},
        "joint_unit": {"type": "string", "enum": ["deg", "rad"],
                       "description": "unit of unsuffixed joint columns"},
        "intrinsics": {"type": "string", "description": f"{_JSON_HELP}: fx, fy, cx, cy, k1, k2, p1, p2, k3 (px), "
                                                        f"width, height — or give calibration_images"},
        "calibration_images": {"type": "string", "format": "binary",
                               "description": "zip of >= 3 tilted views of the board, to calibrate the camera"},
        "board": {"type": "string", "description": f'{_JSON_HELP}: {{"type": "chessboard", "cols": 9, "rows": 6, '
                                                   f'"square_mm": 40}}, {{"type": "circle_grid", "cols", "rows", '
                                                   f'"spacing_mm", "diameter_mm"}} or {{"type": "charuco", "cols", '
                                                   f'"rows" (squares), "square_mm", "marker_mm", "dictionary" '
                                                   f'(default DICT_5X5_100)}}'},
        "max_rms_px": {"type": "number", "default": 1.0, "description": "PnP fits worse than this are refused"},
        "distortion_model": {"type": "string", "enum": ["k1", "k1k2", "k1k2k3", "k1k2p1p2"], "default": "k1k2"},
    }}}}}}


class _ScratchMultiPart(LimitedMultiPart):
    """`LimitedMultiPart` for the camera upload's parts: the byte limit counts every file
    part together, and each file part is written straight into `folder/FILE_PARTS[part]`."""

    def __init__(self, request: Request, limit: int, folder: Path) -> None:
        super().__init__(request, limit, max_files=len(service.FILE_PARTS), max_fields=len(service.FIELD_PARTS))
        self.folder = folder
        self.seen: set[str] = set()

    def on_headers_finished(self) -> None:
        super().on_headers_finished()
        part = self._current_part
        if part.file is None:
            return
        name = part.field_name
        if name not in service.FILE_PARTS:
            raise BadInput(f"{name!r}: unexpected file part; expected some of {list(service.FILE_PARTS)}")
        if name in self.seen:
            raise BadInput(f"{name}: given twice; expected one file part of that name")
        self.seen.add(name)
        spooled = part.file.file
        assert isinstance(spooled, SpooledTemporaryFile), "Starlette's parser spools each file part"
        self._files_to_close_on_error.remove(spooled)
        spooled.close()
        handle = open(self.folder / service.FILE_PARTS[name], "xb")  # noqa: SIM115 — the form closes it (or the parser, on an error)
        self._files_to_close_on_error.append(handle)  # type: ignore[arg-type]  # Starlette types the list as spooled files; it only closes them
        part.file.file = handle


async def _read_parts(request: Request, limit: int, folder: Path) -> FormData:
    return await parse_multipart(_ScratchMultiPart(request, limit, folder), request, limit, len(service.FIELD_PARTS))


def _collect(form: FormData, staging: Path) -> service.ImageUpload:
    twice = [k for k, n in Counter(k for k, _ in form.multi_items()).items() if n > 1]
    if twice:
        raise BadInput(f"{twice[0]}: given twice; expected each part once")
    files = {k: display_name(v.filename or service.FILE_PARTS[k], service.FILE_PARTS[k]) for k, v in form.multi_items()
             if isinstance(v, UploadFile)}
    fields = {k: v for k, v in form.multi_items() if isinstance(v, str)}
    return service.ImageUpload(staging=staging, files=files, fields=fields)


@router.post("/api/campaigns/{campaign_id}/images", summary="Upload a camera campaign's images",
             status_code=status.HTTP_202_ACCEPTED, response_model=ImportStarted, dependencies=[WriteGuard],
             openapi_extra=_UPLOAD_BODY,
             responses={**_NOT_FOUND, 409: {"description": "not a camera campaign, closed, or an import pending"},
                        413: {"description": "upload over the limit"},
                        422: {"description": "a missing or invalid part, named"}})
async def upload_images(campaign_id: CampaignIdPath, request: Request, session: SessionDep,
                        settings: SettingsDep) -> ImportStarted:
    """Queue a `camera_import` job for a zip of images and their joint table, with the
    camera's intrinsics (or calibration views) and the board. The job measures the camera's
    pose in the board frame in every image, reports each image's status and replaces the
    campaign's camera poses; the campaign stays open."""
    await run_in_threadpool(lambda: service.check_importable(session, campaign_id=campaign_id))  # 404/409 first
    content_type = request.headers.get("content-type", "").lower()
    if not content_type.startswith("multipart/form-data"):
        raise BadInput(f"Content-Type: expected multipart/form-data (images zip, joints CSV, …), "
                       f"got {content_type or 'none'!r}")
    staging = await run_in_threadpool(service.new_staging_dir, settings)
    try:
        form = await _read_parts(request, settings.upload_limit_bytes, staging)
        try:
            upload = _collect(form, staging)
        finally:
            await form.close()
        campaign, job = await run_in_threadpool(lambda: service.start_import(
            session, settings=settings, campaign_id=campaign_id, upload=upload))
    finally:
        # on success the staging directory became the job's scratch directory
        await run_in_threadpool(lambda: shutil.rmtree(staging, ignore_errors=True))
    return ImportStarted(campaign=CampaignRead.model_validate(campaign), job=JobRead.model_validate(job))


@router.get("/api/campaigns/{campaign_id}/images", summary="Per-image status of a camera campaign",
            response_model=ImageList, responses={**_NOT_FOUND, 409: {"description": "not a camera campaign"}})
def list_images(campaign_id: CampaignIdPath, session: SessionDep) -> ImageList:
    """Every image of the last completed import (file, status, reason, reprojection RMS px),
    counts per status, and the camera (intrinsics px; with the calibration report when it
    was calibrated from uploaded views)."""
    return service.list_images(session, campaign_id=campaign_id)
