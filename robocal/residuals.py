"""Residual and Jacobian assembly of one campaign, and the checks and registration around it.

Residual of pose k (DESIGN.md "Identification, as the seeds describe it"):

    r_k = √w_k · [ p_model(q_k; x) − p_measured,k ]                       3 rows, mm
          √w_k · ρ · log(R_model · R_measuredᵀ)   (6D instruments only)  3 rows, mm-equivalent

with ρ (mm/rad) the ratio of the instrument's position and orientation noise. Residuals keep
their components (three rows per point). The Jacobian is the chain's analytic
identification Jacobian; central differences are available for checking.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from . import chain as _chain
from .geometry import kabsch, rotation_error, xyz_rxyz_from_frame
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


def declared_noise(meta: Mapping[str, Any]) -> tuple[float | None, float | None]:
    """Standard deviations (position mm, rotation rad) a campaign declares, if any.

    Reads `meta["position_sigma_mm"]` / `meta["rotation_sigma_rad"]`, or a virtual
    instrument record `meta["instrument"]` (uniform half-widths w become w/√3).
    """
    pos = meta.get("position_sigma_mm")
    rot = meta.get("rotation_sigma_rad")
    inst = meta.get("instrument")
    if pos is None and isinstance(inst, dict):
        f = 1.0 / np.sqrt(3.0) if inst.get("noise") == "uniform" else 1.0
        pos = inst.get("position_sigma_mm")
        pos = None if pos is None else float(pos) * f
        if inst.get("kind") == "pose" and inst.get("rotation_sigma_rad"):
            rot = float(inst["rotation_sigma_rad"]) * f
    pos = float(pos) if pos else None
    rot = float(rot) if rot else None
    return pos, rot


def _spread(p: FloatArray) -> float:
    """RMS distance of points `(N, 3)` from their centroid, mm."""
    return float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))


SPREAD_RATIO_LIMIT = 3.0  # measured vs model point spread: kinematic errors change it by ‰, not ×3


def check_campaign(robot: Robot, data: MeasurementSet) -> None:
    """Refuse campaigns that cannot belong to this robot as declared.

    Besides the joint count, compares the spread of the measured points (RMS distance from
    their centroid, which no choice of instrument frame changes) with that of the nominal
    model at the same joints. Millimetres of kinematic error change it by a fraction of a
    percent; a factor 3 or more means wrong units (m read as mm, degrees read as radians)
    or a campaign of another robot.

    Raises:
        ValueError: saying what was expected and what arrived.
    """
    if not isinstance(data, MeasurementSet):
        raise ValueError(f"expected a MeasurementSet, got {type(data).__name__}")
    if data.n_joints != robot.n_joints:
        raise ValueError(
            f"{robot.name} has {robot.n_joints} joints but the measurements have "
            f"{data.n_joints} joint columns")
    lim = robot.joint_limits
    tol = np.where([t.value == "revolute" for t in robot.joint_types], 0.01, 0.1)  # rad / mm
    outside = (data.q < lim[:, 0] - tol) | (data.q > lim[:, 1] + tol)
    if outside.any():
        k, j = np.argwhere(outside)[0]
        unit = "rad" if robot.joint_types[j].value == "revolute" else "mm"
        raise ValueError(
            f"pose {str(data.ids[k])!r}: joint {j + 1} = {data.q[k, j]:.6g} {unit} is outside the limits "
            f"[{lim[j, 0]:.4g}, {lim[j, 1]:.4g}] {unit} of {robot.name} ({int(outside.any(axis=1).sum())} "
            f"poses affected): check the declared joint units (deg vs rad)")
    if data.n_poses < 3:
        return
    p_model = _chain.propagate(robot.chain, robot.params, data.q, with_frames=False).T[:, :3, 3]
    s_model, s_meas = _spread(p_model), _spread(data.position)
    if s_model > 1.0 and not (1.0 / SPREAD_RATIO_LIMIT < s_meas / s_model < SPREAD_RATIO_LIMIT):
        raise ValueError(
            f"the measured points spread {s_meas:.4g} mm around their centroid but {robot.name} "
            f"at the same joints spreads {s_model:.4g} mm: check the declared units "
            f"(positions in m vs mm, joints in deg vs rad) and that the data is of this robot")


def length_scale(robot: Robot, data: MeasurementSet, params: FloatArray | None = None) -> float:
    """L (mm): largest TCP distance from the arm's root frame over the campaign (≥ 1 mm).

    The root is the base frame, or for MCPC the frame after B_0 (B_0 places the arm in the
    world, and that distance says nothing about how far angle errors reach).
    """
    p = robot.params if params is None else params
    st = _chain.propagate(robot.chain, p, data.q)
    root = st.frames[:, robot.frame_names.index(robot.root_frame_name()), :3, 3]
    return float(max(np.linalg.norm(st.T[:, :3, 3] - root, axis=1).max(), 1.0))


def register_base(robot: Robot, data: MeasurementSet, params: FloatArray | None = None
                  ) -> tuple[FloatArray, float]:
    """Parameter vector with the base frame replaced by the Kabsch fit of model to measured
    points, and the campaign's length scale L (largest TCP distance from the base, mm).

    Needs ≥ 3 non-collinear poses; otherwise the parameters are returned unchanged.
    """
    p = (robot.params if params is None else params).copy()
    ib = robot.indices([f"base.{c}" for c in ("x", "y", "z", "rx", "ry", "rz")])
    p0 = p.copy()
    p0[ib] = 0.0
    pts = _chain.propagate(robot.chain, p0, data.q, with_frames=False).T[:, :3, 3]
    L = float(max(np.linalg.norm(pts, axis=1).max(), 1.0))  # base at the origin here
    centred = pts - pts.mean(axis=0)
    if data.n_poses < 3 or np.linalg.matrix_rank(centred, tol=1e-6 * max(1.0, np.abs(centred).max())) < 2:
        return p, L
    T = kabsch(pts, data.position, data.weights)
    xyz, rxyz = xyz_rxyz_from_frame(T)
    p[ib] = np.concatenate([xyz, rxyz])
    return p, L
