"""The identification kernel (`robocal.tcp_kernel`) and the residual assembly over it.

Its FK and full identification Jacobian are also `kinematics.forward_kinematics` /
`identification_jacobian`, which tests/robocal/test_chain.py checks against link-table
matrix products and central differences on random DH/MDH/MCPC chains. Here: the TCP
against `chain.propagate` (the other kernel), any subset of motions in any order, the
chunked normal equations against the explicit Jacobian, and the tail chain.
"""

from __future__ import annotations

import numpy as np
import pytest

from robocal import chain as _chain
from robocal.chain import Chain, Motion
from robocal.library import load_robot
from robocal.measure.sets import MeasurementSet
from robocal.measure.virtual import Instrument, measure, perturb, sample_joints
from robocal.registration import register_base, root_points
from robocal.residuals import Residuals
from robocal.tcp_kernel import TcpKernel, chain_forward_kinematics, chain_identification_jacobian, tail

ROBOTS = ["rs010n", "ur5", "ur10", "puma560_dh", "puma560_mcpc"]


def _robot_q(name: str, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    robot = load_robot(name).with_frames(tool={"x": 10.0, "z": 100.0, "rx": 0.1})
    robot = perturb(robot, (0.5, 1e-3), rng)  # nothing at zero: every offset path runs
    return robot, sample_joints(robot, n, rng)


@pytest.mark.parametrize("name", ROBOTS)
def test_tcp_matches_the_propagating_kernel(name: str) -> None:
    robot, q = _robot_q(name, 300)
    st = _chain.propagate(robot.chain, robot.params, q, with_frames=False)
    T = chain_forward_kinematics(robot.chain, robot.params, q)
    assert np.abs(T[:, :3, 3] - st.T[:, :3, 3]).max() < 1e-9
    assert np.abs(T[:, :3, :3] - st.T[:, :3, :3]).max() < 1e-12


@pytest.mark.parametrize("name", ROBOTS)
def test_any_subset_of_motions_in_any_order(name: str) -> None:
    robot, q = _robot_q(name, 40, seed=1)
    rng = np.random.default_rng(2)
    kernel = TcpKernel(robot.chain, q)
    st = _chain.propagate(robot.chain, robot.params, q, with_frames=False)
    for _ in range(5):
        motions = rng.permutation(robot.chain.n_motions)[:rng.integers(1, robot.chain.n_motions)]
        ref = _chain.motion_jacobian(robot.chain, st, 6, motions)  # (N, 6, n)
        _, J = kernel.state(robot.params, motions=motions)
        assert J is not None
        got = J[kernel.columns(motions).row_of].transpose(2, 1, 0)
        assert np.abs(got - ref).max() < 1e-9
        # position rows only, and a slice of the poses
        _, J3 = kernel.state(robot.params, slice(5, 17), motions, rows=3)
        assert J3 is not None
        assert np.abs(J3[kernel.columns(motions).row_of].transpose(2, 1, 0) - ref[5:17, :3]).max() < 1e-9


def test_a_parameter_driving_two_motions() -> None:
    """The general incidence path: one parameter moves two motions (and one motion is constant)."""
    chain = Chain(motion=[Motion.TX, Motion.RZ, Motion.TX, Motion.RY, Motion.TZ, Motion.RX],
                  param=[0, -1, 0, 1, 2, 1], joint=[-1, 0, -1, 1, -1, -1],
                  const=[5.0, 0.1, 300.0, 0.0, 200.0, 0.0], n_params=3, n_joints=2)
    rng = np.random.default_rng(3)
    q = rng.uniform(-2, 2, (25, 2))
    x = np.array([12.0, 0.3, -40.0])
    _, J = chain_identification_jacobian(chain, x, q)
    for c, h in enumerate([1e-4, 1e-7, 1e-4]):
        dx = np.zeros(3)
        dx[c] = h
        dp = (chain_forward_kinematics(chain, x + dx, q)[:, :3, 3]
              - chain_forward_kinematics(chain, x - dx, q)[:, :3, 3]) / (2 * h)
        assert np.abs(J[:, :3, c] - dp).max() < 1e-5 * max(1.0, np.abs(dp).max())


def _campaign(name: str, n: int, six_d: bool, weighted: bool):
    robot, q = _robot_q(name, n, seed=4)
    nominal = load_robot(name).with_frames(tool={"x": 10.0, "z": 100.0, "rx": 0.1})
    inst = Instrument("pose" if six_d else "tracker", "gaussian", 0.02, 2e-5)
    data = measure(robot, q, inst, np.random.default_rng(5))
    if weighted:
        data = MeasurementSet(data.q, data.position, data.rotation, ids=data.ids,
                              weights=np.random.default_rng(6).uniform(0.2, 3.0, n))
    return nominal, data


@pytest.mark.parametrize("six_d", [False, True])
@pytest.mark.parametrize("weighted", [False, True])
def test_chunked_normal_equations_equal_the_explicit_jacobian(six_d: bool, weighted: bool) -> None:
    nominal, data = _campaign("ur5", 53, six_d, weighted)
    cols = np.array([30, 2, 7, 11, 19, 0, 25])
    whole = Residuals(nominal, data, rotation_weight=800.0)
    chunked = Residuals(nominal, data, rotation_weight=800.0, chunk=7)  # 8 chunks, the last short
    J = whole.jacobian(nominal.params, cols)
    r = whole.residual(nominal.params).ravel()
    ne = chunked.normal(nominal.params, cols)
    assert J.shape == (53 * whole.rows, cols.size)
    assert np.allclose(ne.H, J.T @ J, rtol=1e-11, atol=1e-9)
    assert np.allclose(ne.g, J.T @ r, rtol=1e-11, atol=1e-9)
    assert ne.cost == pytest.approx(0.5 * r @ r, rel=1e-12)
    assert np.array_equal(chunked.jacobian(nominal.params, cols), J)
    # and the analytic Jacobian is the derivative of the residual (central differences) where
    # the model meets the data: the orientation rows are the twist, which is the derivative of
    # log(R_model·R_measuredᵀ) only at zero rotation error (to first order near it)
    exact = MeasurementSet(data.q, chain_forward_kinematics(nominal.chain, nominal.params, data.q)[:, :3, 3],
                           None if data.rotation is None else
                           chain_forward_kinematics(nominal.chain, nominal.params, data.q)[:, :3, :3],
                           ids=data.ids, weights=data.weights)
    J0 = Residuals(nominal, exact, rotation_weight=800.0).jacobian(nominal.params, cols)
    fd = Residuals(nominal, exact, rotation_weight=800.0, finite_differences=True).jacobian(nominal.params, cols)
    assert np.abs(J0 - fd).max() < 1e-6 * np.abs(J0).max()


@pytest.mark.parametrize("name", ROBOTS)
def test_root_points_are_the_tcp_in_the_root_frame(name: str) -> None:
    robot, q = _robot_q(name, 30, seed=7)
    data = measure(robot, q, Instrument("tracker", "gaussian", 0.0), np.random.default_rng(0))
    k_root = robot.chain.frame_ends[robot.frame_names.index(robot.root_frame_name())]
    st = _chain.propagate(robot.chain, robot.params, q)
    F = st.frames[:, robot.frame_names.index(robot.root_frame_name())]
    expected = np.einsum("nji,nj->ni", F[:, :3, :3], st.T[:, :3, 3] - F[:, :3, 3])
    assert np.abs(root_points(robot, data) - expected).max() < 1e-9
    assert tail(robot.chain, k_root + 1).n_motions == robot.chain.n_motions - k_root - 1


@pytest.mark.parametrize("name", ["rs010n", "puma560_mcpc"])
def test_register_base_with_and_without_shared_points(name: str) -> None:
    robot, q = _robot_q(name, 30, seed=8)
    data = measure(robot, q, Instrument("tracker", "gaussian", 0.0), np.random.default_rng(0))
    nominal = load_robot(name).with_frames(tool={"x": 10.0, "z": 100.0, "rx": 0.1})
    x1, L1 = register_base(nominal, data)
    x2, L2 = register_base(nominal, data, points=root_points(nominal, data))
    if nominal.convention.value != "mcpc":
        assert np.array_equal(x1, x2) and L1 == L2
    # the base zeroed, directly: the points register_base fits
    p0 = nominal.params.copy()
    p0[nominal.indices([f"base.{c}" for c in ("x", "y", "z", "rx", "ry", "rz")])] = 0.0
    pts = chain_forward_kinematics(nominal.chain, p0, q)[:, :3, 3]
    assert pytest.approx(max(np.linalg.norm(pts, axis=1).max(), 1.0), rel=1e-12) == L1


def test_identifiability_from_the_normal_equations_is_the_jacobians() -> None:
    """The analysis the solver now runs (chunked JᵀJ of the lean kernel, `analyze_normal`) gives
    the answers of the analysis on the explicit Jacobian of the other kernel (`analyze`), on the
    real UR5 grid: the same fitted, unobservable and redundant sets and singular values."""
    from robocal.identify import identification_order
    from robocal.io.datasets import bundled_dataset_path, load_dataset
    from robocal.observability import analyze, analyze_normal

    data = load_dataset(bundled_dataset_path("ur5_grid_1000"))
    nominal = load_robot("ur5").with_frames(tool={"z": 31.0})
    x, L = register_base(nominal, data)
    names = nominal.model_parameter_names()
    idx = nominal.indices(names)
    order = identification_order(nominal, names)
    st = _chain.propagate(nominal.chain, x, data.q, with_frames=False)
    J_other = _chain.motion_jacobian(nominal.chain, st, 3) @ nominal.chain._param_incidence[:, idx]
    J_other = J_other.reshape(-1, idx.size)
    options = dict(n_poses=data.n_poses, length_scale_mm=L, noise_mm=0.05, priority=order)
    ref = analyze(J_other, names, nominal.is_angle()[idx], **options)
    ne = Residuals(nominal, data, rotation_weight=1000.0, chunk=300).normal(x, idx)
    got = analyze_normal(ne.H, 3 * data.n_poses, names, nominal.is_angle()[idx], **options)
    assert got.fitted == ref.fitted and got.unobservable == ref.unobservable and got.fixed == ref.fixed
    assert [r.parameter for r in got.redundancies] == [r.parameter for r in ref.redundancies]
    # the Gram route squares the condition number: values far under the threshold (the exact
    # redundancies, ~1e-6 mm here) are rounding either way; the ones that decide agree closely
    big = ref.singular_values > ref.threshold
    assert got.rank == ref.rank and got.threshold == pytest.approx(ref.threshold, rel=1e-12)
    assert np.allclose(got.singular_values[big], ref.singular_values[big], rtol=1e-9)
    assert (got.singular_values[~big] < 1e-3 * got.threshold).all()
    assert got.indices["O1"] == pytest.approx(ref.indices["O1"], rel=1e-9)
