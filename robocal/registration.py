"""Registration of the instrument frame to the robot base, and the arm's lever length.

`register_base` is step 1 of an identification (DESIGN.md): the Kabsch fit of the nominal
model's TCP points to the measured ones places the base frame, a start point from which
the frames (and then everything else) are solved. `lever_length` is L, the reach by which
angle parameters are scaled to millimetres before any SVD or solve.
"""

from __future__ import annotations

import numpy as np

from . import chain as _chain
from .geometry import kabsch, xyz_rxyz_from_frame
from .measure.sets import MeasurementSet
from .robot import Robot
from .typing import FloatArray


def lever_length(robot: Robot, data: MeasurementSet, params: FloatArray | None = None) -> float:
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
    points, and the campaign's lever length L (largest TCP distance from the base, mm).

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
