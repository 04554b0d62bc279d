"""Residual and Jacobian assembly of one campaign (checks before it: `robocal.measure.checks`;
the base registration that starts it: `robocal.registration`).

Residual of pose k (DESIGN.md "Identification, as the seeds describe it"):

    r_k = √w_k · [ p_model(q_k; x) − p_measured,k ]                       3 rows, mm
          √w_k · ρ · log(R_model · R_measuredᵀ)   (6D instruments only)  3 rows, mm-equivalent

with ρ (mm/rad) the ratio of the instrument's position and orientation noise. Residuals keep
their components (three rows per point). The Jacobian is the chain's analytic
identification Jacobian; central differences are available for checking.
"""

from __future__ import annotations

import numpy as np

from . import chain as _chain
from .geometry import rotation_error
from .measure.sets import MeasurementSet
from .robot import Robot
from .typing import ArrayLike, FloatArray, IntArray


class Residuals:
    """Residual and Jacobian of one campaign, with the chain state cached between the two."""

    def __init__(self, robot: Robot, data: MeasurementSet, rotation_weight: float,
                 finite_differences: bool = False) -> None:
        self.chain = robot.chain
        self.finite_differences = finite_differences
        self.is_angle = robot.is_angle()
        self.q = data.q
        self.p_meas = data.position
        self.R_meas = data.rotation
        self.weighted = data.weights is not None
        self.sqrt_w = np.sqrt(data.weights) if data.weights is not None else np.ones(data.n_poses)
        self.rho = rotation_weight
        self.rows = 6 if data.rotation is not None else 3
        self.n_poses = data.n_poses
        # the last two states: MINPACK evaluates a trial point after the accepted one, and
        # the Jacobian is wanted at the accepted one
        self._states: dict[bytes, _chain.ChainState] = {}
        self._jac_key: bytes | None = None
        self._jac = np.zeros((0, 0))

    def state(self, params: FloatArray) -> _chain.ChainState:
        key = params.tobytes()
        st = self._states.get(key)
        if st is None:
            st = _chain.propagate(self.chain, params, self.q, with_frames=False)
            if len(self._states) >= 2:
                self._states.pop(next(iter(self._states)))
            self._states[key] = st
        return st

    def residual(self, params: FloatArray) -> FloatArray:
        """(N, rows) weighted residuals."""
        return self._residual_of(self.state(params))

    def jacobian(self, params: FloatArray, cols: ArrayLike | None = None) -> FloatArray:
        """(N·rows, len(cols)) Jacobian of the flattened residual w.r.t. parameters `cols`
        (default: all)."""
        cols = np.arange(self.chain.n_params) if cols is None else np.asarray(cols, dtype=int)
        key = params.tobytes() + cols.tobytes()
        if key == self._jac_key:
            return self._jac
        if self.finite_differences:
            J = self._fd_jacobian(params, cols)
            self._jac_key, self._jac = key, J
            return J
        G = _chain.param_jacobian(self.chain, self.state(params), self.rows, cols)
        if self.rows == 6:
            G[:, 3:] *= self.rho
        if self.weighted:
            G *= self.sqrt_w[:, None, None]
        J = G.reshape(-1, cols.size)
        self._jac_key, self._jac = key, J
        return J


    def _fd_jacobian(self, params: FloatArray, cols: IntArray) -> FloatArray:
        """Central differences, for checking and for the benchmark baseline only.

        Steps 1e-4 mm / 1e-7 rad: truncation (h² times the third derivative) stays below
        1e-8 of a column while rounding (eps·|r|/h) stays near 1e-9 for metre-size residuals.
        """
        J = np.empty((self.q.shape[0] * self.rows, cols.size))
        for j, c in enumerate(cols):
            h = 1e-7 if self.is_angle[c] else 1e-4
            xp, xm = params.copy(), params.copy()
            xp[c] += h
            xm[c] -= h
            rp = _chain.propagate(self.chain, xp, self.q, with_frames=False)
            rm = _chain.propagate(self.chain, xm, self.q, with_frames=False)
            J[:, j] = (self._residual_of(rp) - self._residual_of(rm)).ravel() / (2 * h)
        return J

    def _residual_of(self, state: _chain.ChainState) -> FloatArray:
        T = state.T
        r = T[:, :3, 3] - self.p_meas
        if self.R_meas is not None:
            r = np.concatenate([r, self.rho * rotation_error(T[:, :3, :3], self.R_meas)], axis=1)
        return r * self.sqrt_w[:, None] if self.weighted else r
