"""Planar calibration targets: geometry in mm, reflectance for rendering, detection by OpenCV.

A board's frame has its origin at the first target point, x along a row of points, y along
a column, z = x × y into the board (the side a camera looking at the printed face does not
see), so `T_cam_board` of a board facing the camera has a rotation near the identity.

    Chessboard(cols, rows, square)   inner corners p_ij = (i·square, j·square, 0),
                                     i = 0..cols−1 fastest (OpenCV's order); the square
                                     diagonally before corner 0 is black.
    CircleGrid(cols, rows, spacing)  OpenCV's asymmetric grid: row j holds `cols` dots at
                                     p = ((2i + j mod 2)·spacing, j·spacing, 0).

Both boards print on white paper with a white margin around the pattern (the detectors need
a quiet zone). `reflectance(x, y)` gives the printed grey level at board points (mm),
vectorized, for `robocal.measure.camera.render`.

OpenCV may return a chessboard's corners in either of two orders (turned by 180°). With one
even and one odd corner count (cols + rows odd, which `Chessboard` requires) the two orders
differ in colour — the square before corner 0 is black, the one after the last corner
white — so `Chessboard.detect` reads that square from the image and reverses the order when
it is white: the board frame is always the printed one (a wrong order would be a 180° error
in the measured pose). A board with cols + rows even is the same turned around and is refused.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ...typing import ArrayLike, FloatArray

BLACK, WHITE = 0.08, 0.92  # printed reflectances (of full scale)


class DetectionStatus(str, enum.Enum):  # noqa: UP042 — StrEnum would change str() and f-strings
    """What happened to one image."""

    OK = "ok"
    NOT_FOUND = "not found"
    TOO_FEW_POINTS = "too few points"
    PNP_FAILED = "pnp failed"
    UNREADABLE = "unreadable file"
    MISSING = "missing file"


@dataclass(frozen=True, eq=False)
class Detection:
    """Target points found in one image.

    Attributes:
        status: OK or why not.
        image_points: (M, 2) pixel coordinates in the board's point order (None unless OK).
        reason: a sentence for the report ('' when OK).
    """

    status: DetectionStatus
    image_points: FloatArray | None = None
    reason: str = ""

    @property
    def found(self) -> bool:
        return self.status is DetectionStatus.OK


def _gray(image: ArrayLike) -> NDArray[np.uint8]:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if img.ndim != 2:
        raise ValueError(f"expected a grey (H, W) or colour (H, W, 3) image, got shape {img.shape}")
    if img.dtype != np.uint8:
        raise ValueError(f"expected an 8-bit image, got dtype {img.dtype}")
    return img


def _positive(**values: float) -> None:
    for name, v in values.items():
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"expected {name} > 0, got {v}")


def _grid(cols: int, rows: int, minimum: int) -> None:
    if int(cols) != cols or int(rows) != rows or cols < minimum or rows < minimum:
        raise ValueError(f"expected integer cols, rows >= {minimum}, got {cols} x {rows}")


class _GridBoard:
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
class Chessboard(_GridBoard):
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
        _grid(self.cols, self.rows, 2)
        if (self.cols + self.rows) % 2 == 0:
            raise ValueError(f"a {self.cols}x{self.rows} chessboard (cols + rows even) looks the same turned by "
                             f"180°, so its pose would be ambiguous: use one even and one odd count, e.g. 9x6")
        _positive(square=self.square)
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

    def detect(self, image: ArrayLike) -> Detection:
        """Inner corners, refined by `cv2.cornerSubPix` and put in the printed order.

        1. A quick census (`findChessboardCornersSBWithMeta`, a 3 × 3 pattern or larger, on
           the image halved when wider than 1000 px) counts the visible corners.
        2. `cv2.findChessboardCorners` (skipped when the census saw part of a board: on partial
           boards it can take seconds), falling back on `findChessboardCornersSB`. A board
           that neither finds but the census saw in part is TOO_FEW_POINTS.
        3. `cv2.cornerSubPix` with a window of about a third of the imaged square.

        On rendered 1280 × 960 images the refined corners are within ~0.02–0.04 px RMS of the
        truth; `findChessboardCornersSB` alone (even with CALIB_CB_ACCURACY) gave ~0.1 px.
        """
        gray = _gray(image)
        scale = 0.5 if max(gray.shape) > 1000 else 1.0
        small = gray if scale == 1.0 else cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        ok, census, _ = cv2.findChessboardCornersSBWithMeta(
            small, (3, 3), cv2.CALIB_CB_LARGER | cv2.CALIB_CB_NORMALIZE_IMAGE)
        n_seen = len(census) if ok and census is not None else 0
        found, corners = False, None
        if n_seen == 0 or n_seen >= self.n_points:
            found, corners = cv2.findChessboardCorners(
                gray, self.pattern_size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
                | cv2.CALIB_CB_FAST_CHECK)
        if not found:
            found, corners = cv2.findChessboardCornersSB(gray, self.pattern_size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found or corners is None or len(corners) != self.n_points:
            if 0 < n_seen < self.n_points:
                return Detection(DetectionStatus.TOO_FEW_POINTS,
                                 reason=f"found {n_seen} of {self.n_points} corners: the board is partly "
                                        f"outside the image or hidden")
            return Detection(DetectionStatus.NOT_FOUND, reason=f"no {self.cols}x{self.rows} chessboard found")
        grid = corners.reshape(self.rows, self.cols, 2).astype(np.float32)
        spacing = min(np.linalg.norm(np.diff(grid, axis=0), axis=-1).min(),
                      np.linalg.norm(np.diff(grid, axis=1), axis=-1).min())
        if spacing < 4.0:
            return Detection(DetectionStatus.NOT_FOUND,
                             reason=f"corners only {spacing:.1f} px apart: the board is too small in the image")
        half = int(np.clip(0.3 * spacing, 2, 10))
        criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
        pts = cv2.cornerSubPix(gray, grid.reshape(-1, 1, 2), (half, half), (-1, -1), criteria)
        return Detection(DetectionStatus.OK, self._oriented(gray, pts.reshape(-1, 2).astype(float)))

    def _oriented(self, gray: NDArray[np.uint8], pts: FloatArray) -> FloatArray:
        """Corners in the printed order: the square before corner 0 must image black."""
        obj = self.object_points()[:, :2]
        H, _ = cv2.findHomography(obj, pts)
        s = self.square
        probe = np.array([[-0.5 * s, -0.5 * s], [0.5 * s, -0.5 * s]])  # black, then white
        uv = cv2.perspectiveTransform(probe.reshape(-1, 1, 2), H).reshape(-1, 2)
        h, w = gray.shape
        uv = np.clip(np.round(uv).astype(int), 0, [w - 1, h - 1])
        black, white = (float(gray[v, u]) for u, v in uv)
        if black <= white:
            return pts
        return pts.reshape(self.rows, self.cols, 2)[::-1, ::-1].reshape(-1, 2).copy()


@dataclass(frozen=True, init=False)
class CircleGrid(_GridBoard):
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
        _grid(self.cols, self.rows, 2)
        _positive(spacing=self.spacing, diameter=self.diameter)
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

    def detect(self, image: ArrayLike) -> Detection:
        """Dot centres by `cv2.findCirclesGrid` (asymmetric grid; the order is unambiguous)."""
        gray = _gray(image)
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


Board = Chessboard | CircleGrid
