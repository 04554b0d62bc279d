"""What a board detector returns for one image, and the checks every detector makes on entry.

A detection holds the image points of the target points it found. For a chessboard or a
circle grid that is all of them, in the board's point order (`ids` None). A ChArUco board
is identified point by point, so a partial view gives a subset: `ids` (M,) are then rows of
`board.object_points()`, and `matched(board.object_points())` pairs them up for PnP and
calibration either way.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ...typing import ArrayLike, FloatArray, IntArray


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
        image_points: (M, 2) pixel coordinates (None unless OK): in the board's point order,
            or in the order of `ids`.
        reason: a sentence for the report ('' when OK).
        ids: (M,) rows of the board's `object_points()` that were found, or None: all of them.
    """

    status: DetectionStatus
    image_points: FloatArray | None = None
    reason: str = ""
    ids: IntArray | None = None

    @property
    def found(self) -> bool:
        return self.status is DetectionStatus.OK

    @property
    def n_points(self) -> int:
        return 0 if self.image_points is None else len(self.image_points)

    def matched(self, p_board: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(board points (M, 3) mm, image points (M, 2) px) of the points found.

        Args:
            p_board: (N, 3) the board's `object_points()`, mm.

        Raises:
            ValueError: no points (not OK), or points and ids that do not fit `p_board`.
        """
        p = np.asarray(p_board, dtype=float).reshape(-1, 3)
        if self.image_points is None:
            raise ValueError(f"expected a detection with points, got status {self.status.value!r}")
        uv = np.asarray(self.image_points, dtype=float).reshape(-1, 2)
        if self.ids is None:
            if len(uv) != len(p):
                raise ValueError(f"expected {len(p)} image points (the whole board), got {len(uv)}")
            return p, uv
        ids = np.asarray(self.ids, dtype=np.intp).ravel()
        if ids.shape != (len(uv),) or ids.min(initial=0) < 0 or ids.max(initial=0) >= len(p):
            raise ValueError(f"expected {len(uv)} point ids in 0..{len(p) - 1}, got {ids.tolist()}")
        return p[ids], uv


def as_gray(image: ArrayLike) -> NDArray[np.uint8]:
    """An (H, W) 8-bit grey image from a grey (H, W) or BGR(A) (H, W, 3|4) 8-bit one.

    Raises:
        ValueError: another shape or dtype.
    """
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if img.ndim != 2:
        raise ValueError(f"expected a grey (H, W) or colour (H, W, 3) image, got shape {img.shape}")
    if img.dtype != np.uint8:
        raise ValueError(f"expected an 8-bit image, got dtype {img.dtype}")
    return img


def require_positive(**values: float) -> None:
    """ValueError unless every value is finite and > 0 (the message names it)."""
    for name, v in values.items():
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"expected {name} > 0, got {v}")


def require_grid(cols: int, rows: int, minimum: int) -> None:
    """ValueError unless cols and rows are integers ≥ minimum."""
    if int(cols) != cols or int(rows) != rows or cols < minimum or rows < minimum:
        raise ValueError(f"expected integer cols, rows >= {minimum}, got {cols} x {rows}")


def to_full(pts: FloatArray, scale: float) -> FloatArray:
    """Pixels (..., 2) on an image resized by `scale` -> on the full image (pixel centres at integers)."""
    return pts if scale == 1.0 else (pts + 0.5) / scale - 0.5
