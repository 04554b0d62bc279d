"""The kernel: a robot as an ordered chain of elementary transforms.

Every convention (DH, Hayati/MDH, MCPC, the 6-parameter base and tool frames) is a product
of elementary motions  Rx, Ry, Rz (rad) and Tx, Ty, Tz (mm) along the axes of the frame
they act in. Motion k has the value

    v_k = c_k + p[param_k] (if driven by a parameter) + q[joint_k] (if driven by a joint)

so FK and the Jacobians are written once for every model, in two kernels over this one
description: `propagate` here keeps every motion's world axis and origin (link frames, the
joint Jacobian of IK); `robocal.tcp_kernel` keeps only the TCP and the asked-for motions
(forward kinematics, the identification Jacobian, the solver's normal equations).

Jacobian (DESIGN.md, "the one kernel"). Let frame k be the cumulative transform before
motion k, `u_k` its moving axis in world coordinates and `o_k` its origin. A small change
dv of motion k moves the end frame by

    rotation:     dp = (u_k × (p − o_k)) dv,   dω = u_k dv
    translation:  dp = u_k dv,                 dω = 0

(seed 002 Eqs. 8–13 are this, written out for one MDH link). A parameter's column is the sum
over the motions it drives; a joint's column (the geometric Jacobian) likewise.
All arrays are batched over poses; the only Python loop is over the runs of the chain.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from .geometry import check_shape
from .typing import ArrayLike, BoolArray, FloatArray, IntArray


class Motion(IntEnum):
    """Elementary motion along/about an axis of the current frame."""

    RX = 0
    RY = 1
    RZ = 2
    TX = 3
    TY = 4
    TZ = 5

    @property
    def is_rotation(self) -> bool:
        return self < 3

    @property
    def axis(self) -> int:
        return int(self) % 3


# For a rotation about axis a, the two columns of R it mixes: (first, second) with
# R' = R · Rot_a(v):  first' = c·first + s·second,  second' = −s·first + c·second.
_ROTATION_COLUMNS = {0: (1, 2), 1: (2, 0), 2: (0, 1)}


@dataclass(frozen=True, eq=False)
class Chain:
    """A compiled chain of K elementary motions.

    Attributes:
        motion: (K,) Motion codes.
        param: (K,) index of the driving parameter, −1 for none.
        joint: (K,) index of the driving joint, −1 for none.
        const: (K,) constant part of each motion's value (rad or mm).
        n_params: length of the parameter vector the chain reads.
        n_joints: number of joints.
        frame_ends: indices k such that the frame after motion k is a named link frame
            (for drawing the arm); the last one is the TCP.
    """

    motion: IntArray
    param: IntArray
    joint: IntArray
    const: FloatArray
    n_params: int
    n_joints: int
    frame_ends: tuple[int, ...] = ()
    # derived in __post_init__: motion × parameter and motion × joint incidence matrices
    _param_incidence: FloatArray = field(init=False, repr=False)
    _joint_incidence: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        arrays: dict[str, IntArray | FloatArray] = {}
        for name, dtype in (("motion", int), ("param", int), ("joint", int), ("const", float)):
            arr = np.array(getattr(self, name), dtype=dtype).reshape(-1)
            arr.setflags(write=False)
            arrays[name] = arr
            object.__setattr__(self, name, arr)
        K = arrays["motion"].size
        if any(a.size != K for a in arrays.values()):
            raise ValueError("chain arrays must all have the same length")
        if ((arrays["param"] < -1) | (arrays["param"] >= self.n_params)).any():
            raise ValueError("chain parameter index out of range")
        if ((arrays["joint"] < -1) | (arrays["joint"] >= self.n_joints)).any():
            raise ValueError("chain joint index out of range")
        incidence = np.zeros((K, self.n_params))
        driven = arrays["param"] >= 0
        incidence[np.nonzero(driven)[0], arrays["param"][driven]] = 1.0
        incidence.setflags(write=False)
        object.__setattr__(self, "_param_incidence", incidence)
        joint_incidence = np.zeros((K, self.n_joints))
        jd = arrays["joint"] >= 0
        joint_incidence[np.nonzero(jd)[0], arrays["joint"][jd]] = 1.0
        joint_incidence.setflags(write=False)
        object.__setattr__(self, "_joint_incidence", joint_incidence)

    @property
    def n_motions(self) -> int:
        return int(self.motion.size)

    def values(self, params: FloatArray, q: FloatArray) -> FloatArray:
        """Motion values `(N, K)` for parameters `(n_params,)` and joints `(N, n_joints)`."""
        v = np.broadcast_to(self.const, (q.shape[0], self.n_motions)).copy()
        has_p = self.param >= 0
        v[:, has_p] += params[self.param[has_p]]
        has_q = self.joint >= 0
        v[:, has_q] += q[:, self.joint[has_q]]
        return v


@dataclass(frozen=True, eq=False)
class ChainState:
    """Forward kinematics of a batch, keeping what the Jacobians need.

    Attributes:
        T: (N, 4, 4) end (TCP) transforms in world coordinates.
        axis: (N, 3, K) world direction of each motion's axis (before the motion).
        origin: (N, 3, K) world origin of the frame each motion acts in.
        frames: (N, F, 4, 4) the link frames listed in `Chain.frame_ends`.
    """

    T: FloatArray
    axis: FloatArray
    origin: FloatArray
    frames: FloatArray


def _check_inputs(chain: Chain, params: ArrayLike, q: ArrayLike) -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
    params = np.asarray(params, dtype=float)
    if params.shape != (chain.n_params,):
        raise ValueError(f"expected params with shape ({chain.n_params},), got {params.shape}")
    q = check_shape("q", q, (chain.n_joints,)) if chain.n_joints else np.asarray(q, dtype=float)
    batch = q.shape[:-1]
    return params, q.reshape(-1, chain.n_joints), batch


def _homogeneous(R: FloatArray, p: FloatArray) -> FloatArray:
    N = p.shape[0]
    T = np.zeros((N, 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = p
    T[:, 3, 3] = 1.0
    return T


def _elementary(motion: int, value: float) -> tuple[FloatArray, FloatArray]:
    """(R (3, 3), t (3,)) of one elementary motion with a scalar value."""
    R = np.eye(3)
    t = np.zeros(3)
    a = motion % 3
    if motion < 3:
        i, j = _ROTATION_COLUMNS[a]
        c, s = np.cos(value), np.sin(value)
        R[i, i], R[j, i], R[i, j], R[j, j] = c, s, -s, c
    else:
        t[a] = value
    return R, t


def _runs(chain: Chain, with_frames: bool) -> list[tuple[int, int]]:
    """Split the chain into [start, stop) runs: single joint-driven motions, and maximal
    runs of constant motions (broken after every marked frame when frames are wanted)."""
    runs = []
    marks = set(chain.frame_ends) if with_frames else set()
    k = 0
    K = chain.n_motions
    while k < K:
        if chain.joint[k] >= 0:
            runs.append((k, k + 1))
            k += 1
            continue
        stop = k
        while stop < K and chain.joint[stop] < 0:
            stop += 1
            if stop - 1 in marks:
                break
        runs.append((k, stop))
        k = stop
    return runs


def propagate(chain: Chain, params: ArrayLike, q: ArrayLike, *, with_frames: bool = True) -> ChainState:
    """Run the chain over a batch of joint vectors.

    Motions not driven by a joint have one value for the whole batch, so each run of them
    is composed once as a 3×3 rotation and translation and applied with one batched
    product; only joint-driven motions are evaluated per pose.

    Args:
        chain: the compiled chain.
        params: (n_params,) parameter vector (mm / rad).
        q: (N, n_joints) joint values (rad / mm).
        with_frames: also return the marked link frames.

    Returns:
        ChainState with flattened batch N.
    """
    params, q, _ = _check_inputs(chain, params, q)
    N = q.shape[0]
    K = chain.n_motions
    has_p = chain.param >= 0
    const = chain.const.copy()
    const[has_p] += params[chain.param[has_p]]
    R = np.broadcast_to(np.eye(3), (N, 3, 3))
    p = np.zeros((N, 3))
    axis = np.empty((N, 3, K))
    origin = np.empty((N, 3, K))
    marks = set(chain.frame_ends) if with_frames else set()
    frames = []
    for start, stop in _runs(chain, with_frames):
        m = int(chain.motion[start])
        if chain.joint[start] >= 0:
            a = m % 3
            axis[:, :, start] = R[:, :, a]
            origin[:, :, start] = p
            v = const[start] + q[:, chain.joint[start]]
            if m < 3:
                i, j = _ROTATION_COLUMNS[a]
                c = np.cos(v)[:, None]
                s = np.sin(v)[:, None]
                ci, cj = R[:, :, i], R[:, :, j]
                R_new = np.array(R)
                R_new[:, :, i] = c * ci + s * cj
                R_new[:, :, j] = c * cj - s * ci
                R = R_new
            else:
                p = p + R[:, :, a] * v[:, None]
        else:
            C = np.eye(3)
            t = np.zeros(3)
            n_run = stop - start
            axes = np.empty((n_run, 3))
            origins = np.empty((n_run, 3))
            for r, k in enumerate(range(start, stop)):
                mk = int(chain.motion[k])
                axes[r] = C[:, mk % 3]
                origins[r] = t
                Rk, tk = _elementary(mk, const[k])
                t = t + C @ tk
                C = C @ Rk
            # world axes/origins of the whole run in single GEMMs: (N·3, 3) · (3, n_run)
            R2 = np.ascontiguousarray(R).reshape(3 * N, 3)
            AO = (R2 @ np.concatenate([axes, origins]).T).reshape(N, 3, 2 * n_run)
            axis[:, :, start:stop] = AO[:, :, :n_run]
            origin[:, :, start:stop] = p[:, :, None] + AO[:, :, n_run:]
            p = p + (R2 @ t).reshape(N, 3)
            R = (R2 @ C).reshape(N, 3, 3)
        if stop - 1 in marks:
            # several names may mark the same motion (the last link frame is the flange)
            F = _homogeneous(R, p)
            frames.extend([F] * chain.frame_ends.count(stop - 1))
    frames_arr = np.stack(frames, axis=1) if frames else np.zeros((N, 0, 4, 4))
    return ChainState(T=_homogeneous(R, p), axis=axis, origin=origin, frames=frames_arr)


def motion_jacobian(chain: Chain, state: ChainState, rows: int = 6,
                    motions: IntArray | None = None) -> FloatArray:
    """Twist of the end frame per unit change of each motion value: `(N, rows, K)`.

    Rows 0–2 are the TCP position change (mm per unit), rows 3–5 the world angular change;
    `rows=3` computes the position rows only. `motions` restricts (and orders) the columns.
    """
    if motions is not None:
        sub = ChainState(T=state.T, axis=state.axis[:, :, motions], origin=state.origin[:, :, motions],
                         frames=state.frames)
        return _motion_jacobian(chain.motion[motions] < 3, sub, rows)
    return _motion_jacobian(chain.motion < 3, state, rows)


def _motion_jacobian(rot: BoolArray, state: ChainState, rows: int) -> FloatArray:
    u = state.axis[:, :, rot]
    r = state.T[:, :3, 3, None] - state.origin[:, :, rot]
    N, _, K = state.axis.shape
    out = np.zeros((N, rows, K))
    # u × r written out: np.cross is several times slower on these shapes
    out[:, 0, rot] = u[:, 1] * r[:, 2] - u[:, 2] * r[:, 1]
    out[:, 1, rot] = u[:, 2] * r[:, 0] - u[:, 0] * r[:, 2]
    out[:, 2, rot] = u[:, 0] * r[:, 1] - u[:, 1] * r[:, 0]
    out[:, :3, ~rot] = state.axis[:, :, ~rot]
    if rows == 6:
        out[:, 3:, rot] = u
    return out


def chain_joint_jacobian(chain: Chain, params: ArrayLike, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """FK and the geometric Jacobian d(pose)/dq: `(..., 4, 4)`, `(..., 6, n_joints)`."""
    params, qf, batch = _check_inputs(chain, params, q)
    state = propagate(chain, params, qf, with_frames=False)
    J = motion_jacobian(chain, state) @ chain._joint_incidence
    return state.T.reshape(batch + (4, 4)), J.reshape(batch + (6, chain.n_joints))


def chain_link_frames(chain: Chain, params: ArrayLike, q: ArrayLike) -> FloatArray:
    """World transforms of the chain's link frames: `(..., F, 4, 4)` (F = len(frame_ends))."""
    params, qf, batch = _check_inputs(chain, params, q)
    frames = propagate(chain, params, qf).frames
    return frames.reshape(batch + frames.shape[1:])
