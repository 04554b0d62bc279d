"""A fixed stereo rig measuring the pose of a board on the flange (seed 000 §5).

Seed 000 mounts two calibrated cameras on the robot and triangulates dot patterns; here the
rig is fixed and the board rides on the flange (world = left camera, TCP = board):

    calibration   `cv2.stereoCalibrateExtended` on views of the board seen by both cameras, each
                  camera's intrinsics fixed from its own calibration: T_right_left, with
                  p_right = R·p_left + t (OpenCV's R, T)
    triangulation  the detected pixels undistorted to normalized coordinates, then
                  `cv2.triangulatePoints` with P_left = [I | 0], P_right = [R | t] (DLT)
    board pose    T_left_board = Kabsch(p_board → p_left) over the board's points

The base frame of the identification is then T_left_base and the tool frame T_flange_board;
`robocal.measure.camera.pose.with_hand_eye` seeds both from the measured poses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ...geometry import check_shape, kabsch, transform_points
from ...typing import ArrayLike, FloatArray
from .model import CameraIntrinsics, transform_from_rvec, view_points


@dataclass(frozen=True, eq=False)
class StereoRig:
    """Two calibrated cameras and the rigid transform between them.

    Attributes:
        left, right: the cameras.
        T_right_left: (4, 4) maps left-camera coordinates into right-camera coordinates, mm.
    """

    left: CameraIntrinsics
    right: CameraIntrinsics
    T_right_left: FloatArray

    def __post_init__(self) -> None:
        T = check_shape("T_right_left", self.T_right_left, (4, 4))
        if T.shape != (4, 4):
            raise ValueError(f"expected T_right_left with shape (4, 4), got {T.shape}")
        object.__setattr__(self, "T_right_left", T.copy())

    @property
    def baseline_mm(self) -> float:
        return float(np.linalg.norm(self.T_right_left[:3, 3]))

    def triangulate(self, uv_left: ArrayLike, uv_right: ArrayLike) -> FloatArray:
        """3D points in the left camera frame from matched pixels: (M, 2), (M, 2) px -> (M, 3) mm."""
        uv_left = check_shape("uv_left", uv_left, (2,)).reshape(-1, 2)
        uv_right = check_shape("uv_right", uv_right, (2,)).reshape(-1, 2)
        if uv_left.shape != uv_right.shape:
            raise ValueError(f"expected matched pixel arrays of one shape, got {uv_left.shape} and {uv_right.shape}")
        xl = self.left.normalized(uv_left).T
        xr = self.right.normalized(uv_right).T
        P_left = np.hstack([np.eye(3), np.zeros((3, 1))])
        P_right = self.T_right_left[:3, :]
        X = cv2.triangulatePoints(P_left, P_right, xl, xr)
        p_left: FloatArray = (X[:3] / X[3]).T
        return p_left

    def board_pose(self, p_board: ArrayLike, uv_left: ArrayLike, uv_right: ArrayLike) -> tuple[FloatArray, float]:
        """(T_left_board (4, 4) mm, RMS of the rigid fit mm) from one pair's detected board points."""
        p_board = check_shape("p_board", p_board, (3,)).reshape(-1, 3)
        p_left = self.triangulate(uv_left, uv_right)
        if p_left.shape != p_board.shape:
            raise ValueError(f"expected {len(p_board)} matched points, got {len(p_left)}")
        T = kabsch(p_board, p_left)
        rms = float(np.sqrt(np.mean(np.sum((transform_points(T, p_board) - p_left) ** 2, axis=1))))
        return T, rms


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """Result of `calibrate_stereo`: the rig, RMS reprojection error (px) overall and per view (N, 2)."""

    rig: StereoRig
    rms_px: float
    per_view_rms_px: FloatArray


def calibrate_stereo(p_board: ArrayLike, points_left: Sequence[ArrayLike], points_right: Sequence[ArrayLike],
                     left: CameraIntrinsics, right: CameraIntrinsics, *,
                     ids_left: Sequence[ArrayLike | None] | None = None,
                     ids_right: Sequence[ArrayLike | None] | None = None) -> StereoCalibration:
    """T_right_left from N ≥ 3 views of the board seen by both cameras (intrinsics held fixed).

    Args:
        p_board: (M, 3) board points, mm.
        points_left, points_right: N arrays (M, 2) px each, view by view.
        left, right: each camera's own calibration (`calibrate_intrinsics`).
        ids_left, ids_right: partial views (ChArUco, `Detection.ids`): per view the rows of
            p_board each image holds (None: all); a view uses the points both images hold.

    Raises:
        ValueError: fewer than 3 views, mismatched arrays, a view with fewer than 4 common points.
    """
    p = check_shape("p_board", p_board, (3,)).reshape(-1, 3)
    n = len(points_left)
    if n != len(points_right) or n < 3:
        raise ValueError(f"expected N >= 3 matched views, got {len(points_left)} left and {len(points_right)} right")
    obj, img_l, img_r = [], [], []
    for k in range(n):
        ol, a = view_points(p, points_left[k], None if ids_left is None else ids_left[k], k)
        orr, b = view_points(p, points_right[k], None if ids_right is None else ids_right[k], k)
        il = np.arange(len(p)) if ids_left is None or ids_left[k] is None else np.asarray(ids_left[k]).ravel()
        ir = np.arange(len(p)) if ids_right is None or ids_right[k] is None else np.asarray(ids_right[k]).ravel()
        common, ka, kb = np.intersect1d(il, ir, assume_unique=True, return_indices=True)
        if len(common) < 4:
            raise ValueError(f"view {k}: expected at least 4 board points seen by both cameras, got {len(common)}")
        obj.append(ol[ka].astype(np.float32).reshape(-1, 1, 3))
        img_l.append(a[ka].reshape(-1, 1, 2).astype(np.float32))
        img_r.append(b[kb].reshape(-1, 1, 2).astype(np.float32))
        assert np.array_equal(ol[ka], orr[kb]), "common ids pick the same board points"
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    out = cv2.stereoCalibrateExtended(obj, img_l, img_r, left.matrix, left.dist_coeffs, right.matrix,
                                      right.dist_coeffs, left.image_size, np.eye(3), np.zeros((3, 1)),
                                      flags=cv2.CALIB_FIX_INTRINSIC, criteria=criteria)
    rms, R, t, per_view = out[0], out[5], out[6], out[11]
    rvec, _ = cv2.Rodrigues(R)
    rig = StereoRig(left, right, transform_from_rvec(rvec, t))
    return StereoCalibration(rig, float(rms), np.asarray(per_view, dtype=float).reshape(-1, 2))
