"""Camera model, boards, synthetic images and intrinsic calibration, checked against known truth."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from robocal.geometry import invert_transform
from robocal.measure.camera import (
    CameraIntrinsics,
    Chessboard,
    CircleGrid,
    Renderer,
    calibrate_intrinsics,
    look_at,
    project_board,
    reprojection_rms,
)
from robocal.measure.camera.board import BLACK, WHITE, DetectionStatus
from robocal.measure.camera.render import BACKGROUND

# a wide lens at VGA: strong barrel distortion, off-centre principal point
VGA = CameraIntrinsics(fx=700.0, fy=702.0, cx=322.4, cy=236.7, width=640, height=480, dist=(-0.25, 0.12, 0, 0, 0))
BOARD = Chessboard(cols=9, rows=6, square=30.0)


def _view(rng: np.random.Generator, board, distance=(450.0, 650.0), tilt_deg=(10.0, 40.0), aim_mm=30.0):
    """T_cam_board of a tilted view of the board centre (camera above the printed face)."""
    x0, x1, y0, y1 = board.extent()
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    r, tilt, phi = rng.uniform(*distance), np.radians(rng.uniform(*tilt_deg)), rng.uniform(0, 2 * np.pi)
    eye = centre + r * np.array([np.sin(tilt) * np.cos(phi), np.sin(tilt) * np.sin(phi), -np.cos(tilt)])
    target = centre + np.r_[rng.uniform(-aim_mm, aim_mm, 2), 0.0]
    return invert_transform(look_at(eye, target, np.array([0.0, -1.0, 0.0]), rng.uniform(-0.4, 0.4)))


def _truth(cam: CameraIntrinsics, board, T_cam_board: np.ndarray) -> np.ndarray:
    return project_board(cam, T_cam_board[None], board.object_points())[0]


@pytest.fixture(scope="module")
def vga_renderer() -> Renderer:
    return Renderer(VGA, BOARD, supersample=6, blur_px=1.0)


# --- camera model -----------------------------------------------------------------------------

def test_intrinsics_validation():
    with pytest.raises(ValueError, match="expected fx > 0"):
        CameraIntrinsics(fx=0.0, fy=1.0, cx=0, cy=0, width=10, height=10)
    with pytest.raises(ValueError, match="image size"):
        CameraIntrinsics(fx=1.0, fy=1.0, cx=0, cy=0, width=10.5, height=10)
    with pytest.raises(ValueError, match=r"only \(k1, k2, p1, p2, k3\) are supported"):
        CameraIntrinsics.from_opencv(np.eye(3), [0, 0, 0, 0, 0, 0.1], (10, 10))
    with pytest.raises(ValueError, match="3x3 camera matrix"):
        CameraIntrinsics.from_opencv(np.eye(4), [0] * 5, (10, 10))
    cam = CameraIntrinsics.from_opencv(VGA.matrix, VGA.dist_coeffs, VGA.image_size)
    assert cam == VGA and cam.k1 == -0.25 and cam.k2 == 0.12


def test_undistortion_inverts_projection_to_1e9_px():
    """`normalized` (50 undistortPoints iterations) is the inverse of `project` across the
    whole image, corners included, where OpenCV's default 5 iterations leave ~1e-3 px."""
    u, v = np.meshgrid(np.linspace(-0.5, 639.5, 33), np.linspace(-0.5, 479.5, 25))
    uv = np.stack([u, v], axis=-1)
    xy = VGA.normalized(uv)
    back = VGA.project(np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1))
    np.testing.assert_allclose(back, uv, atol=1e-9)


# --- boards -------------------------------------------------------------------------------

def test_board_geometry():
    p = BOARD.object_points()
    assert p.shape == (54, 3)
    np.testing.assert_allclose(p[[0, 1, 9, 53]], [[0, 0, 0], [30, 0, 0], [0, 30, 0], [240, 150, 0]])
    assert BOARD.extent() == (-60.0, 300.0, -60.0, 210.0)
    # the square diagonally before corner 0 is black, its neighbours white, the margin white
    refl = BOARD.reflectance(np.array([-15.0, 15.0, -15.0, -45.0, -1e3]), np.array([-15.0, -15.0, 15.0, -45.0, 0.0]))
    np.testing.assert_allclose(refl[:4], [BLACK, WHITE, WHITE, WHITE])
    assert np.isnan(refl[4])
    grid = CircleGrid(cols=4, rows=5, spacing=20.0, diameter=12.0)
    np.testing.assert_allclose(grid.object_points()[[0, 1, 4, 5]], [[0, 0, 0], [40, 0, 0], [20, 20, 0], [60, 20, 0]])
    np.testing.assert_allclose(grid.reflectance(np.array([20.0, 25.9, 10.0]), np.array([20.0, 20.0, 10.0])),
                               [BLACK, BLACK, WHITE])
    with pytest.raises(ValueError, match="dot diameter < spacing"):
        CircleGrid(4, 5, 10.0, 10.0)
    with pytest.raises(ValueError, match=r"7x5 chessboard .* looks the same turned by 180°"):
        Chessboard(7, 5, 10.0)
    with pytest.raises(ValueError, match="cols, rows >= 2"):
        Chessboard(1, 4, 10.0)
    with pytest.raises(ValueError, match="square > 0"):
        Chessboard(4, 5, 0.0)


# --- rendering ----------------------------------------------------------------------------

def test_subpixel_rays_match_exact_undistortion(vga_renderer):
    """Bilinear blends of exact corner rays stay within 5e-4 px of the exact ray: the blend's
    error is ~h²/8·|∂²x/∂u²| for h = 1 px, ~1e-4 px for this lens in the image corners."""
    rng = np.random.default_rng(0)
    pixels = rng.integers(0, VGA.width * VGA.height, 4000)
    rays = vga_renderer.subpixel_rays(pixels)                                        # (K, s², 2)
    off = vga_renderer._offsets[(pixels * 7919) % len(vga_renderer._offsets)]         # (K, 2, s²)
    v, u = np.divmod(pixels, VGA.width)
    uv = np.stack([u[:, None] - 0.5 + off[:, 0], v[:, None] - 0.5 + off[:, 1]], axis=-1)
    exact = VGA.normalized(uv)
    assert np.abs(rays - exact).max() * VGA.fx < 5e-4
    # the jittered samples fill every stratum of the pixel exactly once
    s = vga_renderer.supersample
    strata = np.floor(off * s).astype(int)
    assert all(len({tuple(c) for c in strata[k].T}) == s * s for k in range(20))


@pytest.mark.parametrize("board", [BOARD, CircleGrid(cols=4, rows=7, spacing=25.0, diameter=15.0)],
                         ids=["chess", "circles"])
def test_edge_pixel_shortcut_equals_full_supersampling(board):
    """Only pixels near an edge are supersampled; the image equals brute-force supersampling
    of every pixel (to float32 rounding), for straight edges and for dot arcs alike."""
    cam = CameraIntrinsics(fx=220.0, fy=220.0, cx=80.3, cy=59.6, width=160, height=120, dist=(-0.2, 0.05, 0, 0, 0))
    r = Renderer(cam, board, supersample=4)
    T = _view(np.random.default_rng(3), board, distance=(500.0, 500.0), tilt_deg=(30.0, 30.0))
    fast = r.reflectance(T)
    H_board_ray = np.linalg.inv(np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]))
    brute = r._lookup(H_board_ray, r.subpixel_rays(np.arange(cam.width * cam.height))).mean(axis=1)
    np.testing.assert_allclose(fast.ravel(), brute, atol=1e-6)
    # the view holds dark print, white paper and background, and edge pixels in between
    for level in (BLACK, WHITE, BACKGROUND):
        assert np.isclose(fast, level, atol=1e-6).mean() > 0.01
    assert (~np.isclose(fast[..., None], [BLACK, WHITE, BACKGROUND], atol=1e-6).any(axis=-1)).mean() > 0.01


def test_render_is_fast_at_1280x960():
    """Per image only a homography and a checker lookup: well under a second at 1280 × 960
    (~0.1–0.3 s measured on 2 cores; the bound leaves 3× for a loaded machine)."""
    cam = CameraIntrinsics(fx=1400.0, fy=1400.0, cx=648.5, cy=474.2, width=1280, height=960,
                           dist=(-0.22, 0.09, 0, 0, 0))
    board = Chessboard(9, 6, 40.0)
    r = Renderer(cam, board, supersample=6, blur_px=1.0)
    T = _view(np.random.default_rng(1), board, distance=(800.0, 800.0))
    times = []
    for k in range(3):
        t = time.perf_counter()
        img = r.render(T, rng=k)
        times.append(time.perf_counter() - t)
    assert img.shape == (960, 1280) and img.dtype == np.uint8
    assert min(times) < 1.0, times


def test_render_noise_and_levels(vga_renderer):
    T = _view(np.random.default_rng(2), BOARD)
    clean = vga_renderer.render(T, noise=0.0).astype(float)
    noisy = vga_renderer.render(T, noise=2.0, rng=5).astype(float)
    # σ = 2 counts plus rounding (variance 1/12 per image, ~doubled in the difference of two)
    assert np.std(noisy - clean) == pytest.approx(np.sqrt(4.0 + 1 / 12), rel=0.03)
    # the background (most of the frame's border) is at BACKGROUND·255
    assert np.median(clean[0]) == pytest.approx(round(BACKGROUND * 255), abs=1)


# --- detection ----------------------------------------------------------------------------

@pytest.mark.parametrize("roll", [0.0, np.pi], ids=["upright", "turned-180"])
def test_chessboard_detection_order_and_accuracy(vga_renderer, roll):
    """Corners come back in the printed order even for a board turned by 180° (OpenCV may
    return either order), within 0.06 px RMS of the true projections (measured 0.02–0.04 px:
    cornerSubPix on a 1 px PSF, 6 × 6 jittered supersampling, σ = 1 count)."""
    rng = np.random.default_rng(7)
    T = _view(rng, BOARD, distance=(550.0, 550.0), tilt_deg=(25.0, 25.0))
    spin = np.eye(4)
    spin[:2, :2] = [[np.cos(roll), -np.sin(roll)], [np.sin(roll), np.cos(roll)]]
    T = spin @ T                                        # turn the camera about its axis
    image = vga_renderer.render(T, rng=rng)
    det = BOARD.detect(image)
    assert det.status is DetectionStatus.OK
    truth = _truth(VGA, BOARD, T)
    err = det.image_points - truth
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.06
    # whichever order OpenCV picked here, the reorder step reads the colours: handed the
    # reversed corners it restores the printed order, handed the right order it keeps it
    np.testing.assert_array_equal(BOARD.oriented(image, truth[::-1].copy()), truth)
    np.testing.assert_array_equal(BOARD.oriented(image, truth.copy()), truth)


def test_circle_grid_detection_accuracy():
    grid = CircleGrid(cols=4, rows=7, spacing=25.0, diameter=15.0)
    r = Renderer(VGA, grid, supersample=6, blur_px=1.0)
    T = _view(np.random.default_rng(4), grid, distance=(500.0, 500.0), tilt_deg=(20.0, 20.0))
    det = grid.detect(r.render(T, rng=0))
    assert det.status is DetectionStatus.OK
    err = det.image_points - _truth(VGA, grid, T)
    # dot centres are biased by perspective (an ellipse's centre is not the projected centre),
    # ~r²·tilt/distance² ≈ 0.01 px here; the fit noise is similar
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.06


def test_detection_statuses(vga_renderer):
    blank = np.full((480, 640), 90, np.uint8)
    assert BOARD.detect(blank).status is DetectionStatus.NOT_FOUND
    # board centre at the image edge: part of it is visible
    T = _view(np.random.default_rng(0), BOARD, distance=(500.0, 500.0), tilt_deg=(0.0, 0.0), aim_mm=0.0)
    T = T.copy()
    T[0, 3] += 200.0
    det = BOARD.detect(vga_renderer.render(T, rng=0))
    assert det.status is DetectionStatus.TOO_FEW_POINTS
    n = int(det.reason.split()[1])
    assert 9 <= n < 54
    with pytest.raises(ValueError, match="8-bit image"):
        BOARD.detect(blank.astype(float))


def test_time_budget_decides_the_full_resolution_search(monkeypatch):
    """Above 1024 px the classic detector first runs on the halved image; the full image only
    when its predicted time fits the budget (the reason says when it was skipped). Up to 1024
    px the image itself is searched whatever the budget: OpenCV's own call, never a skip."""
    calls = []
    real = cv2.findChessboardCorners

    def spy(image: np.ndarray, *args: object, **kwargs: object) -> object:
        calls.append(image.shape)
        return real(image, *args, **kwargs)

    monkeypatch.setattr(cv2, "findChessboardCorners", spy)
    blank = np.full((1536, 2048), 90, np.uint8)
    det = BOARD.detect(blank, budget_s=0.0)
    assert calls == [(768, 1024)] and det.status is DetectionStatus.NOT_FOUND
    assert det.reason.startswith("no 9x6 chessboard found; the full-resolution classic search was skipped (predicted")
    calls.clear()
    det = BOARD.detect(blank, budget_s=60.0)
    assert calls == [(768, 1024), (1536, 2048)] and det.reason == "no 9x6 chessboard found"
    calls.clear()
    BOARD.detect(np.full((480, 640), 90, np.uint8), budget_s=0.0)
    assert calls == [(480, 640)]


# --- intrinsic calibration ----------------------------------------------------------------

@pytest.fixture(scope="module")
def calibration_views(vga_renderer):
    rng = np.random.default_rng(11)
    points, poses = [], []
    while len(points) < 12:
        T = _view(rng, BOARD)
        det = BOARD.detect(vga_renderer.render(T, rng=rng))
        if det.found:
            points.append(det.image_points)
            poses.append(T)
    return points, np.stack(poses)


def test_calibration_recovers_intrinsics(calibration_views):
    points, poses = calibration_views
    cal = calibrate_intrinsics(BOARD.object_points(), points, VGA.image_size, model="k1k2")
    est = cal.intrinsics
    # the issue asks 0.5 %; 12 views at VGA give ~0.05 %. OpenCV's σ is the sharper yardstick:
    # its estimate must lie within 4σ of the truth (σ computed from the same residuals)
    for name in ("fx", "fy"):
        rel = abs(getattr(est, name) / getattr(VGA, name) - 1)
        assert rel < 0.005
        assert abs(getattr(est, name) - getattr(VGA, name)) < 4 * cal.std[name] + 0.05
    assert np.hypot(est.cx - VGA.cx, est.cy - VGA.cy) < 1.0
    assert est.k1 < 0 and est.k1 == pytest.approx(VGA.k1, rel=0.02)
    assert est.k2 > 0 and est.k2 == pytest.approx(VGA.k2, rel=0.15)
    assert est.dist[2:] == (0.0, 0.0, 0.0)               # tangential and k3 held at zero
    # per-image reprojection error: one per view, all small, consistent with the total
    assert cal.per_image_rms_px.shape == (12,)
    assert cal.per_image_rms_px.max() < 0.1
    assert np.sqrt(np.mean(cal.per_image_rms_px**2)) == pytest.approx(cal.rms_px, rel=1e-4)
    np.testing.assert_allclose(reprojection_rms(est, cal.T_cam_board, BOARD.object_points(), points),
                               cal.per_image_rms_px, rtol=1e-9)
    # the per-view poses are the board poses, within a fraction of a mm at 450–650 mm
    assert np.abs(cal.T_cam_board[:, :3, 3] - poses[:, :3, 3]).max() < 0.5
    assert list(cal.worst_images(cal.per_image_rms_px.max() - 1e-12)) == [int(np.argmax(cal.per_image_rms_px))]


def test_calibration_models_and_errors(calibration_views):
    points, _ = calibration_views
    one = calibrate_intrinsics(BOARD.object_points(), points, VGA.image_size, model="k1")
    two = calibrate_intrinsics(BOARD.object_points(), points, VGA.image_size, model="k1k2")
    assert one.intrinsics.k2 == 0.0
    # Tsai's single radial term (seed 001) cannot follow this lens: k1 absorbs part of k2·r⁴
    # (measured −0.236 against −0.25) and the residual grows (nested models)
    assert abs(one.intrinsics.k1 / VGA.k1 - 1) > 0.03 > abs(two.intrinsics.k1 / VGA.k1 - 1)
    assert one.rms_px > two.rms_px
    with pytest.raises(ValueError, match="unknown distortion model 'fisheye'"):
        calibrate_intrinsics(BOARD.object_points(), points, VGA.image_size, model="fisheye")
    with pytest.raises(ValueError, match="at least 3 views"):
        calibrate_intrinsics(BOARD.object_points(), points[:2], VGA.image_size)
    with pytest.raises(ValueError, match=r"view 1: expected image points with shape \(54, 2\)"):
        calibrate_intrinsics(BOARD.object_points(), [points[0], points[1][:10], points[2]], VGA.image_size)
