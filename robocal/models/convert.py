"""Exact conversions between conventions: same joint axes, same zeros, same FK.

A serial arm of revolute joints is fixed by its joint-axis lines at q = 0 (a point and a
direction each, the direction giving the positive sense of rotation) and its TCP pose at
q = 0: in product-of-exponentials form T(q) = exp(ξ1 q1) ⋯ exp(ξn qn) · T(0) with ξi the
world screws at q = 0. Two robots with the same ξi and T(0) therefore agree for every q.
The geometric conversions below read ξi and T(0) off the source chain and build the
target's frames on them:

* `to_dh`: DH frame i−1 has z on axis i; x_i lies on the common normal of axes i and i+1
  (x_i = ±z_{i−1}×z_i, forced as soon as the axes are not parallel), origin on axis i+1.
  Parallel axes: the normal through the previous origin, so d_i = 0. The sign of x_i is
  free; we take the one that keeps θ_i closest to zero, so a DH source maps back onto
  itself and a_i may come out negative (as the UR tables' a2, a3).
* `to_mcpc`: seed 000 §3. Frame i (after B_i) has z on axis i+1 and origin at the foot of
  the previous origin on that axis; Rx(α)·Ry(β) turns the previous z onto the new one,
  so x_i is the projection of x_{i−1} onto the plane ⟂ z_i (β ∈ [−90°, 90°]).
* `to_mdh`: DH → MDH is exact with β = 0 on the chosen joints.

All conversions are evaluated at q = 0 with the source's own chain, so no joint offset is
lost: MCPC has none, and the rotation that a DH θ offset adds about an axis is carried
through the frames into γ_n.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ..chain import Chain, propagate
from ..geometry import invert_transform
from ..robot import Convention, JointType, Robot
from ..typing import ArrayLike, FloatArray

# |sin| of the angle between consecutive axes below which they count as parallel. The
# DH x axis must be ⟂ to both axes; when they are not exactly parallel that forces x to
# z_{i−1}×z_i, so the parallel branch is reserved for rounding-level misalignment.
PARALLEL_TOL = 1e-12
# |sin α_i| below which DH axes i, i+1 are nominally parallel (default MDH β joints).
NOMINAL_PARALLEL_TOL = 1e-9
# cos β below which an XYZ Euler decomposition is in gimbal lock.
_GIMBAL_TOL = 1e-12


# --- small frame helpers ---------------------------------------------------------------
def _rx(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(b: float) -> FloatArray:
    c, s = np.cos(b), np.sin(b)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def euler_xyz(R: FloatArray) -> tuple[float, float, float]:
    """(a, b, c) rad with R = Rx(a)·Ry(b)·Rz(c) for one rotation `(3, 3)`.

    Written out (rather than scipy) so that gimbal lock (b = ±90°) is handled silently
    and exactly: c = 0 and a takes the whole rotation about the common axis.
    """
    b = float(np.arctan2(R[0, 2], np.hypot(R[1, 2], R[2, 2])))
    if np.hypot(R[0, 0], R[0, 1]) < _GIMBAL_TOL:
        return float(np.arctan2(R[2, 1], R[1, 1])), b, 0.0
    return float(np.arctan2(-R[1, 2], R[2, 2])), b, float(np.arctan2(-R[0, 1], R[0, 0]))


def frame_components(T: FloatArray) -> dict[str, float]:
    """6-parameter frame {x, y, z, rx, ry, rz} (mm, rad) of T = Trans·Rx·Ry·Rz, `(4, 4)`."""
    rx, ry, rz = euler_xyz(T[:3, :3])
    x, y, z = (float(v) for v in T[:3, 3])
    return {"x": x, "y": y, "z": z, "rx": rx, "ry": ry, "rz": rz}


def _signed_angle(u: FloatArray, v: FloatArray, axis: FloatArray) -> float:
    """Angle from u to v about `axis` (all unit, u and v ⟂ axis), rad."""
    return float(np.arctan2(np.cross(u, v) @ axis, u @ v))


def frames_at(robot: Robot, q: ArrayLike) -> dict[str, FloatArray]:
    """Named frames (`robot.frame_names`) at joint vector q `(n,)`: name -> `(4, 4)` world, mm.

    Two names can mark the same motion index (the last link and "flange"); a kernel that
    records one frame per distinct index returns fewer frames than names (seen while this
    module was written), so map names through the distinct indices in that case.
    """
    chain = robot.chain
    frames = propagate(chain, robot.params, np.asarray(q, dtype=float).reshape(1, -1)).frames[0]
    ends = chain.frame_ends
    if frames.shape[0] == len(ends):
        return dict(zip(robot.frame_names, frames, strict=True))
    distinct = sorted(set(ends))
    return {nm: frames[distinct.index(k)] for nm, k in zip(robot.frame_names, ends, strict=True)}


def frame_before_motion(chain: Chain, params: FloatArray, k: int) -> FloatArray:
    """World transform `(4, 4)` of the frame motion k acts in, at q = 0 (kernel FK of the prefix)."""
    prefix = Chain(motion=chain.motion[:k], param=chain.param[:k], joint=chain.joint[:k],
                   const=chain.const[:k], n_params=chain.n_params, n_joints=chain.n_joints)
    T_world_frame: FloatArray = propagate(prefix, params, np.zeros((1, chain.n_joints))).T[0]
    return T_world_frame


def joint_axes(robot: Robot) -> tuple[FloatArray, FloatArray]:
    """Joint axis lines at q = 0: (points `(n, 3)` mm, unit directions `(n, 3)`), world frame.

    Raises:
        ValueError: a joint is prismatic (its line of motion has no fixed position).
    """
    for j, jt in enumerate(robot.joint_types):
        if jt is not JointType.REVOLUTE:
            raise ValueError(f"geometric conversion supports revolute joints; joint {j + 1} is prismatic")
    chain = robot.chain
    points, dirs = [], []
    for j in range(robot.n_joints):
        k = int(np.nonzero(chain.joint == j)[0][0])
        F = frame_before_motion(chain, robot.params, k)
        points.append(F[:3, 3])
        dirs.append(F[:3, int(chain.motion[k]) % 3])  # the axis the joint turns about
    return np.array(points), np.array(dirs)


def _derived(robot: Robot, convention: Convention, values: dict[str, float],
             beta_joints: tuple[int, ...], suffix: str, compensable: Iterable[str] | None = None) -> Robot:
    """The converted robot: joints and meta kept, compensable names kept where they exist."""
    skeleton = Robot.from_table("tmp", convention, robot.joints,
                                [{}] * (robot.n_joints + (convention is Convention.MCPC)),
                                beta_joints=beta_joints, compensable=())
    params = np.array([values[nm] for nm in skeleton.param_names])
    names = set(skeleton.param_names)
    keep = robot.compensable if compensable is None else tuple(compensable)
    return Robot(name=f"{robot.name} ({suffix})", convention=convention, joints=robot.joints,
                 params=params, compensable=tuple(c for c in keep if c in names),
                 beta_joints=beta_joints, meta={**robot.meta, "converted_from": robot.convention.value})


# --- DH -> MDH ------------------------------------------------------------------------------
def nominally_parallel_joints(robot: Robot) -> tuple[int, ...]:
    """1-based joints i < n of a DH/MDH robot with |sin α_i| < 1e-9 (axis i+1 ∥ axis i).

    Raises:
        ValueError: the robot is MCPC or URDF (it has no DH twists α).
    """
    if robot.convention in (Convention.MCPC, Convention.URDF):
        raise ValueError(f"nominally_parallel_joints needs a DH or MDH robot, got {robot.convention.value}")
    return tuple(i for i in range(1, robot.n_joints)
                 if abs(np.sin(robot.value(f"alpha[{i}]"))) < NOMINAL_PARALLEL_TOL)


def to_mdh(robot: Robot, beta_joints: Iterable[int] | None = None) -> Robot:
    """Exact DH/MDH -> MDH with β = 0 on `beta_joints` (1-based).

    Args:
        robot: DH, MDH, MCPC or URDF robot (MCPC and URDF go through `to_dh` first).
        beta_joints: joints carrying a β; default `nominally_parallel_joints(robot)`, plus, for
            an MDH source, its joints whose β is not 0 (so the default never loses geometry).

    Raises:
        ValueError: an MDH source has β ≠ 0 on a joint not in `beta_joints`; an MCPC or URDF
            source has a prismatic joint.
    """
    if robot.convention in (Convention.MCPC, Convention.URDF):
        robot = to_dh(robot)
    values = robot.as_dict()
    if beta_joints is None:
        beta_joints = set(nominally_parallel_joints(robot)) | {
            b for b in robot.beta_joints if values[f"beta[{b}]"] != 0.0}
    targets = tuple(sorted({int(b) for b in beta_joints}))
    for b in robot.beta_joints:
        if b not in targets and values[f"beta[{b}]"] != 0.0:
            raise ValueError(
                f"cannot drop beta[{b}] = {values[f'beta[{b}]']!r} rad: an MDH -> MDH conversion keeps "
                f"the geometry only when the dropped betas are 0 (target beta joints {list(targets)})")
    for b in targets:
        values.setdefault(f"beta[{b}]", 0.0)
    return _derived(robot, Convention.MDH, values, targets, "MDH")


# --- any revolute robot -> DH ------------------------------------------------------------------
def to_dh(robot: Robot) -> Robot:
    """Geometric conversion of a revolute robot (DH, MDH, MCPC, URDF) to standard DH, same FK.

    The new base is world -> DH frame 0, which is the frame joint 1 acts in (z on axis 1);
    the last link has θ_n = d_n = a_n = α_n = 0 and the new tool maps DH frame n to the
    old TCP. Joint i rotates about the same line with the same sense and zero.

    Raises:
        ValueError: a joint is prismatic.
    """
    points, dirs = joint_axes(robot)
    n = robot.n_joints
    k1 = int(np.nonzero(robot.chain.joint == 0)[0][0])
    F0 = frame_before_motion(robot.chain, robot.params, k1)
    values = {f"base.{c}": v for c, v in frame_components(F0).items()}
    z_prev, x_prev, o_prev = F0[:3, 2], F0[:3, 0], F0[:3, 3]
    for i in range(1, n):
        u, v = z_prev, dirs[i]            # axes i and i+1 (v = z_i)
        c = np.cross(u, v)
        sin_uv = float(np.linalg.norm(c))
        w = points[i] - o_prev
        if sin_uv < PARALLEL_TOL:
            # Parallel: the normal through o_{i-1}, so d_i = 0; coincident axes keep x.
            foot = w - (w @ v) * v
            x = foot / np.linalg.norm(foot) if np.linalg.norm(foot) > 1e-12 else x_prev
            d = 0.0
        else:
            x = c / sin_uv
            d = float(np.cross(w, v) @ c) / sin_uv**2  # foot of the common normal on axis i
        if x @ x_prev < -1e-12:
            x = -x                        # the sign of x is free: keep θ_i near zero
        a = float((w - d * u) @ x)
        theta = _signed_angle(x_prev, x, u)
        alpha = _signed_angle(u, v, x)
        values.update({f"theta_off[{i}]": theta, f"d[{i}]": d, f"a[{i}]": a, f"alpha[{i}]": alpha})
        # Rebuild frame i from the parameters, as the DH chain will, to avoid drift.
        z_prev, x_prev, o_prev = v, x, o_prev + d * u + a * x
    values.update({f"theta_off[{n}]": 0.0, f"d[{n}]": 0.0, f"a[{n}]": 0.0, f"alpha[{n}]": 0.0})
    Fn = np.eye(4)
    Fn[:3, :3] = np.column_stack([x_prev, np.cross(z_prev, x_prev), z_prev])
    Fn[:3, 3] = o_prev
    tcp = frames_at(robot, np.zeros(n))["tcp"]
    values.update({f"tool.{c}": val for c, val in frame_components(invert_transform(Fn) @ tcp).items()})
    return _derived(robot, Convention.DH, values, (), "DH")


# --- any revolute robot -> MCPC --------------------------------------------------------------
def to_mcpc(robot: Robot) -> Robot:
    """Geometric conversion of a revolute robot to MCPC (seed 000 Eqs. 3.1–3.2), same FK.

    Keeps the source's base and tool frames; B_0 … B_{n−1} follow the MCPC construction and
    B_n maps MCPC frame n−1 (rotated by q_n) to the source's flange frame.

    Raises:
        ValueError: a joint is prismatic.
    """
    points, dirs = joint_axes(robot)
    n = robot.n_joints
    named = frames_at(robot, np.zeros(n))
    values = robot.as_dict()
    values = {nm: v for nm, v in values.items() if nm.startswith(("base.", "tool."))}
    F = named["base"]
    R, o = F[:3, :3], F[:3, 3]
    for i in range(n):
        u = dirs[i]
        dx, dy, dz = R.T @ u              # new z in the previous frame
        beta = float(np.arctan2(dx, np.hypot(dy, dz)))
        alpha = float(np.arctan2(-dy, dz))
        R_new = R @ _rx(alpha) @ _ry(beta)
        foot = points[i] + ((o - points[i]) @ u) * u
        x, y, _ = R_new.T @ (foot - o)    # third component is 0 up to rounding: dropped
        values.update({f"alpha[{i}]": alpha, f"beta[{i}]": beta, f"x[{i}]": float(x), f"y[{i}]": float(y)})
        R, o = R_new, o + R_new[:, 0] * x + R_new[:, 1] * y
    F_last = np.eye(4)
    F_last[:3, :3], F_last[:3, 3] = R, o
    B_n = invert_transform(F_last) @ named["flange"]
    a_n, b_n, g_n = euler_xyz(B_n[:3, :3])
    xn, yn, zn = B_n[:3, :3].T @ B_n[:3, 3]
    values.update({f"alpha[{n}]": a_n, f"beta[{n}]": b_n, f"gamma[{n}]": g_n,
                   f"x[{n}]": float(xn), f"y[{n}]": float(yn), f"z[{n}]": float(zn)})
    return _derived(robot, Convention.MCPC, values, (), "MCPC", compensable=())
