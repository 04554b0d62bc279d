"""Accuracy statistics: error summaries, histograms and ISO 9283 pose accuracy/repeatability.

Lengths in mm, angles in rad (the `as_dict()` of ISO 9283 results gives the orientation
terms in deg, through `robocal.units.to_edge`). With e_k = p_measured,k − p_model,k
(k = 1..N) and d_k = |e_k| the 3D position error ("PE = √(X² + Y² + Z²)", seed 002 §4):

    mean = Σ d_k / N,   rms = √(Σ d_k² / N),   std = √(Σ (d_k − mean)² / N)  (population, ddof=0)
    max = max d_k,       p95 = 95th percentile of d_k (numpy linear interpolation)
    mae_x = Σ |e_k,x| / N  (the per-axis MAE of seed 002 Fig. 4 / Table VIII "Mean"), same y, z

`improvement` is the percent reduction 100·(before − after)/before (seed 002: 16.320 mm →
0.413 mm is 97.47 %).

ISO 9283:1998 (= GB/T 12642-2013) for one commanded point (x_c, y_c, z_c) visited in n
cycles with attained positions (x_j, y_j, z_j), barycentre (x̄, ȳ, z̄) = their mean:

    §7.2.1  AP_p = √((x̄ − x_c)² + (ȳ − y_c)² + (z̄ − z_c)²),
            AP_x = x̄ − x_c, AP_y = ȳ − y_c, AP_z = z̄ − z_c  (signed)
    §7.2.2  RP_l = l̄ + 3·S_l,  l_j = |p_j − barycentre|,  l̄ = Σ l_j / n,
            S_l = √(Σ (l_j − l̄)² / (n − 1))

Orientation (optional): ISO uses per-axis angle differences AP_a = ā − a_c (…b, c) and
RP_a = ±3·S_a. Here the angles are the components of rotation vectors in the local chart
about the mean attained orientation R̄ (chordal mean): AP_(a,b,c) = log(R̄ · R_cᵀ) and
RP_(a,b,c) = 3·S of the components of log(R_j · R̄ᵀ) with n − 1 (world-frame, the
`geometry.rotation_error` convention).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields

import numpy as np
from scipy.spatial.transform import Rotation

from robocal.geometry import check_shape, rotation_error
from robocal.kinematics import forward_kinematics
from robocal.measure.sets import MeasurementSet
from robocal.registration import register_base
from robocal.robot import Robot
from robocal.typing import ArrayLike, FloatArray, IntArray
from robocal.units import to_edge

__all__ = [
    "HISTOGRAM_BINS", "AxisHistograms", "ErrorStats", "Histogram", "Iso9283Point", "Iso9283Result",
    "commanded_poses", "common_histograms", "error_histograms", "error_stats", "histogram",
    "improvement", "iso9283", "iso9283_at_joints", "orientation_stats", "position_errors",
]


def _points(name: str, array: ArrayLike) -> FloatArray:
    """`array` as a finite float (N, 3) array, N ≥ 1."""
    arr = check_shape(name, array, (3,))
    if arr.ndim != 2 or arr.shape[0] == 0:
        raise ValueError(f"expected {name} with shape (N, 3), N >= 1, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite")
    return arr


def position_errors(p_measured: ArrayLike, p_model: ArrayLike) -> FloatArray:
    """Error vectors `p_measured − p_model`, (N, 3) mm, from two (N, 3) point sets in mm."""
    measured = _points("p_measured", p_measured)
    model = _points("p_model", p_model)
    if model.shape != measured.shape:
        raise ValueError(f"expected p_model with shape {measured.shape} (as p_measured), "
                         f"got {model.shape}")
    return measured - model


@dataclass(frozen=True)
class ErrorStats:
    """Summary of N error vectors (mm, or rad for `orientation_stats`).

    `mean, rms, std, max, p95` are statistics of the norms |e_k| (std population, ddof=0);
    `mae_*` mean |e_k,axis|; `mean_*` signed means; `rms_*` per-axis RMS; `std_*` per-axis
    population std; `max_*` per-axis max |e_k,axis|.
    """

    n: int
    mean: float
    rms: float
    std: float
    max: float
    p95: float
    mae_x: float
    mae_y: float
    mae_z: float
    mean_x: float
    mean_y: float
    mean_z: float
    rms_x: float
    rms_y: float
    rms_z: float
    std_x: float
    std_y: float
    std_z: float
    max_x: float
    max_y: float
    max_z: float

    def as_dict(self) -> dict[str, float]:
        """Plain floats keyed `mean, rms, std, max, p95, mae_x, mae_y, mae_z, …, n`."""
        d = {f.name: float(getattr(self, f.name)) for f in fields(self) if f.name != "n"}
        d["n"] = float(self.n)
        return d


def error_stats(errors: ArrayLike) -> ErrorStats:
    """Statistics of (N, 3) error vectors (mm), N ≥ 1; see the module docstring."""
    return _stats(_points("errors", errors))


def _stats(e: FloatArray) -> ErrorStats:
    d = np.linalg.norm(e, axis=1)
    mae, mean_s = np.abs(e).mean(axis=0), e.mean(axis=0)
    rms_a, std_a, max_a = np.sqrt((e**2).mean(axis=0)), e.std(axis=0), np.abs(e).max(axis=0)
    return ErrorStats(
        n=len(e), mean=float(d.mean()), rms=float(np.sqrt(np.mean(d**2))), std=float(d.std()),
        max=float(d.max()), p95=float(np.percentile(d, 95.0)),
        mae_x=float(mae[0]), mae_y=float(mae[1]), mae_z=float(mae[2]),
        mean_x=float(mean_s[0]), mean_y=float(mean_s[1]), mean_z=float(mean_s[2]),
        rms_x=float(rms_a[0]), rms_y=float(rms_a[1]), rms_z=float(rms_a[2]),
        std_x=float(std_a[0]), std_y=float(std_a[1]), std_z=float(std_a[2]),
        max_x=float(max_a[0]), max_y=float(max_a[1]), max_z=float(max_a[2]),
    )


def orientation_stats(rotvec_errors: ArrayLike) -> ErrorStats:
    """`error_stats` of (N, 3) rotation-vector errors (rad): norms are rotation angles, rad."""
    return _stats(_points("rotvec_errors", rotvec_errors))


def improvement(before: ErrorStats, after: ErrorStats, key: str = "mean") -> float:
    """Percent reduction `100·(before.key − after.key) / before.key` (negative = worse)."""
    b, a = before.as_dict(), after.as_dict()
    if key not in b or key == "n":
        raise ValueError(f"unknown statistic {key!r}: expected one of {list(b)[:-1]}")
    if b[key] == 0.0:
        raise ValueError(f"improvement undefined: before.{key} is 0")
    return 100.0 * (b[key] - a[key]) / b[key]


@dataclass(frozen=True, eq=False)
class Histogram:
    """Bin edges (B+1,) and int counts (B,); bins are [e_i, e_i+1), the last one closed."""

    edges: FloatArray
    counts: IntArray

    def as_dict(self) -> dict[str, list[float] | list[int]]:
        """`{"edges": [...], "counts": [...]}` as plain Python lists."""
        return {"edges": [float(x) for x in self.edges], "counts": [int(c) for c in self.counts]}


def _values(name: str, values: ArrayLike) -> FloatArray:
    v = np.asarray(values, dtype=float)
    if v.ndim != 1 or v.size == 0:
        raise ValueError(f"expected {name} with shape (N,), N >= 1, got {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError(f"{name} must be finite")
    return v


def histogram(values: ArrayLike, *, bins: int | Sequence[float] | FloatArray = 20,
              range: tuple[float, float] | None = None) -> Histogram:
    """Histogram of (N,) values; `bins` a count or explicit increasing edges (numpy rules).

    Values outside `range` (or the edges) are not counted.
    """
    v = _values("values", values)
    if np.ndim(bins) == 0 and int(np.asarray(bins)) < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    counts, edges = np.histogram(v, bins=bins, range=range)
    return Histogram(edges=edges.astype(float), counts=counts.astype(int))


def common_histograms(errors_by_scheme: Mapping[str, ArrayLike], bins: int = 20, *,
                      signed: bool = False) -> dict[str, Histogram]:
    """Histograms of each scheme's (N,) values on SHARED edges, for overlaying.

    Unsigned (error norms, mm): edges span 0 .. max over all schemes. `signed=True`
    (per-axis signed errors): edges span −m .. m with m = max |value| over all schemes.
    """
    if not errors_by_scheme:
        raise ValueError("expected at least one scheme in errors_by_scheme")
    data = {k: _values(f"errors_by_scheme[{k!r}]", v) for k, v in errors_by_scheme.items()}
    if not signed and any((v < 0).any() for v in data.values()):
        raise ValueError("negative values need signed=True (unsigned edges start at 0)")
    top = max(float(np.abs(v).max()) for v in data.values()) or 1.0  # all zero: 0 .. 1
    lo = -top if signed else 0.0
    return {k: histogram(v, bins=bins, range=(lo, top)) for k, v in data.items()}


HISTOGRAM_BINS = 20


@dataclass(frozen=True, eq=False)
class AxisHistograms:
    """Histograms of several error sets on one set of edges (B+1,): counts (B,) per set."""

    edges: FloatArray
    counts: dict[str, IntArray]

    def as_dict(self) -> dict[str, list[float] | list[int]]:
        """`{"edges": [...], "<set>": [counts], …}` as plain lists (mm)."""
        out: dict[str, list[float] | list[int]] = {"edges": [float(e) for e in self.edges]}
        out.update({k: [int(c) for c in v] for k, v in self.counts.items()})
        return out


def error_histograms(errors: Mapping[str, ArrayLike], bins: int = HISTOGRAM_BINS) -> dict[str, AxisHistograms]:
    """Histograms of (N, 3) error sets (mm) for overlaying: keys "norm" (|e| on 0 .. max) and
    "x", "y", "z" (the signed components on −m .. m), each on edges shared by every set
    (`common_histograms`)."""
    arrays = {k: _points(f"errors[{k!r}]", e) for k, e in errors.items()}
    out: dict[str, AxisHistograms] = {}
    for key, axis in (("norm", None), ("x", 0), ("y", 1), ("z", 2)):
        values = {k: (np.linalg.norm(e, axis=1) if axis is None else e[:, axis]) for k, e in arrays.items()}
        hist = common_histograms(values, bins, signed=axis is not None)
        out[key] = AxisHistograms(edges=next(iter(hist.values())).edges, counts={k: h.counts for k, h in hist.items()})
    return out


@dataclass(frozen=True, eq=False)
class Iso9283Point:
    """ISO 9283 results for one commanded point (mm).

    `commanded`, `barycentre` (3,); `AP_x/y/z` signed; `RP = l_mean + 3·S_l`. `AP_abc`,
    `RP_abc` (3,) rad: orientation accuracy/repeatability about x, y, z, or None.
    """

    point_id: int
    n_cycles: int
    commanded: FloatArray
    barycentre: FloatArray
    AP: float
    AP_x: float
    AP_y: float
    AP_z: float
    RP: float
    l_mean: float
    S_l: float
    AP_abc: FloatArray | None = None
    RP_abc: FloatArray | None = None


@dataclass(frozen=True, eq=False)
class Iso9283Result:
    """Per-point ISO 9283 results (sorted by point id) and the worst point values."""

    points: tuple[Iso9283Point, ...]
    AP_max: float
    RP_max: float

    def as_dict(self) -> dict[str, object]:
        """Plain Python data (lists and floats): lengths in mm, the orientation terms
        `AP_abc`, `RP_abc` in deg (`robocal.units.to_edge`)."""
        pts = [{k: (to_edge(v, "rad").tolist() if k in ("AP_abc", "RP_abc") and v is not None
                    else v.tolist() if isinstance(v, np.ndarray) else v)
                for k, v in asdict(p).items()} for p in self.points]
        return {"AP_max": self.AP_max, "RP_max": self.RP_max, "points": pts}


def iso9283(p_attained: ArrayLike, commanded: ArrayLike, target_ids: ArrayLike, *,
            cycles: ArrayLike | None = None, R_attained: ArrayLike | None = None,
            R_commanded: ArrayLike | None = None, tol: float = 1e-6) -> Iso9283Result:
    """ISO 9283 position (and optionally orientation) accuracy AP and repeatability RP.

    Args:
        p_attained: (N, 3) attained positions, mm.
        commanded: (P, 3) commanded positions indexed by target id (ids in 0..P−1), or
            (N, 3) per-pose commanded positions (identical within `tol` mm per point);
            an array with exactly N rows is always read per pose.
        target_ids: (N,) int, the commanded point each pose belongs to.
        cycles: optional (N,) int cycle ids; each (target, cycle) pair must be unique.
        R_attained: optional (N, 3, 3) attained rotations, with R_commanded (P or N, 3, 3).
        tol: agreement tolerance for per-pose commanded values (mm, rad).

    Raises:
        ValueError: bad shapes, unknown ids, a point with < 2 cycles, repeated cycles,
            inconsistent per-pose commanded values.
    """
    p = _points("p_attained", p_attained)
    n = len(p)
    cmd = _points("commanded", commanded)
    ids = np.asarray(target_ids)
    if ids.shape != (n,) or not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"expected integer target_ids with shape ({n},), "
                         f"got {ids.dtype} {ids.shape}")
    per_pose = len(cmd) == n
    if not per_pose and (ids.min() < 0 or ids.max() >= len(cmd)):
        raise ValueError(f"target_ids must index the {len(cmd)} commanded points, "
                         f"got range {ids.min()}..{ids.max()}")
    if cycles is not None:
        cyc = np.asarray(cycles)
        if cyc.shape != (n,):
            raise ValueError(f"expected cycles with shape ({n},), got {cyc.shape}")
        if len({(int(t), int(c)) for t, c in zip(ids, cyc, strict=True)}) != n:
            raise ValueError("repeated (target, cycle) pair in target_ids/cycles")
    rot = R_attained is not None
    if rot != (R_commanded is not None):
        raise ValueError("R_attained and R_commanded must be given together")
    if R_attained is not None and R_commanded is not None:  # both or neither, checked above
        Ra = check_shape("R_attained", R_attained, (3, 3))
        Rc = check_shape("R_commanded", R_commanded, (3, 3))
        if Ra.shape != (n, 3, 3) or Rc.shape != (len(cmd), 3, 3):
            raise ValueError(f"expected R_attained ({n}, 3, 3) and R_commanded "
                             f"({len(cmd)}, 3, 3), got {Ra.shape} and {Rc.shape}")
    results = []
    for pid in np.unique(ids):
        rows = np.nonzero(ids == pid)[0]
        if len(rows) < 2:
            raise ValueError(f"point {pid} has {len(rows)} cycle(s); ISO 9283 needs >= 2")
        c = cmd[rows[0]] if per_pose else cmd[pid]
        if per_pose and np.abs(cmd[rows] - c).max() > tol:
            raise ValueError(f"point {pid}: per-pose commanded positions differ by > {tol} mm")
        bary = p[rows].mean(axis=0)
        ap = bary - c
        l_j = np.linalg.norm(p[rows] - bary, axis=1)
        s_l = float(l_j.std(ddof=1))
        ap_abc = rp_abc = None
        if rot:
            Rc_p = Rc[rows[0]] if per_pose else Rc[pid]
            if per_pose and np.abs(rotation_error(Rc[rows], Rc_p)).max() > tol:
                raise ValueError(f"point {pid}: per-pose commanded rotations differ by > {tol} rad")
            R_bar = Rotation.from_matrix(Ra[rows]).mean().as_matrix()
            ap_abc = rotation_error(R_bar, Rc_p)
            rp_abc = 3.0 * rotation_error(Ra[rows], R_bar).std(axis=0, ddof=1)
        results.append(Iso9283Point(
            point_id=int(pid), n_cycles=len(rows), commanded=c.copy(), barycentre=bary,
            AP=float(np.linalg.norm(ap)), AP_x=float(ap[0]), AP_y=float(ap[1]),
            AP_z=float(ap[2]), RP=float(l_j.mean() + 3.0 * s_l), l_mean=float(l_j.mean()),
            S_l=s_l, AP_abc=ap_abc, RP_abc=rp_abc))
    return Iso9283Result(points=tuple(results), AP_max=max(r.AP for r in results),
                         RP_max=max(r.RP for r in results))


def commanded_poses(T_model: ArrayLike, target_ids: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The commanded pose of each pose of cycle data: a model's TCP poses at the recorded
    joints, averaged over the repeats of the same commanded point.

    Args:
        T_model: (N, 4, 4) the model's TCP poses at the recorded joints (mm).
        target_ids: (N,) int, the commanded point of each pose.

    Returns:
        ((N, 3) commanded positions (mm): the mean over the point's poses, (N, 3, 3)
        commanded rotations: their chordal mean).
    """
    T = check_shape("T_model", T_model, (4, 4))
    ids = np.asarray(target_ids)
    if T.ndim != 3 or ids.shape != (len(T),):
        raise ValueError(f"expected T_model (N, 4, 4) and target_ids (N,), got {T.shape} and {ids.shape}")
    position, rotation = np.empty((len(T), 3)), np.empty((len(T), 3, 3))
    for t in np.unique(ids):
        rows = ids == t
        position[rows] = T[rows, :3, 3].mean(axis=0)
        rotation[rows] = Rotation.from_matrix(T[rows, :3, :3]).mean().as_matrix()
    return position, rotation


def iso9283_at_joints(nominal: Robot, data: MeasurementSet, frames: Robot | None = None) -> Iso9283Result:
    """ISO 9283 AP/RP of cycle data, the commanded poses being the nominal model at the
    recorded joints (`commanded_poses`) in the instrument's frame.

    Args:
        nominal: the robot's nominal model.
        data: poses with `cycle` and `target` (and `rotation` for the orientation terms).
        frames: a model whose base and tool frames register the instrument to the robot
            (a calibration on a campaign of the same set-up); None fits the base to these
            poses themselves (Kabsch), which absorbs part of the kinematic error.

    Raises:
        ValueError: no cycle/target data, or what `iso9283` refuses.
    """
    if data.cycle is None or data.target is None:
        raise ValueError("ISO 9283 needs 'cycle' and 'target' on every pose")
    if frames is None:
        params, _ = register_base(nominal, data)
    else:
        if frames.param_names != nominal.param_names:
            raise ValueError(f"the frames come from a robot of another structure ({frames.name}) than {nominal.name}")
        params = nominal.params.copy()
        idx = nominal.indices(nominal.frame_parameter_names())
        params[idx] = frames.params[idx]
    commanded, R_cmd = commanded_poses(forward_kinematics(nominal.with_params(params), data.q), data.target)
    rot = data.rotation is not None
    return iso9283(data.position, commanded, data.target, cycles=data.cycle,
                   R_attained=data.rotation if rot else None, R_commanded=R_cmd if rot else None)
