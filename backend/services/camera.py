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

Job (`execute_import`, in a solver process): calibrate the intrinsics first when calibration
views were uploaded (per-view status and reprojection error), import the campaign with
progress per image, then replace the campaign's camera rows (the ok images of its previous
import) by the new ones, and store the per-image report in `campaign.meta["images"]`
and the camera in `campaign.meta["camera"]`, in one transaction guarded by the job still
running, the campaign open and this job being its latest import. Nothing is closed. The
scratch directory is removed at the end, whatever happened.
"""

from __future__ import annotations

import math
import re
import shutil
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import TypeAdapter, ValidationError
from sqlalchemy import delete, func, insert, select, update
from sqlalchemy.orm import Session

from robocal.io.archive import ExtractedZip, ZipLimits, extract_zip
from robocal.io.csvtable import read_header_fields
from robocal.measure.camera import (Board, CameraIntrinsics, DetectionStatus, calibrate_intrinsics, import_campaign,
                                    read_image, read_joint_table)
from robocal.measure.camera.campaign import IMAGE_SUFFIXES
from robocal.measure.checks import check_campaign

from ..core.config import Settings
from ..core.db import utcnow
from ..errors import BadInput, Conflict, NotFound
from ..models import CampaignRow, CampaignStatus, Instrument, JobRow, JobStatus, MeasurementRow
from ..schemas.camera import BoardIn, CameraRead, ImageList, ImageRead, ImageUploadOptions, IntrinsicsIn
from ..worker import queue
from ..worker.tasks import JobContext
from .campaigns import lock_open_campaign, writable_campaign
from .robots import load_robot_model
from .uploads import POSE_ID_MAX, _NamedText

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
_BOARD = TypeAdapter(BoardIn)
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
                       '"square_mm": 40} or {"type": "circle_grid", "cols", "rows", "spacing_mm", "diameter_mm"}')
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
        text = _NamedText(raw, encoding="utf-8-sig", newline="")
        text._display = shown  # type: ignore[attr-defined]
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


# --- the job --------------------------------------------------------------------------------
class _ProgressBoard:
    """The board, reporting progress each time `import_campaign` looks for it in an image
    (readable images of the right size; the others are reported by robocal without a look)."""

    def __init__(self, board: Board, report, n: int) -> None:  # noqa: ANN001
        self._board, self._report, self._n, self._k = board, report, max(n, 1), 0

    def detect(self, image: np.ndarray):  # noqa: ANN201
        self._report(self._k, self._n)
        self._k += 1
        return self._board.detect(image)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._board, name)

    def __repr__(self) -> str:
        return repr(self._board)


def _row(name: str, status: DetectionStatus | str, reason: str = "", rms: float | None = None) -> dict[str, Any]:
    value = status.value if isinstance(status, DetectionStatus) else status
    return {"file": name, "status": value, "reason": reason,
            "reprojection_rms_px": None if rms is None or not math.isfinite(rms) else float(rms)}


def _finite(values: dict[str, float]) -> dict[str, float | None]:
    return {k: (float(v) if math.isfinite(v) else None) for k, v in values.items()}


def _calibrate(folder: Path, board: Board, model: str, ctx: JobContext, span: float
               ) -> tuple[CameraIntrinsics, dict[str, Any]]:
    """Zhang calibration from every image file under `folder`; per-view status and RMS."""
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    rows: list[dict[str, Any]] = []
    points, used, size = [], [], None
    for k, path in enumerate(files):
        name = path.relative_to(folder).as_posix()
        ctx.progress(span * k / len(files), f"calibration view {k + 1} of {len(files)}: {name}")
        try:
            image = read_image(path)
        except ValueError as exc:
            rows.append(_row(name, DetectionStatus.UNREADABLE, str(exc)))
            continue
        shape = (image.shape[1], image.shape[0])
        if size is not None and shape != size:
            rows.append(_row(name, DetectionStatus.UNREADABLE, f"image {name!r} is {shape[0]} x {shape[1]} px, "
                                                               f"the first calibration view {size[0]} x {size[1]}"))
            continue
        size = shape
        det = board.detect(image)
        if not det.found:
            rows.append(_row(name, det.status, det.reason))
            continue
        used.append(len(rows))
        rows.append(_row(name, DetectionStatus.OK))
        points.append(det.image_points)
    if len(points) < MIN_CALIBRATION_VIEWS:
        why = "; ".join(f"{r['file']}: {r['reason']}" for r in rows if r["status"] != "ok")[:400]
        raise BadInput(f"calibration_images: the board was found in {len(points)} of {len(files)} views, "
                       f"at least {MIN_CALIBRATION_VIEWS} are needed ({why})")
    ctx.progress(span, f"calibrating the camera from {len(points)} views")
    try:
        cal = calibrate_intrinsics(board.object_points(), points, size, model=model)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise BadInput(f"calibration_images: calibration failed: {exc}") from None
    for i, rms in zip(used, cal.per_image_rms_px):
        rows[i]["reprojection_rms_px"] = float(rms)
    return cal.intrinsics, {"model": model, "rms_px": float(cal.rms_px), "n_images": len(files),
                            "n_used": len(points), "std": _finite(cal.std), "images": rows}


def _no_usable_image(counts: dict[str, int], items: list[dict[str, Any]]) -> BadInput:
    shown = ", ".join(f"{k} {v}" for k, v in counts.items() if v and k not in ("total", "ok"))
    why = "; ".join(f"{r['file']}: {r['reason']}" for r in items if r["status"] != "ok")[:600]
    return BadInput(f"no usable image among the {counts['total']} listed ({shown}): {why}")


def execute_import(ctx: JobContext) -> None:
    """Job body of kind `camera_import` (see the module docstring)."""
    p = ctx.payload
    campaign_id, scratch = int(p["campaign_id"]), Path(p["scratch"])
    try:
        if not (scratch / IMAGES_DIR).is_dir():
            raise Conflict(f"job {ctx.job_id}: its scratch directory with the uploaded images is gone; "
                           f"upload the images again")
        ctx.progress(0.0, "loading the campaign")
        with ctx.session_factory() as session:
            campaign = session.get(CampaignRow, campaign_id)
            if campaign is None:
                raise NotFound(f"campaign {campaign_id} does not exist")
            _check_current(campaign, ctx.job_id)  # fail fast; checked again where it is stored
            robot = load_robot_model(session, campaign.robot_id)
        board = _board_from_spec(p["board"])
        cal_span = 0.3 if p["calibrate"] else 0.0
        if p["calibrate"]:
            intrinsics, calibration = _calibrate(scratch / CALIBRATION_DIR, board, p["distortion_model"], ctx, cal_span)
        else:
            intrinsics, calibration = CameraIntrinsics(**_intrinsics_args(p["intrinsics"])), None
        span = 0.95 - cal_span

        def report(k: int, n: int) -> None:
            ctx.progress(cal_span + span * k / n, f"looking for the board in image {k + 1} of {n}")

        result = import_campaign(scratch / IMAGES_DIR, _ProgressBoard(board, report, int(p["n_listed"])), intrinsics,
                                 joints=scratch / FILE_PARTS["joints"], joint_unit=p["joint_unit"],
                                 n_joints=robot.n_joints, max_rms_px=float(p["max_rms_px"]))
        items = [_row(r["image"], r["status"], r["reason"], r["rms_px"]) for r in result.report()]
        items += [_row(n, "unlisted", "in the archive but not listed in the joint table") for n in result.unlisted]
        counts = result.counts()
        if not result.ok:
            raise _no_usable_image(counts, items)
        data = result.measurements()
        try:
            check_campaign(robot, data)
        except ValueError as exc:
            raise BadInput(f"joints: {exc}") from None
        camera = {**intrinsics.as_dict(), "unit": "px", "source": "calibrated" if calibration else "given",
                  "calibration": calibration}
        ctx.progress(0.97, f"storing {data.n_poses} camera poses")
        _store(ctx, campaign_id, data, items=items, counts=counts, camera=camera, units=p["units"])
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _board_from_spec(spec: dict[str, Any]) -> Board:
    return _BOARD.validate_python(spec).to_robocal()


def _intrinsics_args(d: dict[str, Any]) -> dict[str, Any]:
    return {"fx": d["fx"], "fy": d["fy"], "cx": d["cx"], "cy": d["cy"], "width": d["width"], "height": d["height"],
            "dist": tuple(d[k] for k in ("k1", "k2", "p1", "p2", "k3"))}


def _check_current(campaign: CampaignRow, job_id: int) -> None:
    """Conflict unless the campaign is open and `job_id` is its latest image import."""
    latest = (campaign.meta.get("camera_import") or {}).get("job_id")
    if latest != job_id:
        raise Conflict(f"campaign {campaign.id}: a later upload (job {latest}) replaced this import; "
                       f"nothing of job {job_id} was stored")
    if campaign.status is not CampaignStatus.OPEN:
        raise Conflict(f"campaign {campaign.id} was closed before the import of job {job_id} finished: "
                       f"nothing was stored")


def _store(ctx: JobContext, campaign_id: int, data, *, items: list[dict[str, Any]],  # noqa: ANN001
           counts: dict[str, int], camera: dict[str, Any], units: dict[str, str]) -> None:
    """Replace the campaign's camera rows (the ok images of its previous import) by `data`,
    with the report, in one transaction; only while this job runs and is the campaign's
    latest import, and the campaign is open."""
    M, table = MeasurementRow, CampaignRow.__table__
    running = ctx.owns_job()  # this attempt still owns the job (running, under its lease)
    with ctx.session_factory() as session:
        try:
            lock_open_campaign(session, campaign_id)   # first: a concurrent upload waits (else: refused below)
            campaign = session.scalars(select(CampaignRow).where(CampaignRow.id == campaign_id)).one_or_none()
            if campaign is None:
                raise NotFound(f"campaign {campaign_id} does not exist")
            _check_current(campaign, ctx.job_id)
            meta = dict(campaign.meta or {})
            previous = [r["file"] for r in meta.get("images", []) if r.get("status") == "ok"]
            ids = [str(i) for i in data.ids]
            where_others = [M.campaign_id == campaign_id]
            if previous:
                where_others.append(M.pose_id.not_in(previous))
            others = set(session.scalars(select(M.pose_id).where(*where_others)))
            if others and not campaign.has_orientation:
                raise BadInput(f"campaign {campaign_id} holds position-only poses from a CSV upload; camera poses "
                               f"carry orientation: import the images into a campaign of their own")
            clash = [i for i in ids if i in others]
            if clash:
                raise BadInput(f"campaign {campaign_id}: pose id(s) {clash[:5]} of the images are already stored by "
                               f"a CSV upload; pose ids must be unique in a campaign")
            if previous:
                session.execute(delete(M).where(M.campaign_id == campaign_id, M.pose_id.in_(previous)))
            last = session.scalar(select(func.max(M.seq)).where(M.campaign_id == campaign_id))
            start = 0 if last is None else last + 1
            n = data.n_poses
            q, pos, rot = data.q.tolist(), data.position.tolist(), data.rotation.reshape(n, 9).tolist()
            rows = [{"campaign_id": campaign_id, "seq": start + k, "pose_id": ids[k], "q": q[k], "x": pos[k][0],
                     "y": pos[k][1], "z": pos[k][2], "rotation": rot[k], "weight": None, "cycle": None,
                     "target": None} for k in range(n)]
            session.execute(insert(M.__table__), rows)
            meta["camera_import"] = {**meta["camera_import"], "imported_at": utcnow().isoformat(), "stored": n}
            # the PnP noise robocal declares (identify reads it from a MeasurementSet's meta)
            noise = {k: data.meta[k] for k in ("position_sigma_mm", "rotation_sigma_rad") if k in data.meta}
            meta.update(images=items, image_counts=counts, camera=camera, pose_noise=noise)
            done = session.execute(
                update(table).where(table.c.id == campaign_id, table.c.status == CampaignStatus.OPEN, running)
                .values(n_poses=select(func.count()).where(M.campaign_id == campaign_id).scalar_subquery(),
                        has_orientation=True, units=dict(units), meta=meta))
            if done.rowcount != 1:
                raise Conflict(f"job {ctx.job_id} is no longer running under this attempt (recovered or "
                               f"cancelled) or campaign {campaign_id} was closed: nothing was stored")
            session.commit()
        except BaseException:
            session.rollback()
            raise
