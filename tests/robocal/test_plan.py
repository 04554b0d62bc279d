"""Tests of `robocal.plan`: pose planning on O1, regular-configuration sampling, bad input.

The planner's O1 is recomputed here independently — from the scaled identification Jacobian
of the chosen poses (`_o1_of_subsets`) — and compared with random subsets of the same
candidates, with greedy vs DETMAX, and with every single exchange around the DETMAX optimum.
All randomness is seeded.
"""

from __future__ import annotations

import numpy as np
import pytest

from robocal.identify import select_parameters
from robocal.kinematics import forward_kinematics, identification_jacobian, link_frames
from robocal.library import load_robot
from robocal.observability import column_scale
from robocal.plan import joint_conditioning, plan_poses, sample_regular_joints
from robocal.robot import Robot

N_CANDIDATES = 120
N_POSES = 15


def _o1_of_subsets(robot: Robot, candidates: np.ndarray, names, orientation: bool,
                   subsets: list[np.ndarray]) -> tuple[np.ndarray, int]:
    """O1 of each subset, computed the way the planner defines it, without its code.

    Why not call `plan_poses(candidates=subset, n_poses=len(subset))`? Its scaling L (largest
    TCP distance from the arm's root over the *candidates*) and its identifiable subspace (rank r of
    the whole candidate set's information) would then come from the subset, so the numbers
    would not be comparable with the plan's. Here both come from the full candidate set:

      * columns scaled by 1 (lengths) or 1/L (angles); orientation rows × L (mm-equivalent);
      * r = number of squared singular values of the stacked candidate Jacobian above 1e-10 ×
        the largest (the planner's eigenvalue cut on G_all);
      * a subset's O1 = (s_1 ⋯ s_r)^(1/r) / √|subset| over its r largest singular values.
        Structural null directions of G_all are null for every pose, so the subset's singular
        values restricted to the identifiable subspace are exactly its r largest.
    """
    idx = robot.indices(names)
    F = link_frames(robot, candidates)
    # distance from the arm's root: the base frame, or for MCPC the frame after B_0 (frame 1),
    # since B_0 only places the arm in the world
    root = 1 if robot.convention.value == "mcpc" else 0
    L = float(max(np.linalg.norm(F[:, -1, :3, 3] - F[:, root, :3, 3], axis=1).max(), 1.0))
    rows = 6 if orientation else 3
    _, J = identification_jacobian(robot, candidates)
    J = J[:, :rows][:, :, idx] * column_scale(robot.is_angle()[idx], L)
    if orientation:
        J[:, 3:] *= L
    s_all = np.linalg.svd(J.reshape(-1, len(idx)), compute_uv=False)
    r = int(np.sum(s_all ** 2 > s_all[0] ** 2 * 1e-10))
    out = []
    for S in subsets:
        s = np.linalg.svd(J[np.asarray(S)].reshape(-1, len(idx)), compute_uv=False)[:r]
        out.append(float(np.exp(np.mean(np.log(s))) / np.sqrt(len(S))) if s.size == r and s[-1] > 0 else 0.0)
    return np.array(out), r


CASES = [("ur5", "full", False), ("ur5", "full", True), ("rs010n", "compensable", False),
         ("puma560_mcpc", "full", False)]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"{c[0]}-{c[1]}-{'6d' if c[2] else '3d'}")
def planned(request):
    name, parameters, orientation = request.param
    robot = load_robot(name)
    candidates = sample_regular_joints(robot, N_CANDIDATES, np.random.default_rng(3))
    plans = {m: plan_poses(robot, N_POSES, parameters=parameters, candidates=candidates, method=m,
                           orientation=orientation) for m in ("greedy", "detmax")}
    return robot, candidates, select_parameters(robot, parameters), orientation, plans


def test_plan_returns_distinct_candidates_inside_limits(planned) -> None:
    robot, candidates, _, _, plans = planned
    lo, hi = robot.joint_limits.T
    for method, plan in plans.items():
        idx = plan.candidate_index
        assert idx.shape == (N_POSES,), method
        assert len(set(idx.tolist())) == N_POSES, method
        assert ((idx >= 0) & (idx < N_CANDIDATES)).all(), method
        np.testing.assert_array_equal(plan.q, candidates[idx])
        assert ((plan.q >= lo) & (plan.q <= hi)).all(), method
    assert plans["greedy"].exchanges == 0


def test_plan_o1_matches_independent_computation(planned) -> None:
    """The reported O1 is that of the chosen poses' scaled Jacobian on the identifiable subspace.
    The planner adds a ridge 1e-12·λmax to its information matrix and subtracts it again, and
    works with eigenvalues of JᵀJ (condition squared): agreement to 1e-6 relative is ample."""
    robot, candidates, names, orientation, plans = planned
    o1, r = _o1_of_subsets(robot, candidates, names, orientation, [p.candidate_index for p in plans.values()])
    assert r <= (6 if orientation else 3) * N_POSES  # a 15-pose subset can reach full rank r
    for (method, plan), mine in zip(plans.items(), o1, strict=True):
        assert plan.indices["O1"] == pytest.approx(mine, rel=1e-6), method
        assert mine > 0.0


def test_planned_o1_beats_random_subsets_and_detmax_beats_greedy(planned) -> None:
    """20 random 15-pose subsets of the same 120 candidates never reach the planned O1.

    Not a theorem for greedy (it is a heuristic), but with 120 candidates the planned sets are
    ~6–14 % above the best of 20 random sets in every case here (measured), so a 1e-9 slack is
    only rounding. DETMAX starts from the greedy set and accepts only swaps that raise log det,
    so O1(detmax) ≥ O1(greedy) is guaranteed (1e-12 relative slack for rounding)."""
    robot, candidates, names, orientation, plans = planned
    rng = np.random.default_rng(7)
    subsets = [rng.choice(N_CANDIDATES, N_POSES, replace=False) for _ in range(20)]
    random_o1, _ = _o1_of_subsets(robot, candidates, names, orientation, subsets)
    for method, plan in plans.items():
        assert plan.indices["O1"] >= random_o1.max() * (1 + 1e-9), method
    assert plans["detmax"].indices["O1"] >= plans["greedy"].indices["O1"] * (1 - 1e-12)


def test_detmax_is_a_local_optimum_under_single_exchanges(planned) -> None:
    """DETMAX stops when no exchange of one chosen pose for one candidate raises the index by
    more than 1e-9 in log det, i.e. O1 by a factor exp(1e-9/(2r)): so no swap may raise the
    independently computed O1 by more than 1e-9 relative (plus rounding of two SVDs, ~1e-13)."""
    robot, candidates, names, orientation, plans = planned
    plan = plans["detmax"]
    assert plan.exchanges < 200  # converged, not stopped by max_exchanges
    chosen = plan.candidate_index
    others = np.setdiff1d(np.arange(N_CANDIDATES), chosen)
    swaps = []
    for pos in range(N_POSES):
        for c in others:
            S = chosen.copy()
            S[pos] = c
            swaps.append(S)
    o1, _ = _o1_of_subsets(robot, candidates, names, orientation, [chosen] + swaps)
    assert o1[1:].max() <= o1[0] * (1 + 1e-9)


def test_plan_default_candidates_are_regular_samples_inside_limits() -> None:
    """Without `candidates`, the planner draws `n_candidates` regular samples from `seed`: the
    chosen q are rows of `sample_regular_joints(robot, n, default_rng(seed))`."""
    robot = load_robot("ur5")
    plan = plan_poses(robot, 8, n_candidates=60, seed=5, method="greedy")
    cands = sample_regular_joints(robot, 60, np.random.default_rng(5))
    np.testing.assert_array_equal(plan.q, cands[plan.candidate_index])
    lo, hi = robot.joint_limits.T
    assert ((plan.q >= lo) & (plan.q <= hi)).all()
    assert len(set(plan.candidate_index.tolist())) == 8


# ============================================================ joint_conditioning & sampling

UR5_GENERIC = np.array([0.3, -1.0, 1.2, -0.7, 1.1, 0.4])


def _conditioning_by_differences(robot: Robot, q: np.ndarray) -> float:
    """s_min/s_max of [dp/dq; L·dω/dq] for one pose, by central differences of FK (h = 1e-6
    rad: truncation ~h²·|p| ≈ 1e-9 mm, rounding eps·|p|/h ≈ 2e-7 mm on columns of ~100–1000
    mm), with L = the arm's size: the sum of |link lengths| and |TCP offset| (for the UR5
    89.159 + 425 + 392.25 + 109.15 + 94.65 + 82.3 mm, summed here from the DH table)."""
    h = 1e-6
    T0 = forward_kinematics(robot, q)
    L = sum(abs(robot.value(f"{k}[{i}]")) for k in ("a", "d") for i in range(1, 7))
    L += sum(abs(robot.value(f"tool.{c}")) for c in "xyz")
    cols = []
    for j in range(robot.n_joints):
        e = np.zeros(robot.n_joints)
        e[j] = h
        Tp, Tm = forward_kinematics(robot, q + e), forward_kinematics(robot, q - e)
        dp = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T0[:3, :3].T  # Ω(ω)
        cols.append(np.concatenate([dp, L * np.array([W[2, 1], W[0, 2], W[1, 0]])]))
    s = np.linalg.svd(np.array(cols).T, compute_uv=False)
    return float(s[-1] / s[0])


def test_joint_conditioning_generic_and_singular_ur5() -> None:
    ur5 = load_robot("ur5")
    c = joint_conditioning(ur5, UR5_GENERIC[None])
    assert c.shape == (1,)
    # ≈ 0.079 here; the FD reference has relative error ≲ 1e-6 (see its docstring)
    assert c[0] == pytest.approx(_conditioning_by_differences(ur5, UR5_GENERIC), rel=1e-5)
    assert c[0] > 0.02
    # UR5 singularities: wrist (q5 = 0: axes 4 and 6 parallel) and elbow (q3 = 0: the upper arm
    # and forearm in line). The Jacobian loses rank exactly; what remains is rounding of
    # O(1000 mm) entries, relative ~1e-16 (measured ~4e-17 and 2e-17), so < 1e-12.
    for joint in (4, 2):
        q = UR5_GENERIC.copy()
        q[joint] = 0.0
        assert joint_conditioning(ur5, q[None])[0] < 1e-12, joint
        # and it rises continuously away from it: clearly non-zero 0.05 rad off
        q[joint] = 0.05
        assert joint_conditioning(ur5, q[None])[0] > 1e-3, joint


def test_sample_regular_joints_respects_threshold_and_limits() -> None:
    ur5 = load_robot("ur5")
    threshold = 0.05
    q = sample_regular_joints(ur5, 40, np.random.default_rng(11), min_conditioning=threshold)
    assert q.shape == (40, 6)
    # sample_joints cuts a ±360° revolute range to a 2π window and keeps 10 % off each end
    lo, hi = -np.pi, np.pi
    margin = 0.1 * (hi - lo)
    assert ((q >= lo + margin - 1e-12) & (q <= hi - margin + 1e-12)).all()
    lim_lo, lim_hi = ur5.joint_limits.T
    assert ((q >= lim_lo) & (q <= lim_hi)).all()
    # every configuration is regular, judged one at a time and as the returned batch
    single = np.array([joint_conditioning(ur5, x[None])[0] for x in q])
    assert (single >= threshold).all()
    assert (joint_conditioning(ur5, q) >= threshold).all()
    # reproducible from the generator's seed
    np.testing.assert_array_equal(q, sample_regular_joints(ur5, 40, np.random.default_rng(11),
                                                           min_conditioning=threshold))


def test_sample_regular_joints_impossible_threshold_raises() -> None:
    # s_min/s_max ≤ 1 always, so 1.5 can never be met
    with pytest.raises(ValueError, match=r"found only 0 of 5 configurations with conditioning >= 1.5"):
        sample_regular_joints(load_robot("ur5"), 5, np.random.default_rng(0), min_conditioning=1.5, max_rounds=3)


def test_joint_conditioning_is_a_property_of_each_pose() -> None:
    ur5 = load_robot("ur5")
    q = np.stack([UR5_GENERIC, np.zeros(6)])
    alone = joint_conditioning(ur5, UR5_GENERIC[None])[0]
    moved = ur5.with_frames(base={"x": 2000.0})  # the same arm, placed 2 m away in the world
    assert joint_conditioning(ur5, q)[0] == pytest.approx(alone, rel=1e-9)
    assert joint_conditioning(moved, UR5_GENERIC[None])[0] == pytest.approx(alone, rel=1e-9)


# ===================================================================================== bad input

@pytest.mark.parametrize("candidates", [np.zeros((10, 5)), np.zeros(6), np.zeros((2, 10, 6))],
                         ids=["wrong-joints", "1d", "3d"])
def test_plan_rejects_wrong_candidate_shape(candidates: np.ndarray) -> None:
    with pytest.raises(ValueError, match=r"expected candidates with shape \(M, 6\)"):
        plan_poses(load_robot("ur5"), 2, candidates=candidates)


@pytest.mark.parametrize("n_poses", [11, 0])
def test_plan_rejects_impossible_pose_count(n_poses: int) -> None:
    cands = sample_regular_joints(load_robot("ur5"), 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match=f"cannot choose {n_poses} poses from 10 candidates"):
        plan_poses(load_robot("ur5"), n_poses, candidates=cands)


def test_plan_rejects_unknown_method() -> None:
    with pytest.raises(ValueError, match=r"unknown planning method 'random': expected 'greedy' or 'detmax'"):
        plan_poses(load_robot("ur5"), 3, candidates=np.zeros((5, 6)), method="random")
