"""Board pose by PnP, the flange-camera campaign as a 6D measurement set, hand–eye warm start.

Seed 001 §3: a single camera on the flange measures its own pose relative to a fixed target
by space resection. With the board as the world frame, each robot pose k gives

    T_board_cam,k = T_cam_board,k⁻¹        (the measured "TCP" pose; TCP = camera)

and the robot model board ← base ← flange ← camera has the base frame T_board_base and the
tool frame T_flange_cam — the unknown board placement and hand–eye transform become the 6 + 6
frame parameters of `robocal.identify`. The same holds for a fixed stereo rig looking at a
board on the flange (seed 000 §5, `robocal.measure.camera.stereo`): world = left camera,
TCP = board, base T_left_base, tool T_flange_board.

Hand–eye warm start (`hand_eye`): with A_k = T_base_flange(q_k) from the nominal model and
B_k = T_world_tcp,k measured, A_k·X = Y·B_k for X = T_flange_tcp and Y = T_base_world. The
rotation part R_A·R_X − R_Y·R_B = 0 is linear in (R_X, R_Y): the null vector of the stacked
9N × 18 system (SVD), each 3 × 3 block projected onto SO(3) (the orthogonal Procrustes /
Kabsch step); then R_A·t_X − t_Y = R_Y·t_B − t_A by linear least squares. (The robot–world
form of Shah 2013 / Li et al. 2010; `cv2.calibrateRobotWorldHandEye` does the same, but
OpenCV 5.0.0's Python package does not export it, nor `calibrateHandEye`.)

PnP: `cv2.solvePnP` with SOLVEPNP_IPPE (planar targets), refined by `cv2.solvePnPRefineLM`.
Its covariance is s²·(JᵀJ)⁻¹ with J the 2M × 6 Jacobian of the projections w.r.t.
(rvec, tvec) from `cv2.projectPoints` and s² = Σ r² / (2M − 6), carried to the camera pose
in the board frame (position mm, world-frame rotation vector rad) by finite differences.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ... import kinematics
from ...geometry import check_shape, invert_transform, make_transform, rotation_error, xyz_rxyz_from_frame
from ...robot import Robot
from ...typing import ArrayLike, FloatArray
from ..sets import MeasurementSet
from .model import CameraIntrinsics, transform_from_rvec


class PoseError(ValueError):
    """PnP found no pose, or none that fits the detected points."""


@dataclass(frozen=True, eq=False)
class BoardPose:
    """The board seen by one camera.

    Attributes:
        T_cam_board: (4, 4) board pose in camera coordinates, mm.
        rms_px: RMS reprojection error of the fit, px.
        covariance: (6, 6) covariance of the camera pose in the board frame: position (mm)
            then world(board)-frame rotation vector (rad).
    """

    T_cam_board: FloatArray
    rms_px: float
    covariance: FloatArray

    @property
    def T_board_cam(self) -> FloatArray:
        return invert_transform(self.T_cam_board)

    @property
    def position_sigma_mm(self) -> float:
        """Per-axis RMS σ of the camera position in the board frame, mm."""
        return float(np.sqrt(np.trace(self.covariance[:3, :3]) / 3.0))

    @property
    def rotation_sigma_rad(self) -> float:
        """Per-axis RMS σ of the camera orientation, rad."""
        return float(np.sqrt(np.trace(self.covariance[3:, 3:]) / 3.0))


def _camera_in_board(rvec: ArrayLike, tvec: ArrayLike) -> FloatArray:
    """(4, 4) T_board_cam of OpenCV's (rvec, tvec)."""
    return invert_transform(transform_from_rvec(rvec, tvec))


def estimate_board_pose(intrinsics: CameraIntrinsics, p_board: ArrayLike, image_points: ArrayLike, *,
                        max_rms_px: float = 1.0) -> BoardPose:
    """Board pose from one image's detected points.

    Args:
        intrinsics: the calibrated camera.
        p_board: (M, 3) board points, mm (z = 0), M ≥ 4.
        image_points: (M, 2) detected pixels in the same order.
        max_rms_px: a fit worse than this is refused (wrong correspondences, wrong camera).

    Raises:
        PoseError: no PnP solution, the board behind the camera, or RMS > max_rms_px.
        ValueError: bad shapes.
    """
    p = check_shape("p_board", p_board, (3,)).reshape(-1, 3)
    uv = check_shape("image_points", image_points, (2,)).reshape(-1, 2)
    if len(p) < 4 or uv.shape != (len(p), 2):
        raise ValueError(f"expected (M, 3) board points and (M, 2) image points with M >= 4, "
                         f"got {p.shape} and {uv.shape}")
    K, d = intrinsics.matrix, intrinsics.dist_coeffs
    planar = np.ptp(p[:, 2]) == 0.0
    try:
        ok, rvec, tvec = cv2.solvePnP(p, uv, K, d, flags=cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_SQPNP)
        if ok:
            rvec, tvec = cv2.solvePnPRefineLM(p, uv, K, d, rvec, tvec)
    except cv2.error as exc:
        raise PoseError(f"solvePnP failed: {exc.err}") from None
    if not ok or not np.isfinite(rvec).all() or not np.isfinite(tvec).all():
        raise PoseError("solvePnP found no pose")
    if float(tvec.ravel()[2]) <= 0:
        raise PoseError(f"solvePnP put the board behind the camera (z = {float(tvec.ravel()[2]):.1f} mm)")
    proj, J = cv2.projectPoints(p, rvec, tvec, K, d)
    r = (proj.reshape(-1, 2) - uv).ravel()
    rms = float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2 @ np.ones(2))))
    if rms > max_rms_px:
        raise PoseError(f"reprojection RMS {rms:.3g} px exceeds {max_rms_px} px: the points do not fit a board pose")
    dof = max(r.size - 6, 1)
    J6 = J[:, :6]
    cov_rt = float(r @ r) / dof * np.linalg.pinv(J6.T @ J6)
    return BoardPose(transform_from_rvec(rvec, tvec), rms, _propagate(rvec.ravel(), tvec.ravel(), cov_rt))


def _propagate(rvec: ArrayLike, tvec: ArrayLike, cov_rt: FloatArray) -> FloatArray:
    """Covariance of (position, rotation vector) of T_board_cam from that of (rvec, tvec)."""
    T0 = _camera_in_board(rvec, tvec)
    x0 = np.concatenate([rvec, tvec])
    F = np.empty((6, 6))
    for j in range(6):
        h = 1e-7 if j < 3 else 1e-4
        x = x0.copy()
        x[j] += h
        T = _camera_in_board(x[:3], x[3:])
        F[:3, j] = (T[:3, 3] - T0[:3, 3]) / h
        F[3:, j] = rotation_error(T[:3, :3], T0[:3, :3]) / h
    return F @ cov_rt @ F.T


def board_pose_errors(T_measured: ArrayLike, T_true: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(translation error (N,) mm, rotation error (N,) rad) between two batches of (N, 4, 4) poses."""
    T_measured = check_shape("T_measured", T_measured, (4, 4)).reshape(-1, 4, 4)
    T_true = check_shape("T_true", T_true, (4, 4)).reshape(-1, 4, 4)
    if T_measured.shape != T_true.shape:
        raise ValueError(f"expected two pose batches of the same shape, got {T_measured.shape} and {T_true.shape}")
    dt = np.linalg.norm(T_measured[:, :3, 3] - T_true[:, :3, 3], axis=1)
    dr = np.linalg.norm(rotation_error(T_measured[:, :3, :3], T_true[:, :3, :3]), axis=1)
    return dt, dr


def pose_measurements(q: ArrayLike, T_world_tcp: ArrayLike, *, ids: ArrayLike | None = None,
                      position_sigma_mm: float | None = None, rotation_sigma_rad: float | None = None,
                      meta: Mapping[str, Any] | None = None) -> MeasurementSet:
    """A 6D MeasurementSet from measured TCP poses.

    Args:
        q: (N, n_joints) joint values, rad (mm for prismatic joints).
        T_world_tcp: (N, 4, 4) measured poses, mm: T_board_cam for a flange camera,
            T_left_board for a fixed stereo rig.
        position_sigma_mm, rotation_sigma_rad: declared noise, which sets `identify`'s
            rotation weight (σ_position / σ_rotation mm/rad) and identifiability threshold.
    """
    T = check_shape("T_world_tcp", T_world_tcp, (4, 4)).reshape(-1, 4, 4)
    info = dict(meta or {})
    if position_sigma_mm is not None:
        info["position_sigma_mm"] = float(position_sigma_mm)
    if rotation_sigma_rad is not None:
        info["rotation_sigma_rad"] = float(rotation_sigma_rad)
    info.setdefault("units", {"position": "mm", "q": "rad (mm for prismatic joints)"})
    return MeasurementSet(q=q, position=T[:, :3, 3], rotation=T[:, :3, :3], ids=ids, meta=info)


def camera_measurements(q: ArrayLike, poses: Sequence[BoardPose], *, ids: ArrayLike | None = None,
                        meta: Mapping[str, Any] | None = None) -> MeasurementSet:
    """Flange-camera campaign -> MeasurementSet of T_board_cam (world = board, TCP = camera).

    The declared noise is the RMS over poses of each pose's PnP σ (`BoardPose`).
    """
    if len(poses) == 0:
        raise ValueError("expected at least one board pose, got none")
    T = np.stack([invert_transform(p.T_cam_board) for p in poses])
    sp = float(np.sqrt(np.mean([p.position_sigma_mm ** 2 for p in poses])))
    sr = float(np.sqrt(np.mean([p.rotation_sigma_rad ** 2 for p in poses])))
    info = {"instrument": "flange camera (PnP)", "world": "board", "tcp": "camera", **dict(meta or {})}
    return pose_measurements(q, T, ids=ids, position_sigma_mm=sp if sp > 0 else None,
                             rotation_sigma_rad=sr if sr > 0 else None, meta=info)


def hand_eye(T_base_flange: ArrayLike, T_world_tcp: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Closed-form robot–world hand–eye: solve A_k·X = Y·B_k (see the module docstring).

    Args:
        T_base_flange: (N, 4, 4) flange poses in the robot base from the nominal model, mm.
        T_world_tcp: (N, 4, 4) measured TCP poses in the world (instrument) frame, mm.

    Returns:
        (T_flange_tcp, T_world_base), each (4, 4) mm: the tool and base frames.

    Raises:
        ValueError: fewer than 3 poses, or orientations too alike to fix both rotations.
    """
    A = check_shape("T_base_flange", T_base_flange, (4, 4)).reshape(-1, 4, 4)
    B = check_shape("T_world_tcp", T_world_tcp, (4, 4)).reshape(-1, 4, 4)
    if A.shape != B.shape or len(A) < 3:
        raise ValueError(f"expected two (N, 4, 4) pose batches with N >= 3, got {A.shape} and {B.shape}")
    RA, RB = A[:, :3, :3], B[:, :3, :3]
    eye = np.eye(3)
    # row-major vec: vec(R_A·X) = (R_A ⊗ I)·vec(X),  vec(Y·R_B) = (I ⊗ R_Bᵀ)·vec(Y)
    M = np.concatenate([np.einsum("nij,kl->nikjl", RA, eye).reshape(-1, 9, 9),
                        -np.einsum("ij,nlk->nikjl", eye, RB).reshape(-1, 9, 9)], axis=2).reshape(-1, 18)
    _, s, Vt = np.linalg.svd(M)
    if s[-2] < 1e-3 * s[0]:
        raise ValueError(f"hand-eye: the {len(A)} orientations are too alike to fix the rotations "
                         f"(singular values {s[-2]:.2e} / {s[0]:.2e}); vary the camera's orientation more")
    v = Vt[-1]
    X, Y = v[:9].reshape(3, 3), v[9:].reshape(3, 3)
    sign = np.sign(np.linalg.det(X))
    R_X, R_Y = _nearest_rotation(sign * X), _nearest_rotation(sign * Y)
    lhs = np.concatenate([RA, np.broadcast_to(-eye, RA.shape)], axis=2).reshape(-1, 6)
    rhs = (np.einsum("ij,nj->ni", R_Y, B[:, :3, 3]) - A[:, :3, 3]).ravel()
    t, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    T_flange_tcp = make_transform(R_X, t[:3])
    T_base_world = make_transform(R_Y, t[3:])
    return T_flange_tcp, invert_transform(T_base_world)


def _nearest_rotation(M: FloatArray) -> FloatArray:
    """The rotation closest to M in the Frobenius norm (orthogonal Procrustes)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R: FloatArray = U @ D @ Vt
    return R


def with_hand_eye(robot: Robot, data: MeasurementSet) -> Robot:
    """`robot` with its base and tool frames replaced by the hand–eye estimate from `data`.

    The flange poses come from the robot's own link parameters (base and tool set to the
    identity); use the result as the nominal robot of `identify` so LM starts close.
    """
    if data.rotation is None:
        raise ValueError("hand-eye needs 6D measurements (rotation), got a position-only set")
    zero = dict.fromkeys(("x", "y", "z", "rx", "ry", "rz"), 0.0)
    bare = robot.with_frames(base=zero, tool=zero)
    T_base_flange = kinematics.forward_kinematics(bare, data.q)
    T_tool, T_base = hand_eye(T_base_flange, make_transform(data.rotation, data.position))
    (tx, rx), (bx, bry) = xyz_rxyz_from_frame(T_tool), xyz_rxyz_from_frame(T_base)
    names = ("x", "y", "z", "rx", "ry", "rz")
    return robot.with_frames(base=dict(zip(names, np.concatenate([bx, bry]), strict=True)),
                             tool=dict(zip(names, np.concatenate([tx, rx]), strict=True)))
