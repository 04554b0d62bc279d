"""Board pose by PnP, hand–eye warm start, flange-camera and stereo measurement sets."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from robocal.geometry import invert_transform, make_transform, xyz_rxyz_from_frame
from robocal.identify import identify
from robocal.ik import inverse_kinematics
from robocal.kinematics import forward_kinematics
from robocal.library import load_robot
from robocal.measure.camera import (
    CameraIntrinsics,
    Chessboard,
    PoseError,
    Renderer,
    StereoRig,
    board_pose_errors,
    calibrate_stereo,
    camera_measurements,
    estimate_board_pose,
    hand_eye,
    look_at,
    pose_measurements,
    project_board,
    with_hand_eye,
)
from robocal.measure.virtual import measure_exact, perturb
from robocal.metrics import error_stats
from robocal.plan import joint_conditioning

FRAME = ("x", "y", "z", "rx", "ry", "rz")


def _frame(T: np.ndarray) -> dict[str, float]:
    xyz, rxyz = xyz_rxyz_from_frame(T)
    return dict(zip(FRAME, np.r_[xyz, rxyz], strict=True))


def _random_poses(rng: np.random.Generator, n: int, spread_mm: float = 500.0) -> np.ndarray:
    return make_transform(Rotation.random(n, random_state=rng).as_matrix(), rng.uniform(-spread_mm, spread_mm, (n, 3)))


# --- hand–eye -----------------------------------------------------------------------------

def test_hand_eye_recovers_both_frames_exactly():
    rng = np.random.default_rng(0)
    X = _random_poses(rng, 1, 100.0)[0]            # T_flange_tcp
    W = _random_poses(rng, 1, 1000.0)[0]           # T_world_base
    A = _random_poses(rng, 8)                       # T_base_flange
    B = W @ A @ X                                   # T_world_tcp = T_world_base · T_base_flange · T_flange_tcp
    X_est, W_est = hand_eye(A, B)
    np.testing.assert_allclose(X_est, X, atol=1e-9)
    np.testing.assert_allclose(W_est, W, atol=1e-8)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(3, 12))
def test_hand_eye_exact_for_any_frames(seed, n):
    """Property: for random frames and N ≥ 3 random flange poses the closed form is exact."""
    rng = np.random.default_rng(seed)
    X, W, A = _random_poses(rng, 1, 200.0)[0], _random_poses(rng, 1, 2000.0)[0], _random_poses(rng, n)
    X_est, W_est = hand_eye(A, W @ A @ X)
    np.testing.assert_allclose(X_est, X, atol=1e-7)
    np.testing.assert_allclose(W_est, W, atol=1e-6)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), batch=st.sampled_from([(), (1,), (5,), (2, 3)]))
def test_look_at_frames(seed, batch):
    """Property, over batch shapes: a proper rotation whose z axis points at the target and
    whose image-down axis y leans away from `up`; roll turns about z only."""
    rng = np.random.default_rng(seed)
    eye, target = rng.uniform(-1e3, 1e3, batch + (3,)), rng.uniform(-1e3, 1e3, batch + (3,))
    up, roll = rng.normal(size=3), rng.uniform(-np.pi, np.pi, batch)
    T = look_at(eye, target, up, roll)
    assert T.shape == batch + (4, 4)
    R = T[..., :3, :3]
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    d = (target - eye) / np.linalg.norm(target - eye, axis=-1, keepdims=True)
    np.testing.assert_allclose(R[..., :, 2], d, atol=1e-12)
    np.testing.assert_allclose(T[..., :3, 3], eye)
    y0 = look_at(eye, target, up)[..., :3, 1]
    assert np.all(np.einsum("...i,i->...", y0, up) <= 1e-12)
    np.testing.assert_allclose(np.einsum("...i,...i->...", y0, R[..., :, 1]), np.cos(roll), atol=1e-12)


def test_hand_eye_degrades_gracefully_with_noise():
    """With 0.1 mm / 0.1 mrad pose noise over 20 poses the closed form lands within about a mm
    and a mrad: close enough for LM, which is all it is for."""
    rng = np.random.default_rng(1)
    X, W, A = _random_poses(rng, 1, 100.0)[0], _random_poses(rng, 1, 1000.0)[0], _random_poses(rng, 20)
    noise = make_transform(Rotation.from_rotvec(rng.normal(0, 1e-4, (20, 3))).as_matrix(), rng.normal(0, 0.1, (20, 3)))
    X_est, W_est = hand_eye(A, noise @ (W @ A @ X))
    dt, dr = board_pose_errors(np.stack([X_est, W_est]), np.stack([X, W]))
    assert dt.max() < 1.0 and dr.max() < 1e-3


def test_hand_eye_errors():
    rng = np.random.default_rng(2)
    A = make_transform(np.broadcast_to(np.eye(3), (5, 3, 3)), rng.uniform(-500, 500, (5, 3)))  # translations only
    with pytest.raises(ValueError, match="too alike to fix the rotations"):
        hand_eye(A, A)
    with pytest.raises(ValueError, match="N >= 3"):
        hand_eye(A[:2], A[:2])
    with pytest.raises(ValueError, match="rotation"):
        with_hand_eye(load_robot("ur5"), measure_exact(load_robot("ur5"), np.zeros((3, 6))).position_only())


def test_with_hand_eye_recovers_base_and_tool_of_a_robot():
    """On exact poses of the nominal arm with unknown base and tool, the warm start is exact."""
    nominal = load_robot("ur5")
    rng = np.random.default_rng(3)
    true = nominal.with_frames(base=_frame(_random_poses(rng, 1, 800.0)[0]),
                               tool=_frame(_random_poses(rng, 1, 80.0)[0]))
    data = measure_exact(true, rng.uniform(-2.0, 2.0, (6, 6)))
    start = with_hand_eye(nominal, data)
    np.testing.assert_allclose(forward_kinematics(start, data.q), forward_kinematics(true, data.q), atol=1e-8)


# --- PnP ----------------------------------------------------------------------------------

CAM = CameraIntrinsics(fx=1400.0, fy=1400.0, cx=648.5, cy=474.2, width=1280, height=960, dist=(-0.22, 0.09, 0, 0, 0))
BOARD = Chessboard(cols=9, rows=6, square=40.0)
CENTRE = np.array([160.0, 100.0, 0.0])


def _view(distance: float, tilt_deg: float, phi: float, roll: float) -> np.ndarray:
    """T_cam_board: the camera `distance` mm from the board centre, `tilt_deg` off its normal."""
    t = np.radians(tilt_deg)
    eye = CENTRE + distance * np.array([np.sin(t) * np.cos(phi), np.sin(t) * np.sin(phi), -np.cos(t)])
    return invert_transform(look_at(eye, CENTRE, np.array([0.0, -1.0, 0.0]), roll))


def test_pnp_on_exact_projections():
    T = _view(800.0, 25.0, 0.7, 0.3)
    uv = project_board(CAM, T[None], BOARD.object_points())[0]
    pose = estimate_board_pose(CAM, BOARD.object_points(), uv)
    np.testing.assert_allclose(pose.T_cam_board, T, atol=1e-6)
    assert pose.rms_px < 1e-6
    np.testing.assert_allclose(pose.T_board_cam, invert_transform(T), atol=1e-6)


def test_pnp_refuses_what_does_not_fit():
    T = _view(800.0, 25.0, 0.7, 0.3)
    uv = project_board(CAM, T[None], BOARD.object_points())[0]
    swapped = uv.copy()
    swapped[[0, 53]] = uv[[53, 0]]                 # two corners matched the wrong way round
    with pytest.raises(PoseError, match=r"reprojection RMS .* exceeds 1\.0 px"):
        estimate_board_pose(CAM, BOARD.object_points(), swapped)
    with pytest.raises(PoseError, match=r"behind the camera|exceeds 1\.0 px"):
        estimate_board_pose(CAM, BOARD.object_points(), np.random.default_rng(0).permutation(uv))
    with pytest.raises(ValueError, match=r"got \(54, 3\) and \(53, 2\)"):
        estimate_board_pose(CAM, BOARD.object_points(), uv[:-1])


def test_pnp_covariance_matches_monte_carlo():
    """The declared σ of the camera position (from s²(JᵀJ)⁻¹) matches the scatter of 300 PnP
    solutions under 0.1 px Gaussian corner noise. The sample σ of 300 draws is within ~4 %
    (1/√(2·300)) of the truth at 1σ; 15 % is about 3.5σ."""
    T = _view(900.0, 30.0, 2.0, -0.4)
    p = BOARD.object_points()
    uv = project_board(CAM, T[None], p)[0]
    rng = np.random.default_rng(4)
    centres, predicted = [], []
    for _ in range(300):
        pose = estimate_board_pose(CAM, p, uv + rng.normal(0.0, 0.1, uv.shape))
        centres.append(pose.T_board_cam[:3, 3])
        predicted.append(np.sqrt(np.diag(pose.covariance)[:3]))
    observed = np.std(centres, axis=0)
    np.testing.assert_allclose(observed, np.mean(predicted, axis=0), rtol=0.15)


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(CAM, BOARD, supersample=6, blur_px=1.0)


def test_board_pose_from_rendered_images_600_to_1000_mm(renderer):
    """Seed 001 reports 0.2–0.4 mm at 600–1000 mm (752 × 582 px). Here (1280 × 960 px, exact
    intrinsics, corners ~0.03 px) the camera centre comes out within 0.2 mm, the board within
    0.1 mm and 0.01°, each also within 5σ of the pose's own declared covariance."""
    rng = np.random.default_rng(5)
    for distance, tilt in ((600.0, 15.0), (750.0, 30.0), (900.0, 20.0), (1000.0, 35.0)):
        T = _view(distance, tilt, rng.uniform(0, 2 * np.pi), rng.uniform(-0.5, 0.5))
        det = BOARD.detect(renderer.render(T, rng=rng))
        assert det.found, det.reason
        pose = estimate_board_pose(CAM, BOARD.object_points(), det.image_points)
        dt, dr = board_pose_errors(pose.T_cam_board[None], T[None])
        centre_err = np.linalg.norm(pose.T_board_cam[:3, 3] - invert_transform(T)[:3, 3])
        assert dt[0] < 0.1 and np.degrees(dr[0]) < 0.01
        assert centre_err < 0.2
        assert centre_err < 5 * np.sqrt(3) * pose.position_sigma_mm
        assert 0.02 < pose.rms_px < 0.1


def test_camera_measurements_are_the_inverse_board_poses():
    Ts = np.stack([_view(d, 20.0, 1.0, 0.0) for d in (700.0, 800.0, 900.0)])
    p = BOARD.object_points()
    rng = np.random.default_rng(6)
    poses = [estimate_board_pose(CAM, p, project_board(CAM, T[None], p)[0] + rng.normal(0, 0.05, (54, 2))) for T in Ts]
    q = np.zeros((3, 6))
    data = camera_measurements(q, poses, ids=["a", "b", "c"])
    np.testing.assert_allclose(data.position, [invert_transform(pp.T_cam_board)[:3, 3] for pp in poses])
    assert data.meta["world"] == "board" and data.meta["tcp"] == "camera"
    assert data.meta["position_sigma_mm"] == pytest.approx(np.sqrt(np.mean([pp.position_sigma_mm**2 for pp in poses])))
    assert 0 < data.meta["rotation_sigma_rad"] < 1e-3
    with pytest.raises(ValueError, match="at least one board pose"):
        camera_measurements(q[:0], [])
    exact = pose_measurements(q, invert_transform(Ts), position_sigma_mm=0.1, rotation_sigma_rad=1e-4)
    assert exact.meta["position_sigma_mm"] == 0.1 and exact.has_orientation


# --- stereo (seed 000 §5): fixed rig, board on the flange ---------------------------------

LEFT = CameraIntrinsics(800.0, 800.0, 318.0, 242.0, 640, 480, (-0.10, 0.02, 0, 0, 0))
RIGHT = CameraIntrinsics(810.0, 808.0, 325.0, 236.0, 640, 480, (-0.12, 0.03, 0, 0, 0))
SMALL = Chessboard(cols=8, rows=5, square=25.0)
SMALL_CENTRE = np.array([87.5, 50.0, 0.0])
# the right camera 250 mm to the right of the left one, turned 8° inwards
T_RIGHT_LEFT = invert_transform(make_transform(Rotation.from_euler("y", -8.0, degrees=True).as_matrix(),
                                               [250.0, 0.0, 0.0]))


def _board_views(rng: np.random.Generator, n: int) -> np.ndarray:
    """T_left_board: the board 700–900 mm in front of the rig, facing it within ~20°."""
    out = []
    for _ in range(n):
        c = np.array([rng.uniform(60, 190), rng.uniform(-50, 50), rng.uniform(700, 900)])
        d = np.array([rng.uniform(-0.35, 0.35), rng.uniform(-0.35, 0.35), 1.0])
        out.append(look_at(c, c + d, np.array([0.0, -1.0, 0.0]), rng.uniform(-0.5, 0.5))
                   @ make_transform(np.eye(3), -SMALL_CENTRE))
    return np.stack(out)


@pytest.fixture(scope="module")
def stereo_calibration():
    rl, rr = Renderer(LEFT, SMALL, blur_px=1.0), Renderer(RIGHT, SMALL, blur_px=1.0)
    rng = np.random.default_rng(7)
    left, right, poses = [], [], []
    for T in _board_views(rng, 10):
        dl, dr = SMALL.detect(rl.render(T, rng=rng)), SMALL.detect(rr.render(T_RIGHT_LEFT @ T, rng=rng))
        if dl.found and dr.found:
            left.append(dl.image_points)
            right.append(dr.image_points)
            poses.append(T)
    assert len(left) >= 6
    return calibrate_stereo(SMALL.object_points(), left, right, LEFT, RIGHT), left, right, np.stack(poses)


def test_stereo_calibration_and_triangulation(stereo_calibration):
    cal, left, right, poses = stereo_calibration
    rig = cal.rig
    # T_right_left from ~8 views: depth-like error of the baseline ~ z·σ/(f·√(points)) ≪ 0.5 mm
    dt, dr = board_pose_errors(rig.T_right_left[None], T_RIGHT_LEFT[None])
    assert dt[0] < 0.5 and np.degrees(dr[0]) < 0.02
    assert rig.baseline_mm == pytest.approx(np.linalg.norm(T_RIGHT_LEFT[:3, 3]), abs=0.3)
    assert cal.per_view_rms_px.shape == (len(left), 2) and cal.rms_px < 0.1
    # triangulated points: depth σ ≈ z²·σ_px/(f·b) ≈ 0.1 mm at 800 mm; 0.5 mm bounds every point
    p_true = (poses[0][:3, :3] @ SMALL.object_points().T).T + poses[0][:3, 3]
    assert np.linalg.norm(rig.triangulate(left[0], right[0]) - p_true, axis=1).max() < 0.5
    # the rigid fit averages 40 points: ~0.1 mm; its tilt is depth error over the board's
    # ±100 mm half-width, and depth errors of neighbouring points share the rig's calibration
    # error, so ~1 mrad is the scale (measured 0.75 mrad)
    T, rms = rig.board_pose(SMALL.object_points(), left[0], right[0])
    dt, dr = board_pose_errors(T[None], poses[0][None])
    assert dt[0] < 0.15 and dr[0] < 2e-3 and rms < 0.2
    with pytest.raises(ValueError, match="matched pixel arrays of one shape"):
        rig.triangulate(left[0], right[0][:-1])
    with pytest.raises(ValueError, match="N >= 3 matched views"):
        calibrate_stereo(SMALL.object_points(), left[:2], right[:2], LEFT, RIGHT)
    with pytest.raises(ValueError, match=r"T_right_left with shape \(4, 4\)"):
        StereoRig(LEFT, RIGHT, np.stack([T_RIGHT_LEFT] * 2))


def test_stereo_campaign_full_pose_identification(stereo_calibration):
    """Seed 000's set-up turned around: fixed rig, board on the flange of an RS010N. Board poses
    from the calibrated rig (corners with 0.05 px noise) identify the full model; held-out
    poses then agree with the true robot to ~0.1 mm, from ~1 mm after the hand–eye start."""
    rig = stereo_calibration[0].rig
    rng = np.random.default_rng(8)
    T_base_left = look_at(np.array([1700.0, -125.0, 450.0]), np.array([900.0, 0.0, 400.0]), np.array([0.0, 0.0, 1.0]))
    R = np.diag([1.0, -1.0, -1.0])                                   # printed face along flange z
    T_flange_board = make_transform(R, np.array([0.0, 0.0, 40.0]) - R @ SMALL_CENTRE)
    nominal = load_robot("rs010n")
    arm = nominal.with_frames(tool=_frame(T_flange_board))
    targets = T_base_left @ _board_views(rng, 80)
    ik = inverse_kinematics(arm, targets, np.radians([0.0, 0.0, 0.0, 0.0, -90.0, 0.0]), max_iter=200)
    lim = arm.joint_limits
    ok = ik.converged & np.all((ik.q > lim[:, 0]) & (ik.q < lim[:, 1]), axis=1)
    ok[ok] &= joint_conditioning(arm, ik.q[ok]) > 0.05
    q = ik.q[ok][:45]
    assert len(q) == 45
    links = [n for n, g in zip(nominal.param_names, nominal.param_groups, strict=True) if g not in ("base", "tool")]
    true = perturb(nominal, None, rng, names=links).with_frames(base=_frame(invert_transform(T_base_left)),
                                                                tool=_frame(T_flange_board))
    T_left_board = forward_kinematics(true, q)
    p = SMALL.object_points()
    measured = []
    for T in T_left_board:
        ul = project_board(LEFT, T[None], p)[0] + rng.normal(0, 0.05, (len(p), 2))
        ur = project_board(RIGHT, (T_RIGHT_LEFT @ T)[None], p)[0] + rng.normal(0, 0.05, (len(p), 2))
        measured.append(rig.board_pose(p, ul, ur)[0])
    data = pose_measurements(q[:30], np.stack(measured[:30]), position_sigma_mm=0.05, rotation_sigma_rad=1e-4)
    start = with_hand_eye(nominal, data)
    result = identify(start, data, parameters="full")
    T_true = forward_kinematics(true, q[30:])
    before = error_stats(forward_kinematics(start, q[30:])[:, :3, 3] - T_true[:, :3, 3])
    after = error_stats(forward_kinematics(result.robot, q[30:])[:, :3, 3] - T_true[:, :3, 3])
    assert result.converged
    assert before.mean > 0.5
    assert after.mean < 0.15 and after.mean < 0.2 * before.mean
