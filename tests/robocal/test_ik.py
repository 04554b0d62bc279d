"""Tests for robocal.ik: round trips FK -> IK -> FK on RS010N-like (MDH) and UR5-like (DH) arms."""

from __future__ import annotations

import numpy as np
import pytest

from robocal import kinematics
from robocal.geometry import rotation_error
from robocal.ik import inverse_kinematics
from robocal.measure.virtual import perturb, sample_joints
from robocal.robot import Joint, Robot

deg = np.deg2rad


def rs010n() -> Robot:
    """Seed 002 Table I geometry: MDH with β on joint 2, tool 100 mm along the flange z."""
    theta, alpha = deg([0, -90, 0, 0, 90, 0]), deg([-90, 0, -90, 90, -90, 0])
    a, d = [100, 650, 0, 0, 0, 0], [0, 0, 0, 700, 0, 0]
    rows = [dict(theta=t, d=di, a=ai, alpha=al) for t, di, ai, al in zip(theta, d, a, alpha, strict=True)]
    rows[1]["beta"] = 0.0
    return Robot.from_table("RS010N", "mdh", [Joint()] * 6, rows, tool=dict(z=100.0), beta_joints=(2,))


def ur5() -> Robot:
    d = [89.159, 0, 0, 109.15, 94.65, 82.3]
    a = [0, -425.0, -392.25, 0, 0, 0]
    alpha = deg([90, 0, 0, 90, -90, 0])
    return Robot.from_table("UR5", "dh", [Joint()] * 6,
                            [dict(d=di, a=ai, alpha=al) for di, ai, al in zip(d, a, alpha, strict=True)])


ROBOTS = pytest.mark.parametrize("make", [rs010n, ur5], ids=["RS010N", "UR5"])


def fk_errors(robot: Robot, q: np.ndarray, T_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (mm) and rotation (rad) error norms of FK(q) against the targets, recomputed here."""
    T = kinematics.forward_kinematics(robot, q)
    dp = np.linalg.norm(T[:, :3, 3] - T_target[:, :3, 3], axis=1)
    dr = np.linalg.norm(rotation_error(T_target[:, :3, :3], T[:, :3, :3]), axis=1)
    return dp, dr


@ROBOTS
def test_round_trip_from_nearby_seeds(make) -> None:
    robot = make()
    rng = np.random.default_rng(2024)
    q_true = sample_joints(robot, 200, rng)
    T_target = kinematics.forward_kinematics(robot, q_true)
    q0 = q_true + 0.05 * rng.choice([-1.0, 1.0], q_true.shape)  # every joint 0.05 rad off
    res = inverse_kinematics(robot, T_target, q0)
    assert res.q.shape == (200, 6) and res.converged.shape == (200,) and res.iterations.shape == (200,)
    assert res.converged.all()
    dp, dr = fk_errors(robot, res.q, T_target)
    assert dp.max() < 1e-8 and dr.max() < 1e-10
    # The reported errors are the true ones.
    np.testing.assert_allclose(res.position_error_mm, dp, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.rotation_error_rad, dr, rtol=0, atol=1e-13)
    # From 0.05 rad the solution found is the one the targets came from (no branch jump),
    # except possibly a few poses close to a singularity, where solutions crowd together.
    back = np.abs(res.q - q_true).max(axis=1) < 1e-6
    assert back.mean() >= 0.97
    assert (res.iterations <= 100).all() and np.median(res.iterations) <= 10


@ROBOTS
def test_true_robot_reaches_nominal_targets(make) -> None:
    """Target correction: move a robot ~0.5 mm / 0.5 mrad off nominal onto nominal-FK targets.

    Only well-conditioned poses are demanded. Near a singular surface the FK map folds and a
    target a few mm off may lie on its empty side (no solution nearby at all: checked with
    scipy's LM from 30 restarts while writing this test). A step Δx/σ_min (σ_min of the Jacobian
    with rotation rows × L) stays in the linear regime when L·(Δx/σ_min)² ≪ Δx, i.e.
    σ_min² ≫ L·Δx ≈ 1.5 m × 2 mm: σ_min ≥ 50 mm/rad (about 70 % of uniform samples).
    """
    nominal = make()
    rng = np.random.default_rng(7)
    true = perturb(nominal, None, rng)
    q_nom = sample_joints(nominal, 400, rng)
    L = sum(abs(nominal.value(n))
            for n, qn, g in zip(nominal.param_names, nominal.param_quantities, nominal.param_groups, strict=True)
            if qn == "length" and g != "base")
    _, J = kinematics.joint_jacobian(nominal, q_nom)
    J[:, 3:] *= L
    well = np.linalg.svd(J, compute_uv=False)[:, -1] >= 50.0
    q_nom = q_nom[well][:200]
    assert q_nom.shape == (200, 6)
    T_target = kinematics.forward_kinematics(nominal, q_nom)
    # Not a trivial problem: at the nominal joints the true TCP misses by about a millimetre.
    assert np.median(np.linalg.norm(kinematics.tcp_position(true, q_nom) - T_target[:, :3, 3], axis=1)) > 0.5
    res = inverse_kinematics(true, T_target, q_nom)
    assert res.converged.all()
    dp, dr = fk_errors(true, res.q, T_target)
    assert dp.max() < 1e-8 and dr.max() < 1e-10
    assert np.abs(res.q - q_nom).max() < 0.05  # a correction, not another branch
    # Passing the true parameters to the nominal robot is the same problem.
    res2 = inverse_kinematics(nominal, T_target, q_nom, params=true.params)
    np.testing.assert_allclose(res2.q, res.q, rtol=0, atol=1e-12)


@ROBOTS
def test_position_only(make) -> None:
    robot = make()
    rng = np.random.default_rng(11)
    q_true = sample_joints(robot, 200, rng)
    T_target = kinematics.forward_kinematics(robot, q_true)
    q0 = q_true + 0.05 * rng.choice([-1.0, 1.0], q_true.shape)
    res = inverse_kinematics(robot, T_target[:, :3, 3], q0)
    assert res.converged.all()
    p = kinematics.tcp_position(robot, res.q)
    assert np.linalg.norm(p - T_target[:, :3, 3], axis=1).max() < 1e-8
    assert np.isnan(res.rotation_error_rad).all()  # no target orientation given
    # Three equations, six joints: the damped steps stay near the seed — no farther from it
    # (in the median, clearly closer) than the full-pose solution the targets came from.
    ratio = np.linalg.norm(res.q - q0, axis=1) / np.linalg.norm(q_true - q0, axis=1)
    assert np.median(ratio) < 0.9 and np.quantile(ratio, 0.9) < 1.05
    # position_only with full targets: same positions reached, orientation left free but reported.
    res_T = inverse_kinematics(robot, T_target, q0, position_only=True)
    assert res_T.converged.all() and res_T.position_error_mm.max() < 1e-8
    _, dr = fk_errors(robot, res_T.q, T_target)
    np.testing.assert_allclose(res_T.rotation_error_rad, dr, rtol=0, atol=1e-12)
    assert dr.max() > 1e-3  # orientation was really not enforced


def test_converged_poses_stop_and_unreachable_poses_report_failure() -> None:
    robot = ur5()
    rng = np.random.default_rng(3)
    q_true = sample_joints(robot, 3, rng)
    T_target = kinematics.forward_kinematics(robot, q_true)
    T_target[2, :3, 3] = [5000.0, 0.0, 0.0]  # beyond reach (≈ 1 m)
    q0 = q_true.copy()
    q0[1] += 0.05
    res = inverse_kinematics(robot, T_target, q0)
    np.testing.assert_array_equal(res.q[0], q_true[0])  # exact at the seed: never moved
    assert res.iterations[0] == 0
    assert res.converged[:2].all() and not res.converged[2]
    assert res.position_error_mm[2] > 3000.0
    assert res.iterations.max() <= 100
    res0 = inverse_kinematics(robot, T_target, q0, max_iter=0)
    np.testing.assert_array_equal(res0.q, q0)
    assert not res0.converged[1:].any()


def test_single_seed_broadcasts() -> None:
    robot = rs010n()
    q_true = np.array([[0.1, -0.2, 0.3, 0.4, 0.5, 0.6], [0.12, -0.18, 0.33, 0.41, 0.52, 0.58]])
    res = inverse_kinematics(robot, kinematics.forward_kinematics(robot, q_true), q_true[0] + 0.01)
    assert res.converged.all()
    np.testing.assert_allclose(res.q, q_true, rtol=0, atol=1e-8)


def test_shape_errors() -> None:
    robot = ur5()
    T = kinematics.forward_kinematics(robot, np.zeros((3, 6)))
    expected = r"expected T_target with shape \(N, 4, 4\) or p_target with shape \(N, 3\)"
    with pytest.raises(ValueError, match=expected + r", got \(4, 4\)"):
        inverse_kinematics(robot, T[0], np.zeros(6))
    with pytest.raises(ValueError, match=r"got \(3, 3, 4\)"):
        inverse_kinematics(robot, T[:, :3, :], np.zeros(6))
    with pytest.raises(ValueError, match=r"expected q0 with shape \(3, 6\) or \(6,\), got \(3, 5\)"):
        inverse_kinematics(robot, T, np.zeros((3, 5)))
    with pytest.raises(ValueError, match=r"expected q0 with shape \(3, 6\) or \(6,\), got \(2, 6\)"):
        inverse_kinematics(robot, T[:, :3, 3], np.zeros((2, 6)))
    with pytest.raises(ValueError, match=rf"expected params with shape \({robot.n_params},\), got \(3,\)"):
        inverse_kinematics(robot, T, np.zeros(6), params=np.zeros(3))
    bad = T.copy()
    bad[1, 0, 3] = np.nan
    with pytest.raises(ValueError, match="target must be finite"):
        inverse_kinematics(robot, bad, np.zeros(6))
    with pytest.raises(ValueError, match="q0 must be finite"):
        inverse_kinematics(robot, T, np.full(6, np.inf))
    with pytest.raises(ValueError, match="tol_mm > 0"):
        inverse_kinematics(robot, T, np.zeros(6), tol_mm=0.0)
