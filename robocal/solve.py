"""The solve of one identification step: Levenberg–Marquardt on the fitted columns of a
campaign's residuals, by robocal's own LM on the normal equations (`robocal.lm`) or by
scipy's `least_squares` (MINPACK's LM, TRF for robust losses), with progress and
cooperative cancelling through a callback.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypedDict

import numpy as np
from scipy.optimize import OptimizeResult, least_squares

from .lm import NormalEquations, levenberg_marquardt
from .residuals import Residuals
from .typing import FloatArray, IntArray


class Cancelled(Exception):
    """Raised through the solver when the progress callback asks to stop."""


ProgressCallback = Callable[[float, str], bool | None]


class SolveOptions(TypedDict):
    """The options every `solve_columns` call of one identification shares."""

    loss: str
    f_scale: float
    max_nfev: int | None
    callback: ProgressCallback | None
    history: list[float]
    solver: str


def solve_columns(problem: Residuals, x_full: FloatArray, fit_idx: IntArray, scale: FloatArray, *,
           loss: str, f_scale: float, max_nfev: int | None, callback: ProgressCallback | None,
           progress: tuple[float, float], history: list[float], tol: float = 1e-10,
           solver: str = "auto", first: NormalEquations | None = None
           ) -> tuple[FloatArray, OptimizeResult, NormalEquations]:
    """LM on the fitted columns; returns (x_full, result, normal equations at the result).
    `first`: the normal equations of the fitted columns at the start, if already known.

    `solver`: "robocal" (`robocal.lm` on the normal equations), "minpack" (`least_squares`
    LM, or TRF for a robust loss) or "auto" — robocal's for the plain loss with the analytic
    Jacobian, else scipy's. Both stop on MINPACK's tests with the same tolerances.
    """
    base = x_full.copy()
    n_iter = [0]

    def expand(z: FloatArray) -> FloatArray:
        x = base.copy()
        x[fit_idx] = z
        return x

    def accepted(cost: float) -> None:
        history.append(cost)
        n_iter[0] += 1
        if callback is not None:
            lo, hi = progress
            frac = lo + (hi - lo) * (1.0 - 1.0 / (1.0 + 0.3 * n_iter[0]))
            if callback(frac, f"iteration {n_iter[0]}: cost {cost:.6g}") is False:
                raise Cancelled("identification cancelled")

    if solver == "auto":
        solver = "robocal" if loss == "linear" and not problem.finite_differences else "minpack"
    if solver == "robocal":
        if loss != "linear":
            raise ValueError(f"robocal's LM solves the plain least-squares loss, not {loss!r}")
        res, ne = levenberg_marquardt(lambda z: problem.normal(expand(z), fit_idx), x_full[fit_idx],
                                      scale[fit_idx], xtol=tol, ftol=tol, gtol=tol, max_nfev=max_nfev,
                                      on_accept=lambda z, ne: accepted(ne.cost), first=first)
        return expand(res.x), res, ne

    def fun(z: FloatArray) -> FloatArray:
        return problem.residual(expand(z)).ravel()

    def jac(z: FloatArray) -> FloatArray:
        x = expand(z)
        accepted(0.5 * float(np.sum(problem.residual(x) ** 2)))
        return problem.jacobian(x, fit_idx)

    method = "lm" if loss == "linear" else "trf"
    res = least_squares(fun, x_full[fit_idx], jac=jac, method=method, loss=loss, f_scale=f_scale,
                        x_scale=scale[fit_idx], max_nfev=max_nfev, xtol=tol, ftol=tol, gtol=tol)
    x = expand(res.x)
    return x, res, problem.normal(x, fit_idx)
