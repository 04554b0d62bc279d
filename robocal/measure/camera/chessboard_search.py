"""How `Chessboard.detect` finds a chessboard: both OpenCV detectors on the whole image, within
a time budget, then the printed corner order, then a verdict whose reason is true.

    1. `cv2.findChessboardCorners` with OpenCV's default flags, on the image itself when its
       long side is ≤ 1024 px, else on the image halved until it is (the classic detector's
       time grows steeply with size when it fails: measured on a board cut by the border,
       0.2 s at 640 × 480, 2 s at 1280 × 960, 40–70 s at 2448 × 2048).
    2. `cv2.findChessboardCornersSB` (CALIB_CB_NORMALIZE_IMAGE) on the full image (its cost
       grows about linearly: 0.02 s at VGA, 0.4–0.6 s at 5 Mpx).
    3. When step 1 ran on a reduced image: the classic detector on the full image, if its
       time predicted from step 1's, t₁·(1/scale)^4.5, fits what is left of the budget (the
       measured growth is (1/scale)^3 to (1/scale)^5). Otherwise the reason says it was skipped.
    4. `cv2.cornerSubPix` on the full image with a window of about a third of a square.
    5. The printed order (`orient_chessboard`).

Only when all of that fails is the census of the visible pattern consulted, to say why
(`robocal.measure.camera.census`): a hint for the reason, never a veto. TOO_FEW_POINTS only
when it establishes a board cut by the image border; otherwise "no 9x6 chessboard found".
"""

from __future__ import annotations

import time

import cv2
import numpy as np
from numpy.typing import NDArray

from ...typing import FloatArray
from . import DETECT_BUDGET_S
from .census import verdict
from .detection import Detection, DetectionStatus, to_full

CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE   # OpenCV's default flags
SB_FLAGS = cv2.CALIB_CB_NORMALIZE_IMAGE        # finds 26 of OpenCV's 26 sample boards; flags=0 finds 22
WORK_SIDE = 1024                               # px: step 1's image size limit
COST_EXPONENT = 4.5                            # step 3's time ≈ step 1's × (1/scale)^4.5
_SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)


def _halved(gray: NDArray[np.uint8]) -> tuple[NDArray[np.uint8], float]:
    """The image halved (INTER_AREA) until its long side is ≤ WORK_SIDE, and the scale."""
    small, scale = gray, 1.0
    while max(small.shape) > WORK_SIDE:
        small = np.asarray(cv2.resize(small, (small.shape[1] // 2, small.shape[0] // 2),
                                      interpolation=cv2.INTER_AREA), dtype=np.uint8)
        scale /= 2.0
    return small, scale


def find_chessboard(gray: NDArray[np.uint8], cols: int, rows: int, *, budget_s: float = DETECT_BUDGET_S
                    ) -> Detection:
    """The inner corners of a cols × rows chessboard in printed order (see the module docstring).

    Args:
        gray: (H, W) 8-bit image.
        cols, rows: inner corners per row / per column; cols + rows odd.
        budget_s: time budget, s: step 3 runs only if predicted to fit (steps 1, 2 always run).

    Returns:
        OK with (cols·rows, 2) px corners, or NOT_FOUND / TOO_FEW_POINTS with the reason.
    """
    start = time.perf_counter()
    pattern = (int(cols), int(rows))
    small, scale = _halved(gray)
    t0 = time.perf_counter()
    found, corners = cv2.findChessboardCorners(small, pattern, flags=CLASSIC_FLAGS)
    t_classic = time.perf_counter() - t0
    if found:
        corners = to_full(corners.reshape(-1, 2).astype(float), scale)
    else:
        found, corners = cv2.findChessboardCornersSB(gray, pattern, flags=SB_FLAGS)
    skipped = ""
    if not found and scale < 1.0:
        predicted = t_classic * (1.0 / scale) ** COST_EXPONENT
        left = budget_s - (time.perf_counter() - start)
        if predicted <= left:
            found, corners = cv2.findChessboardCorners(gray, pattern, flags=CLASSIC_FLAGS)
        else:
            skipped = (f"; the full-resolution classic search was skipped (predicted {predicted:.1f} s, "
                       f"{max(left, 0.0):.1f} s of the {budget_s:g} s budget left)")
    if not found or corners is None or len(corners) != cols * rows:
        return verdict(gray, cols, rows, skipped)
    grid = np.asarray(corners, dtype=np.float32).reshape(rows, cols, 2)
    spacing = float(min(np.linalg.norm(np.diff(grid, axis=0), axis=-1).min(),
                        np.linalg.norm(np.diff(grid, axis=1), axis=-1).min()))
    if spacing < 4.0:
        return Detection(DetectionStatus.NOT_FOUND,
                         reason=f"corners only {spacing:.1f} px apart: the board is too small in the image")
    half = int(np.clip(0.3 * spacing, 2, 10))
    pts = cv2.cornerSubPix(gray, grid.reshape(-1, 1, 2), (half, half), (-1, -1), _SUBPIX)
    return Detection(DetectionStatus.OK, orient_chessboard(gray, pts.reshape(-1, 2).astype(float), cols, rows))


def orient_chessboard(gray: NDArray[np.uint8], pts: FloatArray, cols: int, rows: int) -> FloatArray:
    """Corners (cols·rows, 2) px, in any of the grid's orders, put in the printed order.

    Two steps, each read from the image rather than trusted to the detector:
      handedness  the camera sees the printed face, so the row direction x and the column
                  direction y of the board turn like the image's u, v: cross(x, y) > 0 in
                  pixels; a mirrored order is put right first (each row reversed).
      180°        interior square (i, j) (between corners i..i+1, j..j+1) is black when
                  i + j is even; with cols + rows odd, turning the order by 180° swaps every
                  square's colour. Compare the mean grey at the centres (mean of the four
                  corners: no extrapolation, distortion-proof) of the squares expected black
                  and white over all (cols−1)(rows−1) squares, on a slightly smoothed image.
    """
    grid = np.asarray(pts, dtype=float).reshape(rows, cols, 2)
    x_dir, y_dir = grid[0, -1] - grid[0, 0], grid[-1, 0] - grid[0, 0]
    if x_dir[0] * y_dir[1] - x_dir[1] * y_dir[0] < 0:
        grid = grid[:, ::-1]
    centres = 0.25 * (grid[:-1, :-1] + grid[:-1, 1:] + grid[1:, :-1] + grid[1:, 1:])
    step = float(np.linalg.norm(np.diff(grid, axis=1), axis=-1).mean())
    k = max(1, int(0.2 * step)) | 1                       # an odd box well inside one square
    smooth = cv2.blur(gray, (k, k))
    h, w = gray.shape
    uv = np.clip(np.rint(centres).astype(int), 0, [w - 1, h - 1])
    grey = smooth[uv[..., 1], uv[..., 0]].astype(float)
    j, i = np.mgrid[0:rows - 1, 0:cols - 1]
    black = (i + j) % 2 == 0
    if grey[black].mean() > grey[~black].mean():
        grid = grid[::-1, ::-1]
    return np.ascontiguousarray(grid.reshape(-1, 2))
