"""The `camera_import` job: calibrate (when views were uploaded), measure the camera's pose
in the board frame in every image (robocal's `import_campaign`), and store the ok images as
the campaign's 6D measurements.

In a solver process: calibrate the intrinsics first when calibration views were uploaded
(robocal's `detect_folder` + `calibrate_detections`, the loop of `calibrate_folder`: per-view
status, points and reprojection error; ChArUco partial views with their corner ids), import
the campaign with progress per image (each image's board search within the payload's
`detect_budget_s`, from `Settings.camera_detect_budget_s` at upload),
then replace the campaign's camera rows (the ok images of its previous import) by the new
ones, and store the per-image report in `campaign.meta["images"]` and the camera in
`campaign.meta["camera"]`, in one transaction guarded by this attempt still owning the job,
the campaign open and this job being its latest import. Nothing is closed. The scratch
directory (laid out by `backend.services.camera` at upload) is removed at the end,
whatever happened.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import TypeAdapter
from sqlalchemy import delete, func, insert, select, update

from robocal.measure.camera import DETECT_BUDGET_S, Board, CameraIntrinsics, DetectionStatus, import_campaign
from robocal.measure.camera.calibration import calibrate_detections, detect_folder
from robocal.measure.checks import check_campaign
from robocal.measure.sets import MeasurementSet

from ..core.db import rowcount, table_of, utcnow
from ..errors import BadInput, Conflict, NotFound
from ..models import CampaignRow, CampaignStatus, MeasurementRow
from ..schemas.camera import BoardIn
from ..worker.tasks import JobContext
from .camera import CALIBRATION_DIR, FILE_PARTS, IMAGES_DIR, MIN_CALIBRATION_VIEWS
from .campaigns import edge_noise, lock_open_campaign
from .robots import load_robot_model

_BOARD: TypeAdapter[BoardIn] = TypeAdapter(BoardIn)


def _row(name: str, status: DetectionStatus | str, reason: str = "", rms: float | None = None,
         n_points: int | None = None) -> dict[str, Any]:
    value = status.value if isinstance(status, DetectionStatus) else status
    return {"file": name, "status": value, "reason": reason,
            "reprojection_rms_px": None if rms is None or not math.isfinite(rms) else float(rms),
            "n_points": n_points}


def _finite(values: dict[str, float]) -> dict[str, float | None]:
    return {k: (float(v) if math.isfinite(v) else None) for k, v in values.items()}


def _calibrate(folder: Path, board: Board, model: str, budget_s: float, ctx: JobContext, span: float
               ) -> tuple[CameraIntrinsics, dict[str, Any]]:
    """Zhang calibration (robocal's `calibrate_folder` loop) from every image file under
    `folder`: per-view status, points and RMS; progress per view (a cancel raises there)."""

    def report(k: int, n: int, name: str) -> None:
        ctx.progress(span * k / n, f"calibration view {k + 1} of {n}: {name}")

    try:
        size, detections = detect_folder(folder, board, budget_s=budget_s, progress=report, recursive=True,
                                         skip_unreadable=True)
    except ValueError as exc:     # no readable view: the message names the scratch folder, not shown
        raise BadInput(f"calibration_images: {str(exc).replace(repr(str(folder)), 'the zip')}") from None
    ok = [d for d in detections.values() if d.found]
    if len(ok) < MIN_CALIBRATION_VIEWS:
        why = "; ".join(f"{name}: {d.reason}" for name, d in detections.items() if not d.found)[:400]
        raise BadInput(f"calibration_images: the board was found in {len(ok)} of {len(detections)} views, "
                       f"at least {MIN_CALIBRATION_VIEWS} are needed ({why})")
    ctx.progress(span, f"calibrating the camera from {len(ok)} views")
    try:
        result = calibrate_detections(detections, board, size, model=model, label="calibration_images")
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise BadInput(f"calibration_images: calibration failed: {exc}") from None
    cal = result.calibration
    rows = [_row(s.name, s.status, s.reason, s.rms_px, s.n_points if s.status is DetectionStatus.OK else None)
            for s in result.images]
    return cal.intrinsics, {"model": model, "rms_px": float(cal.rms_px), "n_images": len(rows),
                            "n_used": len(cal.per_image_rms_px), "std": _finite(cal.std), "images": rows,
                            "board_points": len(board.object_points())}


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
        budget_s = float(p.get("detect_budget_s", DETECT_BUDGET_S))   # jobs queued before the setting: the default
        cal_span = 0.3 if p["calibrate"] else 0.0
        if p["calibrate"]:
            intrinsics, calibration = _calibrate(scratch / CALIBRATION_DIR, board, p["distortion_model"], budget_s,
                                                 ctx, cal_span)
        else:
            intrinsics, calibration = CameraIntrinsics(**_intrinsics_args(p["intrinsics"])), None
        span = 0.95 - cal_span

        def report(k: int, n: int, name: str) -> None:
            ctx.progress(cal_span + span * k / max(n, 1), f"looking for the board in image {k + 1} of {n}: {name}")

        result = import_campaign(scratch / IMAGES_DIR, board, intrinsics, joints=scratch / FILE_PARTS["joints"],
                                 joint_unit=p["joint_unit"], n_joints=robot.n_joints,
                                 max_rms_px=float(p["max_rms_px"]), budget_s=budget_s, progress=report)
        items = [_row(r["image"], r["status"], r["reason"], r["rms_px"], r["points"] if r["status"] == "ok" else None)
                 for r in result.report()]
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


def _store(ctx: JobContext, campaign_id: int, data: MeasurementSet, *, items: list[dict[str, Any]],
           counts: dict[str, int], camera: dict[str, Any], units: dict[str, str]) -> None:
    """Replace the campaign's camera rows (the ok images of its previous import) by `data`,
    with the report, in one transaction; only while this job runs and is the campaign's
    latest import, and the campaign is open."""
    M, table = MeasurementRow, table_of(CampaignRow)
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
            assert data.rotation is not None, "camera poses carry their orientation"
            q, pos, rot = data.q.tolist(), data.position.tolist(), data.rotation.reshape(n, 9).tolist()
            rows = [{"campaign_id": campaign_id, "seq": start + k, "pose_id": ids[k], "q": q[k], "x": pos[k][0],
                     "y": pos[k][1], "z": pos[k][2], "rotation": rot[k], "weight": None, "cycle": None,
                     "target": None} for k in range(n)]
            session.execute(insert(table_of(M)), rows)
            meta["camera_import"] = {**meta["camera_import"], "imported_at": utcnow().isoformat(), "stored": n}
            # the PnP noise robocal declares (identify reads it from a MeasurementSet's meta)
            noise = edge_noise({k: data.meta[k] for k in ("position_sigma_mm", "rotation_sigma_rad") if k in data.meta})
            meta.update(images=items, image_counts=counts, camera=camera, pose_noise=noise)
            done = session.execute(
                update(table).where(table.c.id == campaign_id, table.c.status == CampaignStatus.OPEN, running)
                .values(n_poses=select(func.count()).where(M.campaign_id == campaign_id).scalar_subquery(),
                        has_orientation=True, units=dict(units), meta=meta))
            if rowcount(done) != 1:
                raise Conflict(f"job {ctx.job_id} is no longer running under this attempt (recovered or "
                               f"cancelled) or campaign {campaign_id} was closed: nothing was stored")
            session.commit()
        except BaseException:
            session.rollback()
            raise
