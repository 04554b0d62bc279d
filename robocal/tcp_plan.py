"""The structure of the identification kernel (`robocal.tcp_kernel`) for one chain: what does
not depend on the joint batch — the ops, the slots of each constant run and their table,
where each elementary value lands in the stacked transforms, and the bookkeeping of every
motion set a Jacobian is asked for. Built once per chain (`plan_of`) and shared by every
batch; its contents never change after they are built.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .chain import _ROTATION_COLUMNS, Chain, _runs
from .typing import FloatArray, IntArray


@dataclass(frozen=True)
class Columns:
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


class Plan:
    """What the kernel of one chain needs that does not depend on the joint batch: the ops,
    the slots and their run table, where the elementary values land, and the bookkeeping of
    every motion set asked for. Built once per chain (`plan_of`) and shared by every batch.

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
        self._columns: dict[bytes, Columns] = {}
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

    def columns(self, motions: IntArray) -> Columns:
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
        cols = Columns(n_rot=int(is_rot.sum()), n=int(motions.size),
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
def plan_of(chain: Chain) -> Plan:
    """The plan of a chain (chains are immutable and hashed by identity)."""
    return Plan(chain)
