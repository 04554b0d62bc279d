"""Measurement-pose planning: choose configurations that make the parameters observable.

Candidates are drawn inside the joint limits (away from singular configurations, where a
controller cannot be commanded reliably); N of them are chosen to maximize an
observability index of the scaled identification Jacobian (`robocal.observability`):

  * greedy — starting from nothing (a vanishing ridge keeps the information matrix
    invertible), add the candidate that raises the index most, until N poses are chosen;
  * DETMAX (Mitchell 1974, used for calibration by Sun & Hollerbach) — from the greedy
    set, exchange one chosen pose for one candidate whenever the swap raises the index,
    until no swap helps (or `max_exchanges`).

O1 (the geometric mean of the singular values) is the default, as it is a D-optimal
criterion: log O1 is concave in the pose set's information matrix, so greedy and
exchange steps are well behaved.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .identify import select_parameters
from .kinematics import identification_jacobian, joint_jacobian
from .measure.sets import MeasurementSet
from .measure.virtual import sample_joints
from .observability import column_scale, observability_indices
from .registration import lever_length
from .robot import Robot
from .typing import ArrayLike, FloatArray, IntArray


def joint_conditioning(robot: Robot, q: ArrayLike) -> FloatArray:
    """Inverse condition number of the geometric Jacobian, `(N,)`, rows scaled so that
    1 rad of orientation counts as the arm's length in mm (`Robot.arm_length`; 1.0 =
    isotropic, 0 = singular). A property of each pose alone, wherever the arm stands."""
    _, J = joint_jacobian(robot, q)
    L = robot.arm_length()
    J = np.concatenate([J[..., :3, :], L * J[..., 3:, :]], axis=-2)
    s = np.linalg.svd(J, compute_uv=False)
    return s[..., -1] / s[..., 0]


def sample_regular_joints(robot: Robot, n: int, rng: np.random.Generator, *, margin: float = 0.1,
                          min_conditioning: float = 0.02, max_rounds: int = 50) -> FloatArray:
    """`n` joint vectors inside the limits whose `joint_conditioning` ≥ `min_conditioning`.

    Singular configurations (stretched elbow, aligned wrist axes) are where a Cartesian
    target near the workspace boundary may be unreachable for the real arm, and where
    IK amplifies model errors; a calibration campaign and its validation avoid them.
    """
    chosen: list[FloatArray] = []
    total = 0
    for _ in range(max_rounds):
        q = sample_joints(robot, max(2 * (n - total), 16), rng, margin=margin)
        ok = q[joint_conditioning(robot, q) >= min_conditioning]
        chosen.append(ok[: n - total])
        total += len(chosen[-1])
        if total >= n:
            return np.concatenate(chosen)[:n]
    raise ValueError(f"found only {total} of {n} configurations with conditioning >= {min_conditioning}")


def _information(robot: Robot, q: FloatArray, names: Sequence[str], rows: int) -> tuple[FloatArray, FloatArray]:
    """Per-pose scaled Jacobian blocks `(N, rows, P)` for the named parameters."""
    idx = robot.indices(names)
    _, J = identification_jacobian(robot, q)
    data = MeasurementSet(q=q, position=np.zeros((len(q), 3)))
    L = lever_length(robot, data)
    scale = column_scale(robot.is_angle()[idx], L)
    Jr = J[:, :rows, :][:, :, idx] * scale
    if rows == 6:
        Jr[:, 3:] *= L  # orientation rows in mm-equivalent at the arm's length
    return Jr, scale


def _gain(G: FloatArray, B: FloatArray) -> FloatArray:
    """log det(G + B_cᵀB_c) − log det G for every candidate block B_c `(M, rows, r)`.

    Matrix determinant lemma: det(G + BᵀB) = det G · det(I + B G⁻¹ Bᵀ), a rows × rows
    determinant per candidate — the whole candidate set is scored in one batched product.
    """
    Gi = np.linalg.inv(G)
    M = np.einsum("nri,ij,nsj->nrs", B, Gi, B) + np.eye(B.shape[1])
    sign, logdet = np.linalg.slogdet(M)
    return np.where(sign > 0, logdet, -np.inf)


@dataclass(frozen=True, eq=False)
class Plan:
    """Chosen configurations and the observability they give."""

    q: FloatArray
    candidate_index: IntArray
    indices: dict[str, float]
    exchanges: int


def plan_poses(robot: Robot, n_poses: int, *, parameters: str | Sequence[str] = "full",
               candidates: ArrayLike | None = None, n_candidates: int = 500, seed: int = 0,
               orientation: bool = False, method: str = "detmax", max_exchanges: int = 200,
               identifiable: Sequence[str] | None = None) -> Plan:
    """Choose `n_poses` measurement configurations that maximize O1.

    Args:
        robot: nominal robot.
        n_poses: configurations to choose.
        parameters: the parameter selection to make observable (see `identify.select_parameters`);
            `identifiable` may give the already-reduced list (redundant parameters removed),
            otherwise structurally redundant parameters simply contribute zero singular
            values, which O1 ignores by working on the identifiable subspace.
        candidates: (M, n_joints) candidate configurations; default: `n_candidates` regular
            samples inside the limits.
        orientation: plan for a 6D instrument (else position only).
        method: 'greedy' or 'detmax'.
    """
    if method not in ("greedy", "detmax"):
        raise ValueError(f"unknown planning method {method!r}: expected 'greedy' or 'detmax'")
    rng = np.random.default_rng(seed)
    if candidates is None:
        candidates = sample_regular_joints(robot, n_candidates, rng)
    candidates = np.asarray(candidates, dtype=float)
    if candidates.ndim != 2 or candidates.shape[1] != robot.n_joints:
        raise ValueError(f"expected candidates with shape (M, {robot.n_joints}), got {candidates.shape}")
    if not 1 <= n_poses <= len(candidates):
        raise ValueError(f"cannot choose {n_poses} poses from {len(candidates)} candidates")
    names = tuple(identifiable) if identifiable is not None else select_parameters(robot, parameters)
    rows = 6 if orientation else 3
    blocks, _ = _information(robot, candidates, names, rows)
    # restrict to the identifiable subspace of the whole candidate set, so that structural
    # redundancies (zero singular values for any pose set) do not make every O1 zero
    G_all = np.einsum("nri,nrj->ij", blocks, blocks)
    lam, V = np.linalg.eigh(G_all)
    keep = lam > lam.max() * 1e-10
    B = blocks @ V[:, keep]                      # (M, rows, r)
    info = np.einsum("nri,nrj->nij", B, B)       # per-candidate information (M, r, r)
    r = B.shape[2]
    ridge = np.eye(r) * lam[keep].max() * 1e-12

    chosen: list[int] = []
    G = ridge.copy()
    for _ in range(n_poses):
        gain = _gain(G, B)
        gain[chosen] = -np.inf
        best = int(np.argmax(gain))
        chosen.append(best)
        G = G + info[best]
    exchanges = 0
    if method == "detmax":
        improved = True
        while improved and exchanges < max_exchanges:
            improved = False
            for pos in range(len(chosen)):
                out = chosen[pos]
                G_out = G - info[out]
                # gain of putting each candidate in place of `out`, relative to keeping it
                gain = _gain(G_out, B)
                gain[chosen] = -np.inf
                keep_gain = float(_gain(G_out, B[out:out + 1])[0])
                c = int(np.argmax(gain))
                if gain[c] > keep_gain + 1e-9:
                    chosen[pos] = c
                    G = G_out + info[c]
                    exchanges += 1
                    improved = True
                    if exchanges >= max_exchanges:
                        break
    sel = np.array(chosen)
    s = np.sqrt(np.clip(np.linalg.eigvalsh(G - ridge), 0.0, None))[::-1]
    return Plan(q=candidates[sel], candidate_index=sel, indices=observability_indices(s, n_poses),
                exchanges=exchanges)
