"""Camera campaigns API: image uploads (zip + joint table + intrinsics or calibration views),
the `camera_import` job on real OpenCV detections of rendered images, the per-image report,
an identification run on the result, and every refusal leaving the database as it was.

Images are rendered by robocal's `Renderer` from a virtual RS010N (the camera experiment's
true robot, board and view poses) with a 640 x 480 flange camera."""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from numpy.testing import assert_allclose, assert_array_equal

from robocal.experiments import camera as experiment
from robocal.geometry import invert_transform, make_transform
from robocal.kinematics import forward_kinematics
from robocal.measure.camera import DETECT_BUDGET_S, CameraIntrinsics, Charuco, Renderer, import_campaign, write_campaign
from robocal_workbench.backend.errors import Conflict
from robocal_workbench.backend.main import create_app
from robocal_workbench.backend.models import JobRow, JobStatus
from robocal_workbench.backend.services.camera_import import execute_import
from robocal_workbench.backend.services.campaigns import load_measurements
from robocal_workbench.backend.worker import queue
from robocal_workbench.backend.worker.tasks import JobContext
from tests.backend.conftest import make_settings, stored_state, wait_for_job

CAMERA = CameraIntrinsics(fx=700.0, fy=700.0, cx=324.3, cy=237.1, width=640, height=480,
                          dist=(-0.2, 0.08, 0.0, 0.0, 0.0))
BOARD = experiment.BOARD  # 9 x 6 inner corners, 40 mm squares
BOARD_JSON = json.dumps({"type": "chessboard", "cols": BOARD.cols, "rows": BOARD.rows, "square_mm": BOARD.square})
INTRINSICS_JSON = json.dumps(CAMERA.as_dict())
CORRUPT = b"\x89PNG\r\n\x1a\n not really a PNG"
N_BOARD = 10


@dataclass(frozen=True)
class Files:
    folder: Path            # the images (and joints.csv) as written
    zip_path: Path          # the images zip (no joint table inside)
    joints_path: Path
    names: list[str]
    calibration_zip: bytes

    @property
    def zip_bytes(self) -> bytes:
        return self.zip_path.read_bytes()

    @property
    def joints(self) -> bytes:
        return self.joints_path.read_bytes()


def _zip(paths: list[Path], root: Path) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for p in paths:
            zf.write(p, p.relative_to(root).as_posix())
    return buf.getvalue()


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Files:
    """10 board images from the true robot's poses, one without the board, one corrupt file,
    their joint table (deg), and 6 calibration views (plus one corrupt one)."""
    root = tmp_path_factory.mktemp("camera")
    rng = np.random.default_rng(7)
    truth = experiment.true_robot(rng)
    renderer = Renderer(CAMERA, BOARD, supersample=4, blur_px=1.0)
    q_all, _ = experiment.reach(experiment.view_poses(rng, 60))
    keep, images = [], []
    for k, T in enumerate(forward_kinematics(truth, q_all)):   # views that show the whole board
        image = renderer.render(invert_transform(T), noise=1.0, rng=rng)
        if BOARD.detect(image).found:
            keep.append(k)
            images.append(image)
        if len(keep) == N_BOARD:
            break
    assert len(keep) == N_BOARD
    q = np.concatenate([q_all[keep], q_all[-2:]])
    away = make_transform(np.eye(3), np.array([5000.0, 0.0, 800.0]))   # the board far out of view
    # own noise seed: on ~1 in 10 pure-noise images OpenCV's corner census sees 9 corners, and
    # robocal reports 'too few points' rather than 'not found'
    images += [renderer.render(away, noise=1.0, rng=0), CORRUPT]
    names = [f"pose_{k:03d}.png" for k in range(N_BOARD)] + ["no_board.png", "corrupt.png"]
    folder = root / "campaign"
    joints = write_campaign(folder, names, images, q)
    zip_path = root / "images.zip"
    zip_path.write_bytes(_zip([folder / n for n in names], folder))

    cal = root / "calibration"
    T_board_base = invert_transform(experiment._board_in_base())
    views = [renderer.render(invert_transform(T_board_base @ T), noise=1.0, rng=rng)
             for T in experiment.view_poses(rng, 6, aim_offset_mm=60.0, cone_deg=40.0)]
    cal_names = [f"view_{k}.png" for k in range(len(views))] + ["broken.png"]
    write_campaign(cal, cal_names, views + [CORRUPT], np.zeros((len(cal_names), 6)))
    return Files(folder, zip_path, joints, names, _zip([cal / n for n in cal_names], cal))


# --- helpers -----------------------------------------------------------------------------
state = stored_state


def new_campaign(client, instrument: str = "camera", robot_id: int | None = None) -> tuple[int, int]:
    if robot_id is None:
        robot_id = client.post("/api/robots", json={"builtin": "rs010n"}).json()["id"]
    r = client.post("/api/campaigns", json={"name": "flange camera", "robot_id": robot_id, "instrument": instrument})
    assert r.status_code == 201, r.text
    return robot_id, r.json()["id"]


def post_images(client, campaign_id: int, files: Files | None = None, *, parts: dict | None = None,
                fields: dict | None = None, drop: tuple[str, ...] = ()):
    body = {} if files is None else {"images": ("campaign.zip", files.zip_bytes, "application/zip"),
                                     "joints": ("joints.csv", files.joints, "text/csv")}
    body.update(parts or {})
    data = {"intrinsics": INTRINSICS_JSON, "board": BOARD_JSON}
    data.update(fields or {})
    for name in drop:
        body.pop(name, None)
        data.pop(name, None)
    return client.post(f"/api/campaigns/{campaign_id}/images", files=body,
                       data={k: v for k, v in data.items() if v is not None})


def stored(client, campaign_id: int):
    with client.app.state.session_factory() as s:
        return load_measurements(s, campaign_id)


def assert_same_poses(got, ref) -> None:
    assert_array_equal(got.ids, ref.ids)
    assert_allclose(got.q, ref.q, rtol=0, atol=1e-12)
    assert_allclose(got.position, ref.position, rtol=0, atol=1e-9)
    assert_allclose(got.rotation, ref.rotation, rtol=0, atol=1e-9)


# --- end to end ------------------------------------------------------------------------------
def test_import_report_poses_and_full_run(worker_client, files):
    c = worker_client
    rid, cid = new_campaign(c)
    empty = c.get(f"/api/campaigns/{cid}/images").json()
    assert empty["items"] == [] and empty["camera"] is None and empty["counts"]["total"] == 0

    r = post_images(c, cid, files)
    assert r.status_code == 202, r.text
    body = r.json()
    assert body["job"]["kind"] == "camera_import" and body["campaign"]["id"] == cid
    assert body["campaign"]["meta"]["camera_import"]["job_id"] == body["job"]["id"]
    job = wait_for_job(c, body["job"]["id"])
    assert job["status"] == "succeeded", job
    assert job["progress"] == 1.0
    scratch = c.app.state.settings.data_dir / "jobs" / str(job["id"])
    assert not scratch.exists()

    report = c.get(f"/api/campaigns/{cid}/images").json()
    by_file = {row["file"]: row for row in report["items"]}
    assert list(by_file) == files.names
    for name in files.names[:N_BOARD]:
        assert by_file[name]["status"] == "ok" and by_file[name]["reason"] == ""
        assert 0 < by_file[name]["reprojection_rms_px"] < 0.5
    assert by_file["no_board.png"]["status"] == "not found"
    assert "chessboard" in by_file["no_board.png"]["reason"] and by_file["no_board.png"]["reprojection_rms_px"] is None
    assert by_file["corrupt.png"]["status"] == "unreadable file"
    assert "corrupt.png" in by_file["corrupt.png"]["reason"] and "decode" in by_file["corrupt.png"]["reason"]
    counts = report["counts"]
    assert (counts["total"], counts["ok"], counts["not found"], counts["unreadable file"], counts["unlisted"]) \
        == (N_BOARD + 2, N_BOARD, 1, 1, 0)
    assert report["camera"]["source"] == "given" and report["camera"]["calibration"] is None
    assert {k: report["camera"][k] for k in CAMERA.as_dict()} == CAMERA.as_dict()

    campaign = c.get(f"/api/campaigns/{cid}").json()
    assert (campaign["status"], campaign["n_poses"], campaign["has_orientation"]) == ("open", N_BOARD, True)
    assert 0 < campaign["meta"]["pose_noise"]["position_sigma_mm"] < 1
    # the stored poses are robocal's own import of the same files
    ref = import_campaign(files.zip_path, BOARD, CAMERA, joints=files.joints_path, n_joints=6).measurements()
    got = stored(c, cid)
    assert got.n_poses == N_BOARD
    assert_same_poses(got, ref)

    # a full identification on the camera campaign (the board is the world, the camera the TCP)
    r = c.post("/api/runs", json={"robot_id": rid, "campaign_id": cid, "scheme": "full",
                                  "split": {"fraction": 0.8, "seed": 0}})
    assert r.status_code == 202, r.text
    run_job = wait_for_job(c, r.json()["job"]["id"], timeout=120)
    assert run_job["status"] == "succeeded", run_job
    result = c.get(f"/api/runs/{r.json()['run']['id']}").json()["result"]
    assert result["validation"]["n_poses"] == 2 and result["fit"]["rms_mm"] < 2.0
    assert result["validation"]["after"]["rms"] < result["validation"]["before"]["rms"]

    # uploading again replaces the campaign's camera rows instead of adding to them
    r = post_images(c, cid, files)
    assert r.status_code == 202, r.text
    assert wait_for_job(c, r.json()["job"]["id"])["status"] == "succeeded"
    assert c.get(f"/api/campaigns/{cid}").json()["n_poses"] == N_BOARD
    assert_same_poses(stored(c, cid), ref)
    assert c.get(f"/api/campaigns/{cid}/images").json()["job_id"] == r.json()["job"]["id"]


def run_here(client, job_id: int) -> list[tuple[float, str]]:
    """Claim and execute the camera_import job in this process, as the pool would; the progress reports."""
    factory = client.app.state.session_factory
    claimed = queue.claim(factory, "test")
    assert claimed is not None and claimed.id == job_id
    reports: list[tuple[float, str]] = []
    ctx = JobContext(job_id=job_id, kind=claimed.kind, payload=claimed.payload, session_factory=factory,
                     report=lambda f, m: reports.append((f, m)) and False, lease=claimed.lease)
    try:
        execute_import(ctx)
    except Exception as exc:
        queue.finish(factory, job_id, JobStatus.FAILED, lease=claimed.lease, message="failed", error=str(exc))
        raise
    queue.finish(factory, job_id, JobStatus.SUCCEEDED, lease=claimed.lease, message="done")
    return reports


def test_calibration_views_give_the_intrinsics(client, files):
    c = client
    _, cid = new_campaign(c)
    views = ("views.zip", files.calibration_zip, "application/zip")
    r = post_images(c, cid, files, parts={"calibration_images": views}, fields={"intrinsics": None})
    assert r.status_code == 202, r.text
    job_id = r.json()["job"]["id"]
    reports = run_here(c, job_id)
    assert not (c.app.state.settings.data_dir / "jobs" / str(job_id)).exists()
    # progress per calibration view and per image, never backwards
    fractions, messages = zip(*reports, strict=True)
    assert list(fractions) == sorted(fractions) and fractions[-1] < 1.0
    assert sum("calibration view" in m for m in messages) == 7
    assert sum("looking for the board in image" in m for m in messages) == N_BOARD + 1   # not the corrupt one
    assert f"image 1 of {N_BOARD + 2}" in " ".join(messages)

    report = c.get(f"/api/campaigns/{cid}/images").json()
    camera = report["camera"]
    assert camera["source"] == "calibrated" and (camera["width"], camera["height"]) == (640, 480)
    cal = camera["calibration"]
    assert (cal["n_images"], cal["n_used"], cal["model"]) == (7, 6, "k1k2")
    views = {row["file"]: row for row in cal["images"]}
    assert views["broken.png"]["status"] == "unreadable file" and views["broken.png"]["reprojection_rms_px"] is None
    assert all(0 < views[f"view_{k}.png"]["reprojection_rms_px"] < 0.5 for k in range(6))
    assert abs(camera["fx"] / CAMERA.fx - 1) < 0.02 and abs(camera["k1"] - CAMERA.k1) < 0.05
    # the poses are those robocal measures with the calibrated camera
    est = CameraIntrinsics(camera["fx"], camera["fy"], camera["cx"], camera["cy"], camera["width"],
                           camera["height"], tuple(camera[k] for k in ("k1", "k2", "p1", "p2", "k3")))
    ref = import_campaign(files.zip_path, BOARD, est, joints=files.joints_path, n_joints=6).measurements()
    assert report["counts"]["ok"] == ref.n_poses == c.get(f"/api/campaigns/{cid}").json()["n_poses"]
    assert_same_poses(stored(c, cid), ref)


def test_a_job_stores_nothing_once_its_campaign_is_closed(client, files):
    c = client
    _, cid = new_campaign(c)
    r = post_images(c, cid, files)
    assert r.status_code == 202, r.text
    assert c.post(f"/api/campaigns/{cid}/close").status_code == 200
    before = state(c)[0][2]
    with pytest.raises(Conflict, match="closed"):
        run_here(c, r.json()["job"]["id"])
    assert state(c)[0][2] == before and c.get(f"/api/campaigns/{cid}").json()["n_poses"] == 0
    assert not (c.app.state.settings.data_dir / "jobs" / str(r.json()["job"]["id"])).exists()


# --- refusals --------------------------------------------------------------------------------
def _evil_zip(files: Files) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("pose_000.png", (files.folder / "pose_000.png").read_bytes())
        zf.writestr("../evil.png", CORRUPT)
    return buf.getvalue()


def test_refusals_change_nothing(client, files):
    c = client
    rid, cid = new_campaign(c)
    _, tracker = new_campaign(c, "laser_tracker", robot_id=rid)
    data_dir = c.app.state.settings.data_dir
    before = state(c)

    def refused(code: int, campaign_id: int, *words: str, **kw) -> None:
        r = post_images(c, campaign_id, files, **kw)
        assert r.status_code == code, r.text
        detail = r.json()["detail"]
        for w in words:
            assert w in detail, (w, detail)
        assert state(c) == before

    refused(409, tracker, "laser_tracker")
    refused(404, 999)
    refused(422, cid, "joints", "missing", drop=("joints",))
    refused(422, cid, "images", "missing", drop=("images",))
    refused(422, cid, "board", "missing", drop=("board",))
    refused(422, cid, "intrinsics or calibration_images", drop=("intrinsics",))
    refused(422, cid, "intrinsics", "fx", fields={"intrinsics": json.dumps({**CAMERA.as_dict(), "fx": -1})})
    refused(422, cid, "board", "180", fields={"board": json.dumps({"type": "chessboard", "cols": 8, "rows": 6,
                                                                   "square_mm": 40})})
    refused(422, cid, "joint_unit", fields={"joint_unit": "rad"})                 # the columns say _deg
    refused(422, cid, "joints", "6 joint columns", parts={"joints": ("j.csv", b"image,q1_deg,q2_deg\na.png,1,2\n")})
    refused(422, cid, "images", "campaign.zip", parts={"images": ("campaign.zip", b"not a zip", "application/zip")})
    refused(422, cid, "images", "../evil.png", parts={"images": ("campaign.zip", _evil_zip(files), "application/zip")})
    assert not list(data_dir.rglob("evil.png")) and not (data_dir / "evil.png").exists()
    refused(422, cid, "unexpected file part", parts={"extra": ("x.bin", b"x")})
    r = c.post(f"/api/campaigns/{cid}/images", json={})
    assert r.status_code == 422 and "multipart" in r.json()["detail"]
    assert c.get(f"/api/campaigns/{tracker}/images").status_code == 409

    # an accepted upload (no worker: its job stays queued) blocks a second one
    r = post_images(c, cid, files)
    assert r.status_code == 202, r.text
    job_id = r.json()["job"]["id"]
    scratch = data_dir / "jobs" / str(job_id)
    assert (scratch / "images" / "pose_000.png").is_file() and (scratch / "joints.csv").is_file()
    assert not (scratch / "images.zip").exists()
    assert r.json()["job"]["status"] == "queued" and r.json()["campaign"]["n_poses"] == 0
    before = state(c)
    refused(409, cid, "still queued")
    c.post(f"/api/jobs/{job_id}/cancel")
    # a closed camera campaign takes no images
    assert c.post(f"/api/campaigns/{cid}/close").status_code == 200
    before = state(c)
    refused(409, cid, "closed")


def test_oversize_upload_is_413(tmp_path, files):
    with TestClient(create_app(make_settings(tmp_path, upload_limit_mb=0.02))) as c:
        _, cid = new_campaign(c)
        before = state(c)
        part = files.zip_bytes[:100_000]   # over the limit, under limit + form-field slack: stopped mid-stream
        r = post_images(c, cid, files, parts={"images": ("campaign.zip", part, "application/zip")})
        assert r.status_code == 413, r.text
        assert "limit" in r.json()["detail"]
        assert state(c) == before
        r = post_images(c, cid, files)      # 1.4 MB: the declared size alone is over the limit
        assert r.status_code == 413, r.text
        assert state(c) == before


# --- ChArUco boards: partial views -----------------------------------------------------------
CHARUCO = Charuco(12, 9, 40.0, 30.0)   # 88 inner corners; corner 0 where BOARD's is, so the true robot sees it
CHARUCO_SPEC = {"type": "charuco", "cols": 12, "rows": 9, "square_mm": 40.0, "marker_mm": 30.0}
N_CHARUCO = 8


@dataclass(frozen=True)
class CharucoFiles:
    zip_path: Path
    joints_path: Path
    names: list[str]
    calibration_zip: bytes
    n_points: dict[str, int]     # corners robocal finds in each campaign image


@pytest.fixture(scope="module")
def charuco_files(tmp_path_factory) -> CharucoFiles:
    """8 campaign images and 6 calibration views of a 12 x 9-square ChArUco board larger than
    the 640 x 480 camera's view: most views see it in part (cut by the image border)."""
    root = tmp_path_factory.mktemp("charuco")
    rng = np.random.default_rng(7)
    truth = experiment.true_robot(rng)
    renderer = Renderer(CAMERA, CHARUCO, supersample=4, blur_px=1.0)
    q_all, _ = experiment.reach(experiment.view_poses(rng, 30))
    q, images, n_points = [], [], {}
    for qk, T in zip(q_all, forward_kinematics(truth, q_all), strict=True):
        image = renderer.render(invert_transform(T), noise=1.0, rng=rng)
        det = CHARUCO.detect(image)
        if det.found:
            n_points[f"pose_{len(q):03d}.png"] = det.n_points
            q.append(qk)
            images.append(image)
        if len(q) == N_CHARUCO:
            break
    assert len(q) == N_CHARUCO
    assert sum(n < CHARUCO.n_points for n in n_points.values()) >= N_CHARUCO // 2   # partial views among them
    folder = root / "campaign"
    joints = write_campaign(folder, list(n_points), images, np.stack(q))
    zip_path = root / "images.zip"
    zip_path.write_bytes(_zip([folder / n for n in n_points], folder))
    cal = root / "calibration"
    T_board_base = invert_transform(experiment._board_in_base())
    views = [renderer.render(invert_transform(T_board_base @ T), noise=1.0, rng=rng)
             for T in experiment.view_poses(rng, 6, aim_offset_mm=60.0, cone_deg=40.0)]
    cal_names = [f"view_{k}.png" for k in range(len(views))]
    write_campaign(cal, cal_names, views, np.zeros((len(views), 6)))
    return CharucoFiles(zip_path, joints, list(n_points), _zip([cal / n for n in cal_names], cal), n_points)


def test_charuco_partial_views_calibrate_and_measure_poses(client, charuco_files):
    """Calibration views and campaign images of a ChArUco board seen in part: the job
    calibrates from the corner subsets (σ of the intrinsics reported), measures a pose in
    every image (fewer points than the board has) and stores them: robocal's own import."""
    c, f = client, charuco_files
    _, cid = new_campaign(c)
    parts = {"images": ("campaign.zip", f.zip_path.read_bytes(), "application/zip"),
             "joints": ("joints.csv", f.joints_path.read_bytes(), "text/csv"),
             "calibration_images": ("views.zip", f.calibration_zip, "application/zip")}
    r = post_images(c, cid, parts=parts, fields={"intrinsics": None, "board": json.dumps(CHARUCO_SPEC)})
    assert r.status_code == 202, r.text
    job_id = r.json()["job"]["id"]
    with c.app.state.session_factory() as s:
        payload = s.get(JobRow, job_id).payload
    assert payload["board"] == {**CHARUCO_SPEC, "dictionary": "DICT_5X5_100", "margin_mm": None}
    assert payload["detect_budget_s"] == c.app.state.settings.camera_detect_budget_s == DETECT_BUDGET_S
    reports = run_here(c, job_id)
    messages = [m for _, m in reports]
    assert sum("calibration view" in m for m in messages) == 6
    assert sum("looking for the board in image" in m for m in messages) == N_CHARUCO

    report = c.get(f"/api/campaigns/{cid}/images").json()
    cal = report["camera"]["calibration"]
    assert (cal["n_images"], cal["n_used"], cal["board_points"]) == (6, 6, CHARUCO.n_points)
    assert all(0 < v["n_points"] <= CHARUCO.n_points and 0 < v["reprojection_rms_px"] < 0.5 for v in cal["images"])
    assert any(v["n_points"] < CHARUCO.n_points for v in cal["images"])
    assert set(cal["std"]) >= {"fx", "fy", "cx", "cy", "k1", "k2"}
    assert all(0 < cal["std"][k] < 5 for k in ("fx", "fy", "cx", "cy"))   # px: a few views, sub-pixel corners
    camera = report["camera"]
    assert abs(camera["fx"] / CAMERA.fx - 1) < 0.02 and abs(camera["k1"] - CAMERA.k1) < 0.05

    rows = {row["file"]: row for row in report["items"]}
    assert list(rows) == f.names and report["counts"]["ok"] == N_CHARUCO
    assert {n: rows[n]["n_points"] for n in f.names} == f.n_points
    assert all(rows[n]["status"] == "ok" and 0 < rows[n]["reprojection_rms_px"] < 0.5 for n in f.names)
    assert c.get(f"/api/campaigns/{cid}").json()["n_poses"] == N_CHARUCO
    est = CameraIntrinsics(camera["fx"], camera["fy"], camera["cx"], camera["cy"], camera["width"],
                           camera["height"], tuple(camera[k] for k in ("k1", "k2", "p1", "p2", "k3")))
    ref = import_campaign(f.zip_path, CHARUCO, est, joints=f.joints_path, n_joints=6).measurements()
    assert_same_poses(stored(c, cid), ref)


@pytest.mark.parametrize(("change", "words"), [
    ({"marker_mm": 40.0}, ("board", "marker_mm", "square_mm")),
    ({"marker_mm": 45.0}, ("board", "marker_mm", "square_mm")),
    ({"dictionary": "DICT_9X9_1"}, ("board", "dictionary", "DICT_9X9_1", "DICT_5X5_100")),
    ({"dictionary": "5x5 100; drop"}, ("board", "dictionary", "pattern")),
    ({"cols": 2}, ("board", "cols", "greater than or equal to 3")),
    ({"rows": 101}, ("board", "rows", "less than or equal to 100")),
    ({"square_mm": 0}, ("board", "square_mm", "greater than 0")),
    ({"cols": 20, "rows": 20}, ("board", "200 markers", "DICT_5X5_100 has 100")),
    ({"size": "12x9"}, ("board", "size", "Extra inputs")),
])
def test_bad_charuco_boards_are_refused_by_field(client, files, change, words):
    _, cid = new_campaign(client)
    before = state(client)
    r = post_images(client, cid, files, fields={"board": json.dumps({**CHARUCO_SPEC, **change})})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    for w in words:
        assert w in detail, (w, detail)
    assert state(client) == before
