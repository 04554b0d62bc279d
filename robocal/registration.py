"""Registration of the instrument frame to the robot base, and the arm's lever length.

`register_base` is step 1 of an identification (DESIGN.md): the Kabsch fit of the nominal
model's TCP points to the measured ones places the base frame, a start point from which
the frames (and then everything else) are solved. `lever_length` is L, the reach by which
angle parameters are scaled to millimetres before any SVD or solve.
"""

from __future__ import annotations

import numpy as np

from .geometry import kabsch, xyz_rxyz_from_frame
from .measure.sets import MeasurementSet
from .robot import Robot
from .tcp_kernel import tail, tcp_positions
from .typing import FloatArray


def _root_motion(robot: Robot) -> int:
    """Index of the first motion after the arm's root frame (`Robot.root_frame_name`)."""
    return robot.chain.frame_ends[robot.frame_names.index(robot.root_frame_name())] + 1


def root_points(robot: Robot, data: MeasurementSet, params: FloatArray | None = None) -> FloatArray:
    """TCP positions `(N, 3)` mm in the arm's root frame (the base frame; MCPC's frame after
    B_0): the chain after the root, TCP-only (`robocal.tcp_kernel`)."""
    p = robot.params if params is None else params
    return tcp_positions(tail(robot.chain, _root_motion(robot)), p, data.q)


def _root_is_base(robot: Robot) -> bool:
    """Whether the motions before the root frame are exactly the base frame's, with nothing
    constant in them — then the TCP in the root frame is the TCP with the base zeroed."""
    k0 = _root_motion(robot)
    c = robot.chain
    names = {robot.param_names[i] for i in c.param[:k0] if i >= 0}
    return bool((c.joint[:k0] < 0).all() and (c.param[:k0] >= 0).all() and not c.const[:k0].any()
                and names == {f"base.{a}" for a in ("x", "y", "z", "rx", "ry", "rz")})


def lever_length(robot: Robot, data: MeasurementSet, params: FloatArray | None = None,
                 points: FloatArray | None = None) -> float:
    """L (mm): largest TCP distance from the arm's root frame over the campaign (≥ 1 mm).

    The root is the base frame, or for MCPC the frame after B_0 (B_0 places the arm in the
    world, and that distance says nothing about how far angle errors reach). `points`:
    `root_points(robot, data, params)`, if the caller has them.
    """
    pts = root_points(robot, data, params) if points is None else points
    return float(max(np.linalg.norm(pts, axis=1).max(), 1.0))


def register_base(robot: Robot, data: MeasurementSet, params: FloatArray | None = None,
                  points: FloatArray | None = None) -> tuple[FloatArray, float]:
    """Parameter vector with the base frame replaced by the Kabsch fit of model to measured
    points, and the campaign's lever length L (largest TCP distance from the base, mm).

    `points`: `root_points(robot, data, params)`, if the caller has them (used when the root
    frame is the base frame). Needs ≥ 3 non-collinear poses; otherwise the parameters are
    returned unchanged.
    """
    p = (robot.params if params is None else params).copy()
    ib = robot.indices([f"base.{c}" for c in ("x", "y", "z", "rx", "ry", "rz")])
    if _root_is_base(robot):
        pts = root_points(robot, data, p) if points is None else points
    else:
        p0 = p.copy()
        p0[ib] = 0.0
        pts = tcp_positions(robot.chain, p0, data.q)
    L = float(max(np.linalg.norm(pts, axis=1).max(), 1.0))  # base at the origin here
    centred = pts - pts.mean(axis=0)
    if data.n_poses < 3 or np.linalg.matrix_rank(centred, tol=1e-6 * max(1.0, np.abs(centred).max())) < 2:
        return p, L
    T = kabsch(pts, data.position, data.weights)
    xyz, rxyz = xyz_rxyz_from_frame(T)
    p[ib] = np.concatenate([xyz, rxyz])
    return p, L
