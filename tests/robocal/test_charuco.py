"""ChArUco boards: OpenCV's layout rendered exactly, partial views with ids, poses as accurate
as the chessboard's, calibration and stereo from partial views."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from robocal.geometry import invert_transform, make_transform
from robocal.measure.camera import (
    CameraIntrinsics,
    Charuco,
    Chessboard,
    Detection,
    DetectionStatus,
    Renderer,
    board_pose_errors,
    calibrate_intrinsics,
    calibrate_stereo,
    estimate_board_pose,
    look_at,
    measure_image,
    parse_board,
    project_board,
)
from robocal.measure.camera.board import BLACK, WHITE
from robocal.measure.camera.charuco import aruco_dictionary

BOARD = Charuco(12, 9, 30.0, 22.0)                   # 88 inner corners, DICT_5X5_100
HD = CameraIntrinsics(fx=1400.0, fy=1400.0, cx=648.5, cy=474.2, width=1280, height=960, dist=(-0.22, 0.09, 0, 0, 0))
VGA = CameraIntrinsics(fx=700.0, fy=702.0, cx=322.4, cy=236.7, width=640, height=480, dist=(-0.25, 0.12, 0, 0, 0))


def _centre(board) -> np.ndarray:
    x0, x1, y0, y1 = board.extent()
    return np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])


def _view(board, distance: float, tilt_deg: float, phi: float, roll: float, aim=(0.0, 0.0)) -> np.ndarray:
    """T_cam_board: the camera `distance` mm from the board centre, `tilt_deg` off its normal,
    looking at the centre shifted by `aim` mm (a large aim puts part of the board outside)."""
    t = np.radians(tilt_deg)
    c = _centre(board)
    eye = c + distance * np.array([np.sin(t) * np.cos(phi), np.sin(t) * np.sin(phi), -np.cos(t)])
    return invert_transform(look_at(eye, c + np.r_[aim, 0.0], np.array([0.0, -1.0, 0.0]), roll))


# --- geometry and rendering ---------------------------------------------------------------

def test_geometry_is_opencvs():
    """Corner i is OpenCV's ChArUco corner id i, in the board frame (origin at corner 0)."""
    ref = np.asarray(BOARD.opencv_board.getChessboardCorners(), dtype=float) - [30.0, 30.0, 0.0]
    np.testing.assert_allclose(BOARD.object_points(), ref, atol=1e-9)
    assert BOARD.n_points == 88 and BOARD.extent() == (-60.0, 360.0, -60.0, 270.0)
    assert BOARD.dictionary == "DICT_5X5_100"
    assert aruco_dictionary("5x5_100") == ("DICT_5X5_100", cv2.aruco.DICT_5X5_100)


def test_reflectance_is_opencvs_board_image():
    """Sampled at pixel centres, the printed board equals OpenCV's own `generateImage` of it
    everywhere but on the edges of its squares and marker cells (where a pixel is split)."""
    ppm = 4                                                # pixels per mm
    ref = BOARD.opencv_board.generateImage((360 * ppm, 270 * ppm), marginSize=0, borderBits=1)
    v, u = np.mgrid[0:ref.shape[0], 0:ref.shape[1]]
    refl = BOARD.reflectance(((u + 0.5) / ppm - 30.0).astype(np.float32), ((v + 0.5) / ppm - 30.0).astype(np.float32))
    assert set(np.unique(refl).tolist()) == {np.float32(BLACK), np.float32(WHITE)}
    edge = cv2.dilate(ref, np.ones((3, 3), np.uint8)) != cv2.erode(ref, np.ones((3, 3), np.uint8))
    wrong = (refl > 0.5) != (ref > 127)
    assert wrong.mean() < 0.01 and not (wrong & ~edge).any()
    x0, _, _, y1 = BOARD.extent()
    assert np.isnan(BOARD.reflectance(np.array([x0 - 1.0, 0.0]), np.array([0.0, y1 + 1.0]))).all()


def test_validation():
    with pytest.raises(ValueError, match=r"expected marker < square, got 30\.0 and 30\.0 mm"):
        Charuco(5, 5, 30.0, 30.0)
    with pytest.raises(ValueError, match="unknown ArUco dictionary 'DICT_9X9_1'"):
        Charuco(5, 5, 30.0, 20.0, "DICT_9X9_1")
    with pytest.raises(ValueError, match="needs 54 markers, DICT_4X4_50 has 50"):
        Charuco(12, 9, 30.0, 20.0, "DICT_4X4_50")
    with pytest.raises(ValueError, match="expected integer cols, rows >= 3"):
        Charuco(2, 5, 30.0, 20.0)
    with pytest.raises(ValueError, match="min_points >= 4"):
        Charuco(5, 5, 30.0, 20.0, min_points=3)
    assert parse_board("charuco:12x9:30:22") == BOARD
    assert parse_board("charuco:5x7:20:15:dict_4x4_50") == Charuco(5, 7, 20.0, 15.0, "DICT_4X4_50")


def test_detection_matched_points():
    p = BOARD.object_points()
    det = Detection(DetectionStatus.OK, np.zeros((3, 2)), ids=np.array([0, 5, 87]))
    np.testing.assert_array_equal(det.matched(p)[0], p[[0, 5, 87]])
    with pytest.raises(ValueError, match=r"expected 3 point ids in 0..87"):
        Detection(DetectionStatus.OK, np.zeros((3, 2)), ids=np.array([0, 5, 88])).matched(p)
    with pytest.raises(ValueError, match="expected 88 image points"):
        Detection(DetectionStatus.OK, np.zeros((54, 2))).matched(p)
    with pytest.raises(ValueError, match="a detection with points"):
        Detection(DetectionStatus.NOT_FOUND).matched(p)


# --- detection and pose -------------------------------------------------------------------

@pytest.fixture(scope="module")
def hd_renderer() -> Renderer:
    return Renderer(HD, BOARD, supersample=6, blur_px=1.0)


def test_partial_view_gives_the_corners_in_view_with_their_ids(hd_renderer):
    """A board half outside the image: the corners in view, each with its id, within 0.1 px
    RMS of their true projections (measured 0.05); a full view gives all 88."""
    T = _view(BOARD, 600.0, 25.0, 0.3, 0.0, aim=(260.0, 0.0))
    det = BOARD.detect(hd_renderer.render(T, rng=1))
    assert det.found and det.ids is not None and 20 <= len(det.ids) < 88
    assert np.all(np.diff(det.ids) > 0)                                     # by id: the board's order
    p, uv = det.matched(BOARD.object_points())
    truth = project_board(HD, T[None], p)[0]
    assert np.sqrt(np.mean(np.sum((uv - truth) ** 2, axis=1))) < 0.1
    inside = (truth[:, 0] > 0) & (truth[:, 0] < 1279) & (truth[:, 1] > 0) & (truth[:, 1] < 959)
    assert inside.all()
    full = BOARD.detect(hd_renderer.render(_view(BOARD, 800.0, 30.0, 2.0, 0.2), rng=2))
    assert full.found and full.ids is not None and list(full.ids) == list(range(88))


def test_detection_statuses(hd_renderer):
    blank = np.full((960, 1280), 90, np.uint8)
    det = BOARD.detect(blank)
    assert det.status is DetectionStatus.NOT_FOUND and "no DICT_5X5_100 marker" in det.reason
    # only the board's corner in view: a marker or two, fewer corners than a pose needs
    T = _view(BOARD, 500.0, 0.0, 0.0, 0.0, aim=(430.0, 330.0))
    det = BOARD.detect(hd_renderer.render(T, rng=3))
    assert det.status is DetectionStatus.TOO_FEW_POINTS, det.reason
    assert det.reason.startswith("found ") and "at least 6 are needed" in det.reason


# partial views (28–49 of 88 corners in view) and steep ones (55–65°), 600–800 mm
HARD_VIEWS = [(600.0, 25.0, 0.3, 0.0, (260.0, 0.0)), (700.0, 30.0, 2.0, 0.3, (-240.0, 150.0)),
              (650.0, 20.0, 4.0, -0.2, (0.0, -220.0)), (700.0, 60.0, 1.0, 0.1, (0.0, 0.0)),
              (800.0, 65.0, 3.5, -0.4, (0.0, 0.0))]


def _pose_error(board, renderer, T, rng) -> tuple[int, float, float, float, float]:
    """(points, board position error mm, rotation error deg, camera centre error mm, that error / its σ)."""
    det = board.detect(renderer.render(T, rng=rng))
    assert det.found, det.reason
    p, uv = det.matched(board.object_points())
    pose = estimate_board_pose(HD, p, uv)
    dt, dr = board_pose_errors(pose.T_cam_board[None], T[None])
    centre = float(np.linalg.norm(pose.T_board_cam[:3, 3] - invert_transform(T)[:3, 3]))
    return len(p), float(dt[0]), float(np.degrees(dr[0])), centre, centre / (np.sqrt(3) * pose.position_sigma_mm)


def test_partial_and_steep_views_are_as_accurate_as_full_chessboard_views(hd_renderer):
    """Against the truth of the renderer, as tests/robocal/test_camera_pose.py does for full
    chessboard views (1280 × 960 px, 600–1000 mm: board position within 0.1 mm, camera centre
    within 0.2 mm and 5σ of the declared covariance, rotation 0.01°). Every ChArUco view here
    meets the same 0.1 mm on the board position and the same 5σ test of its own covariance;
    its camera centre is within 0.3 mm and its rotation within 0.03° (measured ≤ 0.2 mm and
    0.02°): the camera centre is the rotation error times the distance, and σ_rotation grows
    as the board's extent in view shrinks and as ChArUco's corners, interpolated beside
    markers, carry 1.5–8× the chessboard's residual. Side by side with a 9 × 6 chessboard seen
    whole from the same places, the camera centre's RMS error is within 5× (measured 0.16
    against 0.04 mm)."""
    chess = Chessboard(9, 6, 40.0)
    chess_renderer = Renderer(HD, chess, supersample=6, blur_px=1.0)
    rng = np.random.default_rng(5)
    ours, theirs = [], []
    for distance, tilt, phi, roll, aim in HARD_VIEWS:
        T = _view(BOARD, distance, tilt, phi, roll, aim)
        n, dt, dr, centre, normalized = _pose_error(BOARD, hd_renderer, T, rng)
        assert dt < 0.1 and centre < 0.3 and dr < 0.03 and normalized < 5, (distance, tilt, aim, n, dt, dr, centre)
        ours.append(centre)
        theirs.append(_pose_error(chess, chess_renderer, _view(chess, distance, tilt, phi, roll), rng)[3])
    assert np.sqrt(np.mean(np.square(ours))) < 5 * np.sqrt(np.mean(np.square(theirs)))


def test_campaign_measures_a_partial_view(hd_renderer):
    """`measure_image` (the campaign import) takes the subset by its ids."""
    T = _view(BOARD, 700.0, 30.0, 2.0, 0.3, aim=(-240.0, 150.0))
    rec = measure_image("partial.png", np.zeros(6), hd_renderer.render(T, rng=4), BOARD, HD)
    assert rec.status is DetectionStatus.OK and rec.pose is not None
    assert board_pose_errors(rec.pose.T_cam_board[None], T[None])[0][0] < 0.1


# --- calibration and stereo from partial views -------------------------------------------

SMALL = Charuco(8, 6, 30.0, 22.0, "DICT_4X4_50")


@pytest.fixture(scope="module")
def vga_views():
    """12 VGA views of an 8 × 6-square board, half of them cut by the image border."""
    r = Renderer(VGA, SMALL, supersample=4, blur_px=1.0)
    rng = np.random.default_rng(11)
    dets, poses = [], []
    for k in range(12):
        aim = (rng.uniform(-1, 1) * 130.0, rng.uniform(-1, 1) * 100.0) if k % 2 else (0.0, 0.0)
        T = _view(SMALL, rng.uniform(450.0, 650.0), rng.uniform(15.0, 40.0), rng.uniform(0, 2 * np.pi),
                  rng.uniform(-0.4, 0.4), aim)
        det = SMALL.detect(r.render(T, rng=rng))
        assert det.found, det.reason
        dets.append(det)
        poses.append(T)
    assert sum(len(d.ids) < SMALL.n_points for d in dets) >= 4            # partial views among them
    return dets, np.stack(poses)


def test_calibration_from_partial_views(vga_views):
    """Zhang calibration on views with different corner subsets (ids): fx, fy within 0.5 %
    (the chessboard test's bound), principal point within 1.5 px, k1 within 3 %."""
    dets, _ = vga_views
    cal = calibrate_intrinsics(SMALL.object_points(), [d.image_points for d in dets], VGA.image_size,
                               model="k1k2", ids=[d.ids for d in dets])
    est = cal.intrinsics
    assert abs(est.fx / VGA.fx - 1) < 0.005 and abs(est.fy / VGA.fy - 1) < 0.005
    assert np.hypot(est.cx - VGA.cx, est.cy - VGA.cy) < 1.5
    assert est.k1 == pytest.approx(VGA.k1, rel=0.03)
    assert cal.per_image_rms_px.shape == (12,) and cal.rms_px < 0.2
    with pytest.raises(ValueError, match="view 0: expected at least 4 board points"):
        calibrate_intrinsics(SMALL.object_points(), [dets[0].image_points[:3]] + [d.image_points for d in dets[1:]],
                             VGA.image_size, ids=[dets[0].ids[:3]] + [d.ids for d in dets[1:]])


def test_stereo_from_partial_views():
    """Two cameras seeing different parts of the board: each pair uses its common ids; the
    rig comes out within 0.5 mm and 0.05° (exact intrinsics, ~0.05 px corners)."""
    right_cam = CameraIntrinsics(710.0, 708.0, 318.0, 242.0, 640, 480, (-0.2, 0.08, 0, 0, 0))
    T_right_left = make_transform(cv2.Rodrigues(np.array([0.0, 0.12, 0.0]))[0], [-200.0, 5.0, 10.0])
    rl, rr = Renderer(VGA, SMALL, supersample=4, blur_px=1.0), Renderer(right_cam, SMALL, supersample=4, blur_px=1.0)
    rng = np.random.default_rng(7)
    left, right = [], []
    for k in range(8):
        T = _view(SMALL, rng.uniform(600.0, 800.0), rng.uniform(15.0, 35.0), rng.uniform(0, 2 * np.pi),
                  rng.uniform(-0.3, 0.3), (60.0 + 40.0 * (k % 3), rng.uniform(-40.0, 40.0)))
        dl, dr = SMALL.detect(rl.render(T, rng=rng)), SMALL.detect(rr.render(T_right_left @ T, rng=rng))
        if dl.found and dr.found:
            left.append(dl)
            right.append(dr)
    assert len(left) == 8 and any(set(a.ids.tolist()) != set(b.ids.tolist()) for a, b in zip(left, right, strict=True))
    cal = calibrate_stereo(SMALL.object_points(), [d.image_points for d in left], [d.image_points for d in right],
                           VGA, right_cam, ids_left=[d.ids for d in left], ids_right=[d.ids for d in right])
    dt, dr = board_pose_errors(cal.rig.T_right_left[None], T_right_left[None])
    assert dt[0] < 0.5 and np.degrees(dr[0]) < 0.05
