"""The identification's kernel: TCP-only forward kinematics of one chain over one fixed batch
of joint vectors, and the Jacobian of chosen motions only, in one pass.

`chain.propagate` keeps every motion's world axis and origin, for any caller (IK, drawing,
the joint Jacobian). An identification evaluates the same poses tens of times, needs only
the TCP at a trial point and, at a Jacobian, only the fitted motions. So here:

* The state of a batch is one array A `(4, 3, N)`: A[0..2] the columns of R, A[3] the origin
  p, each component contiguous over the poses. A constant transform H (4×4) applied on the
  right is  A ← Hᵀ·A  (R' = R·H_R, p' = p + R·H_t): one (4×4)·(4×3N) product. A joint
  rotation mixes two rows of A, a joint translation adds one row to another.
* A run of constant motions is composed once per parameter vector (4×4 products, all runs
  advancing together).
* Inside a run, the world axis u and origin o before motion k are linear in A:
  u = Σ_l A[l]·P[l, a] and o = Σ_l A[l]·P[l, 3] with P the run's product before k — all
  fitted motions of a run come out of one (2n×4)·(4×3N) product, motion-major and
  contiguous, and nothing is stored for motions that are not asked for.
* A parameter on a joint motion (θ or d offset) commutes with it, Rz(q + δ) = Rz(q)·Rz(δ):
  δ is a constant slot at the head of the next run, and the joints' cosines and sines are
  computed once per batch, not per evaluation.
* What depends on the chain alone (the ops, the run table, the bookkeeping of each motion
  set) is built once per chain and shared by every batch (`robocal.tcp_plan`).
* The normal equations JᵀJ and Jᵀr are accumulated over chunks of poses, so the memory of a
  solve does not grow with the Jacobian of the whole campaign.

The Jacobian is the one of `robocal.chain` (module docstring there): a rotation's column is
u × (p_tcp − o) (position) and u (orientation), a translation's u and 0.
"""

from __future__ import annotations

import functools

import numpy as np

from .chain import _ROTATION_COLUMNS, Chain, _check_inputs
from .tcp_plan import Columns, plan_of
from .typing import ArrayLike, FloatArray, IntArray

#: poses per chunk of the normal equations: a few MB of Jacobian per chunk
CHUNK_POSES = 8192


class TcpKernel:
    """One chain over one batch of joints `q (N, n_joints)`: TCP positions and orientations,
    and the Jacobian of any subset of motions.

    Immutable after construction (the joint batch is fixed).
    """

    def __init__(self, chain: Chain, q: FloatArray) -> None:
        self.chain = chain
        self.plan = plan_of(chain)
        q = np.asarray(q, dtype=float).reshape(-1, chain.n_joints)
        self.n_poses = int(q.shape[0])
        # per joint-driven motion: cos/sin (rotation) or value (translation) of q + const
        self._trig: dict[int, tuple[FloatArray, FloatArray]] = {}
        self._lin: dict[int, FloatArray] = {}
        for k in self.plan.joint_motions:
            v = q[:, chain.joint[k]] + chain.const[k]
            if chain.motion[k] < 3:
                self._trig[k] = (np.cos(v), np.sin(v))
            else:
                self._lin[k] = np.ascontiguousarray(v)

    def columns(self, motions: IntArray) -> Columns:
        """`Plan.columns`: where the Jacobian rows of `motions` are (`row_of`: their order)."""
        return self.plan.columns(motions)

    def parameter_columns(self, cols: IntArray) -> tuple[IntArray, FloatArray]:
        """`Plan.parameter_columns`: the motions behind parameter columns and their mix."""
        return self.plan.parameter_columns(cols)

    def state(self, params: FloatArray, poses: slice = slice(None), motions: IntArray | None = None,
              rows: int = 6) -> tuple[FloatArray, FloatArray | None]:
        """TCP state A `(4, 3, n)` of the poses `poses`, and with `motions` the motion Jacobian
        `(len(motions), rows, n)` in the kernel's internal row order (`columns(motions).row_of`
        maps the caller's order to it): rows 0–2 position (mm per unit), 3–5 (`rows=6`) world
        rotation (rad per unit)."""
        pl = self.plan
        cols = None if motions is None else pl.columns(motions)
        off = pl.motion_offsets(params)
        P = pl.prefixes(off)
        idx = range(self.n_poses)[poses]
        n = len(idx)
        A = np.zeros((4, 3, n))
        A[0, 0] = A[1, 1] = A[2, 2] = 1.0
        buf = coef = None
        if cols is not None:
            buf = np.empty((cols.n_rows, 3 * n))
            r_, run_, col_ = cols.coef
            coef = P[r_, run_, :, col_]  # (rows, 4): column `col` of the prefix before each motion
        for op, (ri, k) in enumerate(pl.ops):
            if ri >= 0:
                A2 = A.reshape(4, -1)
                if cols is not None:
                    assert buf is not None and coef is not None
                    s0, s1, c0 = cols.slabs[op]
                    if s1 > s0:
                        np.matmul(coef[c0:c0 + s1 - s0], A2, out=buf[s0:s1])
                A = (P[pl.lengths[ri], ri].T @ A2).reshape(4, 3, n)
                continue
            m = int(pl.chain.motion[k])
            a = m % 3
            if cols is not None:
                assert buf is not None
                ur, orow = cols.joint_rows[op]
                if ur >= 0:
                    buf[ur] = A[a].reshape(-1)
                if orow >= 0:
                    buf[orow] = A[3].reshape(-1)
            if m < 3:
                cq, sq = self._trig[k]
                c, s = cq[poses], sq[poses]
                i, j = _ROTATION_COLUMNS[a]
                Ai = A[i].copy()
                A[i] *= c
                A[i] += s * A[j]
                A[j] *= c
                A[j] -= s * Ai
            else:
                A[3] += A[a] * self._lin[k][poses]
        if cols is None:
            return A, None
        assert buf is not None
        B = buf.reshape(-1, 3, n)
        J = np.empty((cols.n, rows, n))
        nr = cols.n_rot
        u = B[cols.u_rot]
        d = A[3][None] - B[cols.o_rot]
        # u × d written out: np.cross is several times slower on these shapes
        J[:nr, 0] = u[:, 1] * d[:, 2] - u[:, 2] * d[:, 1]
        J[:nr, 1] = u[:, 2] * d[:, 0] - u[:, 0] * d[:, 2]
        J[:nr, 2] = u[:, 0] * d[:, 1] - u[:, 1] * d[:, 0]
        J[nr:, :3] = B[cols.u_tr]
        if rows == 6:
            J[:nr, 3:] = u
            J[nr:, 3:] = 0.0
        return A, J


def positions_of(A: FloatArray) -> FloatArray:
    """TCP positions `(n, 3)` of a state `(4, 3, n)`."""
    p: FloatArray = A[3].T
    return p


def rotations_of(A: FloatArray) -> FloatArray:
    """TCP rotations `(n, 3, 3)` of a state `(4, 3, n)` (R[:, i, c] = A[c, i])."""
    R: FloatArray = np.transpose(A[:3], (2, 1, 0))
    return R


def transforms_of(A: FloatArray) -> FloatArray:
    """TCP transforms `(n, 4, 4)` of a state `(4, 3, n)`."""
    n = A.shape[2]
    T = np.zeros((n, 4, 4))
    T[:, :3, :3] = rotations_of(A)
    T[:, :3, 3] = positions_of(A)
    T[:, 3, 3] = 1.0
    return T


def chain_forward_kinematics(chain: Chain, params: ArrayLike, q: ArrayLike) -> FloatArray:
    """End transforms `T_world_tcp`: q `(..., n_joints)` -> `(..., 4, 4)` mm."""
    params, qf, batch = _check_inputs(chain, params, q)
    return transforms_of(TcpKernel(chain, qf).state(params)[0]).reshape(batch + (4, 4))


def chain_identification_jacobian(chain: Chain, params: ArrayLike, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """FK and d(pose)/d(params) for every parameter at once.

    Args:
        params: (n_params,) mm / rad.
        q: (..., n_joints).

    Returns:
        (T, J): T `(..., 4, 4)`; J `(..., 6, n_params)` with position rows (mm per unit) then
        world-frame orientation rows (rad per unit).
    """
    params, qf, batch = _check_inputs(chain, params, q)
    kernel = TcpKernel(chain, qf)
    cols = np.arange(chain.n_params)
    motions, mix = kernel.parameter_columns(cols)
    A, Jm = kernel.state(params, motions=motions)
    assert Jm is not None
    J = (mix @ Jm.reshape(motions.size, -1)).reshape(cols.size, 6, -1).transpose(2, 1, 0)
    return transforms_of(A).reshape(batch + (4, 4)), np.ascontiguousarray(J).reshape(batch + (6, chain.n_params))


@functools.lru_cache(maxsize=64)
def tail(chain: Chain, first: int) -> Chain:
    """The chain from motion `first` on (same parameter vector and joints): its FK is the TCP in
    the frame after motion `first − 1`. Cached: chains are immutable (and hashed by identity)."""
    return Chain(motion=chain.motion[first:], param=chain.param[first:], joint=chain.joint[first:],
                 const=chain.const[first:], n_params=chain.n_params, n_joints=chain.n_joints)


def tcp_positions(chain: Chain, params: FloatArray, q: FloatArray) -> FloatArray:
    """TCP positions `(N, 3)` mm of a batch `q (N, n_joints)` — forward kinematics without the
    per-motion state `chain.propagate` keeps (a fraction of its time and memory)."""
    return positions_of(TcpKernel(chain, q).state(np.asarray(params, dtype=float))[0])
