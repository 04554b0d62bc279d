"""Virtual flange-camera calibration (seed 001), end to end through rendered images.

Set-up: an RS010N (seed 002's table) with a 1280 × 960 camera (f = 1400 px, k1 = −0.22,
k2 = 0.09: a wide lens, as seed 001 uses) on the flange, a 9 × 6 chessboard of 40 mm squares
lying on the table in front of it; true robot = nominal + Gaussian link errors (0.5 mm,
0.5 mrad), an unknown camera mount (tool) and board placement (base).

  1. intrinsics: 15 tilted views of the board at 600–1000 mm, rendered (6 × 6 jittered
     supersampling, 1 px PSF, σ = 1 count noise), corners detected, Zhang's calibration
     (k1, k2) — compared with the true camera;
  2. campaign: the robot looks at the board from 600–1000 mm (IK of the nominal model to
     camera poses on a 35° cone), images written as PNG with a joint table, plus images
     that must be rejected (camera aimed off the board, a board half out of view, a corrupt
     file, a listed file that is missing); imported with `import_campaign`;
  3. board pose error of every accepted image against the truth;
  4. full-pose identification (hand–eye warm start, then `identify(..., "full")`) on the
     camera measurements and, at the same poses, on perfect pose measurements;
  5. validation: TCP (camera centre) position and orientation errors of both identified
     models against the true robot on held-out poses of the same kind.
"""

from __future__ import annotations

import tempfile
import time
from typing import Any, TypedDict

import numpy as np
from numpy.typing import NDArray

from ..geometry import invert_transform, make_transform, rotation_error, xyz_rxyz_from_frame
from ..identify import identify
from ..ik import inverse_kinematics
from ..kinematics import forward_kinematics
from ..library import load_robot
from ..measure.camera import (
    CameraCampaign,
    CameraIntrinsics,
    Chessboard,
    IntrinsicCalibration,
    Renderer,
    board_pose_errors,
    calibrate_intrinsics,
    import_campaign,
    look_at,
    pose_measurements,
    with_hand_eye,
    write_campaign,
)
from ..measure.virtual import perturb
from ..metrics import error_stats, orientation_stats
from ..plan import joint_conditioning
from ..robot import Robot
from ..typing import BoolArray, FloatArray

CAMERA = CameraIntrinsics(fx=1400.0, fy=1400.0, cx=648.5, cy=474.2, width=1280, height=960,
                          dist=(-0.22, 0.09, 0.0, 0.0, 0.0))
BOARD = Chessboard(cols=9, rows=6, square=40.0)
#: where the board lies in the robot base frame: face up (board z down), centre at BOARD_CENTRE
BOARD_CENTRE = np.array([1050.0, 0.0, -350.0])
#: the camera mount (tool frame): 80 mm off the flange axis, 60 mm out, optical axis ~1.4° off the
#: flange z, image x along the flange y
MOUNT_XYZ, MOUNT_RXYZ = np.array([0.0, -80.0, 60.0]), np.array([0.015, -0.02, np.pi / 2 + 0.01])
DISTANCE_MM = (600.0, 1000.0)
CONE_DEG = 35.0
class RenderOptions(TypedDict):
    """`Renderer` settings of the experiment."""

    supersample: int
    blur_px: float


RENDER = RenderOptions(supersample=6, blur_px=1.0)
NOISE_COUNTS = 1.0


def _board_in_base() -> FloatArray:
    """T_base_board: the board face up on the table, its centre at BOARD_CENTRE."""
    R = np.diag([1.0, -1.0, -1.0])                     # board x = base x, board z = −base z
    centre_board = np.array([(BOARD.cols - 1) * BOARD.square / 2, (BOARD.rows - 1) * BOARD.square / 2, 0.0])
    return make_transform(R, BOARD_CENTRE - R @ centre_board)


def true_robot(rng: np.random.Generator) -> Robot:
    """The true RS010N in the board frame: link errors, base T_board_base, tool T_flange_cam."""
    nominal = load_robot("rs010n")
    links = [n for n, g in zip(nominal.param_names, nominal.param_groups, strict=True) if g not in ("base", "tool")]
    robot = perturb(nominal, None, rng, names=links)
    names = ("x", "y", "z", "rx", "ry", "rz")
    bx, br = xyz_rxyz_from_frame(invert_transform(_board_in_base()))
    return robot.with_frames(base=dict(zip(names, np.r_[bx, br], strict=True)),
                             tool=dict(zip(names, np.r_[MOUNT_XYZ, MOUNT_RXYZ], strict=True)))


def view_poses(rng: np.random.Generator, n: int, *, aim_offset_mm: float = 30.0, cone_deg: float = CONE_DEG,
               distance_mm: tuple[float, float] = DISTANCE_MM) -> FloatArray:
    """(n, 4, 4) camera poses T_base_cam looking at the board centre from a cone above it."""
    r = rng.uniform(*distance_mm, n)
    cos_t = rng.uniform(np.cos(np.radians(cone_deg)), 1.0, n)          # uniform on the cap
    phi = rng.uniform(0.0, 2 * np.pi, n)
    sin_t = np.sqrt(1.0 - cos_t**2)
    eye = BOARD_CENTRE + r[:, None] * np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)
    target = BOARD_CENTRE + np.c_[rng.uniform(-aim_offset_mm, aim_offset_mm, (n, 2)), np.zeros(n)]
    # image top away from the robot (+x): the camera's attitude at q = 0, so IK stays on one branch
    return look_at(eye, target, np.array([1.0, 0.0, 0.0]), rng.uniform(-np.pi / 4, np.pi / 4, n))


def reach(T_base_cam: FloatArray) -> tuple[FloatArray, BoolArray]:
    """(q (K, 6), kept (n,) bool): joints the controller commands for camera poses T_base_cam
    (IK of the nominal arm with the camera mount as designed), kept when converged, inside the
    limits and away from singular configurations."""
    names = ("x", "y", "z", "rx", "ry", "rz")
    arm = load_robot("rs010n").with_frames(tool=dict(zip(names, np.r_[MOUNT_XYZ, MOUNT_RXYZ], strict=True)))
    q0 = np.broadcast_to(np.radians([0.0, 10.0, -10.0, 0.0, 0.0, 0.0]), (len(T_base_cam), 6))
    res = inverse_kinematics(arm, T_base_cam, q0, tol_mm=1e-6, tol_rad=1e-9, max_iter=200)
    lim = arm.joint_limits
    ok = res.converged & np.all((res.q > lim[:, 0]) & (res.q < lim[:, 1]), axis=1)
    ok[ok] &= joint_conditioning(arm, res.q[ok]) > 0.05
    return res.q[ok], ok


def _ms(x: FloatArray) -> dict[str, float]:
    return {"mean": float(np.mean(x)), "max": float(np.max(x))}


def calibrate_camera(renderer: Renderer, rng: np.random.Generator, n_views: int
                     ) -> tuple[IntrinsicCalibration, int]:
    """Zhang calibration from `n_views` complete views of the board (tilted up to 40°)."""
    T_board_base = invert_transform(_board_in_base())
    rendered = 0
    points: list[FloatArray] = []
    while len(points) < n_views and rendered < 4 * n_views:
        T_board_cam = T_board_base @ view_poses(rng, 1, aim_offset_mm=60.0, cone_deg=40.0)[0]
        rendered += 1
        det = BOARD.detect(renderer.render(invert_transform(T_board_cam), noise=NOISE_COUNTS, rng=rng))
        if det.found and det.image_points is not None:
            points.append(det.image_points)
    return calibrate_intrinsics(BOARD.object_points(), points, CAMERA.image_size, model="k1k2"), rendered


def image_campaign(renderer: Renderer, truth: Robot, camera: CameraIntrinsics, q_id: FloatArray,
                   rng: np.random.Generator) -> CameraCampaign:
    """Render the campaign from the true robot, add the images that must be rejected, write it
    all as PNG + joints.csv and import it again with the estimated `camera`."""
    names = [f"pose_{k:03d}.png" for k in range(len(q_id))]
    images: list[NDArray[np.uint8] | bytes] = [renderer.render(invert_transform(T), noise=NOISE_COUNTS, rng=rng)
                    for T in forward_kinematics(truth, q_id)]
    q_bad, kinds = _rejects()
    for k, (qb, kind) in enumerate(zip(q_bad, kinds, strict=True)):
        names.append(f"reject_{k}_{kind}.png")
        images.append(b"\x89PNG\r\n\x1a\n not really a PNG" if kind == "corrupt" else
                      renderer.render(invert_transform(forward_kinematics(truth, qb[None])[0]),
                                      noise=NOISE_COUNTS, rng=rng))
    with tempfile.TemporaryDirectory(prefix="robocal-camera-") as folder:
        table = write_campaign(folder, names, images, np.concatenate([q_id, q_bad]))
        with table.open("a", encoding="utf-8") as f:       # listed, but the file never arrived
            f.write(",".join(["reject_missing.png"] + [repr(float(v)) for v in np.degrees(q_id[0])]) + "\n")
        return import_campaign(folder, BOARD, camera, n_joints=6)


def _validation(models: dict[str, Robot], truth: Robot, q_val: FloatArray) -> dict[str, Any]:
    """Position stats (mm) per model, and orientation stats (rad) under 'orientation_rad'."""
    T_true = forward_kinematics(truth, q_val)
    out: dict[str, Any] = {"orientation_rad": {}}
    for label, model in models.items():
        T = forward_kinematics(model, q_val)
        out[label] = error_stats(T[:, :3, 3] - T_true[:, :3, 3]).as_dict()
        out["orientation_rad"][label] = orientation_stats(rotation_error(T[:, :3, :3], T_true[:, :3, :3])).as_dict()
    return out


def run(seed: int = 0, *, n_calibration: int = 15, n_campaign: int = 30, n_validation: int = 20) -> dict[str, Any]:
    """The end-to-end virtual camera experiment (see the module docstring); JSON-ready.

    `validation` holds `robocal.metrics.error_stats(...).as_dict()` of the TCP (camera centre)
    position errors, mm, on `n_validation` held-out poses for the hand–eye start
    (`nominal_hand_eye`), the model identified from perfect poses and the one from the camera.
    """
    t_start, timing = time.perf_counter(), {}
    rng = np.random.default_rng(seed)
    truth = true_robot(rng)
    renderer = Renderer(CAMERA, BOARD, **RENDER)

    t = time.perf_counter()
    cal, rendered = calibrate_camera(renderer, rng, n_calibration)
    est = cal.intrinsics
    timing["intrinsics_s"] = time.perf_counter() - t

    t = time.perf_counter()
    q_all, _ = reach(view_poses(rng, 3 * (n_campaign + n_validation)))
    if len(q_all) < n_campaign + n_validation:
        raise RuntimeError(f"only {len(q_all)} reachable view poses, {n_campaign + n_validation} needed")
    q_id, q_val = q_all[:n_campaign], q_all[n_campaign:n_campaign + n_validation]
    campaign = image_campaign(renderer, truth, est, q_id, rng)
    timing["campaign_s"] = time.perf_counter() - t
    data = campaign.measurements()

    # the camera's own error: each accepted image's board pose against the truth
    T_board_cam_true = forward_kinematics(truth, data.q)
    T_cam_board_true = invert_transform(T_board_cam_true)
    T_cam_board = np.stack([r.pose.T_cam_board for r in campaign.ok if r.pose is not None])  # every ok image has one
    dt, dr = board_pose_errors(T_cam_board, T_cam_board_true)
    dc = np.linalg.norm(data.position - T_board_cam_true[:, :3, 3], axis=1)

    t = time.perf_counter()
    nominal = load_robot("rs010n")
    perfect = pose_measurements(data.q, T_board_cam_true, ids=data.ids)
    starts, results = {}, {}
    for label, d in (("camera", data), ("perfect_pose", perfect)):
        starts[label] = with_hand_eye(nominal, d)
        results[label] = identify(starts[label], d, parameters="full")
    timing["identification_s"] = time.perf_counter() - t
    validation = _validation({"nominal_hand_eye": starts["camera"], "perfect_pose": results["perfect_pose"].robot,
                              "camera": results["camera"].robot}, truth, q_val)
    distance = np.linalg.norm(T_cam_board_true[:, :3, 3], axis=1)
    timing["total_s"] = time.perf_counter() - t_start
    return {
        "experiment": "camera", "seed": int(seed),
        "camera": {"true": CAMERA.as_dict(), "estimated": est.as_dict(),
                   "board": {"cols": BOARD.cols, "rows": BOARD.rows, "square_mm": BOARD.square}},
        "intrinsics": {
            "focal_rel_error": float(max(abs(est.fx / CAMERA.fx - 1), abs(est.fy / CAMERA.fy - 1))),
            "k1_true": CAMERA.k1, "k1_est": est.k1, "k2_true": CAMERA.k2, "k2_est": est.k2,
            "principal_point_error_px": float(np.hypot(est.cx - CAMERA.cx, est.cy - CAMERA.cy)),
            "reprojection_rms_px": cal.rms_px, "per_image_rms_px": cal.per_image_rms_px.tolist(),
            "std": cal.std, "n_images": len(cal.per_image_rms_px), "n_views_rendered": rendered,
        },
        "board_pose": {"translation_mm": _ms(dt), "rotation_deg": _ms(np.degrees(dr)), "camera_position_mm": _ms(dc),
                       "distance_mm": {"min": float(distance.min()), "max": float(distance.max())}, "n": len(dt)},
        "validation": validation,
        "identification": {label: {"rms_mm": r.rms_mm, "fitted": len(r.fitted), "fixed": list(r.fixed),
                                   "converged": r.converged} for label, r in results.items()},
        "detection": campaign.counts(),
        "skipped": [row for row in campaign.report() if row["status"] != "ok"],
        "timing_s": timing,
    }


def _rejects() -> tuple[FloatArray, list[str]]:
    """Joint vectors whose images must be rejected: aimed off the board, board half out of view
    (its centre at the image edge), and one pose whose file will be corrupt."""
    centre = BOARD_CENTRE
    eye = centre + np.array([[0.0, 0.0, 800.0], [0.0, 0.0, 700.0], [80.0, 60.0, 750.0]])
    target = centre + np.array([[1600.0, 0.0, 0.0], [300.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    T = look_at(eye, target, np.array([1.0, 0.0, 0.0]), np.zeros(3))
    q, ok = reach(T)
    kinds = [k for k, good in zip(("away", "partial", "corrupt"), ok, strict=True) if good]
    return q, kinds
