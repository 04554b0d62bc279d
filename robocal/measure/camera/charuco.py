"""ChArUco boards: a chessboard whose white squares hold ArUco markers, so that every corner is
identified by itself and a partial view (the board cut by the image border, hidden in part,
seen at a steep angle) still gives a pose.

    Charuco(cols, rows, square, marker, dictionary)
        cols × rows squares of `square` mm (OpenCV's CharucoBoard((cols, rows), …)), markers
        of side `marker` mm (black border included) centred in the white squares, from the
        predefined dictionary (default DICT_5X5_100), marker ids 0, 1, … row by row.
        Target points: the (cols − 1)(rows − 1) inner corners, p_ij = (i·square, j·square, 0),
        i = 0..cols−2 fastest: OpenCV's ChArUco corner ids; the board frame is `Chessboard`'s
        (origin at corner 0, z into the board).

The layout is OpenCV's own (≥ 4.6: the top-left square is black): `reflectance` reads the
marker positions from `cv2.aruco.CharucoBoard.getObjPoints` and their bits from
`cv2.aruco.generateImageMarker`, so rendered boards are the boards OpenCV detects. (Boards
printed by OpenCV < 4.6 with an even number of rows have the legacy layout: not supported.)

Detection is `cv2.aruco.CharucoDetector.detectBoard` (markers, then each corner from the local
homography of its neighbouring markers, refined by cornerSubPix): a `Detection` with the ids of
the corners found. A view is TOO_FEW_POINTS below `min_points` corners or when they lie on one
line (no pose from a line of points).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ...typing import ArrayLike, FloatArray
from . import DETECT_BUDGET_S
from .board import BLACK, WHITE
from .detection import Detection, DetectionStatus, as_gray, require_grid, require_positive

DEFAULT_DICTIONARY = "DICT_5X5_100"


def aruco_dictionary(name: str) -> tuple[str, int]:
    """(OpenCV's name, id) of a predefined ArUco dictionary: 'DICT_5X5_100', '5x5_100', 'apriltag_36h11' …

    Raises:
        ValueError: no such dictionary (the message lists them).
    """
    key = name.strip().upper()
    key = key if key.startswith("DICT_") else "DICT_" + key
    names = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_") and n == n.upper())
    if key not in names:
        raise ValueError(f"unknown ArUco dictionary {name!r}: expected one of {', '.join(names)}")
    value: int = getattr(cv2.aruco, key)
    return key, value


@dataclass(frozen=True, init=False)
class Charuco:
    """A ChArUco board of `cols` × `rows` squares (see the module docstring).

    Attributes:
        cols, rows: squares per row / per column (inner corners: one fewer each).
        square: side of one square, mm. marker: side of one marker, mm (< square).
        dictionary: OpenCV's name of the predefined marker dictionary.
        margin: white border around the squares, mm (default, None: one square).
        min_points: fewest corners a detection must give to be OK (≥ 4).
    """

    cols: int
    rows: int
    square: float
    marker: float
    dictionary: str
    margin: float
    min_points: int

    def __init__(self, cols: int, rows: int, square: float, marker: float, dictionary: str = DEFAULT_DICTIONARY,
                 margin: float | None = None, min_points: int = 6) -> None:
        require_grid(cols, rows, 3)
        require_positive(square=square, marker=marker)
        if marker >= square:
            raise ValueError(f"expected marker < square, got {marker} and {square} mm")
        name, dict_id = aruco_dictionary(dictionary)
        size = len(cv2.aruco.getPredefinedDictionary(dict_id).bytesList)
        if (cols * rows) // 2 > size:
            raise ValueError(f"a {cols}x{rows} ChArUco board needs {(cols * rows) // 2} markers, "
                             f"{dictionary} has {size}: use a larger dictionary")
        if int(min_points) != min_points or min_points < 4:
            raise ValueError(f"expected an integer min_points >= 4, got {min_points}")
        for field, value in (("cols", int(cols)), ("rows", int(rows)), ("square", float(square)),
                             ("marker", float(marker)), ("dictionary", name), ("min_points", int(min_points)),
                             ("margin", float(square if margin is None else margin))):
            object.__setattr__(self, field, value)
        if self.margin < 0:
            raise ValueError(f"expected margin >= 0 mm, got {self.margin}")

    @property
    def n_points(self) -> int:
        return (self.cols - 1) * (self.rows - 1)

    @cached_property
    def opencv_board(self) -> cv2.aruco.CharucoBoard:
        """The same board as OpenCV's object (its units: mm)."""
        d = cv2.aruco.getPredefinedDictionary(aruco_dictionary(self.dictionary)[1])
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square, self.marker, d)

    def object_points(self) -> FloatArray:
        """(N, 3) inner corners in the board frame, mm, row by row: index = OpenCV's corner id."""
        j, i = np.mgrid[0:self.rows - 1, 0:self.cols - 1]
        return np.stack([i.ravel() * self.square, j.ravel() * self.square, np.zeros(i.size)], axis=1)

    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the paper, mm."""
        s, m = self.square, self.margin
        return (-s - m, (self.cols - 1) * s + m, -s - m, (self.rows - 1) * s + m)

    @cached_property
    def _layout(self) -> tuple[NDArray[np.intp], NDArray[np.float32], NDArray[np.float32]]:
        """(rows, cols) marker index per square (−1: none), (K, 2) marker top-left corners in the
        board frame (mm), (K, n, n) marker cells' reflectance (n = bits + 2 border cells)."""
        board = self.opencv_board
        d = board.getDictionary()
        n = d.markerSize + 2
        corners = np.array(board.getObjPoints(), dtype=float)[:, 0, :2] - self.square   # OpenCV's origin: paper corner
        table = np.full((self.rows, self.cols), -1, dtype=np.intp)
        ix = np.floor(corners[:, 0] / self.square + 1).astype(int)
        iy = np.floor(corners[:, 1] / self.square + 1).astype(int)
        table[iy, ix] = np.arange(len(corners))
        ids = np.asarray(board.getIds()).ravel()
        cells = np.stack([cv2.aruco.generateImageMarker(d, int(k), n, borderBits=1) for k in ids])
        refl = np.where(cells > 127, np.float32(WHITE), np.float32(BLACK)).astype(np.float32)
        return table, corners.astype(np.float32), refl

    def reflectance(self, x: NDArray[np.floating[Any]], y: NDArray[np.floating[Any]]) -> NDArray[np.float32]:
        """Printed grey level (0..1) at board points x, y (mm, same shape); NaN off the paper."""
        table, origin, cells = self._layout
        s = np.float32(self.square)
        ix = np.floor(x / s).astype(np.intp) + 1                     # square column, 0..cols-1 on the board
        iy = np.floor(y / s).astype(np.intp) + 1
        on = (ix >= 0) & (ix < self.cols) & (iy >= 0) & (iy < self.rows)
        k = np.where(on, table[np.clip(iy, 0, self.rows - 1), np.clip(ix, 0, self.cols - 1)], -1)
        out = np.where(on & (k < 0), np.float32(BLACK), np.float32(WHITE)).astype(np.float32)
        m = k >= 0
        n = cells.shape[1]
        kk = k[m]
        cx = np.floor((x[m] - origin[kk, 0]) * np.float32(n / self.marker)).astype(np.intp)
        cy = np.floor((y[m] - origin[kk, 1]) * np.float32(n / self.marker)).astype(np.intp)
        inside = (cx >= 0) & (cx < n) & (cy >= 0) & (cy < n)
        vals = np.full(kk.shape, np.float32(WHITE), dtype=np.float32)
        vals[inside] = cells[kk[inside], cy[inside], cx[inside]]
        out[m] = vals
        x0, x1, y0, y1 = self.extent()
        out[~((x >= x0) & (x < x1) & (y >= y0) & (y < y1))] = np.nan
        return out

    def detect(self, image: ArrayLike, *, budget_s: float = DETECT_BUDGET_S) -> Detection:
        """The inner corners in view, with their ids (partial views give a subset).

        `budget_s` is accepted for the boards' common signature: one pass, nothing to skip.
        """
        gray = as_gray(image)
        detector = cv2.aruco.CharucoDetector(self.opencv_board)
        corners, ids, _, marker_ids = detector.detectBoard(gray)
        n_markers = 0 if marker_ids is None else len(marker_ids)
        if n_markers == 0:
            return Detection(DetectionStatus.NOT_FOUND, reason=f"no {self.dictionary} marker of the {self.cols}x"
                                                               f"{self.rows} ChArUco board found")
        n = 0 if ids is None else len(ids)
        if n < self.min_points:
            return Detection(DetectionStatus.TOO_FEW_POINTS,
                             reason=f"found {n} of {self.n_points} corners ({n_markers} markers): at least "
                                    f"{self.min_points} are needed")
        flat_ids = np.asarray(ids, dtype=np.intp).ravel()
        if self.opencv_board.checkCharucoCornersCollinear(flat_ids.astype(np.int32)):
            return Detection(DetectionStatus.TOO_FEW_POINTS,
                             reason=f"the {n} corners found lie on one line: no pose from them")
        order = np.argsort(flat_ids)                       # by id: the board's point order
        uv = np.asarray(corners, dtype=float).reshape(-1, 2)[order]
        return Detection(DetectionStatus.OK, np.ascontiguousarray(uv), ids=flat_ids[order])
