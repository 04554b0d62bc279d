"""Camera campaigns: an upload of images (a zip) and a joint table becomes a `camera_import`
job that measures the camera's pose in the board frame in every image (robocal's
`import_campaign`) and stores the ok ones as the campaign's 6D measurements.

Upload (`start_import`, in the request): the route streams the file parts into a staging
directory `<data_dir>/jobs/.incoming-<random>/` under fixed names (never a client's path);
here the parts are checked — joint table parsed against the robot, JSON parts validated,
zips extracted only through robocal's `extract_zip` (unsafe names, encrypted or corrupt
members, bombs and over-large images refuse the whole upload, naming the member; folders and
files that are not images are skipped, with the reasons in the job's payload) — then, in
one transaction, the `camera_import` job is queued, the staging directory becomes the job's
scratch directory `<data_dir>/jobs/<job id>/`, and the campaign records the import. A
refusal raises before anything is stored (the caller removes the staging directory).

The job itself (`execute_import`, in a solver process) is `backend.services.camera_import`.
Read side: `list_images`, the per-image report of the last completed import.
"""

from __future__ import annotations

import re
import shutil
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import TypeAdapter, ValidationError
from sqlalchemy import select
from sqlalchemy.orm import Session

from robocal.io.archive import ExtractedZip, ZipLimits, extract_zip
from robocal.io.csvtable import named_text, read_header_fields
from robocal.measure.camera import (
    Board,
    CameraIntrinsics,
    DetectionStatus,
    read_joint_table,
)
from robocal.measure.camera.campaign import IMAGE_SUFFIXES

from ..core.config import Settings
from ..core.db import utcnow
from ..errors import BadInput, Conflict, NotFound
from ..models import CampaignRow, Instrument, JobRow, JobStatus
from ..schemas.camera import BoardIn, CameraRead, ImageList, ImageRead, ImageUploadOptions, IntrinsicsIn
from ..worker import queue
from .campaigns import writable_campaign
from .robots import load_robot_model
from .uploads import POSE_ID_MAX

#: file parts of an upload -> their fixed names in the staging / scratch directory
FILE_PARTS = {"images": "images.zip", "joints": "joints.csv", "calibration_images": "calibration.zip",
              "intrinsics": "intrinsics.json", "board": "board.json"}
#: parts that may also come as plain form fields (JSON text)
JSON_PARTS = ("intrinsics", "board")
FIELD_PARTS = tuple(ImageUploadOptions.model_fields) + JSON_PARTS
#: extracted folders inside the scratch directory
IMAGES_DIR, CALIBRATION_DIR = "images", "calibration"
#: a zip may unpack to at most this many times the upload limit (zip bombs; the other zip
#: limits — members, ratio per member, names, image pixels — are robocal's `ZipLimits`)
UNZIP_RATIO = 8
JSON_PART_MAX = 64 * 1024
MIN_CALIBRATION_VIEWS = 3
_BOARD: TypeAdapter[BoardIn] = TypeAdapter(BoardIn)
_SUFFIXED = re.compile(r"^(?:q|joint_?)\d+_([a-z]+)$", re.IGNORECASE)


@dataclass(frozen=True)
class ImageUpload:
    """What the route read from the request: file parts written to `staging/FILE_PARTS[part]`
    (part -> the client's file name, for messages only) and the plain form fields."""

    staging: Path
    files: dict[str, str]
    fields: dict[str, str] = field(default_factory=dict)


# --- directories ----------------------------------------------------------------------------
def jobs_dir(settings: Settings) -> Path:
    return (settings.data_dir / "jobs").resolve()


def scratch_dir(settings: Settings, job_id: int) -> Path:
    """The job's scratch directory: derived from its id alone."""
    return jobs_dir(settings) / str(int(job_id))


def new_staging_dir(settings: Settings) -> Path:
    """A fresh, empty directory for an upload in progress (renamed to the job's scratch
    directory once the job exists; removed by the caller on a refusal)."""
    path = jobs_dir(settings) / f".incoming-{uuid.uuid4().hex}"
    path.mkdir(parents=True)
    return path


# --- checks ---------------------------------------------------------------------------------
def _camera_campaign(session: Session, campaign_id: int) -> CampaignRow:
    """An open camera campaign with no image import pending. Raises NotFound / Conflict."""
    campaign = writable_campaign(session, campaign_id, "import images into")
    if campaign.instrument is not Instrument.CAMERA:
        raise Conflict(f"campaign {campaign_id} is a {campaign.instrument.value} campaign: images can only be "
                       f"imported into a camera campaign (create one with instrument 'camera')")
    job_id = (campaign.meta.get("camera_import") or {}).get("job_id")
    if job_id is not None:
        status = session.scalar(select(JobRow.status).where(JobRow.id == job_id))
        if status in (JobStatus.QUEUED, JobStatus.RUNNING):
            raise Conflict(f"campaign {campaign_id}: the image import of job {job_id} is still {status.value}; "
                           f"wait for it to finish (or cancel it) before uploading again")
    return campaign


def check_importable(session: Session, *, campaign_id: int) -> None:
    """`_camera_campaign` as a pre-check before the body is read; ends its read."""
    try:
        _camera_campaign(session, campaign_id)
    finally:
        session.rollback()


def _pydantic_problems(exc: ValidationError) -> str:
    return "; ".join(f"{'.'.join(map(str, e['loc'])) or 'value'}: {e['msg']}"
                     + ("" if isinstance(e.get("input"), (dict, list)) else f", got {e.get('input')!r}")
                     for e in exc.errors())


def _json_part(upload: ImageUpload, name: str) -> str | None:
    """The JSON text of part `name` (a form field or a small file part), or None if absent."""
    if name in upload.files:
        path = upload.staging / FILE_PARTS[name]
        if path.stat().st_size > JSON_PART_MAX:
            raise BadInput(f"{name}: expected a small JSON object, got {path.stat().st_size} bytes")
        data = path.read_bytes()
        try:
            return data.decode("utf-8-sig")
        except UnicodeDecodeError:
            raise BadInput(f"{name}: not UTF-8 text: expected a JSON object") from None
    value = upload.fields.get(name)
    return None if value is None or value.strip() == "" else value


def _board(text: str | None) -> tuple[Board, dict[str, Any]]:
    if text is None:
        raise BadInput('board: missing; expected JSON like {"type": "chessboard", "cols": 9, "rows": 6, '
                       '"square_mm": 40}, {"type": "circle_grid", "cols", "rows", "spacing_mm", "diameter_mm"} or '
                       '{"type": "charuco", "cols", "rows" (squares), "square_mm", "marker_mm", "dictionary"}')
    try:
        spec = _BOARD.validate_json(text)
        return spec.to_robocal(), spec.model_dump()
    except ValidationError as exc:
        raise BadInput(f"board: {_pydantic_problems(exc)}") from None
    except ValueError as exc:
        raise BadInput(f"board: {exc}") from None


def _intrinsics(text: str) -> CameraIntrinsics:
    try:
        return IntrinsicsIn.model_validate_json(text).to_robocal()
    except ValidationError as exc:
        raise BadInput(f"intrinsics: {_pydantic_problems(exc)} (expected fx, fy, cx, cy, k1, k2, p1, p2, k3 "
                       f"in px and width, height)") from None
    except ValueError as exc:
        raise BadInput(f"intrinsics: {exc}") from None


def _extract(upload: ImageUpload, part: str, folder: str, settings: Settings) -> ExtractedZip:
    """Unpack the images of a zip part into the staging directory with robocal's `extract_zip`
    (other members skipped, with a reason); the zip itself is removed afterwards. BadInput,
    naming the member, for anything that is not a safe zip of images."""
    archive = upload.staging / FILE_PARTS[part]
    shown = upload.files[part]
    limits = ZipLimits(max_total_bytes=UNZIP_RATIO * settings.upload_limit_bytes)
    try:
        out = extract_zip(archive, upload.staging / folder, limits=limits, image_suffixes=IMAGE_SUFFIXES,
                          others=False, label=f"the zip {shown!r}")
    except ValueError as exc:
        raise BadInput(f"{part}: {exc}") from None
    archive.unlink()
    if not out.files:
        skipped = "; ".join(f"{name!r}: {why}" for name, why in out.skipped[:3])
        raise BadInput(f"{part}: the zip {shown!r} holds no image files ({', '.join(IMAGE_SUFFIXES)})"
                       + (f"; skipped {skipped}" if skipped else ""))
    return out


def _joint_table(upload: ImageUpload, n_joints: int, joint_unit: str | None) -> tuple[list[str], str]:
    """(image names, joint unit for the record) of the joint table; BadInput naming line/column."""
    if "joints" not in upload.files:
        raise BadInput("joints: missing; expected the joint table as a CSV file part named 'joints' "
                       "(columns image, q1..qN with units in the names, e.g. q1_deg, or joint_unit)")
    shown = upload.files["joints"]
    with open(upload.staging / FILE_PARTS["joints"], "rb") as raw:
        text = named_text(raw, shown)
        try:
            _, header = read_header_fields(text)   # bounded like every CSV line
            text.seek(0)
            names, _ = read_joint_table(text, joint_unit=joint_unit, n_joints=n_joints)
        except UnicodeDecodeError as exc:
            raise BadInput(f"joints: {shown}: not UTF-8 text ({exc.reason}): expected a UTF-8 CSV") from None
        except ValueError as exc:
            raise BadInput(f"joints: {exc}") from None
        finally:
            text.detach()
    suffixes = {m.group(1).lower() for m in (_SUFFIXED.match(h) for h in header) if m}
    if joint_unit is not None and suffixes - {joint_unit}:
        raise BadInput(f"joints: {shown}: the joint columns declare {sorted(suffixes)} in their names but "
                       f"joint_unit is {joint_unit!r}; give one of the two, or make them agree")
    long = [n for n in names if len(n) > POSE_ID_MAX]
    if long:
        raise BadInput(f"joints: {shown}: image name {long[0][:20]!r}… is longer than {POSE_ID_MAX} characters")
    unit = joint_unit or (suffixes.pop() if len(suffixes) == 1 else "per column")
    return [str(n) for n in names], unit


def _prepare(upload: ImageUpload, *, n_joints: int, settings: Settings) -> dict[str, Any]:
    """Check every part and unpack the zips (in the staging directory); the job's payload."""
    for name in FILE_PARTS:
        if name in upload.fields and name not in JSON_PARTS:
            raise BadInput(f"{name}: expected a file part (multipart filename), got a plain form field")
    plain = {k: v for k, v in upload.fields.items() if k not in JSON_PARTS and v != ""}
    try:
        options = ImageUploadOptions(**plain)
    except ValidationError as exc:
        raise BadInput(f"form field(s): {_pydantic_problems(exc)} (expected the parts {list(FILE_PARTS)} "
                       f"and some of the fields {list(FIELD_PARTS)})") from None
    if "images" not in upload.files:
        raise BadInput("images: missing; expected a zip of the campaign's images as a file part named 'images'")
    names, joint_unit = _joint_table(upload, n_joints, options.joint_unit)
    _, board_spec = _board(_json_part(upload, "board"))
    intrinsics_text = _json_part(upload, "intrinsics")
    calibrate = "calibration_images" in upload.files
    if intrinsics_text is None and not calibrate:
        raise BadInput("intrinsics or calibration_images: missing; expected the camera's intrinsics as JSON "
                       "(fx, fy, cx, cy, k1, k2, … px, width, height) or a zip of calibration views of the board")
    if intrinsics_text is not None and calibrate:
        raise BadInput("intrinsics and calibration_images: got both; expected one of them")
    intrinsics = None if intrinsics_text is None else _intrinsics(intrinsics_text).as_dict()
    skipped = {"images": _extract(upload, "images", IMAGES_DIR, settings).skipped}
    if calibrate:
        unpacked = _extract(upload, "calibration_images", CALIBRATION_DIR, settings)
        skipped["calibration_images"] = unpacked.skipped
        views = [p for p in unpacked.files if p.suffix.lower() in IMAGE_SUFFIXES]
        if len(views) < MIN_CALIBRATION_VIEWS:
            raise BadInput(f"calibration_images: {len(views)} image file(s) in "
                           f"{upload.files['calibration_images']!r}; expected at least {MIN_CALIBRATION_VIEWS} "
                           f"views of the board ({', '.join(IMAGE_SUFFIXES)})")
    return {"board": board_spec, "intrinsics": intrinsics, "calibrate": calibrate,
            "distortion_model": options.distortion_model, "joint_unit": options.joint_unit,
            "max_rms_px": options.max_rms_px, "n_listed": len(names),
            "detect_budget_s": settings.camera_detect_budget_s,
            "units": {"length": "mm", "rotation": "matrix", "joint": joint_unit},
            "sources": dict(upload.files), "skipped": {k: [list(s) for s in v] for k, v in skipped.items()}}


# --- upload ---------------------------------------------------------------------------------
def start_import(session: Session, *, settings: Settings, campaign_id: int,
                 upload: ImageUpload) -> tuple[CampaignRow, JobRow]:
    """Check the upload, then queue its `camera_import` job, move the staging directory to
    the job's scratch directory and record the import on the campaign, in one transaction.

    Raises:
        NotFound, Conflict (not a camera campaign, closed, an import pending),
        BadInput (a missing or invalid part, named).
    """
    try:
        campaign = _camera_campaign(session, campaign_id)
        n_joints = load_robot_model(session, campaign.robot_id).n_joints
    finally:
        session.rollback()  # no transaction stays open while the zips are unpacked
    payload = _prepare(upload, n_joints=n_joints, settings=settings)
    scratch: Path | None = None
    try:
        campaign = _camera_campaign(session, campaign_id)
        job = queue.enqueue(session, kind="camera_import", payload={}, max_attempts=settings.max_attempts)
        scratch = scratch_dir(settings, job.id)
        if scratch.exists():  # left by a job id of an earlier database: not this job's
            shutil.rmtree(scratch)
        upload.staging.rename(scratch)
        job.payload = {"campaign_id": campaign_id, "scratch": str(scratch), **payload}
        campaign.meta = {**campaign.meta, "camera_import": {
            "job_id": job.id, "sources": dict(upload.files), "uploaded_at": utcnow().isoformat()}}
        session.commit()
    except BaseException:
        session.rollback()
        if scratch is not None and scratch.exists():
            shutil.rmtree(scratch, ignore_errors=True)
        raise
    session.refresh(campaign)
    session.refresh(job)
    return campaign, job


# --- reading the report ---------------------------------------------------------------------
def _zero_counts() -> dict[str, int]:
    return {"total": 0, **{s.value: 0 for s in DetectionStatus}, "unlisted": 0}


def list_images(session: Session, *, campaign_id: int) -> ImageList:
    """Per-image status of the campaign's last completed import, and its camera."""
    campaign = session.get(CampaignRow, campaign_id)
    if campaign is None:
        raise NotFound(f"campaign {campaign_id} not found")
    if campaign.instrument is not Instrument.CAMERA:
        raise Conflict(f"campaign {campaign_id} is a {campaign.instrument.value} campaign: it has no images")
    meta = campaign.meta or {}
    camera = meta.get("camera")
    return ImageList(items=[ImageRead(**row) for row in meta.get("images", [])],
                     counts=meta.get("image_counts") or _zero_counts(),
                     camera=None if camera is None else CameraRead(**camera),
                     job_id=(meta.get("camera_import") or {}).get("job_id"))
