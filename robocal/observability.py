"""Identifiability of a campaign: scaled-Jacobian SVD, rank, indices, redundant parameters.

Column scaling (before any SVD, DESIGN.md): a length parameter keeps its column (mm of
TCP motion per mm); an angle column is divided by the characteristic length L of the
campaign (the largest TCP distance from the robot base), so a unit step of every scaled
parameter moves the TCP by at most about 1 mm and the singular values are comparable.

Threshold, argued from the noise rather than tuned. With residual rows of standard
deviation σ_n (mm), the estimate along the i-th right singular vector has standard
deviation σ_n / s_i (scaled units ≈ mm at the TCP). A direction whose standard deviation
exceeds the prior size of kinematic errors τ (default 1 mm / 1 mrad·L) is not determined
by the data better than we knew it beforehand: it is unobservable. Hence

    s_i < σ_n / τ        (noise-argued)    or    s_i < s_1 · max(M, P) · ε   (numerical)

Parameters are chosen greedily in a priority order (frames, then the compensable set, then
the rest): a parameter is fitted only if adding its column keeps every singular value above
the threshold; otherwise it is fixed at its current value and reported, together with the
combination of fitted parameters it duplicates.

Observability indices over the singular values s_1 ≥ … ≥ s_m of the fitted columns
(q = number of poses; Sun & Hollerbach's numbering):
    O1 = (s_1 ⋯ s_m)^(1/m) / √q    (Borm & Menq; seed 000 Eq. 4.31)
    O2 = s_m / s_1                   (inverse condition number, Driels & Pathre)
    O3 = s_m                         (minimum singular value, Nahvi)
    O4 = s_m² / s_1                  (noise amplification index, Nahvi & Hollerbach)
    O5 = 1 / Σ 1/s_i                 (A-optimality)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TypedDict

import numpy as np

from .typing import ArrayLike, BoolArray, FloatArray

PRIOR_LENGTH_MM = 1.0  # τ: prior size of a kinematic error, mm (angles: τ / L rad)


class RedundancyDict(TypedDict):
    """`Redundancy.as_dict()`: plain lists and floats."""

    parameter: str
    combination: list[str]
    coefficients: list[float]
    text: str


class IdentifiabilityDict(TypedDict):
    """`Identifiability.as_dict()`: strict JSON (an infinite index becomes None)."""

    names: list[str]
    singular_values: list[float]
    rank: int
    n_parameters: int
    threshold: float
    length_scale_mm: float
    noise_mm: float
    fitted: list[str]
    fixed: list[str]
    unobservable: list[str]
    redundant: list[RedundancyDict]
    null_space: list[RedundancyDict]
    indices: dict[str, float | None]
    n_poses: int


@dataclass(frozen=True)
class Redundancy:
    """A fixed parameter and the fitted combination that has the same effect on the data.

    `parameter` ≈ Σ coefficients[j] · combination[j] (unscaled: unit of parameter per unit).
    An empty combination means the parameter does not affect the measurements at all.
    """

    parameter: str
    combination: tuple[str, ...] = ()
    coefficients: tuple[float, ...] = ()

    def describe(self) -> str:
        if not self.combination:
            return f"{self.parameter}: no effect on these measurements (unobservable)"
        terms = " ".join(f"{c:+.4g}·{n}" for n, c in zip(self.combination, self.coefficients, strict=True))
        return f"{self.parameter} ≡ {terms}"

    def as_dict(self) -> RedundancyDict:
        return {"parameter": self.parameter, "combination": list(self.combination),
                "coefficients": [float(c) for c in self.coefficients], "text": self.describe()}


@dataclass(frozen=True)
class Identifiability:
    """What a campaign can identify of a chosen parameter set."""

    names: tuple[str, ...]
    singular_values: FloatArray
    rank: int
    threshold: float
    length_scale_mm: float
    noise_mm: float
    fitted: tuple[str, ...]
    fixed: tuple[str, ...]
    unobservable: tuple[str, ...]
    redundancies: tuple[Redundancy, ...]
    null_space: tuple[Redundancy, ...]
    indices: dict[str, float] = field(default_factory=dict)
    n_poses: int = 0

    @property
    def deficient(self) -> bool:
        return self.rank < len(self.names)

    def as_dict(self) -> IdentifiabilityDict:
        return {
            "names": list(self.names),
            "singular_values": [float(s) for s in self.singular_values],
            "rank": int(self.rank),
            "n_parameters": len(self.names),
            "threshold": float(self.threshold),
            "length_scale_mm": float(self.length_scale_mm),
            "noise_mm": float(self.noise_mm),
            "fitted": list(self.fitted),
            "fixed": list(self.fixed),
            "unobservable": list(self.unobservable),
            "redundant": [r.as_dict() for r in self.redundancies],
            "null_space": [r.as_dict() for r in self.null_space],
            # strict JSON: an infinite condition number (nothing fitted) becomes null
            "indices": {k: (float(v) if np.isfinite(v) else None) for k, v in self.indices.items()},
            "n_poses": int(self.n_poses),
        }


def observability_indices(singular_values: ArrayLike, n_poses: int) -> dict[str, float]:
    """O1 … O5 and the condition number of singular values `(m,)` from `n_poses` poses."""
    s = np.sort(np.asarray(singular_values, dtype=float))[::-1]
    if s.size == 0 or s[-1] <= 0.0:
        return {"O1": 0.0, "O2": 0.0, "O3": 0.0, "O4": 0.0, "O5": 0.0, "condition_number": float("inf")}
    return {
        "O1": float(np.exp(np.mean(np.log(s))) / np.sqrt(n_poses)),
        "O2": float(s[-1] / s[0]),
        "O3": float(s[-1]),
        "O4": float(s[-1] ** 2 / s[0]),
        "O5": float(1.0 / np.sum(1.0 / s)),
        "condition_number": float(s[0] / s[-1]),
    }


def column_scale(is_angle: BoolArray, length_scale_mm: float) -> FloatArray:
    """Per-parameter scale s with x = s · x_scaled: 1 for lengths, 1/L for angles."""
    scale: FloatArray = np.where(is_angle, 1.0 / length_scale_mm, 1.0)
    return scale


def _combinations(R: FloatArray, fitted: list[int], cols: list[int], names: Sequence[str],
                  scale: FloatArray) -> tuple[Redundancy, ...]:
    """Express each column of `cols` through the fitted columns (one least-squares solve on
    the R factor with a right-hand side per column)."""
    if not cols:
        return ()
    if not fitted:
        return tuple(Redundancy(names[c]) for c in cols)
    betas, *_ = np.linalg.lstsq(R[:, fitted], R[:, cols], rcond=None)
    # back to unscaled units: J_c/s_c = Σ β_j J_j/s_j  ->  Δx_c acts like Σ (β_j s_j/s_c) Δx_j
    coefs = (betas * scale[fitted][:, None] / scale[cols][None, :]).T.tolist()
    out = []
    for beta, coef, col in zip(np.abs(betas).T.tolist(), coefs, cols, strict=True):
        big = 0.05 * max(max(beta), 1e-300)
        # the terms that matter, largest first (a stable sort: ties keep the fitted order)
        keep = sorted((j for j, w in enumerate(beta) if w > big), key=lambda j: -beta[j])
        out.append(Redundancy(names[col], tuple(names[fitted[j]] for j in keep), tuple(coef[j] for j in keep)))
    return tuple(out)


class _DistanceTest:
    """Fast first pass: accept a column when its distance from the span of the accepted
    ones exceeds the threshold (its σ given the already-fitted parameters is then below the
    prior). Modified Gram–Schmidt: accepting a column takes its direction out of every
    column at once, so a column's distance is the norm of what is left of it (MGS gives that
    residual norm stably). `analyze` keeps this set only if its smallest singular value also
    clears the threshold — the rule the module states — and otherwise redoes the choice with
    `_SvdTest`."""

    def __init__(self, R: FloatArray) -> None:
        self.W = np.array(R, dtype=float)

    def accept(self, fitted: list[int], c: int, threshold: float) -> bool:
        v = self.W[:, c]
        dist = float(np.sqrt(v @ v))
        if dist <= threshold:
            return False
        q = v / dist
        self.W -= np.outer(q, q @ self.W)
        return True


class _SvdTest:
    """Accept a column when the smallest singular value of the accepted set stays above
    the threshold."""

    def __init__(self, R: FloatArray) -> None:
        self.R = R

    def accept(self, fitted: list[int], c: int, threshold: float) -> bool:
        return bool(np.linalg.svd(self.R[:, fitted + [c]], compute_uv=False)[-1] > threshold)


def _greedy(test: _DistanceTest | _SvdTest, order: Sequence[int], col_norm: FloatArray, threshold: float
            ) -> tuple[list[int], list[int], list[int]]:
    """(fitted, unobservable, redundant) column indices, offering columns in `order`."""
    fitted: list[int] = []
    unobservable: list[int] = []
    redundant: list[int] = []
    for c in order:
        if col_norm[c] <= threshold:
            unobservable.append(c)
        elif test.accept(fitted, c, threshold):
            fitted.append(c)
        else:
            redundant.append(c)
    return fitted, unobservable, redundant


def _check_columns(P: int, names: Sequence[str], is_angle: ArrayLike, priority: Sequence[int] | None) -> BoolArray:
    if P == 0:
        raise ValueError("no parameters selected")
    mask = np.asarray(is_angle, dtype=bool)
    if len(names) != P or mask.shape != (P,):
        raise ValueError(f"expected {P} names and is_angle flags for {P} columns, "
                         f"got {len(names)} and {mask.shape}")
    if priority is not None and sorted(priority) != list(range(P)):
        raise ValueError(f"priority must be a permutation of 0..{P - 1}, got {list(priority)}")
    return mask


def _gram_factor(G: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(R, s, Vt) from the scaled Gram matrix G = JsᵀJs: R = √Λ·Vᵀ (P × P, ‖R x‖ = ‖Js x‖),
    its singular values s (descending) and right singular vectors Vt — all from one eigh."""
    lam, V = np.linalg.eigh(G)
    s = np.sqrt(np.clip(lam, 0.0, None))[::-1]
    Vt = V.T[::-1]
    R: FloatArray = s[:, None] * Vt
    return R, s, Vt


def analyze(
    J: ArrayLike,
    names: Sequence[str],
    is_angle: ArrayLike,
    *,
    n_poses: int,
    length_scale_mm: float,
    noise_mm: float,
    priority: Sequence[int] | None = None,
    prior_mm: float = PRIOR_LENGTH_MM,
) -> Identifiability:
    """Identifiability of the parameters behind Jacobian columns `J (M, P)`.

    Args:
        J: residual Jacobian (rows already weighted), M rows × P parameters (mm / unit).
        names: (P,) parameter names; is_angle: (P,) mask.
        n_poses: number of measured poses (for O1).
        length_scale_mm: L for angle scaling.
        noise_mm: σ_n of one residual row, mm.
        priority: order in which to try fitting the columns (default: given order).
        prior_mm: τ, prior size of a kinematic error in mm.
    """
    J = np.asarray(J, dtype=float)
    if J.ndim != 2:
        raise ValueError(f"expected J with shape (M, P), got {J.shape}")
    M, P = J.shape
    mask = _check_columns(P, names, is_angle, priority)
    if M > 4 * P:
        return analyze_normal(J.T @ J, M, names, mask, n_poses=n_poses, length_scale_mm=length_scale_mm,
                              noise_mm=noise_mm, priority=priority, prior_mm=prior_mm)
    scale = column_scale(mask, length_scale_mm)
    Js = J * scale
    # R of a QR of the scaled Jacobian has the same column geometry (||Js x|| = ||R x||) and is
    # only P × P, so the greedy subset tests below cost microseconds
    R: FloatArray = np.linalg.qr(Js, mode="r") if M >= P else Js  # type: ignore[assignment]
    _, s_all, Vt = np.linalg.svd(R, full_matrices=True)
    return _analyze_factor(R, s_all, Vt, M, gram=False, names=names, scale=scale, n_poses=n_poses,
                           length_scale_mm=length_scale_mm, noise_mm=noise_mm, priority=priority, prior_mm=prior_mm)


def analyze_normal(
    H: ArrayLike,
    n_rows: int,
    names: Sequence[str],
    is_angle: ArrayLike,
    *,
    n_poses: int,
    length_scale_mm: float,
    noise_mm: float,
    priority: Sequence[int] | None = None,
    prior_mm: float = PRIOR_LENGTH_MM,
) -> Identifiability:
    """`analyze` from the normal matrix H = JᵀJ `(P, P)` of a Jacobian with `n_rows` rows (the
    route `analyze` itself takes when M > 4P, for a solver that accumulates JᵀJ over chunks of
    poses and never holds J).

    The Gram route squares the condition number, which only matters below s_max·1e-8 — far
    under the noise threshold — so the numerical threshold is raised to s_max·1e-7 here.
    """
    H = np.asarray(H, dtype=float)
    P = H.shape[0]
    if H.shape != (P, P):
        raise ValueError(f"expected a square normal matrix, got {H.shape}")
    mask = _check_columns(P, names, is_angle, priority)
    scale = column_scale(mask, length_scale_mm)
    R, s_all, Vt = _gram_factor(H * np.outer(scale, scale))
    return _analyze_factor(R, s_all, Vt, int(n_rows), gram=True, names=names, scale=scale, n_poses=n_poses,
                           length_scale_mm=length_scale_mm, noise_mm=noise_mm, priority=priority, prior_mm=prior_mm)


def _analyze_factor(R: FloatArray, s_all: FloatArray, Vt: FloatArray, n_rows: int, *, gram: bool,
                    names: Sequence[str], scale: FloatArray,
                    n_poses: int, length_scale_mm: float, noise_mm: float, priority: Sequence[int] | None,
                    prior_mm: float) -> Identifiability:
    """The analysis on R (‖R x‖ = ‖Js x‖) of a scaled Jacobian with `n_rows` rows, given R's
    singular values `s_all` (descending) and right singular vectors `Vt` (P × P)."""
    P = R.shape[1]
    s_max = float(s_all[0]) if s_all.size else 0.0
    numerical = s_max * max(max(n_rows, P) * np.finfo(float).eps * 10.0, 1e-7 if gram else 0.0)
    threshold = max(noise_mm / prior_mm, numerical)
    rank = int(np.sum(s_all > threshold))
    col_norm = np.linalg.norm(R, axis=0)
    order = list(range(P)) if priority is None else list(priority)
    if s_all.size == P and s_all[-1] > threshold:
        # every direction clears the threshold: each column's distance from the span of any
        # others is at least s_min, so the greedy choice below would keep all of them
        return Identifiability(
            names=tuple(names), singular_values=s_all, rank=rank, threshold=float(threshold),
            length_scale_mm=float(length_scale_mm), noise_mm=float(noise_mm), fitted=tuple(names), fixed=(),
            unobservable=(), redundancies=(), null_space=(), indices=observability_indices(s_all, n_poses),
            n_poses=n_poses)
    fitted, unobservable, redundant = _greedy(_DistanceTest(R), order, col_norm, threshold)
    s_fit = np.linalg.svd(R[:, fitted], compute_uv=False) if fitted else np.zeros(0)
    if fitted and s_fit[-1] <= threshold:
        # many mildly dependent columns can pass one by one yet leave a weak direction:
        # fall back to testing the smallest singular value of every trial set
        fitted, unobservable, redundant = _greedy(_SvdTest(R), order, col_norm, threshold)
        s_fit = np.linalg.svd(R[:, fitted], compute_uv=False) if fitted else np.zeros(0)
    redundancies = _combinations(R, fitted, redundant, names, scale)
    # null-space directions of the full selection, for the report
    null_dirs = []
    s_pad = np.concatenate([s_all, np.zeros(P - s_all.size)])
    weak = np.nonzero(s_pad <= threshold)[0]
    V = Vt[weak] * scale
    V = V / np.abs(V).max(axis=1, keepdims=True)
    for i, v in zip(weak.tolist(), V.tolist(), strict=True):
        cols = sorted((j for j, c in enumerate(v) if abs(c) > 0.05), key=lambda j: -abs(v[j]))
        null_dirs.append(Redundancy(f"direction {i + 1} (s = {s_pad[i]:.3g})",
                                    tuple(names[j] for j in cols), tuple(v[j] for j in cols)))
    return Identifiability(
        names=tuple(names),
        singular_values=s_all,
        rank=rank,
        threshold=float(threshold),
        length_scale_mm=float(length_scale_mm),
        noise_mm=float(noise_mm),
        fitted=tuple(names[i] for i in sorted(fitted)),
        fixed=tuple(names[i] for i in sorted(unobservable + redundant)),
        unobservable=tuple(names[i] for i in sorted(unobservable)),
        redundancies=redundancies,
        null_space=tuple(null_dirs),
        indices=observability_indices(s_fit, n_poses),
        n_poses=n_poses,
    )
