"""Tests for robocal.measure.virtual: joint sampling, error injection, instrument noise.

Statistical tolerances: the sample standard deviation of N draws has relative standard error
≈ 1/√(2N) for Gaussian noise (0.5 % at N = 20000; less for uniform noise), so "within 3 %"
is a ≥ 6-sigma bound — it fails for a wrong σ, a wrong w/√3, or a missing noise term, not by
chance. All generators are seeded.
"""

from __future__ import annotations

from dataclasses import FrozenInstanceError

import numpy as np
import pytest

from robocal import kinematics
from robocal.geometry import rotation_error
from robocal.measure.virtual import (
    DEFAULT_SIGMA,
    LASER_TRACKER,
    SEED000_POSE,
    Instrument,
    measure,
    measure_exact,
    perturb,
    sample_joints,
    simulate_campaign,
)
from robocal.robot import Joint, Robot

N = 20000


def arm() -> Robot:
    """A 6-joint MDH arm (RS010N-like) with asymmetric, one huge (±360°) and one prismatic limit."""
    joints = [Joint(lower=-np.deg2rad(165), upper=np.deg2rad(165)), Joint(lower=-1.0, upper=2.0),
              Joint(lower=-2 * np.pi, upper=2 * np.pi), Joint("prismatic", lower=100.0, upper=400.0),
              Joint(lower=-0.5, upper=0.2), Joint(lower=-2 * np.pi, upper=np.pi)]
    rows = [dict(alpha=-np.pi / 2, a=100.0), dict(theta=-np.pi / 2, a=650.0, beta=0.0), dict(alpha=-np.pi / 2),
            dict(alpha=np.pi / 2), dict(theta=np.pi / 2, alpha=-np.pi / 2), dict()]
    return Robot.from_table("arm", "mdh", joints, rows, tool=dict(z=100.0), beta_joints=(2,),
                            compensable=())


# ---------------------------------------------------------------------------- joints

def test_sample_joints_inside_shrunk_limits() -> None:
    robot = arm()
    q = sample_joints(robot, N, np.random.default_rng(0), margin=0.1)
    assert q.shape == (N, 6)
    lo, hi = robot.joint_limits.T.copy()
    # ±360° is sampled on ±π; [−2π, π] (3π wide) on the 2π window centred on −π/2.
    lo[2], hi[2] = -np.pi, np.pi
    lo[5], hi[5] = -np.pi / 2 - np.pi, -np.pi / 2 + np.pi
    span = hi - lo
    assert (q >= lo + 0.1 * span).all() and (q <= hi - 0.1 * span).all()
    # … and fills that interval (uniform: the extremes come within 0.1 % of its ends).
    assert (q.min(axis=0) - (lo + 0.1 * span) < 1e-3 * span).all()
    assert ((hi - 0.1 * span) - q.max(axis=0) < 1e-3 * span).all()
    np.testing.assert_allclose(q.std(axis=0), 0.8 * span / np.sqrt(12), rtol=0.03)


def test_sample_joints_reproducible_and_validated() -> None:
    robot = arm()
    np.testing.assert_array_equal(sample_joints(robot, 5, 42), sample_joints(robot, 5, np.random.default_rng(42)))
    q0 = sample_joints(robot, 1000, 1, margin=0.0)
    assert (q0[:, 3] >= 100.0).all() and (q0[:, 3] <= 400.0).all()
    with pytest.raises(ValueError, match=r"expected 0 <= margin < 0.5, got 0.5"):
        sample_joints(robot, 5, 0, margin=0.5)
    with pytest.raises(ValueError, match=r"expected n >= 1 joint vectors, got 0"):
        sample_joints(robot, 0, 0)


# ---------------------------------------------------------------------- perturbation

def test_perturbation_statistics() -> None:
    robot = arm()
    rng = np.random.default_rng(1)
    errors = np.array([perturb(robot, None, rng).params - robot.params for _ in range(600)])
    angle = robot.is_angle()
    # 600 robots × ~18 parameters per quantity ≈ 1.1e4 draws: standard error of σ̂ ≈ 0.7 %.
    np.testing.assert_allclose(errors[:, ~angle].std(), DEFAULT_SIGMA[0], rtol=0.03)
    np.testing.assert_allclose(errors[:, angle].std(), DEFAULT_SIGMA[1], rtol=0.03)
    assert abs(errors[:, ~angle].mean()) < 4 * DEFAULT_SIGMA[0] / np.sqrt(errors[:, ~angle].size)
    # Independent parameters: correlations of ±4/√600 at most.
    C = np.corrcoef(errors.T)
    assert np.abs(C - np.eye(len(C))).max() < 4 / np.sqrt(600) * 1.5


def test_perturb_per_name_overrides_and_restriction() -> None:
    robot = arm()
    rng = np.random.default_rng(2)
    names = ["d_off[4]", "theta_off[2]", "tool.z", "beta[2]"]
    sigma = {"d_off[4]": 2.0, "beta[2]": 1e-4, "length": 0.1}
    errs = np.array([perturb(robot, sigma, rng, names=names).params - robot.params for _ in range(2000)])
    others = np.ones(robot.n_params, dtype=bool)
    others[robot.indices(names)] = False
    assert (errs[:, others] == 0.0).all()  # untouched parameters stay exactly nominal
    sd = dict(zip(names, errs[:, robot.indices(names)].std(axis=0), strict=True))
    # 2000 draws: standard error 1.6 %, so 6 % is ~4 sigma.
    np.testing.assert_allclose([sd["d_off[4]"], sd["beta[2]"], sd["tool.z"], sd["theta_off[2]"]],
                               [2.0, 1e-4, 0.1, DEFAULT_SIGMA[1]], rtol=0.06)
    true = perturb(robot, (1.0, 2e-3), 3)
    assert true.meta["perturbation"]["a[2]"] == 1.0 and true.meta["perturbation"]["alpha[1]"] == 2e-3
    assert true.n_params == robot.n_params and true.name == robot.name
    np.testing.assert_array_equal(perturb(robot, None, 5).params, perturb(robot, None, 5).params)


def test_perturb_errors() -> None:
    robot = arm()
    with pytest.raises(ValueError, match="unknown parameter 'd\\[9\\]'"):
        perturb(robot, {"d[9]": 1.0}, 0)
    with pytest.raises(ValueError, match="unknown parameter 'foo'"):
        perturb(robot, None, 0, names=["a[1]", "foo"])
    with pytest.raises(ValueError, match=r"sigma given for parameter\(s\) \['a\[1\]'\] that are not in names"):
        perturb(robot, {"a[1]": 1.0}, 0, names=["a[2]"])
    with pytest.raises(ValueError, match=r"finite and >= 0, got \{.a\[1\].: -1.0\}"):
        perturb(robot, {"a[1]": -1.0}, 0)
    with pytest.raises(ValueError, match="expected sigma as"):
        perturb(robot, (1.0, 2.0, 3.0), 0)


# ------------------------------------------------------------------------ instruments

def test_gaussian_pose_noise_statistics() -> None:
    robot = arm()
    rng = np.random.default_rng(3)
    q = sample_joints(robot, N, rng)
    inst = Instrument("pose", "gaussian", 0.05, 0.002)
    meas = measure(robot, q, inst, rng)
    T = kinematics.forward_kinematics(robot, q)
    dp = meas.position - T[:, :3, 3]
    dr = rotation_error(meas.rotation, T[:, :3, :3])  # = the rotation-vector noise (world frame)
    np.testing.assert_allclose(dp.std(axis=0), 0.05, rtol=0.03)
    np.testing.assert_allclose(dr.std(axis=0), 0.002, rtol=0.03)
    assert (np.abs(dp.mean(axis=0)) < 4 * 0.05 / np.sqrt(N)).all()
    assert abs(np.corrcoef(dp[:, 0], dr[:, 0])[0, 1]) < 4 / np.sqrt(N)
    assert meas.meta["instrument"] == {"kind": "pose", "noise": "gaussian", "position_sigma_mm": 0.05,
                                       "rotation_sigma_rad": 0.002}
    assert meas.has_orientation and meas.n_poses == N


def test_uniform_noise_is_bounded_with_std_w_over_sqrt3() -> None:
    robot = arm()
    rng = np.random.default_rng(4)
    q = sample_joints(robot, N, rng)
    meas = measure(robot, q, SEED000_POSE, rng)  # seed 000: U[−0.1, 0.1] mm, U[−0.001, 0.001] rad
    T = kinematics.forward_kinematics(robot, q)
    dp = meas.position - T[:, :3, 3]
    dr = rotation_error(meas.rotation, T[:, :3, :3])
    # World-frame application keeps each rotation-vector component inside ±w; body-frame noise
    # (R_true · exp(n)) would show up here rotated by R_true and break the bound.
    assert np.abs(dp).max() <= 0.1 and np.abs(dr).max() <= 0.001 * (1 + 1e-9)
    assert np.abs(dp).max() > 0.0999 and np.abs(dr).max() > 0.000999  # the bound is the half-width
    np.testing.assert_allclose(dp.std(axis=0), 0.1 / np.sqrt(3), rtol=0.03)
    np.testing.assert_allclose(dr.std(axis=0), 0.001 / np.sqrt(3), rtol=0.03)


def test_tracker_measures_positions_only() -> None:
    robot = arm()
    rng = np.random.default_rng(5)
    q = sample_joints(robot, N, rng)
    meas = measure(robot, q, LASER_TRACKER, rng, ids=[f"p{i}" for i in range(N)])
    assert meas.rotation is None and not meas.has_orientation
    assert meas.ids[7] == "p7"
    dp = meas.position - kinematics.tcp_position(robot, q)
    np.testing.assert_allclose(dp.std(axis=0), LASER_TRACKER.position_sigma_mm, rtol=0.03)


def test_measure_exact_is_fk() -> None:
    robot = perturb(arm(), None, 6)
    q = sample_joints(robot, 50, 7)
    meas = measure_exact(robot, q)
    T = kinematics.forward_kinematics(robot, q)
    np.testing.assert_array_equal(meas.position, T[:, :3, 3])
    np.testing.assert_array_equal(meas.rotation, T[:, :3, :3])
    np.testing.assert_array_equal(meas.q, q)
    assert meas.meta["instrument"] == "exact"
    # A noise-free instrument is exact too.
    quiet = measure(robot, q, Instrument("pose", "uniform", 0.0, 0.0), 0)
    np.testing.assert_array_equal(quiet.position, T[:, :3, 3])
    np.testing.assert_allclose(quiet.rotation, T[:, :3, :3], rtol=0, atol=1e-15)


def test_instrument_validation() -> None:
    with pytest.raises(ValueError, match="expected instrument kind 'tracker' or 'pose', got 'camera'"):
        Instrument("camera", "gaussian", 0.1, 0.0)
    with pytest.raises(ValueError, match="expected noise 'gaussian' or 'uniform', got 'laplace'"):
        Instrument("pose", "laplace", 0.1, 0.0)
    with pytest.raises(ValueError, match=r"expected position_sigma_mm finite and >= 0, got -0\.1"):
        Instrument("pose", "gaussian", -0.1, 0.0)
    with pytest.raises(FrozenInstanceError):
        SEED000_POSE.position_sigma_mm = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match=r"expected q with shape \(\.\.\., 6\)"):
        measure(arm(), np.zeros((4, 5)), SEED000_POSE, 0)
    with pytest.raises(ValueError, match=r"expected q with shape \(N, 6\), got \(6,\)"):
        measure(arm(), np.zeros(6), SEED000_POSE, 0)


# ------------------------------------------------------------------------- campaigns

def test_simulate_campaign() -> None:
    nominal = arm()
    true, meas = simulate_campaign(nominal, n_poses=25, rng=8)
    assert meas.n_poses == 25 and meas.has_orientation
    assert not np.array_equal(true.params, nominal.params)
    # The measurements are the TRUE robot's FK plus seed 000's bounded noise.
    dp = meas.position - kinematics.tcp_position(true, meas.q)
    assert np.abs(dp).max() <= 0.1
    assert np.abs(meas.position - kinematics.tcp_position(nominal, meas.q)).max() > 0.1
    true2, meas2 = simulate_campaign(nominal, n_poses=25, rng=8)  # reproducible
    np.testing.assert_array_equal(true2.params, true.params)
    np.testing.assert_array_equal(meas2.position, meas.position)
    q = sample_joints(nominal, 10, 9)
    _, m3 = simulate_campaign(nominal, rng=9, q=q, instrument=LASER_TRACKER, names=["d_off[4]"])
    np.testing.assert_array_equal(m3.q, q)
    assert m3.rotation is None
    with pytest.raises(ValueError, match=r"expected q with shape \(5, 6\), got \(10, 6\)"):
        simulate_campaign(nominal, n_poses=5, rng=0, q=q)
    with pytest.raises(ValueError, match="expected n_poses or q"):
        simulate_campaign(nominal, rng=0)
