"""Robot-level kinematics: forward kinematics and Jacobians of a `Robot`.

Thin wrappers over the kernels that check the joint count and default the parameter
vector to the robot's own: FK and the identification Jacobian from the TCP-only kernel
(`robocal.tcp_kernel`), link frames and the joint Jacobian from `robocal.chain.propagate`.
Shapes: q `(..., n_joints)` rad/mm.
"""

from __future__ import annotations

import numpy as np

from . import chain as _chain
from . import tcp_kernel as _tcp
from .robot import Robot
from .typing import ArrayLike, FloatArray


def _q(robot: Robot, q: ArrayLike) -> FloatArray:
    q = np.asarray(q, dtype=float)
    if q.ndim == 0 or q.shape[-1] != robot.n_joints:
        raise ValueError(
            f"expected q with shape (..., {robot.n_joints}) for {robot.name}, got {q.shape}"
        )
    if not np.isfinite(q).all():
        raise ValueError("q must be finite (got NaN or inf)")
    return q


def _p(robot: Robot, params: ArrayLike | None) -> FloatArray:
    if params is None:
        return robot.params
    params = np.asarray(params, dtype=float)
    if params.shape != (robot.n_params,):
        raise ValueError(f"expected params with shape ({robot.n_params},), got {params.shape}")
    return params


def forward_kinematics(robot: Robot, q: ArrayLike, params: ArrayLike | None = None) -> FloatArray:
    """`T_world_tcp` for joint vectors q `(..., n)` -> `(..., 4, 4)` (mm)."""
    return _tcp.chain_forward_kinematics(robot.chain, _p(robot, params), _q(robot, q))


def tcp_position(robot: Robot, q: ArrayLike, params: ArrayLike | None = None) -> FloatArray:
    """TCP positions in the world frame: `(..., 3)` mm."""
    return forward_kinematics(robot, q, params)[..., :3, 3]


def identification_jacobian(robot: Robot, q: ArrayLike, params: ArrayLike | None = None
                            ) -> tuple[FloatArray, FloatArray]:
    """`(T (..., 4, 4), J (..., 6, P))`: TCP pose and its derivative w.r.t. every parameter."""
    return _tcp.chain_identification_jacobian(robot.chain, _p(robot, params), _q(robot, q))


def joint_jacobian(robot: Robot, q: ArrayLike, params: ArrayLike | None = None
                   ) -> tuple[FloatArray, FloatArray]:
    """`(T (..., 4, 4), J (..., 6, n))`: geometric Jacobian in the world frame."""
    return _chain.chain_joint_jacobian(robot.chain, _p(robot, params), _q(robot, q))


def link_frames(robot: Robot, q: ArrayLike, params: ArrayLike | None = None) -> FloatArray:
    """World transforms of the named frames (`robot.frame_names`): `(..., F, 4, 4)`."""
    return _chain.chain_link_frames(robot.chain, _p(robot, params), _q(robot, q))
