"""The camera path on real images: OpenCV's sample stereo chessboards, against plain OpenCV.

The reference is OpenCV called directly, as its calibration samples do: `findChessboardCorners`
with its default flags, `cornerSubPix` (30 iterations, ε = 0.01), `calibrateCamera` with the
same distortion model, `stereoCalibrate` with CALIB_FIX_INTRINSIC. Its corner window is
half-size 5 (11 × 11 px): the imaged squares here are 21–40 px, and the tutorials' half-size
11 (a 23 px window) reaches into the neighbouring corners (measured: RMS 0.42 / 0.46 px and
fx 0.6 % / 0.9 % higher than with half-size 5, whose RMS is 0.20 / 0.21 px; robocal 0.19 px).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from robocal.measure.camera import Chessboard, DetectionStatus, calibrate_intrinsics, calibrate_pairs
from robocal.measure.camera.census import verdict

from .camera_samples import SQUARE_MM, names, sample_dir, stereo_folders

BOARD = Chessboard(9, 6, SQUARE_MM)
SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
K1K2 = cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST          # robocal's model 'k1k2'


def plain_corners(gray: np.ndarray) -> np.ndarray | None:
    """Plain OpenCV: (54, 2) px corners in OpenCV's order, or None."""
    found, corners = cv2.findChessboardCorners(gray, (9, 6))
    if not found:
        return None
    return cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), SUBPIX).reshape(-1, 2).astype(float)


@pytest.fixture(scope="module")
def images() -> dict[str, np.ndarray]:
    data = sample_dir()
    return {n: cv2.imread(str(data / n), cv2.IMREAD_GRAYSCALE) for n in names("left") + names("right")}


@pytest.fixture(scope="module")
def found(images) -> dict[str, np.ndarray]:
    out = {}
    for name, gray in images.items():
        det = BOARD.detect(gray)
        assert det.found, f"{name}: {det.reason}"
        out[name] = det.image_points
    return out


def _variants(gray: np.ndarray) -> dict[str, np.ndarray]:
    """The image as is, letterboxed to 640 × 512 (black bars of 16 px) and mirrored: on the
    last two the census of the old detector vetoed the classic detector (right11 letterboxed,
    right14 mirrored: 'found 35 / 28 of 54 corners: the board is partly outside the image')."""
    return {"as is": gray, "640x512": cv2.copyMakeBorder(gray, 16, 16, 0, 0, cv2.BORDER_CONSTANT, value=0),
            "mirrored": cv2.flip(gray, 1)}


def test_every_board_plain_opencv_finds_is_found(images):
    """robocal finds the board wherever plain `findChessboardCorners` does (all 26 here, in each
    variant), and never calls a whole board partial."""
    for name, gray in images.items():
        for variant, image in _variants(gray).items():
            plain = plain_corners(image)
            det = BOARD.detect(image)
            assert plain is not None, f"{name} {variant}: the reference itself fails"
            assert det.found, f"{name} {variant}: {det.status.value}: {det.reason}"


def test_corners_agree_with_plain_opencv(images, found):
    """Same corners as plain OpenCV (up to its order) within 0.25 px RMS per image (measured
    ≤ 0.15 px, median 0.07; the reprojection RMS of either is ~0.2 px): only the refinement
    windows differ."""
    for name, gray in images.items():
        plain = plain_corners(gray)
        ours = found[name]
        rms = min(np.sqrt(np.mean(np.sum((c - ours) ** 2, axis=1))) for c in (plain, plain[::-1]))
        assert rms < 0.25, name


def test_printed_order_survives_turning_the_image(images, found):
    """The 180° disambiguation on real images: the image turned by 90°, 180°, 270° gives the
    same physical corners in the same order (a wrong order would put corner 0 at least one
    square, ~20 px, away); measured ≤ 0.1 px (the corner refinement starts elsewhere)."""
    for name, gray in images.items():
        h, w = gray.shape
        p = found[name]
        turns = {cv2.ROTATE_180: np.c_[w - 1 - p[:, 0], h - 1 - p[:, 1]],
                 cv2.ROTATE_90_CLOCKWISE: np.c_[h - 1 - p[:, 1], p[:, 0]],
                 cv2.ROTATE_90_COUNTERCLOCKWISE: np.c_[p[:, 1], w - 1 - p[:, 0]]}
        for code, expected in turns.items():
            det = BOARD.detect(cv2.rotate(gray, code))
            assert det.found, f"{name} turned: {det.reason}"
            np.testing.assert_allclose(det.image_points, expected, atol=0.2, err_msg=f"{name} turned ({code})")


@pytest.mark.parametrize("side", ["left", "right"])
def test_intrinsics_match_plain_opencv(images, found, side):
    """fx, fy, cx, cy within 1σ (OpenCV's own σ, ~0.4–0.5 px, ≈ 0.08 % of f) of plain OpenCV's
    on the same 13 images, and an RMS no worse: both see the same image noise, and only the
    corner refinement differs (≤ 0.15 px RMS, see above), which moves the estimates far less
    than that noise (measured: ≤ 0.3 px, fx within 0.02 %; the issue asked 1 %)."""
    views = names(side)
    obj = BOARD.object_points().astype(np.float32)
    plain = [plain_corners(images[n]).astype(np.float32) for n in views]
    rms_ref, K, dist, *_ = cv2.calibrateCamera([obj] * len(plain), plain, (640, 480), None, None, flags=K1K2)
    cal = calibrate_intrinsics(BOARD.object_points(), [found[n] for n in views], (640, 480), model="k1k2")
    est = cal.intrinsics
    for name, ref in (("fx", K[0, 0]), ("fy", K[1, 1]), ("cx", K[0, 2]), ("cy", K[1, 2])):
        assert abs(getattr(est, name) - ref) < cal.std[name], (name, getattr(est, name), ref, cal.std[name])
    assert abs(est.fx / K[0, 0] - 1) < 0.001 and abs(est.fy / K[1, 1] - 1) < 0.001
    assert est.k1 == pytest.approx(dist.ravel()[0], abs=3 * cal.std["k1"])
    assert cal.rms_px <= 1.02 * rms_ref and cal.rms_px < 0.25
    assert cal.per_image_rms_px.shape == (13,) and cal.per_image_rms_px.max() < 0.3


def test_stereo_rig_matches_plain_opencv(images, tmp_path):
    """T_right_left by `calibrate_pairs` (the folders, paired by number) against plain
    `stereoCalibrate` on plain corners and plain intrinsics: baseline within 0.1 mm of 83.2 mm
    (0.12 %; measured 0.002 mm — the tutorial's 23 px window gives 83.65 mm), rotation
    within 0.05°, RMS no worse. The square is 25 mm by OpenCV's left_intrinsics.yml."""
    left, right = stereo_folders(tmp_path)
    rig = calibrate_pairs(left, right, BOARD, model="k1k2")
    assert [p.number for p in rig.pairs] == [1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14] and rig.refused == ()
    obj = BOARD.object_points().astype(np.float32)
    pts = {side: [plain_corners(images[n]).astype(np.float32) for n in names(side)] for side in ("left", "right")}
    cams = {side: cv2.calibrateCamera([obj] * 13, pts[side], (640, 480), None, None, flags=K1K2)[1:3]
            for side in ("left", "right")}
    out = cv2.stereoCalibrate([obj] * 13, pts["left"], pts["right"], *cams["left"], *cams["right"], (640, 480),
                              flags=cv2.CALIB_FIX_INTRINSIC)
    rms_ref, R, T = out[0], out[5], out[6].ravel()
    ours = rig.stereo.rig
    assert ours.baseline_mm == pytest.approx(np.linalg.norm(T), abs=0.1)
    assert 80.0 < ours.baseline_mm < 86.0
    dR = ours.T_right_left[:3, :3] @ R.T
    assert np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 0.05
    assert rig.stereo.rms_px <= 1.02 * rms_ref and rig.stereo.rms_px < 0.25


def _halves(gray: np.ndarray, corners: np.ndarray) -> dict[str, np.ndarray]:
    """The image cut through the middle of the board: {the border that cuts it: crop}."""
    u = int((corners[:, 0].min() + corners[:, 0].max()) / 2)
    v = int((corners[:, 1].min() + corners[:, 1].max()) / 2)
    return {"right": gray[:, :u], "left": gray[:, u:], "bottom": gray[:v], "top": gray[v:]}


def test_board_cut_by_the_border_is_too_few_points(images, found):
    """left01 cut through the middle of the board, from each side: TOO_FEW_POINTS, with the
    count of the corners seen and the reason that the board runs out of the image."""
    for border, crop in _halves(images["left01.jpg"], found["left01.jpg"]).items():
        det = BOARD.detect(np.ascontiguousarray(crop))
        assert det.status is DetectionStatus.TOO_FEW_POINTS, (border, det.reason)
        assert det.reason.startswith("found ") and "the board runs out of the image" in det.reason, det.reason
        assert 9 <= int(det.reason.split()[1]) <= 30                       # 54 / 2 + a cut column
        assert all(f"past the {b}" not in det.reason for b in ("left", "right", "top", "bottom") if b != border)


def test_cut_boards_never_get_a_false_reason(images, found):
    """Every sample cut once (the side cycling): never found (the board is not whole); a
    TOO_FEW_POINTS verdict names no border but the one that cuts, a NOT_FOUND one says no
    board was found. Measured over all 4 sides × 26 images: 55 of 130 established as cut, the
    rest 'no 9x6 chessboard found …' (the census is only a hint): at least a fifth here."""
    sides = ["right", "left", "bottom", "top"]
    cut = 0
    for k, (name, gray) in enumerate(images.items()):
        side = sides[k % 4]
        det = BOARD.detect(np.ascontiguousarray(_halves(gray, found[name])[side]))
        assert det.status in (DetectionStatus.TOO_FEW_POINTS, DetectionStatus.NOT_FOUND), (name, side)
        if det.status is DetectionStatus.TOO_FEW_POINTS:
            cut += 1
            assert "the board runs out of the image" in det.reason
            assert all(f"past the {b}" not in det.reason for b in sides if b != side), (name, side, det.reason)
        else:
            assert det.reason.startswith("no 9x6 chessboard found"), (name, side, det.reason)
    assert cut >= len(images) // 5


def test_whole_boards_are_never_called_partial(images):
    """The census alone on whole boards (as if both detectors had failed): never TOO_FEW_POINTS."""
    for name, gray in images.items():
        for variant, image in _variants(gray).items():
            det = verdict(image, 9, 6)
            assert det.status is DetectionStatus.NOT_FOUND, (name, variant, det.reason)
