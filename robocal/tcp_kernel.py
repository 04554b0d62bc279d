"""The identification's kernel: TCP-only forward kinematics of one chain over one fixed batch
of joint vectors, and the Jacobian of chosen motions only, in one pass.

`chain.propagate` keeps every motion's world axis and origin, for any caller (IK, drawing,
the joint Jacobian). An identification evaluates the same poses tens of times, needs only
the TCP at a trial point and, at a Jacobian, only the fitted motions. So here:

* The state of a batch is one array A `(4, 3, N)`: A[0..2] the columns of R, A[3] the origin
  p, each component contiguous over the poses. A constant transform H (4×4) applied on the
  right is  A ← Hᵀ·A  (R' = R·H_R, p' = p + R·H_t): one (4×4)·(4×3N) product. A joint
  rotation mixes two rows of A, a joint translation adds one row to another.
* A run of constant motions is composed once per parameter vector (4×4 products).
* Inside a run, the world axis u and origin o before motion k are linear in A:
  u = Σ_l A[l]·P[l, a] and o = Σ_l A[l]·P[l, 3] with P the run's product before k — all
  fitted motions of a run come out of one (2n×4)·(4×3N) product, motion-major and
  contiguous, and nothing is stored for motions that are not asked for.
* Joint cosines and sines are computed once: cos(q + δ) = cos q·cos δ − sin q·sin δ.
* The normal equations JᵀJ and Jᵀr are accumulated over chunks of poses, so the memory of a
  solve does not grow with the Jacobian of the whole campaign.

The Jacobian is the one of `robocal.chain` (module docstring there): a rotation's column is
u × (p_tcp − o) (position) and u (orientation), a translation's u and 0.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .chain import _ROTATION_COLUMNS, Chain, _check_inputs, _runs
from .typing import ArrayLike, FloatArray, IntArray

#: poses per chunk of the normal equations: a few MB of Jacobian per chunk
CHUNK_POSES = 8192


@dataclass(frozen=True)
class _Columns:
    """Where the Jacobian of one set of motions is gathered from.

    While the chain runs, every op writes the world axes (and, for rotations, origins) of the
    asked-for motions it holds into one slab of a buffer `(rows, 3, n)`: a constant run with a
    single product of gathered prefix columns and its state, a joint op by copying two rows of
    the state. The Jacobian's internal order is rotations first, then translations.
    """

    n_rot: int
    n: int
    coef: tuple[IntArray, IntArray, IntArray]  # (position in run, run, column) of every coefficient row
    slabs: tuple[tuple[int, int, int], ...]     # per op: [start, stop) rows of the buffer, first coef row
    joint_rows: tuple[tuple[int, int], ...]     # per op: buffer rows of (axis, origin) of a joint motion, −1 none
    u_rot: IntArray
    o_rot: IntArray
    u_tr: IntArray
    row_of: IntArray                            # internal row of each asked-for motion, caller's order
    n_rows: int


class _Plan:
    """What the kernel of one chain needs that does not depend on the joint batch: the ops,
    the slots and their run table, where the elementary values land, and the bookkeeping of
    every motion set asked for. Built once per chain (`_plan_of`) and shared by every batch.

    A parameter on a joint motion (a θ or d offset) commutes with it — Rz(q + δ) =
    Rz(q)·Rz(δ) — so δ becomes a constant slot at the head of the next run, and a joint's
    trigonometry is computed once per batch (`TcpKernel`).
    """

    def __init__(self, chain: Chain) -> None:
        self.chain = chain
        motion, joint, const, param = chain.motion, chain.joint, chain.const, chain.param
        self.joint_motions: list[int] = []
        # slots: the elementary transforms composed per parameter vector — every constant
        # motion (value const + parameter), and the offset of every parameter-driven joint
        slot_motion: list[int] = []
        slot_const: list[float] = []
        runs: list[list[int]] = []   # slot numbers of each run
        ops: list[tuple[int, int]] = []  # (run number, −1) or (−1, joint motion)
        self._pos_of: dict[int, tuple[int, int]] = {}  # constant motion → (run, position)
        pending: int | None = None  # a joint offset slot waiting for the next run
        for start, stop in _runs(chain, with_frames=False):
            if joint[start] >= 0:
                if pending is not None:  # two joint motions in a row: the offset runs alone
                    ops.append((len(runs), -1))
                    runs.append([pending])
                    pending = None
                self.joint_motions.append(start)
                ops.append((-1, start))
                if param[start] >= 0:
                    pending = len(slot_motion)
                    slot_motion.append(start)
                    slot_const.append(0.0)
                continue
            run = [] if pending is None else [pending]
            pending = None
            for k in range(start, stop):
                self._pos_of[k] = (len(runs), len(run))
                run.append(len(slot_motion))
                slot_motion.append(k)
                slot_const.append(float(const[k]))
            ops.append((len(runs), -1))
            runs.append(run)
        if pending is not None:
            ops.append((len(runs), -1))
            runs.append([pending])
        self.ops = tuple(ops)
        self._run_motions: list[list[int]] = [[] for _ in runs]
        for k, (ri, _) in self._pos_of.items():
            self._run_motions[ri].append(k)
        self._slot_motion = np.array(slot_motion, dtype=int)
        self._slot_const = np.array(slot_const)
        self.lengths = np.array([len(r) for r in runs], dtype=int)
        max_len = int(self.lengths.max()) if runs else 0
        n_slots = len(slot_motion)
        # padded with the identity slot so that all runs' prefix products advance together
        table = np.full((len(runs), max_len), n_slots, dtype=int)
        for ri, run in enumerate(runs):
            table[ri, :len(run)] = run
        self._table = table
        # where each slot's value lands in the stacked E (n_slots + 1, 4, 4): a rotation's
        # c, c, s, −s and a translation's value, as flat indices for one `put` each
        m = motion[self._slot_motion]
        rot = np.nonzero(m < 3)[0]
        tr = np.nonzero(m >= 3)[0]
        ij = np.array([_ROTATION_COLUMNS[int(a) % 3] for a in m[rot]], dtype=int).reshape(-1, 2)
        rot_i, rot_j = ij[:, 0], ij[:, 1]
        flat = np.ravel_multi_index
        shape = (n_slots + 1, 4, 4)
        self._rot_k, self._tr_k = rot, tr
        self._cos_at = np.concatenate([flat((rot, rot_i, rot_i), shape), flat((rot, rot_j, rot_j), shape)])
        self._sin_at = flat((rot, rot_j, rot_i), shape)
        self._msin_at = flat((rot, rot_i, rot_j), shape)
        self._tr_at = flat((tr, m[tr] % 3, np.full(tr.size, 3)), shape)
        self._E0 = np.broadcast_to(np.eye(4), shape).copy()
        self._columns: dict[bytes, _Columns] = {}
        self._mix: dict[bytes, tuple[IntArray, FloatArray]] = {}

    # --- per parameter vector ---------------------------------------------------------------
    def motion_offsets(self, params: FloatArray) -> FloatArray:
        """(K,) parameter part of every motion's value."""
        off = np.zeros(self.chain.n_motions)
        has_p = self.chain.param >= 0
        off[has_p] = params[self.chain.param[has_p]]
        return off

    def prefixes(self, off: FloatArray) -> FloatArray:
        """(max_len + 1, n_runs, 4, 4): [r, run] the product of the run's first r motions."""
        values = self._slot_const + off[self._slot_motion]
        E = self._E0.copy()
        c, s = np.cos(values[self._rot_k]), np.sin(values[self._rot_k])
        E.flat[self._cos_at] = np.concatenate([c, c])
        E.flat[self._sin_at] = s
        E.flat[self._msin_at] = -s
        E.flat[self._tr_at] = values[self._tr_k]
        n_runs, max_len = self._table.shape
        P = np.empty((max_len + 1, n_runs, 4, 4))
        P[0] = np.eye(4)
        Et = E[self._table]  # (n_runs, max_len, 4, 4)
        for k in range(max_len):
            np.matmul(P[k], Et[:, k], out=P[k + 1])
        return P

    def columns(self, motions: IntArray) -> _Columns:
        """The bookkeeping of one set of motions (cached: a solve asks for the same set often)."""
        motions = np.asarray(motions, dtype=int)
        key = motions.tobytes()
        cols = self._columns.get(key)
        if cols is not None:
            return cols
        is_rot = self.chain.motion[motions] < 3
        axis = self.chain.motion[motions] % 3
        order = np.concatenate([np.nonzero(is_rot)[0], np.nonzero(~is_rot)[0]])
        row_of = np.empty(motions.size, dtype=int)
        row_of[order] = np.arange(motions.size)
        u_row = np.full(motions.size, -1)
        o_row = np.full(motions.size, -1)
        coef_r: list[int] = []
        coef_run: list[int] = []
        coef_col: list[int] = []
        slabs: list[tuple[int, int, int]] = []
        joint_rows: list[tuple[int, int]] = []
        n_rows = 0
        where = {int(m): c for c, m in enumerate(motions.tolist())}
        for ri, k in self.ops:
            if ri < 0:
                slabs.append((n_rows, n_rows, len(coef_r)))
                c = where.get(k, -1)
                if c >= 0:
                    u_row[c] = n_rows
                    if is_rot[c]:
                        o_row[c] = n_rows + 1
                    joint_rows.append((n_rows, n_rows + 1 if is_rot[c] else -1))
                    n_rows += 2 if is_rot[c] else 1
                else:
                    joint_rows.append((-1, -1))
                continue
            joint_rows.append((-1, -1))
            inside = [where[m] for m in self._run_motions[ri] if m in where]
            first, first_coef = n_rows, len(coef_r)
            for c in inside:
                u_row[c] = n_rows
                coef_r.append(self._pos_of[int(motions[c])][1])
                coef_run.append(ri)
                coef_col.append(int(axis[c]))
                n_rows += 1
            for c in inside:
                if is_rot[c]:
                    o_row[c] = n_rows
                    coef_r.append(self._pos_of[int(motions[c])][1])
                    coef_run.append(ri)
                    coef_col.append(3)
                    n_rows += 1
            slabs.append((first, n_rows, first_coef))
        rot_idx, tr_idx = np.nonzero(is_rot)[0], np.nonzero(~is_rot)[0]
        cols = _Columns(n_rot=int(is_rot.sum()), n=int(motions.size),
                        coef=(np.array(coef_r, dtype=int), np.array(coef_run, dtype=int),
                              np.array(coef_col, dtype=int)),
                        slabs=tuple(slabs), joint_rows=tuple(joint_rows), u_rot=u_row[rot_idx],
                        o_rot=o_row[rot_idx], u_tr=u_row[tr_idx], row_of=row_of, n_rows=n_rows)
        self._columns[key] = cols
        return cols

    def parameter_columns(self, cols: IntArray) -> tuple[IntArray, FloatArray]:
        """(motions, mix): the motions behind parameter columns `cols`, and the
        (len(cols), len(motions)) matrix taking `state`'s motion rows (internal order) to the
        parameter columns — a permutation when each parameter drives one motion."""
        key = cols.tobytes()
        hit = self._mix.get(key)
        if hit is not None:
            return hit
        incidence = self.chain._param_incidence[:, cols]
        motions = np.nonzero(incidence.any(axis=1))[0]
        mix = np.zeros((cols.size, motions.size))
        mix[:, self.columns(motions).row_of] = incidence[motions].T
        motions.setflags(write=False)
        mix.setflags(write=False)
        self._mix[key] = (motions, mix)
        return motions, mix


@functools.lru_cache(maxsize=64)
def _plan_of(chain: Chain) -> _Plan:
    """The plan of a chain (chains are immutable and hashed by identity)."""
    return _Plan(chain)


class TcpKernel:
    """One chain over one batch of joints `q (N, n_joints)`: TCP positions and orientations,
    and the Jacobian of any subset of motions.

    Immutable after construction (the joint batch is fixed).
    """

    def __init__(self, chain: Chain, q: FloatArray) -> None:
        self.chain = chain
        self.plan = _plan_of(chain)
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

    def columns(self, motions: IntArray) -> _Columns:
        """`_Plan.columns`: where the Jacobian rows of `motions` are (`row_of`: their order)."""
        return self.plan.columns(motions)

    def parameter_columns(self, cols: IntArray) -> tuple[IntArray, FloatArray]:
        """`_Plan.parameter_columns`: the motions behind parameter columns and their mix."""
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

    def tcp(self, params: FloatArray) -> tuple[FloatArray, FloatArray]:
        """TCP positions `(N, 3)` mm and rotations `(N, 3, 3)` of the whole batch."""
        A, _ = self.state(params)
        return positions_of(A), rotations_of(A)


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
