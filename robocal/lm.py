"""Levenberg–Marquardt on the normal equations, for problems whose Jacobian has few columns
and many rows (an identification: tens of parameters, thousands of residual rows).

MINPACK's `lmder` (what `scipy.optimize.least_squares(method="lm")` runs) factors the whole
(M × P) Jacobian by QR at every iteration. Here the residual and the normal equations
JᵀJ, Jᵀr come from one pass of the caller's kernel (accumulated over chunks of poses, never
the whole J), and each step solves the P × P damped system

    (Hs + μ·I) δ = −gs,     Hs = S·JᵀJ·S,  gs = S·Jᵀr,  x = x₀ + S·δ

in the variables scaled by S = diag(x_scale), as MINPACK scales them by `diag`. The damping
follows Nielsen (1999): μ ← μ·max(1/3, 1 − (2ρ − 1)³) after a step with gain ratio ρ > 0,
else μ ← μ·ν, ν ← 2ν. Squaring the condition number is harmless here: an identification
fits only columns whose scaled singular values clear the noise threshold (robocal.observability),
so cond(Hs) stays far below 1/ε.

Convergence, MINPACK's tests with its meaning of the tolerances:
  gtol — max_i |gs_i| / (√Hs_ii · ‖r‖) ≤ gtol (the cosine between r and every column);
  ftol — the actual and the predicted relative reduction of the cost both ≤ ftol;
  xtol — ‖δ‖ ≤ xtol·(xtol + ‖x/S‖).
Status codes as scipy's: 0 evaluation budget, 1 gtol, 2 ftol, 3 xtol, 4 ftol and xtol.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import OptimizeResult

from .typing import FloatArray

MESSAGES = {
    0: "The maximum number of function evaluations is exceeded.",
    1: "`gtol` termination condition is satisfied.",
    2: "`ftol` termination condition is satisfied.",
    3: "`xtol` termination condition is satisfied.",
    4: "Both `ftol` and `xtol` termination conditions are satisfied.",
}


@dataclass(frozen=True, eq=False)
class NormalEquations:
    """Cost ½‖r‖², gradient g = Jᵀr `(P,)` and Gauss–Newton matrix H = JᵀJ `(P, P)` at a point
    (units of the unscaled variables)."""

    cost: float
    g: FloatArray
    H: FloatArray


def levenberg_marquardt(
    normal: Callable[[FloatArray], NormalEquations],
    x0: FloatArray,
    x_scale: FloatArray,
    *,
    xtol: float = 1e-10,
    ftol: float = 1e-10,
    gtol: float = 1e-10,
    max_nfev: int | None = None,
    on_accept: Callable[[FloatArray, NormalEquations], None] | None = None,
    first: NormalEquations | None = None,
) -> tuple[OptimizeResult, NormalEquations]:
    """Minimise ½‖r(x)‖² from `x0 (P,)`.

    Args:
        normal: x ↦ NormalEquations at x (one evaluation of residual and Jacobian).
        x_scale: (P,) characteristic size of each variable (as `least_squares`' x_scale).
        xtol, ftol, gtol: MINPACK's tolerances (module docstring).
        max_nfev: evaluation budget (default 100·(P + 1), MINPACK's).
        on_accept: called with (x, normal equations) at the start and after every accepted
            step; it may raise to stop the solve.
        first: the normal equations at x0, if the caller has them (not evaluated again).

    Returns:
        (result, normal equations at result.x): `result` has scipy's fields x, cost, fun=None,
        status, message, success, nfev, njev.
    """
    x = np.array(x0, dtype=float)
    S = np.asarray(x_scale, dtype=float)
    P = x.size
    budget = 100 * (P + 1) if max_nfev is None else int(max_nfev)
    ne = normal(x) if first is None else first
    nfev = 1
    if on_accept is not None:
        on_accept(x, ne)
    Hs = ne.H * np.outer(S, S)
    gs = ne.g * S
    mu = 1e-12 * max(float(np.max(np.diag(Hs))), 1e-300) if P else 0.0
    nu = 2.0
    status = 0
    eye = np.eye(P)
    while P:
        if ne.cost == 0.0 or _gradient_small(Hs, gs, ne.cost, gtol):
            status = 1
            break
        if nfev >= budget:
            status = 0
            break
        try:
            # Hs + μI is symmetric positive definite (Hs ⪰ 0, μ > 0); LU on P × P costs
            # microseconds and raises only when μ is lost in rounding against Hs
            delta: FloatArray = -np.linalg.solve(Hs + mu * eye, gs)
        except np.linalg.LinAlgError:
            mu, nu = max(mu, 1e-16 * float(np.max(np.diag(Hs)))) * nu, nu * 2.0
            continue
        x_s_norm = float(np.linalg.norm(x / S))
        step_small = float(np.linalg.norm(delta)) <= xtol * (xtol + x_s_norm)
        x_new = x + S * delta
        ne_new = normal(x_new)
        nfev += 1
        predicted = 0.5 * float(delta @ (mu * delta - gs))
        actual = ne.cost - ne_new.cost
        rho = actual / predicted if predicted > 0 else -1.0
        # MINPACK tests the reduction whether or not the step is taken: at the optimum the
        # trial steps only change the cost by rounding, and a rejected one ends the solve too
        small_reduction = abs(actual) <= ftol * ne.cost and 0.0 <= predicted <= ftol * ne.cost and rho <= 2.0
        if rho > 0:
            x, ne = x_new, ne_new
            Hs = ne.H * np.outer(S, S)
            gs = ne.g * S
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            if on_accept is not None:
                on_accept(x, ne)
        else:
            mu, nu = mu * nu, nu * 2.0
        if small_reduction or step_small:
            status = 4 if small_reduction and step_small else (2 if small_reduction else 3)
            break
    result = OptimizeResult(x=x, cost=ne.cost, fun=None, status=status, message=MESSAGES[status],
                            success=status > 0, nfev=nfev, njev=nfev)
    return result, ne


def _gradient_small(Hs: FloatArray, gs: FloatArray, cost: float, gtol: float) -> bool:
    """MINPACK's gtol test: the largest cosine between the residual and a Jacobian column."""
    col_norm = np.sqrt(np.clip(np.diag(Hs), 0.0, None))
    r_norm = np.sqrt(2.0 * cost)
    cos = np.abs(gs) / np.where(col_norm > 0, col_norm * r_norm, np.inf)
    return bool(np.max(cos, initial=0.0) <= gtol)
