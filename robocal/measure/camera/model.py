"""Pinhole camera with radial (and optional tangential) distortion; intrinsic calibration.

OpenCV's model (Brown–Conrady), for a point p_cam = (X, Y, Z) in camera coordinates (mm):

    x = X/Z, y = Y/Z,  r² = x² + y²
    x_d = x·(1 + k1·r² + k2·r⁴ + k3·r⁶) + 2·p1·x·y + p2·(r² + 2x²)
    y_d = y·(1 + k1·r² + k2·r⁴ + k3·r⁶) + p1·(r² + 2y²) + 2·p2·x·y
    u = fx·x_d + cx,  v = fy·y_d + cy                                 (pixels)

Seed 001 (Tsai's radial-alignment model, eqs. 15–16) keeps one radial term, X/(1 − k·r²) with
r measured on the *distorted* image; k1 here is its first-order equivalent with the opposite
sign convention and r on the ideal image. Pixel coordinates follow OpenCV: the centre of the
top-left pixel is (0, 0).

Calibration (`calibrate_intrinsics`) is Zhang's method as `cv2.calibrateCameraExtended`
implements it (homography initialisation, then LM over intrinsics and every view's pose);
the reprojection error is reported per image as the RMS pixel distance of its points.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypedDict

import cv2
import numpy as np

from ...geometry import check_shape, make_transform
from ...typing import ArrayLike, FloatArray, IntArray

#: Distortion models the calibration can fit: which of (k1, k2, p1, p2, k3) are free.
DISTORTION_MODELS = {
    "k1": cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
    "k1k2": cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
    "k1k2k3": cv2.CALIB_ZERO_TANGENT_DIST,
    "k1k2p1p2": cv2.CALIB_FIX_K3,
}
_UNDISTORT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)


class IntrinsicsDict(TypedDict):
    """`CameraIntrinsics.as_dict()`: px for fx … cy, width, height; k1 … k3 dimensionless."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    k1: float
    k2: float
    p1: float
    p2: float
    k3: float


@dataclass(frozen=True)
class CameraIntrinsics:
    """Focal lengths and principal point (pixels), distortion, image size.

    Attributes:
        fx, fy: focal lengths, px. cx, cy: principal point, px.
        width, height: image size, px.
        dist: (k1, k2, p1, p2, k3), dimensionless.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"expected {name} > 0 px, got {v}")
        if int(self.width) != self.width or int(self.height) != self.height or self.width < 2 or self.height < 2:
            raise ValueError(f"expected an integer image size >= 2 x 2 px, got {self.width} x {self.height}")
        dist = tuple(float(d) for d in np.asarray(self.dist, dtype=float).ravel())
        if len(dist) < 5:
            dist = dist + (0.0,) * (5 - len(dist))
        if len(dist) != 5 or not np.isfinite(dist).all() or not np.isfinite([self.cx, self.cy]).all():
            raise ValueError(f"expected finite cx, cy and dist = (k1, k2, p1, p2, k3), "
                             f"got {self.cx}, {self.cy}, {self.dist}")
        for name in ("fx", "fy", "cx", "cy"):
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "dist", dist)

    @classmethod
    def from_opencv(cls, camera_matrix: ArrayLike, dist_coeffs: ArrayLike, image_size: tuple[int, int]
                    ) -> CameraIntrinsics:
        """From OpenCV's 3×3 matrix, distortion vector (≥ 5 used, extra terms must be 0) and (width, height)."""
        K = np.asarray(camera_matrix, dtype=float)
        d = np.asarray(dist_coeffs, dtype=float).ravel()
        if K.shape != (3, 3):
            raise ValueError(f"expected a 3x3 camera matrix, got shape {K.shape}")
        if d.size > 5 and np.any(d[5:] != 0):
            raise ValueError(f"only (k1, k2, p1, p2, k3) are supported, got {d.size} non-zero terms")
        return cls(K[0, 0], K[1, 1], K[0, 2], K[1, 2], int(image_size[0]), int(image_size[1]), tuple(d[:5]))

    @property
    def matrix(self) -> FloatArray:
        """(3, 3) camera matrix K, px."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> FloatArray:
        """(5,) OpenCV distortion vector (k1, k2, p1, p2, k3)."""
        return np.array(self.dist)

    @property
    def k1(self) -> float:
        return self.dist[0]

    @property
    def k2(self) -> float:
        return self.dist[1]

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height), px — OpenCV's order."""
        return self.width, self.height

    def project(self, p_cam: ArrayLike) -> FloatArray:
        """Pixels of camera-frame points: (..., 3) mm -> (..., 2) px (`cv2.projectPoints`)."""
        p = check_shape("p_cam", p_cam, (3,))
        uv, _ = cv2.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.matrix, self.dist_coeffs)
        return np.asarray(uv, dtype=float).reshape(p.shape[:-1] + (2,))  # float64 already: no copy

    def normalized(self, uv: ArrayLike) -> FloatArray:
        """Undistorted normalized coordinates (x, y) = (X/Z, Y/Z) of pixels: (..., 2) px -> (..., 2).

        `cv2.undistortPoints` with 50 fixed-point iterations (tolerance 1e-12); OpenCV's default
        of 5 leaves ~2e-3 px in the corners of a k1 = −0.25 lens. (OpenCV 5 has no
        `undistortPointsIter`; `undistortPoints` itself now takes the termination criteria.)
        """
        uv = check_shape("uv", uv, (2,))
        xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), self.matrix, self.dist_coeffs, criteria=_UNDISTORT)
        return np.asarray(xy, dtype=float).reshape(uv.shape)  # float64 already: no copy

    def as_dict(self) -> IntrinsicsDict:
        """JSON-ready: fx, fy, cx, cy (px), k1, k2, p1, p2, k3, width, height."""
        k1, k2, p1, p2, k3 = self.dist
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "width": self.width,
                "height": self.height, "k1": k1, "k2": k2, "p1": p1, "p2": p2, "k3": k3}


def project_board(intrinsics: CameraIntrinsics, T_cam_board: ArrayLike, p_board: ArrayLike) -> FloatArray:
    """Pixels of board points seen from poses: T_cam_board (N, 4, 4) mm, p_board (M, 3) mm -> (N, M, 2) px."""
    T = check_shape("T_cam_board", T_cam_board, (4, 4)).reshape(-1, 4, 4)
    p = check_shape("p_board", p_board, (3,)).reshape(-1, 3)
    p_cam = np.einsum("nij,mj->nmi", T[:, :3, :3], p) + T[:, None, :3, 3]
    return intrinsics.project(p_cam)


def view_points(p_board: FloatArray, image_points: ArrayLike, ids: ArrayLike | None, k: int
                ) -> tuple[FloatArray, FloatArray]:
    """(board points (M, 3) mm, image points (M, 2) px) of view k: all of p_board in order when
    `ids` is None, else its rows `ids` (M,) — a partial view (`Detection.ids`).

    Raises:
        ValueError: shapes or ids that do not fit (the message names the view).
    """
    pts = np.asarray(image_points, dtype=float)
    if ids is None:
        if pts.shape != (len(p_board), 2):
            raise ValueError(f"view {k}: expected image points with shape ({len(p_board)}, 2), got {pts.shape}")
        return p_board, pts
    idx = np.asarray(ids, dtype=np.intp).ravel()
    if pts.shape != (len(idx), 2) or idx.min(initial=0) < 0 or idx.max(initial=0) >= len(p_board):
        raise ValueError(f"view {k}: expected ({len(idx)}, 2) image points for {len(idx)} point ids in "
                         f"0..{len(p_board) - 1}, got shape {pts.shape}")
    return p_board[idx], pts


def reprojection_rms(intrinsics: CameraIntrinsics, T_cam_board: ArrayLike, p_board: ArrayLike,
                     image_points: Sequence[ArrayLike], *, ids: Sequence[ArrayLike | None] | None = None
                     ) -> FloatArray:
    """Per-image RMS pixel distance between detected and projected points, (N,) px.

    Args:
        T_cam_board: (N, 4, 4) board poses, mm.
        p_board: (M, 3) board points, mm.
        image_points: N arrays (M, 2) px, in the board's point order (or in the order of `ids`).
        ids: N arrays (M_k,) of rows of p_board, or None entries / None: whole views.
    """
    T = check_shape("T_cam_board", T_cam_board, (4, 4)).reshape(-1, 4, 4)
    p = check_shape("p_board", p_board, (3,)).reshape(-1, 3)
    if len(image_points) != len(T) or (ids is not None and len(ids) != len(T)):
        raise ValueError(f"expected {len(T)} image point arrays (one per pose), got {len(image_points)}")
    out = np.empty(len(T))
    for k, pts in enumerate(image_points):
        obj, uv = view_points(p, pts, None if ids is None else ids[k], k)
        out[k] = np.sqrt(np.mean(np.sum((uv - project_board(intrinsics, T[k], obj)[0]) ** 2, axis=1)))
    return out


def transform_from_rvec(rvec: ArrayLike, tvec: ArrayLike) -> FloatArray:
    """OpenCV's (rvec rad, tvec mm) of one pose -> (4, 4) transform."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3, 1))
    return make_transform(R, np.asarray(tvec, dtype=float).reshape(3))


@dataclass(frozen=True, eq=False)
class IntrinsicCalibration:
    """Result of `calibrate_intrinsics`.

    Attributes:
        intrinsics: the fitted camera.
        rms_px: RMS reprojection error over all points, px.
        per_image_rms_px: (N,) RMS reprojection error of each image, px.
        T_cam_board: (N, 4, 4) board pose in each image, mm.
        std: standard deviations of fx, fy, cx, cy (px), k1, k2, p1, p2, k3 from OpenCV.
        flags: the OpenCV flags used.
    """

    intrinsics: CameraIntrinsics
    rms_px: float
    per_image_rms_px: FloatArray
    T_cam_board: FloatArray
    std: dict[str, float]
    flags: int

    def worst_images(self, threshold_px: float) -> IntArray:
        """Indices of images whose RMS exceeds `threshold_px` (candidates to drop and re-run)."""
        return np.nonzero(self.per_image_rms_px > threshold_px)[0]


def calibrate_intrinsics(p_board: ArrayLike, image_points: Sequence[ArrayLike], image_size: tuple[int, int], *,
                         model: str = "k1k2", guess: CameraIntrinsics | None = None,
                         ids: Sequence[ArrayLike | None] | None = None) -> IntrinsicCalibration:
    """Zhang calibration of one camera from views of a planar board.

    Args:
        p_board: (M, 3) board points, mm (z = 0).
        image_points: N ≥ 3 arrays (M, 2) px, the board seen from different, tilted views.
        image_size: (width, height), px.
        model: free distortion terms, one of `DISTORTION_MODELS` ('k1', 'k1k2', 'k1k2k3', 'k1k2p1p2').
        guess: start intrinsics (otherwise OpenCV's homography initialisation).
        ids: partial views (ChArUco): N arrays (M_k ≥ 4,) of the rows of p_board that each view
            holds (`Detection.ids`), None entries for whole views; None: every view whole.

    Raises:
        ValueError: unknown model, fewer than 3 views, or mismatched point arrays.
    """
    if model not in DISTORTION_MODELS:
        raise ValueError(f"unknown distortion model {model!r}: expected one of {sorted(DISTORTION_MODELS)}")
    p = check_shape("p_board", p_board, (3,)).reshape(-1, 3)
    if len(image_points) < 3:
        raise ValueError(f"expected at least 3 views of the board, got {len(image_points)}")
    if ids is not None and len(ids) != len(image_points):
        raise ValueError(f"expected one id array per view, got {len(ids)} for {len(image_points)} views")
    obj, img = [], []
    for k, pts in enumerate(image_points):
        o, uv = view_points(p, pts, None if ids is None else ids[k], k)
        if len(o) < 4:
            raise ValueError(f"view {k}: expected at least 4 board points, got {len(o)}")
        obj.append(o.astype(np.float32).reshape(-1, 1, 3))
        img.append(uv.reshape(-1, 1, 2).astype(np.float32))
    flags = DISTORTION_MODELS[model]
    K0, d0 = np.eye(3), np.zeros(5)
    if guess is not None:
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
        K0, d0 = guess.matrix, guess.dist_coeffs
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, K, d, rvecs, tvecs, std_in, _, _ = cv2.calibrateCameraExtended(
        obj, img, tuple(int(s) for s in image_size), K0, d0, flags=flags, criteria=criteria)
    intr = CameraIntrinsics.from_opencv(K, d.ravel()[:5], image_size)
    T = np.stack([transform_from_rvec(r, t) for r, t in zip(rvecs, tvecs, strict=True)])
    per_image = reprojection_rms(intr, T, p, [i.reshape(-1, 2) for i in img], ids=ids)
    s = np.asarray(std_in, dtype=float).ravel()
    std = dict(zip(("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"), s[:9].tolist(), strict=True))
    return IntrinsicCalibration(intr, float(rms), per_image, T, std, int(flags))
