"""Identification on virtual robots with known errors (the truth is known, so it is the test)."""

from __future__ import annotations

import numpy as np
import pytest

from robocal.geometry import frame_from_xyz_rxyz, xyz_rxyz_from_frame
from robocal.identify import Cancelled, identify, select_parameters
from robocal.kinematics import forward_kinematics
from robocal.measure.sets import MeasurementSet
from robocal.measure.virtual import Instrument, measure, measure_exact, perturb
from robocal.plan import sample_regular_joints


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def _campaign(robot, n, seed, noise=0.0, sigma=(0.5, 0.5e-3), kind="tracker"):
    rng = np.random.default_rng(seed)
    true = perturb(robot, sigma, rng)
    q = sample_regular_joints(robot, n, rng)
    data = measure(true, q, Instrument(kind, "gaussian", noise, noise / 100.0 if kind == "pose" else 0.0), rng)
    return true, data, rng


def test_exact_data_recovers_true_predictions(rs010n):
    true, data, rng = _campaign(rs010n, 60, seed=1)
    # declared noise 1e-6 mm: only exact redundancies are fixed (see the next test for 0.01 mm)
    res = identify(rs010n, data, noise_mm=1e-6)
    q_val = sample_regular_joints(rs010n, 200, rng)
    err = forward_kinematics(res.robot, q_val)[:, :3, 3] - forward_kinematics(true, q_val)[:, :3, 3]
    # noise-free data and a complete model: the prediction error is at solver precision
    assert np.abs(err).max() < 1e-6
    assert res.rms_mm < 1e-7
    assert res.converged


def test_weak_directions_fixed_by_the_noise_argument(rs010n):
    """With the SMR on the flange axis, the wrist offsets a5/d5 move the TCP by only ~0.003 mm
    per mm over this campaign: at 0.01 mm noise they would be determined to ±4 mm, worse than
    the 1 mm prior, so they are fixed; at 1e-6 mm noise they are fitted."""
    _true, data, _ = _campaign(rs010n, 60, seed=1)
    noisy = identify(rs010n, data, noise_mm=0.01)
    exact = identify(rs010n, data, noise_mm=1e-6)
    weak = [s for s in noisy.identifiability.singular_values if 1e-5 < s < 0.01]
    assert weak, noisy.identifiability.singular_values
    assert len(exact.fitted) > len(noisy.fitted)
    assert noisy.identifiability.threshold == pytest.approx(0.01)


def test_minimal_parameter_set_recovers_true_values(rs010n):
    """With the redundant parameters removed, the fitted values equal the true ones."""
    rng = np.random.default_rng(2)
    names = ["a[1]", "a[2]", "d[4]", "alpha[2]", "beta[2]", "theta_off[2]", "theta_off[3]", "tool.x", "tool.z"]
    true = perturb(rs010n, (0.5, 0.5e-3), rng, names=names)
    data = measure_exact(true, sample_regular_joints(rs010n, 40, rng)).position_only()
    res = identify(rs010n, data, parameters=names, noise_mm=0.01)
    assert set(res.fitted) == set(names)
    idx = rs010n.indices(names)
    np.testing.assert_allclose(res.robot.params[idx], true.params[idx], rtol=0, atol=1e-8)


def test_noise_floor_and_sigma_calibrated(rs010n):
    """Validation error close to the noise; reported σ matches the Monte-Carlo scatter."""
    noise = 0.02
    rng = np.random.default_rng(3)
    true = perturb(rs010n, (0.5, 0.5e-3), rng)
    q_id = sample_regular_joints(rs010n, 50, rng)
    q_val = sample_regular_joints(rs010n, 200, rng)
    p_true_val = forward_kinematics(true, q_val)[:, :3, 3]
    estimates, sigmas, ratios = [], [], []
    tracker = Instrument("tracker", "gaussian", noise, 0.0)
    for _ in range(30):
        res = identify(rs010n, measure(true, q_id, tracker, rng))
        estimates.append(res.robot.value("a[2]"))
        sigmas.append(res.sigma[rs010n.index("a[2]")])
        ratios.append(_rms(forward_kinematics(res.robot, q_val)[:, :3, 3] - p_true_val) / (noise * np.sqrt(3)))
    # the model's own error at new poses is a fraction of the noise (P/N leverage ≈ 25/150)
    assert np.median(ratios) < 0.6
    # σ from s²(JᵀJ)⁻¹ agrees with the scatter over 30 campaigns (χ² spread of a 30-sample std ≈ 13 %)
    assert np.std(estimates, ddof=1) == pytest.approx(np.mean(sigmas), rel=0.35)


def test_rs010n_redundancies_reported(rs010n):
    _, data, _ = _campaign(rs010n, 50, seed=4, noise=0.02)
    res = identify(rs010n, data)
    info = res.identifiability
    red = {r.parameter: r for r in info.redundancies}
    # the parallel axes 2 ‖ 3: Δd2 and Δd3 shift the same line (seed 002 removes Δd2)
    pair = [r for r in info.redundancies if {"d[2]", "d[3]"} <= {r.parameter, *r.combination}]
    assert pair, [r.describe() for r in info.redundancies]
    assert abs(abs(pair[0].coefficients[0]) - 1.0) < 1e-6
    # Δa6 is the tool's x, Δd1 the base's z, Δθ1 the base's rz
    assert red["a[6]"].combination[0] == "tool.x"
    assert red["d[1]"].combination[0] == "base.z"
    assert red["theta_off[1]"].combination[0] == "base.rz"
    # a position-only tracker cannot see the tool orientation
    assert {"tool.rx", "tool.ry", "tool.rz"} <= set(info.unobservable)
    assert set(res.fixed) >= {"d[3]", "a[6]", "tool.rx", "tool.ry", "tool.rz"}
    for name in res.fixed:
        assert res.robot.value(name) == rs010n.value(name)


def test_theta6_does_not_wander(rs010n):
    """θ6 has no effect at nominal (TCP on the flange axis) but a tiny one once tool.x/y move:
    it must stay fixed, not swing to absorb noise through a 0.5 mm lever."""
    _, data, _ = _campaign(rs010n, 50, seed=5, noise=0.02, sigma={"tool.x": 0.5, "tool.y": 0.5,
                                                                   "length": 0.5, "angle": 0.5e-3})
    res = identify(rs010n, data)
    assert "theta_off[6]" in res.identifiability.unobservable
    assert res.robot.value("theta_off[6]") == rs010n.value("theta_off[6]")
    assert "theta_off[6]" not in res.at_estimate.fitted


def test_rank_deficient_campaigns_get_a_report(rs010n):
    _, data, _ = _campaign(rs010n, 3, seed=6, noise=0.02)
    res = identify(rs010n, data)
    assert res.identifiability.rank <= 9
    assert len(res.fitted) <= 9
    assert np.isfinite(res.robot.params).all()
    # one joint never moved: its offset is indistinguishable from the base
    rng = np.random.default_rng(7)
    true = perturb(rs010n, (0.5, 0.5e-3), rng)
    q = sample_regular_joints(rs010n, 40, rng)
    q[:, 1] = 0.3
    res = identify(rs010n, measure_exact(true, q).position_only())
    assert "theta_off[2]" in res.fixed or "a[2]" in res.fixed or res.identifiability.rank < len(res.selected)
    assert np.isfinite(res.sigma).all()


def test_warm_start_finds_a_far_tracker_frame(rs010n):
    """Tracker 3 m away and rotated 120°: the Kabsch registration gives LM its start."""
    rng = np.random.default_rng(8)
    true = perturb(rs010n, (0.5, 0.5e-3), rng)
    T_world_base = frame_from_xyz_rxyz(np.array([2500.0, -1200.0, 400.0]), np.array([0.1, -0.2, 2.1]))
    xyz, rxyz = xyz_rxyz_from_frame(T_world_base)
    true = true.with_frames(base=dict(zip(("x", "y", "z", "rx", "ry", "rz"), [*xyz, *rxyz], strict=True)))
    data = measure_exact(true, sample_regular_joints(rs010n, 50, rng)).position_only()
    res = identify(rs010n, data, noise_mm=1e-6)
    assert res.rms_mm < 1e-6
    np.testing.assert_allclose(forward_kinematics(res.robot, data.q)[:, :3, 3], data.position, atol=1e-5)


def test_angles_come_back_periodic(rs010n):
    _true, data, _ = _campaign(rs010n, 50, seed=9)
    start = rs010n.with_params({"theta_off[2]": rs010n.value("theta_off[2]") + 2 * np.pi})
    res = identify(rs010n, data, start=start, noise_mm=0.01)
    assert abs(res.robot.value("theta_off[2]") - rs010n.value("theta_off[2]")) < 0.01
    assert abs(res.delta()[rs010n.index("theta_off[2]")]) < 0.01


def test_history_decreases_and_callback_cancels(rs010n):
    _, data, _ = _campaign(rs010n, 50, seed=10, noise=0.02)
    seen = []
    res = identify(rs010n, data, callback=lambda f, m: seen.append(f))
    assert res.history[-1] <= res.history[0]
    assert seen[0] == 0.0 and seen[-1] == 1.0 and all(0 <= f <= 1 for f in seen)
    with pytest.raises(Cancelled):
        identify(rs010n, data, callback=lambda f, m: f < 0.3)


def test_robust_loss_resists_outliers(rs010n):
    true, data, rng = _campaign(rs010n, 60, seed=11, noise=0.02)
    pos = data.position.copy()
    pos[:3] += 5.0  # three gross outliers (e.g. a beam break)
    bad = MeasurementSet(q=data.q, position=pos, meta=data.meta)
    q_val = sample_regular_joints(rs010n, 100, rng)
    p_val = forward_kinematics(true, q_val)[:, :3, 3]
    plain = identify(rs010n, bad)
    robust = identify(rs010n, bad, loss="soft_l1", f_scale_mm=0.05)
    e_plain = _rms(forward_kinematics(plain.robot, q_val)[:, :3, 3] - p_val)
    e_robust = _rms(forward_kinematics(robust.robot, q_val)[:, :3, 3] - p_val)
    assert e_robust < 0.5 * e_plain


def test_pose_measurements_identify_tool_orientation(rs010n):
    true, data, _ = _campaign(rs010n, 30, seed=12, noise=0.01, kind="pose")
    res = identify(rs010n, data)
    assert "tool.rz" not in res.identifiability.unobservable
    R_err = forward_kinematics(res.robot, data.q)[:, :3, :3] @ np.swapaxes(
        forward_kinematics(true, data.q)[:, :3, :3], 1, 2)
    angle = np.arccos(np.clip((np.trace(R_err, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert angle.max() < 1e-3  # within a few noise σ (1e-4 rad)


def test_bad_input_is_refused(rs010n):
    _, data, _ = _campaign(rs010n, 10, seed=13)
    wrong = MeasurementSet(q=data.q[:, :5], position=data.position)
    with pytest.raises(ValueError, match="6 joints but the measurements have 5"):
        identify(rs010n, wrong)
    with pytest.raises(ValueError, match="unknown parameter 'a\\[9\\]'"):
        identify(rs010n, data, parameters=["a[9]"])
    with pytest.raises(ValueError, match="unknown parameter selection"):
        select_parameters(rs010n, "everything")
    with pytest.raises(ValueError, match="must be finite"):
        MeasurementSet(q=np.full((2, 6), np.nan), position=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="noise_mm must be a positive"):
        identify(rs010n, data, noise_mm=-1.0)


def test_wrong_units_are_refused(rs010n):
    """Positions in metres read as mm, or joints in degrees read as radians, cannot fit."""
    _, data, _ = _campaign(rs010n, 20, seed=14)
    in_metres = MeasurementSet(q=data.q, position=data.position / 1000.0)
    with pytest.raises(ValueError, match="check the declared units"):
        identify(rs010n, in_metres)
    degrees_as_rad = MeasurementSet(q=np.degrees(data.q), position=data.position)
    with pytest.raises(ValueError, match=r"pose '\d+': joint \d = .* rad is outside the limits .*\(deg vs rad\)"):
        identify(rs010n, degrees_as_rad)


def test_a_second_selection_reuses_the_first_ones_frames_fit(rs010n):
    """`frames_fit_of`: the full model started from the T-10 identification's frames-only fit
    reaches the full model identified from scratch (step 1 is the same fit on the same poses)."""
    nominal = rs010n
    _, data, _ = _campaign(rs010n, 300, 3, noise=0.02)
    t10 = identify(nominal, data, parameters="compensable+frames", noise_mm=0.02)
    fresh = identify(nominal, data, noise_mm=0.02)
    reused = identify(nominal, data, noise_mm=0.02, frames_fit_of=t10)
    fit = nominal.indices(fresh.fitted)
    assert reused.fitted == fresh.fitted
    assert (np.abs(reused.robot.params[fit] - fresh.robot.params[fit]) / fresh.sigma[fit]).max() < 1e-4
    assert reused.registered is t10.registered
    assert np.array_equal(reused.registered.params, fresh.registered.params)
    other = nominal.with_params({"a[2]": nominal.value("a[2]") + 1.0})
    with pytest.raises(ValueError, match="frames_fit_of: expected an identification of this nominal robot"):
        identify(other, data, frames_fit_of=t10)
    with pytest.raises(ValueError, match="on these poses"):
        identify(nominal, data.subset(np.arange(200)), frames_fit_of=t10)
