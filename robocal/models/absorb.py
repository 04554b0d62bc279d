"""Exact MDH -> DH: Hayati's β absorbed into standard DH terms, the FK unchanged.

A controller whose model is standard DH (Universal Robots' calibration.conf holds Δθ, Δa, Δd,
Δα per joint, no β) can still hold a calibrated MDH arm exactly, because DH frames can be laid
on any revolute axes: DH frame i has z on axis i+1 and x on the common normal of axes i and
i+1. An MDH frame i carries Ry(β_i) (seed 002 Eq. 1), so where β_i ≠ 0 it is not a DH frame of
its predecessor; it is rebuilt on the same axis with x on that common normal. Every other MDH
frame already is a DH frame (its x is perpendicular to, and meets, the previous z line, which
the rebuilt frame keeps), so only

  * links i and i+1 of every joint i with β_i ≠ 0 change (θ, d, a, α of link i; θ, d of
    link i+1, whose a and α stay), and
  * β_n on the last joint, if any, moves into the tool frame;

all other links, the base and the tool keep their values bit for bit.

The price is the one UR's own factory calibration pays: a small β tilts axis i+1 in the
plane of two nominally parallel axes, the axes then meet (or pass closest) about a_i/β_i away,
and d_i and d_{i+1} become that long — hundreds of metres for β of a few tenths of a mrad —
while the FK stays what it was. Rounding in such a DH chain grows like ε·a_i/β_i; for β below
`PARALLEL_TOL` the axes count as parallel and the normal is taken through the MDH frame's
origin (an error below 1e-9 mm for β < 1e-12 rad).
"""

from __future__ import annotations

import numpy as np

from ..robot import Convention, JointType, Robot
from ..typing import FloatArray
from .builder import FRAME_COMPONENTS
from .convert import PARALLEL_TOL, frame_components
from .dh import link_parameter_names

# |o_i − a_i x_i − o_{i−1} − d_i z_{i−1}| (relative to the frame distance) above which the
# rebuilt frames were not DH frames of each other: an internal invariant, not an input check
_CONSISTENCY_TOL = 1e-9


def _rz(t: float) -> FloatArray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def _rx(t: float) -> FloatArray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[1.0, 0.0, 0.0, 0.0], [0.0, c, -s, 0.0], [0.0, s, c, 0.0], [0.0, 0.0, 0.0, 1.0]])


def _ry(t: float) -> FloatArray:
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0.0, s, 0.0], [0.0, 1.0, 0.0, 0.0], [-s, 0.0, c, 0.0], [0.0, 0.0, 0.0, 1.0]])


def _trans(x: float, y: float, z: float) -> FloatArray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def dh_link_frames(robot: Robot) -> tuple[list[FloatArray], list[FloatArray]]:
    """The frames of a DH/MDH robot at q = 0 in its base coordinates (base frame excluded).

    Returns:
        (joint_frames, link_frames), n `(4, 4)` each, mm: `joint_frames[i−1]` =
        F_{i−1}·Rz(θ_i)·Tz(d_i), the frame joint i turns (z on axis i, origin at the foot of
        link i's common normal on that axis); `link_frames[i−1]` = F_i = that frame ·
        Tx(a_i)·Rx(α_i)·Ry(β_i), so `link_frames[n−1]` is the flange.

    Raises:
        ValueError: the robot is neither DH nor MDH.
    """
    if robot.convention not in (Convention.DH, Convention.MDH):
        raise ValueError(f"expected a dh or mdh robot, got {robot.convention.value}")
    v = robot.as_dict()
    F = np.eye(4)
    joint_frames, link_frames = [], []
    for i in range(1, robot.n_joints + 1):
        names = link_parameter_names(i, robot.joints[i - 1].type is JointType.PRISMATIC, i in robot.beta_joints)
        theta, d, a, alpha = (v[nm] for nm in names[:4])
        L = F @ _rz(theta) @ _trans(0.0, 0.0, d)
        F = L @ _trans(a, 0.0, 0.0) @ _rx(alpha) @ (_ry(v[names[4]]) if len(names) == 5 else np.eye(4))
        joint_frames.append(L)
        link_frames.append(F)
    return joint_frames, link_frames


def _signed_angle(u: FloatArray, v: FloatArray, axis: FloatArray) -> float:
    return float(np.arctan2(np.cross(u, v) @ axis, u @ v))


def _common_normal_frame(G_prev: FloatArray, F: FloatArray) -> FloatArray:
    """DH frame on F's z axis (axis i+1) with x on the common normal from G_prev's z axis (axis i)."""
    u, o_prev = G_prev[:3, 2], G_prev[:3, 3]
    v, o = F[:3, 2], F[:3, 3]
    c = np.cross(u, v)
    s = float(np.linalg.norm(c))
    if s < PARALLEL_TOL:
        # parallel: the normal through F's origin; coincident axes keep F's x (made ⟂ v)
        foot = o_prev + ((o - o_prev) @ u) * u
        x = o - foot if np.linalg.norm(o - foot) > 1e-12 else F[:3, 0] - (F[:3, 0] @ v) * v
        x = x / np.linalg.norm(x)
        origin = o
    else:
        x = c / s
        # foot of the normal on axis i+1; |c|² rather than 1 − (u·v)², which loses all its
        # digits to cancellation when the axes are nearly parallel
        t = float(np.cross(o - o_prev, u) @ c) / (s * s)
        origin = o + t * v
    if x @ F[:3, 0] < 0.0:
        x = -x                                                  # keep θ near the MDH frame's
    G = np.eye(4)
    G[:3, 0], G[:3, 1], G[:3, 2], G[:3, 3] = x, np.cross(v, x), v, origin
    return G


def _dh_terms(G_prev: FloatArray, G: FloatArray) -> tuple[float, float, float, float]:
    """(θ, d, a, α) with G = G_prev·Rz(θ)·Tz(d)·Tx(a)·Rx(α)."""
    z_prev, x_prev, o_prev = G_prev[:3, 2], G_prev[:3, 0], G_prev[:3, 3]
    x, z, o = G[:3, 0], G[:3, 2], G[:3, 3]
    w = o - o_prev
    d, a = float(w @ z_prev), float(w @ x)
    miss = float(np.linalg.norm(w - d * z_prev - a * x))
    assert miss <= _CONSISTENCY_TOL * max(1.0, float(np.linalg.norm(w))), f"frames are not DH-related ({miss} mm)"
    return _signed_angle(x_prev, x, z_prev), d, a, _signed_angle(z_prev, z, x)


def absorb_beta(robot: Robot) -> Robot:
    """The standard DH robot with the same FK as an MDH (or DH) robot.

    Links that no β touches keep their values exactly, as do the base and the tool (see the
    module docstring); β = 0 changes nothing, so a β-free MDH robot maps onto the same
    numbers. Joints, limits, the compensable names that DH has, the controller and the meta
    are kept (meta records `converted_from`).

    Raises:
        ValueError: the robot is neither DH nor MDH (`robocal.models.convert.to_dh` converts
            any revolute robot, with a frame choice of its own).
    """
    if robot.convention is Convention.DH:
        return robot
    if robot.convention is not Convention.MDH:
        raise ValueError(f"absorb_beta needs a dh or mdh robot, got {robot.convention.value}")
    n = robot.n_joints
    values = robot.as_dict()
    _, F = dh_link_frames(robot)
    frames = [np.eye(4), *F]                       # frames[i] = MDH frame i, base coordinates
    tilted = {b for b in robot.beta_joints if values[f"beta[{b}]"] != 0.0}
    G = list(frames)
    for i in sorted(tilted - {n}):
        G[i] = _common_normal_frame(G[i - 1], frames[i])
    if n in tilted:
        G[n] = frames[n] @ _ry(-values[f"beta[{n}]"])
    out = {nm: v for nm, v in values.items() if not nm.startswith("beta[")}
    for i in range(1, n + 1):
        if i in tilted or i - 1 in tilted:
            names = link_parameter_names(i, robot.joints[i - 1].type is JointType.PRISMATIC, False)
            out.update(zip(names, _dh_terms(G[i - 1], G[i]), strict=True))
    if n in tilted:
        tool = np.eye(4)
        tool[:3, :3] = _ry(values[f"beta[{n}]"])[:3, :3]
        T_flange_tcp = tool @ _frame(values, "tool")
        out.update({f"tool.{c}": v for c, v in frame_components(T_flange_tcp).items()})
    skeleton = Robot.from_table("dh", Convention.DH, robot.joints, [{}] * n, compensable=())
    params = np.array([out[nm] for nm in skeleton.param_names])
    known = set(skeleton.param_names)
    return Robot(name=robot.name, convention=Convention.DH, joints=robot.joints, params=params,
                 compensable=tuple(c for c in robot.compensable if c in known), meta={
                     **robot.meta, "converted_from": robot.convention.value}, controller=robot.controller)


def _frame(values: dict[str, float], prefix: str) -> FloatArray:
    """The 6-parameter frame `prefix` (Trans·Rx·Ry·Rz) of a parameter map, `(4, 4)` mm."""
    x, y, z, rx, ry, rz = (values[f"{prefix}.{c}"] for c, _ in FRAME_COMPONENTS)
    T: FloatArray = _trans(x, y, z) @ _rx(rx) @ _ry(ry) @ _rz(rz)
    return T

