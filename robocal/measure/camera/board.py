"""Planar calibration targets: geometry in mm, reflectance for rendering, detection by OpenCV.

A board's frame has its origin at the first target point, x along a row of points, y along
a column, z = x × y into the board (the side a camera looking at the printed face does not
see), so `T_cam_board` of a board facing the camera has a rotation near the identity.

    Chessboard(cols, rows, square)   inner corners p_ij = (i·square, j·square, 0),
                                     i = 0..cols−1 fastest (OpenCV's order); the square
                                     diagonally before corner 0 is black.
    CircleGrid(cols, rows, spacing)  OpenCV's asymmetric grid: row j holds `cols` dots at
                                     p = ((2i + j mod 2)·spacing, j·spacing, 0).

(ChArUco boards, whose corners carry ids, are `robocal.measure.camera.charuco.Charuco`.)
Both boards print on white paper with a white margin around the pattern (the detectors need
a quiet zone). `reflectance(x, y)` gives the printed grey level at board points (mm),
vectorized, for `robocal.measure.camera.render`.

OpenCV may return a chessboard's corners in either of two orders (turned by 180°). With one
even and one odd corner count (cols + rows odd, which `Chessboard` requires) the two orders
differ in colour: turned by 180°, every square between the corners changes colour. So
`Chessboard.detect` reads the squares' colours from the image (all (cols−1)(rows−1) inner
squares, at the mean of their four corners: `chessboard_search.orient_chessboard`) and
reverses the order when the squares that should be black are the lighter: the board frame is
always the printed one (a wrong order would be a 180° error in the measured pose), on
rendered and real images alike (OpenCV's samples turned by 90°, 180°, 270° give the same
physical corners). A board with cols + rows even is the same turned around and is refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ...typing import ArrayLike, FloatArray
from . import DETECT_BUDGET_S
from .chessboard_search import find_chessboard, orient_chessboard
from .detection import Detection, DetectionStatus, as_gray, require_grid, require_positive

__all__ = ["BLACK", "WHITE", "Chessboard", "CircleGrid", "Detection", "DetectionStatus", "GridBoard"]

BLACK, WHITE = 0.08, 0.92  # printed reflectances (of full scale)


class GridBoard:
    """What every grid target has: `cols` × `rows` points, in OpenCV's pattern-size order."""

    cols: int
    rows: int

    @property
    def pattern_size(self) -> tuple[int, int]:
        return int(self.cols), int(self.rows)

    @property
    def n_points(self) -> int:
        return int(self.cols * self.rows)


@dataclass(frozen=True, init=False)
class Chessboard(GridBoard):
    """A chessboard with `cols` × `rows` inner corners and squares of `square` mm.

    Attributes:
        cols, rows: inner corners per row / per column (OpenCV's patternSize = (cols, rows)).
        square: side of one square, mm.
        margin: white border around the squares, mm (default, None: one square).
    """

    cols: int
    rows: int
    square: float
    margin: float

    def __init__(self, cols: int, rows: int, square: float, margin: float | None = None) -> None:
        object.__setattr__(self, "cols", cols)
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "square", square)
        require_grid(self.cols, self.rows, 2)
        if (self.cols + self.rows) % 2 == 0:
            raise ValueError(f"a {self.cols}x{self.rows} chessboard (cols + rows even) looks the same turned by "
                             f"180°, so its pose would be ambiguous: use one even and one odd count, e.g. 9x6")
        require_positive(square=self.square)
        object.__setattr__(self, "margin", float(self.square if margin is None else margin))
        if self.margin < 0:
            raise ValueError(f"expected margin >= 0 mm, got {self.margin}")

    def object_points(self) -> FloatArray:
        """(M, 3) inner corners in the board frame, mm, in detection order."""
        j, i = np.mgrid[0:self.rows, 0:self.cols]
        return np.stack([i.ravel() * self.square, j.ravel() * self.square, np.zeros(i.size)], axis=1)

    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the paper, mm."""
        s, m = self.square, self.margin
        return (-s - m, self.cols * s + m, -s - m, self.rows * s + m)

    def reflectance(self, x: NDArray[np.floating[Any]], y: NDArray[np.floating[Any]]) -> NDArray[np.float32]:
        """Printed grey level (0..1) at board points x, y (mm, same shape); NaN off the paper."""
        ix = np.floor(x * np.float32(1.0 / self.square)).astype(np.int32)
        iy = np.floor(y * np.float32(1.0 / self.square)).astype(np.int32)
        black = ((ix + iy) & 1) == 0
        black &= (ix >= -1) & (ix < self.cols) & (iy >= -1) & (iy < self.rows)
        x0, x1, y0, y1 = self.extent()
        paper = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
        out = np.where(black, np.float32(BLACK), np.float32(WHITE))
        out[~paper] = np.nan
        return out

    def detect(self, image: ArrayLike, *, budget_s: float = DETECT_BUDGET_S) -> Detection:
        """Inner corners, refined by `cv2.cornerSubPix` and put in the printed order.

        Both OpenCV detectors are tried on the whole image within `budget_s` seconds, the
        census of the visible pattern only explains a failure (`chessboard_search`).

        On rendered 1280 × 960 images the refined corners are within ~0.02–0.04 px RMS of the
        truth; `findChessboardCornersSB` alone (even with CALIB_CB_ACCURACY) gave ~0.1 px.
        """
        return find_chessboard(as_gray(image), self.cols, self.rows, budget_s=budget_s)

    def oriented(self, image: ArrayLike, pts: FloatArray) -> FloatArray:
        """(M, 2) corners of this board in any grid order -> in the printed order (see the module docstring)."""
        return orient_chessboard(as_gray(image), pts, self.cols, self.rows)


@dataclass(frozen=True, init=False)
class CircleGrid(GridBoard):
    """OpenCV's asymmetric circle grid: `rows` rows of `cols` black dots on white.

    Attributes:
        cols: dots per row; rows: number of rows (patternSize = (cols, rows)).
        spacing: row pitch and half the in-row pitch, mm.
        diameter: dot diameter, mm (< spacing, so dots of neighbouring rows stay apart).
        margin: white border beyond the outermost dot centres, mm (default, None: 1.5 spacings).
    """

    cols: int
    rows: int
    spacing: float
    diameter: float
    margin: float

    def __init__(self, cols: int, rows: int, spacing: float, diameter: float, margin: float | None = None) -> None:
        object.__setattr__(self, "cols", cols)
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "spacing", spacing)
        object.__setattr__(self, "diameter", diameter)
        require_grid(self.cols, self.rows, 2)
        require_positive(spacing=self.spacing, diameter=self.diameter)
        if self.diameter >= self.spacing:
            raise ValueError(f"expected dot diameter < spacing, got {self.diameter} and {self.spacing} mm")
        object.__setattr__(self, "margin", float(1.5 * self.spacing if margin is None else margin))
        if self.margin < self.diameter / 2:
            raise ValueError(f"expected margin >= dot radius {self.diameter / 2} mm, got {self.margin}")

    def object_points(self) -> FloatArray:
        """(M, 3) dot centres in the board frame, mm, in detection order."""
        j, i = np.mgrid[0:self.rows, 0:self.cols]
        x = (2 * i + j % 2) * self.spacing
        return np.stack([x.ravel(), (j * self.spacing).ravel(), np.zeros(i.size)], axis=1).astype(float)

    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the paper, mm."""
        m = self.margin
        x_max = (2 * (self.cols - 1) + (1 if self.rows > 1 else 0)) * self.spacing
        return (-m, x_max + m, -m, (self.rows - 1) * self.spacing + m)

    def reflectance(self, x: NDArray[np.floating[Any]], y: NDArray[np.floating[Any]]) -> NDArray[np.float32]:
        """Printed grey level (0..1) at board points x, y (mm); NaN off the paper."""
        s = self.spacing
        j = np.round(y / s)          # a dot's row: |y − j·s| ≤ r < s/2
        odd = j % 2
        i = np.round((x / s - odd) / 2.0)
        dx, dy = x - (2 * i + odd) * s, y - j * s
        dot = (dx * dx + dy * dy <= (self.diameter / 2) ** 2) & (i >= 0) & (i < self.cols) & (j >= 0) & (j < self.rows)
        x0, x1, y0, y1 = self.extent()
        paper = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
        return np.where(paper, np.where(dot, BLACK, WHITE), np.nan).astype(np.float32)

    def detect(self, image: ArrayLike, *, budget_s: float = DETECT_BUDGET_S) -> Detection:
        """Dot centres by `cv2.findCirclesGrid` (asymmetric grid; the order is unambiguous).

        `budget_s` is accepted for the boards' common signature: one pass, nothing to skip.
        """
        gray = as_gray(image)
        params = cv2.SimpleBlobDetector.Params()
        params.minArea, params.maxArea = 10.0, float(gray.size) / 20.0
        detector = cv2.SimpleBlobDetector.create(params)
        found, centres = cv2.findCirclesGrid(gray, self.pattern_size, flags=cv2.CALIB_CB_ASYMMETRIC_GRID,
                                             blobDetector=detector)
        if not found or centres is None:
            n = len(detector.detect(gray))
            status = DetectionStatus.TOO_FEW_POINTS if 0 < n < self.n_points else DetectionStatus.NOT_FOUND
            return Detection(status, reason=f"no {self.cols}x{self.rows} asymmetric circle grid found "
                                            f"({n} blobs, {self.n_points} needed)")
        return Detection(DetectionStatus.OK, centres.reshape(-1, 2).astype(float))

