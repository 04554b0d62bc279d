"""The campaign page's forms in Debian's Chromium, against a real `robocal serve`.

1. Start a run: the validation drop-down lists only campaigns of the campaign's robot (its
   lineage), never another robot's with the same joint count; the API refuses such a run
   (422 naming both robots) and stores nothing.
2. CSV upload: the preview (the server's reading) states the detected layout and, for the
   tracker-grid file, that position = x_t + x_dif — and its first row is x_t + x_dif of the
   file; the delimiter it names is the server's; after the upload the page states the layout
   again; the page's Plotly scatter (a deferred bundle) is drawn.
3. Camera campaign: the image form uploads a small rendered campaign (board images, one without
   the board, one corrupt file, their joint table, the camera's intrinsics), follows the
   import job and shows each image's status as `GET /api/campaigns/{id}/images` reports it.
4. The Plotly bundle over HTTP: gzip, `Cache-Control: … immutable`, a versioned URL.
"""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path

import httpx
import numpy as np
import pytest
from numpy.testing import assert_allclose

from robocal.io.datasets import bundled_dataset_path

from .conftest import Workbench
from .test_dashboard import check, wait_for_job

UR5_CSV = bundled_dataset_path("ur5_grid_1000")
GRID_FORMULA = "position = x_t + x_dif"


def grid_head(n_poses: int) -> bytes:
    """The header and the first `n_poses` rows of the shipped UR5 tracker grid."""
    lines = UR5_CSV.read_bytes().splitlines(keepends=True)
    return b"".join(lines[:n_poses + 1])


def new_campaign(c: httpx.Client, robot_id: int, name: str, instrument: str = "laser_tracker") -> int:
    return check(c.post("/api/campaigns", json={"name": name, "robot_id": robot_id, "instrument": instrument}),
                 201)["id"]


def upload(c: httpx.Client, campaign_id: int, content: bytes) -> None:
    check(c.post(f"/api/campaigns/{campaign_id}/measurements", files={"file": ("grid.csv", content, "text/csv")}),
          201)


def open_campaign(page, bench: Workbench, campaign_id: int) -> None:
    page.goto(f"{bench.url}/campaigns/{campaign_id}")
    page.wait_for_selector("body[data-ready='1']", state="attached", timeout=60_000)


# --- 1. validation campaigns of the robot only ------------------------------------------------

def test_validation_choices_are_the_robots_own_and_the_api_refuses_another_robots(workbench, page) -> None:
    with workbench.api() as c:
        ur5 = check(c.post("/api/robots", json={"builtin": "ur5", "name": "UR5 forms"}), 201)
        rs = check(c.post("/api/robots", json={"builtin": "rs010n", "name": "RS010N forms"}), 201)
        ident = new_campaign(c, ur5["id"], "UR5 identify")
        valid = new_campaign(c, ur5["id"], "UR5 validate")
        other = new_campaign(c, rs["id"], "RS010N poses")          # 6 joints too: same shape, another robot
        empty = new_campaign(c, ur5["id"], "UR5 empty")             # no poses: not offered either
        for cid, rows in ((ident, 60), (valid, 30), (other, 30)):
            upload(c, cid, grid_head(rows))
        runs_before = check(c.get("/api/runs"), 200)["count"]

    open_campaign(page, workbench, ident)
    page.wait_for_selector("#run-form[data-ready='1']", state="attached")
    offered = page.eval_on_selector_all("#run-validation-select option", "os => os.map(o => [o.value, o.textContent])")
    assert [v for v, _ in offered] == [str(valid)], offered
    assert "UR5 validate" in offered[0][1]
    assert str(other) not in {v for v, _ in offered} and str(empty) not in {v for v, _ in offered}

    # the API, asked directly (a script, or an old page): refused, naming both robots, nothing stored
    with workbench.api() as c:
        r = c.post("/api/runs", json={"robot_id": ur5["id"], "campaign_id": ident, "validation_campaign_id": other,
                                      "scheme": "full"})
        assert r.status_code == 422, r.text
        detail = r.json()["detail"]
        assert f"#{rs['id']} RS010N forms" in detail and f"#{ur5['id']} UR5 forms" in detail, detail
        assert check(c.get("/api/runs"), 200)["count"] == runs_before
        assert check(c.get(f"/api/robots/{ur5['id']}"), 200)["locked"] is False


# --- 2. what the upload read ------------------------------------------------------------------

def test_preview_and_upload_state_the_layout_and_the_grid_formula(workbench, page) -> None:
    with workbench.api() as c:
        ur5 = check(c.post("/api/robots", json={"builtin": "ur5", "name": "UR5 preview"}), 201)
        cid = new_campaign(c, ur5["id"], "UR5 grid preview")
    open_campaign(page, workbench, cid)
    page.set_input_files("#upload-file", str(UR5_CSV))
    page.wait_for_selector("#upload-preview-table")
    layout = page.inner_text("#upload-preview-layout")
    assert layout.startswith("Layout: tracker-grid layout (recognised from the header)"), layout
    assert GRID_FORMULA in layout, layout
    summary = page.inner_text("#upload-preview-summary")
    assert "1000 pose(s)" in summary and "split on comma" in summary, summary
    # one statement about the delimiter, the server's: no other warning in the panel
    assert len(re.findall(r"delimiter|split on", page.inner_text("#upload-preview"), re.IGNORECASE)) == 1

    # the preview's first row is x_t + x_dif of the file's first row (what the formula says)
    first = next(csv.DictReader(io.StringIO(UR5_CSV.read_text())))
    expected = [float(first[f"{a}_t"]) + float(first[f"{a}_dif"]) for a in "xyz"]
    cells = page.eval_on_selector_all("#upload-preview-table tbody tr:first-child td",
                                      "tds => tds.map(t => t.textContent)")
    header = page.eval_on_selector_all("#upload-preview-table thead th", "ths => ths.map(t => t.textContent)")
    shown = [float(cells[header.index(f"{a} (mm)")]) for a in "xyz"]
    assert_allclose(shown, expected, rtol=0, atol=5e-4)   # the table rounds to 3 decimals
    assert abs(shown[0] - float(first["x_t"])) > 1.0      # and it is not the file's x_t

    page.click("#upload-submit")
    page.wait_for_selector("#upload-success")
    done = page.inner_text("#upload-success")
    assert "Added 1000 pose(s)" in done and "tracker-grid layout" in done and GRID_FORMULA in done, done
    # the scatter is a Plotly graph: the deferred bundle arrived and RC.plot drew it
    page.wait_for_function("() => { const el = document.getElementById('plot-points3d');"
                           " return el && Array.isArray(el.data) && el.data[0].x.length === 1000; }", timeout=60_000)


# --- 3. camera campaign -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def camera_files(tmp_path_factory) -> dict[str, Path]:
    """4 rendered board images seen by a virtual RS010N's flange camera, one image without the
    board, one corrupt file; their joint table (deg) and the camera's intrinsics JSON."""
    pytest.importorskip("cv2", reason="the camera form's test renders images with OpenCV (robocal[camera])")
    from robocal.experiments import camera as experiment
    from robocal.geometry import invert_transform, make_transform
    from robocal.kinematics import forward_kinematics
    from robocal.measure.camera import CameraIntrinsics, Renderer, write_campaign

    cam = CameraIntrinsics(fx=700.0, fy=700.0, cx=324.3, cy=237.1, width=640, height=480,
                           dist=(-0.2, 0.08, 0.0, 0.0, 0.0))
    board = experiment.BOARD
    root = tmp_path_factory.mktemp("camera-form")
    rng = np.random.default_rng(7)
    truth = experiment.true_robot(rng)
    renderer = Renderer(cam, board, supersample=2, blur_px=1.0)
    q_all, _ = experiment.reach(experiment.view_poses(rng, 30))
    keep, images = [], []
    for k, T in enumerate(forward_kinematics(truth, q_all)):
        image = renderer.render(invert_transform(T), noise=1.0, rng=rng)
        if board.detect(image).found:
            keep.append(k)
            images.append(image)
        if len(keep) == 4:
            break
    assert len(keep) == 4
    away = make_transform(np.eye(3), np.array([5000.0, 0.0, 800.0]))   # the board out of view
    images += [renderer.render(away, noise=1.0, rng=0), b"\x89PNG\r\n\x1a\n not really a PNG"]
    names = [f"pose_{k}.png" for k in range(4)] + ["no_board.png", "corrupt.png"]
    folder = root / "campaign"
    joints = write_campaign(folder, names, images, np.concatenate([q_all[keep], q_all[-2:]]))
    import zipfile

    zip_path = root / "images.zip"
    with zipfile.ZipFile(zip_path, "w") as zf:
        for n in names:
            zf.write(folder / n, n)
    intrinsics = root / "intrinsics.json"
    intrinsics.write_text(json.dumps(cam.as_dict()))
    return {"images": zip_path, "joints": joints, "intrinsics": intrinsics}


def test_camera_form_imports_images_and_shows_each_status(workbench, page, camera_files) -> None:
    with workbench.api() as c:
        rs = check(c.post("/api/robots", json={"builtin": "rs010n", "name": "RS010N camera"}), 201)
        cid = new_campaign(c, rs["id"], "flange camera (form)", instrument="camera")
        tracker = new_campaign(c, rs["id"], "tracker, no images")
    # a tracker campaign has no camera panel
    open_campaign(page, workbench, tracker)
    assert page.is_hidden("#camera-panel")

    open_campaign(page, workbench, cid)
    assert page.is_visible("#camera-form")
    page.wait_for_selector("#camera-images-box .state.empty")
    page.set_input_files("#camera-images", str(camera_files["images"]))
    page.set_input_files("#camera-joints", str(camera_files["joints"]))
    page.set_input_files("#camera-intrinsics", str(camera_files["intrinsics"]))
    assert page.input_value("#camera-board-type") == "chessboard"   # 9 x 6 inner corners, 40 mm: the defaults
    assert (page.input_value("#camera-board-cols"), page.input_value("#camera-board-rows"),
            page.input_value("#camera-board-square_mm")) == ("9", "6", "40")
    assert page.is_hidden("#camera-board-marker_mm")
    page.select_option("#camera-board-type", "charuco")
    assert page.is_visible("#camera-board-marker_mm")              # the fields follow the board type
    page.select_option("#camera-board-type", "chessboard")
    page.click("#camera-submit")
    page.wait_for_selector("#camera-job-progress")
    page.wait_for_function("() => { const b = document.getElementById('camera-job-progress');"
                           " return b && ['succeeded', 'failed', 'cancelled'].includes(b.dataset.status); }",
                           timeout=120_000)
    assert page.get_attribute("#camera-job-progress", "data-status") == "succeeded", page.inner_text("#camera-job-box")
    page.wait_for_selector("#camera-images-table")

    with workbench.api() as c:
        report = check(c.get(f"/api/campaigns/{cid}/images"), 200)
        assert wait_for_job(workbench, report["job_id"])["status"] == "succeeded"
        campaign = check(c.get(f"/api/campaigns/{cid}"), 200)
    statuses = {i["file"]: i["status"] for i in report["items"]}
    assert [statuses[f"pose_{k}.png"] for k in range(4)] == ["ok"] * 4, statuses
    assert statuses["no_board.png"] != "ok" and statuses["corrupt.png"] == "unreadable file", statuses
    assert campaign["n_poses"] == 4

    rows = page.eval_on_selector_all("#camera-images-table tbody tr",
                                     "trs => trs.map(tr => Array.from(tr.cells).map(td => td.textContent.trim()))")
    assert {r[0]: r[1] for r in rows} == statuses
    for item, row in zip(report["items"], rows, strict=True):
        if item["status"] == "ok":
            assert row[3] == f"{item['reprojection_rms_px']:.3f}", (row, item)   # the page shows 3 decimals
        else:
            assert item["reason"] and row[4] == item["reason"], (row, item)
    counts = page.inner_text("#camera-counts")
    assert f"4 of {report['counts']['total']} measured a pose" in counts, counts
    assert "Camera (given): 640 × 480 px, fx 700.00" in page.inner_text("#camera-intrinsics-read")
    # the campaign head and the point table follow the import
    page.wait_for_function("() => /4$/.test(document.getElementById('campaign-poses').textContent)")
    page.wait_for_function("() => /of 4$/.test(document.getElementById('points-range').textContent)")


# --- 4. the Plotly bundle over HTTP -----------------------------------------------------------

def test_plotly_is_served_gzip_with_a_long_cache_under_its_version(workbench) -> None:
    html = httpx.get(f"{workbench.url}/campaigns/1", timeout=30).text
    src = re.search(r'<script id="plotly-js" defer src="([^"]+)"></script>', html)
    assert src and re.fullmatch(r"/static/vendor/plotly-[0-9][\w.+-]*\.min\.js", src.group(1)), html[-800:]
    with httpx.stream("GET", workbench.url + src.group(1), headers={"Accept-Encoding": "gzip"}, timeout=60) as r:
        raw = b"".join(r.iter_raw())
        assert r.status_code == 200
        assert r.headers["content-encoding"] == "gzip"
        assert r.headers["cache-control"] == "public, max-age=31536000, immutable"
    import gzip

    body = gzip.decompress(raw)
    assert len(raw) < 0.35 * len(body), (len(raw), len(body))   # 1.47 MB on the wire for 4.8 MB
    assert body.startswith(b"/**\n* plotly.js v")
