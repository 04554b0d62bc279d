"""Numerical inverse kinematics on any robot, batched over poses.

Levenberg–Marquardt (damped least squares) per pose with the chain's geometric Jacobian
`J (6, n)` (`kinematics.joint_jacobian`) and the residual `e = geometry.pose_error(T_target,
T(q))` — position difference (mm), then the world rotation vector `log(R_target · R(q)ᵀ)` (rad),
which to first order is `J_rot · dq`. Each iteration solves, for every active pose at once,

    (JᵀWJ + λ·s·I) dq = JᵀW e,        s = trace(JᵀWJ) / n

with W weighting the rotation rows by a length `L²` (mm², the robot's size) so mm and rad are
commensurate, and λ adapted per pose from the gain ratio ρ (actual over predicted cost
decrease; Nielsen's schedule): a step that lowers the cost is accepted and λ shrinks by up to
3×, otherwise it is rejected and λ grows by 2, 4, 8 … Scaling λ by `s` makes it
dimensionless. Poses that meet both tolerances stop updating.

This is a *local* method: it converges to the solution in the basin of the seed `q0`,
normally the one nearest the seed. There is no branch selection (elbow/wrist/shoulder flips),
no joint-limit handling and no angle wrapping — seed it from a nearby configuration (e.g. the
nominal robot's joints when moving a calibrated robot to a target). Close to a singular
configuration a target a few mm off the seed's pose may have no solution nearby at all (the
FK map folds there); such poses come back with `converged = False` and the least-squares
residual.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kinematics
from .geometry import rotation_error
from .robot import Robot
from .typing import ArrayLike, BoolArray, FloatArray, IntArray

_LAMBDA_MIN = 1e-12  # near the solution the step is Gauss–Newton: quadratic convergence
_LAMBDA_MAX = 1e12  # beyond this the pose has stalled (unreachable target or rounding floor)


@dataclass(frozen=True, eq=False)
class IKResult:
    """Outcome of `inverse_kinematics`.

    Attributes:
        q: (N, n_joints) joint values, rad (mm for prismatic joints).
        converged: (N,) both tolerances met.
        position_error_mm: (N,) final |p_target − p(q)|, mm.
        rotation_error_rad: (N,) final |log(R_target · R(q)ᵀ)|, rad (NaN when only target
            positions were given).
        iterations: (N,) LM iterations used per pose (accepted and rejected steps).
    """

    q: FloatArray
    converged: BoolArray
    position_error_mm: FloatArray
    rotation_error_rad: FloatArray
    iterations: IntArray

    @property
    def all_converged(self) -> bool:
        return bool(self.converged.all())


def _check_target(target: ArrayLike) -> FloatArray:
    target = np.asarray(target, dtype=float)
    if not (target.ndim == 3 and target.shape[1:] == (4, 4)) and not (target.ndim == 2 and target.shape[1] == 3):
        raise ValueError(f"expected T_target with shape (N, 4, 4) or p_target with shape (N, 3), got {target.shape}")
    if target.shape[0] == 0:
        raise ValueError("expected at least one target, got N = 0")
    if not np.isfinite(target).all():
        raise ValueError("target must be finite (got NaN or inf)")
    return target


def _check_seed(q0: ArrayLike, n_targets: int, n_joints: int) -> FloatArray:
    q0 = np.asarray(q0, dtype=float)
    if q0.shape == (n_joints,):
        q0 = np.broadcast_to(q0, (n_targets, n_joints))
    if q0.shape != (n_targets, n_joints):
        raise ValueError(f"expected q0 with shape ({n_targets}, {n_joints}) or ({n_joints},), got {q0.shape}")
    if not np.isfinite(q0).all():
        raise ValueError("q0 must be finite (got NaN or inf)")
    return q0.copy()


def inverse_kinematics(
    robot: Robot,
    target: ArrayLike,
    q0: ArrayLike,
    *,
    params: ArrayLike | None = None,
    position_only: bool = False,
    tol_mm: float = 1e-9,
    tol_rad: float = 1e-12,
    max_iter: int = 100,
    damping: float = 1e-3,
) -> IKResult:
    """Joint values that bring the TCP to target poses (or positions), one LM solve per pose.

    Args:
        robot: the robot (its chain; `params` overrides its parameter vector).
        target: (N, 4, 4) target transforms `T_world_tcp` (mm) or (N, 3) target positions (mm);
            positions only imply `position_only`.
        q0: (N, n_joints) or (n_joints,) seeds, rad / mm. The solution found is the one in the
            seed's basin (normally the nearest); no branch selection, limits are not enforced.
        params: (P,) parameter vector (mm / rad); default `robot.params`.
        position_only: fit the 3 position rows only (for n_joints > 3 the remaining freedom
            is resolved by the damped step, i.e. close to the seed).
        tol_mm: position tolerance, mm.
        tol_rad: orientation tolerance, rad (ignored when position_only).
        max_iter: maximum LM iterations (accepted or rejected steps) per pose.
        damping: initial λ (dimensionless, relative to trace(JᵀWJ)/n).

    Returns:
        IKResult; `converged` is False for poses that ran out of iterations or stalled.

    Raises:
        ValueError: target, q0 or params of the wrong shape or not finite; bad options.
    """
    n = robot.n_joints
    target = _check_target(target)
    N = target.shape[0]
    q = _check_seed(q0, N, n)
    p_vec = robot.params if params is None else np.asarray(params, dtype=float)
    if p_vec.shape != (robot.n_params,):
        raise ValueError(f"expected params with shape ({robot.n_params},), got {p_vec.shape}")
    if tol_mm <= 0 or tol_rad <= 0 or max_iter < 0 or damping <= 0:
        raise ValueError(f"expected tol_mm > 0, tol_rad > 0, max_iter >= 0, damping > 0, got "
                         f"{tol_mm}, {tol_rad}, {max_iter}, {damping}")
    has_rot = target.ndim == 3
    p_target = target[:, :3, 3] if has_rot else target
    R_target = target[:, :3, :3] if has_rot else None
    use_rot = has_rot and not position_only
    w_rot = robot.with_params(p_vec).arm_length() if params is not None else robot.arm_length()

    def evaluate(idx: IntArray, q_idx: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Weighted residual (M, m), weighted Jacobian (M, m, n), position and rotation errors."""
        T, J = kinematics.joint_jacobian(robot, q_idx, p_vec)
        dp = p_target[idx] - T[:, :3, 3]
        dr = rotation_error(R_target[idx], T[:, :3, :3]) if R_target is not None else np.full((len(idx), 3), np.nan)
        if use_rot:
            e = np.concatenate([dp, w_rot * dr], axis=1)
            Jw = np.concatenate([J[:, :3], w_rot * J[:, 3:]], axis=1)
        else:
            e, Jw = dp, J[:, :3]
        return e, Jw, np.linalg.norm(dp, axis=1), np.linalg.norm(dr, axis=1)

    def done(pos_err: FloatArray, rot_err: FloatArray) -> BoolArray:
        return (pos_err <= tol_mm) & ((rot_err <= tol_rad) if use_rot else True)

    all_idx = np.arange(N)
    e, J, pos_err, rot_err = evaluate(all_idx, q)
    cost = np.einsum("ij,ij->i", e, e)
    lam = np.full(N, float(damping))
    nu = np.full(N, 2.0)
    iterations = np.zeros(N, dtype=int)
    converged = done(pos_err, rot_err)
    eye = np.eye(n)
    for _ in range(max_iter):
        idx = np.nonzero(~converged & (lam < _LAMBDA_MAX))[0]
        if idx.size == 0:
            break
        Ja = J[idx]
        JtJ = np.swapaxes(Ja, 1, 2) @ Ja
        g = np.einsum("kmi,km->ki", Ja, e[idx])
        # The +tiny keeps the system regular for a Jacobian that vanishes identically.
        s = np.trace(JtJ, axis1=1, axis2=2) / n + 1e-300
        A = JtJ + (lam[idx] * s)[:, None, None] * eye
        dq = np.linalg.solve(A, g[..., None])[..., 0]
        q_try = q[idx] + dq
        e_t, J_t, pe_t, re_t = evaluate(idx, q_try)
        cost_t = np.einsum("ij,ij->i", e_t, e_t)
        iterations[idx] += 1
        # Gain ratio ρ = actual / predicted cost decrease; predicted = dqᵀ(λ·s·dq + g) for the
        # cost ‖e‖² (factor 2 on both sides). Nielsen's update (Madsen, Nielsen & Tingleff,
        # "Methods for non-linear least squares problems", 2004, §3.2) moves λ smoothly with ρ,
        # which crawls far less than ×/÷10 along a nearly singular direction.
        predicted = np.einsum("ki,ki->k", dq, (lam[idx] * s)[:, None] * dq + g)
        rho = (cost[idx] - cost_t) / np.maximum(predicted, 1e-300)
        better = (cost_t < cost[idx]) & (rho > 0)
        acc, rej = idx[better], idx[~better]
        q[acc], e[acc], J[acc], cost[acc] = q_try[better], e_t[better], J_t[better], cost_t[better]
        pos_err[acc], rot_err[acc] = pe_t[better], re_t[better]
        r = rho[better]
        lam[acc] = np.maximum(lam[acc] * np.maximum(1.0 / 3.0, 1.0 - (2.0 * r - 1.0) ** 3), _LAMBDA_MIN)
        nu[acc] = 2.0
        lam[rej] *= nu[rej]
        nu[rej] *= 2.0
        converged[acc] = done(pe_t[better], re_t[better])
    return IKResult(q=q, converged=converged, position_error_mm=pos_err, rotation_error_rad=rot_err,
                    iterations=iterations)
