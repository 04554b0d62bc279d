"""Residual and Jacobian assembly of one campaign (checks before it: `robocal.measure.checks`;
the base registration that starts it: `robocal.registration`).

Residual of pose k (DESIGN.md "Identification, as the seeds describe it"):

    r_k = √w_k · [ p_model(q_k; x) − p_measured,k ]                       3 rows, mm
          √w_k · ρ · log(R_model · R_measuredᵀ)   (6D instruments only)  3 rows, mm-equivalent

with ρ (mm/rad) the ratio of the instrument's position and orientation noise. Residuals keep
their components (three rows per point). The Jacobian is the chain's analytic
identification Jacobian (`robocal.tcp_kernel`); central differences are available for checking.

Two forms of the same Jacobian: `jacobian` (M × P, rows pose-major as `residual(x).ravel()`,
for `least_squares` and small analyses) and `normal` (JᵀJ, Jᵀr accumulated over chunks of
poses from the kernel's motion-major columns, for robocal's own Levenberg–Marquardt and the
analyses of large campaigns).
"""

from __future__ import annotations

import numpy as np

from .geometry import rotation_error
from .lm import NormalEquations
from .measure.sets import MeasurementSet
from .robot import Robot
from .tcp_kernel import CHUNK_POSES, TcpKernel, positions_of, rotations_of
from .typing import ArrayLike, FloatArray, IntArray


class Residuals:
    """Residual and Jacobian of one campaign for one robot structure (the parameter vector is
    an argument of every call; nothing here changes after construction but caches)."""

    def __init__(self, robot: Robot, data: MeasurementSet, rotation_weight: float,
                 finite_differences: bool = False, chunk: int = CHUNK_POSES) -> None:
        self.chain = robot.chain
        self.finite_differences = finite_differences
        self.is_angle = robot.is_angle()
        self.kernel = TcpKernel(robot.chain, data.q)
        self.p_meas_t = np.ascontiguousarray(data.position.T)  # (3, N): the kernel's layout
        self.R_meas = data.rotation
        self.weighted = data.weights is not None
        self.sqrt_w = np.sqrt(data.weights) if data.weights is not None else np.ones(data.n_poses)
        self.rho = rotation_weight
        self.rows = 6 if data.rotation is not None else 3
        self.n_poses = data.n_poses
        self.chunk = max(int(chunk), 1)

    # --- residual -----------------------------------------------------------------------------
    def _residual_t(self, A: FloatArray, poses: slice) -> FloatArray:
        """(rows, n) weighted residual of a kernel state of the poses `poses`."""
        r = A[3] - self.p_meas_t[:, poses]
        if self.R_meas is not None:
            rot = self.rho * rotation_error(rotations_of(A), self.R_meas[poses]).T
            r = np.concatenate([r, rot])
        out: FloatArray = r * self.sqrt_w[poses] if self.weighted else r
        return out

    def evaluate(self, params: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(weighted residuals `(N, rows)`, TCP positions `(N, 3)` mm) at `params`."""
        A, _ = self.kernel.state(params)
        return self._residual_t(A, slice(None)).T, positions_of(A)

    def residual(self, params: FloatArray) -> FloatArray:
        """(N, rows) weighted residuals."""
        return self.evaluate(params)[0]

    # --- Jacobian -----------------------------------------------------------------------------
    def _chunk(self, params: FloatArray, poses: slice, cols: IntArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(weighted residual `(rows, n)`, weighted motion Jacobian `(n_motions, rows·n)`, mix)
        of a chunk: the parameter columns are `mix @ motion Jacobian`."""
        motions, mix = self.kernel.parameter_columns(cols)
        A, Jm = self.kernel.state(params, poses, motions, rows=self.rows)
        assert Jm is not None
        if self.rows == 6:
            Jm[:, 3:] *= self.rho
        if self.weighted:
            Jm *= self.sqrt_w[poses]
        return self._residual_t(A, poses), Jm.reshape(motions.size, -1), mix

    def _chunks(self) -> list[slice]:
        return [slice(a, min(a + self.chunk, self.n_poses)) for a in range(0, self.n_poses, self.chunk)]

    def jacobian(self, params: FloatArray, cols: ArrayLike | None = None) -> FloatArray:
        """(N·rows, len(cols)) Jacobian of the flattened residual w.r.t. parameters `cols`
        (default: all)."""
        cols = np.arange(self.chain.n_params) if cols is None else np.asarray(cols, dtype=int)
        if self.finite_differences:
            return self._fd_jacobian(params, cols)
        blocks = []
        for sl in self._chunks():
            _, Jm, mix = self._chunk(params, sl, cols)
            G = mix @ Jm
            # (P, rows·n) component-major → (n·rows, P) pose-major, as residual(x).ravel()
            blocks.append(G.reshape(cols.size, self.rows, -1).transpose(2, 1, 0).reshape(-1, cols.size))
        return np.concatenate(blocks) if len(blocks) > 1 else blocks[0]

    def normal(self, params: FloatArray, cols: ArrayLike | None = None) -> NormalEquations:
        """Cost, Jᵀr and JᵀJ for parameter columns `cols` at `params`, over chunks of poses."""
        cols = np.arange(self.chain.n_params) if cols is None else np.asarray(cols, dtype=int)
        if self.finite_differences:
            J = self._fd_jacobian(params, cols)
            r = self.residual(params).ravel()
            return NormalEquations(cost=0.5 * float(r @ r), g=J.T @ r, H=J.T @ J)
        motions, mix = self.kernel.parameter_columns(cols)
        # accumulated in motion space, taken to the parameter columns once at the end
        Hm = np.zeros((motions.size, motions.size))
        gm = np.zeros(motions.size)
        cost = 0.0
        for sl in self._chunks():
            r, Jm, _ = self._chunk(params, sl, cols)
            rf = r.reshape(-1)
            Hm += Jm @ Jm.T
            gm += Jm @ rf
            cost += 0.5 * float(rf @ rf)
        return NormalEquations(cost=cost, g=mix @ gm, H=mix @ Hm @ mix.T)

    def _fd_jacobian(self, params: FloatArray, cols: IntArray) -> FloatArray:
        """Central differences, for checking and for the benchmark baseline only.

        Steps 1e-4 mm / 1e-7 rad: truncation (h² times the third derivative) stays below
        1e-8 of a column while rounding (eps·|r|/h) stays near 1e-9 for metre-size residuals.
        """
        J = np.empty((self.n_poses * self.rows, cols.size))
        for j, c in enumerate(cols):
            h = 1e-7 if self.is_angle[c] else 1e-4
            xp, xm = params.copy(), params.copy()
            xp[c] += h
            xm[c] -= h
            J[:, j] = (self.residual(xp) - self.residual(xm)).ravel() / (2 * h)
        return J
