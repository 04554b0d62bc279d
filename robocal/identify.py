"""Identification: parameter selection, identifiability, Levenberg–Marquardt, σ.

The residuals and their analytic Jacobian are assembled in `robocal.residuals`.

Steps: (1) register the instrument frame to the base (Kabsch) and solve the frames alone on
every pose — the frames-only identification, which is both the warm start and the
"registered" model (nominal kinematics, frames fitted) a report compares against; (2)
identifiability at that start (scaled SVD, greedy choice of the fitted set;
redundant/unobservable parameters stay fixed); (3) Levenberg–Marquardt with the analytic
Jacobian: robocal's own on the normal equations (`robocal.lm`, one kernel pass per step) for
the plain least-squares loss, `scipy.optimize.least_squares` (TRF) for the robust losses and
for finite differences; (4) identifiability again at the estimate, from the normal matrix the
last step left — a parameter that became (weakly) observable only because the estimate moved
is not allowed to wander: if the fitted set lost rank there, the weak ones are fixed and the
solve repeated; (5) σ from s²·(JᵀJ)⁻¹ with s² = 2·cost/(M − P_fit), the same normal matrix.

The checks before the solve (joint count and limits, the units check on the point spread),
the base registration and the lever length share one TCP-only forward kinematics of the
nominal model in the arm's root frame (`robocal.registration.root_points`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import OptimizeResult

from .geometry import wrap_angle
from .lm import NormalEquations
from .measure.checks import check_joints, check_spread, declared_noise
from .measure.sets import MeasurementSet
from .observability import Identifiability, analyze, analyze_normal
from .registration import lever_length, register_base, root_points
from .residuals import Residuals
from .robot import Convention, Robot
from .solve import Cancelled, ProgressCallback, SolveOptions, solve_columns
from .typing import BoolArray, FloatArray, IntArray

__all__ = ["DEFAULT_NOISE_MM", "DEFAULT_ROTATION_WEIGHT", "Cancelled", "IdentificationResult", "ProgressCallback",
           "identification_order", "identify", "select_parameters"]

DEFAULT_ROTATION_WEIGHT = 1000.0  # mm per rad: 1 mrad of orientation counts as 1 mm at 1 m lever
DEFAULT_NOISE_MM = 0.05           # residual σ assumed when the campaign does not declare one


@dataclass(frozen=True, eq=False)
class IdentificationResult:
    """Outcome of one identification.

    Attributes:
        robot: the identified robot (a new object; the nominal one is untouched).
        nominal: the robot it started from.
        selected: parameters asked for; fitted: actually fitted; fixed: held at start values.
        sigma: (P,) standard deviation of every parameter (0 for parameters never selected or
            fixed), mm / rad.
        identifiability: analysis at the start point; at_estimate: at the solution.
        history: cost (½ Σ r²) per Jacobian evaluation, i.e. per accepted LM step.
        residuals: (N, 3 or 6) final residual per pose (mm, mm-equivalent).
        rms_mm: RMS of the final position residual norms.
        registered: the frames-only identification on the same poses (the nominal
            kinematics with the base and tool frames fitted, as
            `identify(nominal, data, parameters="frames")` gives them, from the nominal
            robot whatever `start` is) — step 1 of the solve; None when it was skipped
            (`warm_start=False`, unless the selection is the frames).
    """

    robot: Robot
    nominal: Robot
    selected: tuple[str, ...]
    fitted: tuple[str, ...]
    fixed: tuple[str, ...]
    sigma: FloatArray
    identifiability: Identifiability
    at_estimate: Identifiability
    history: tuple[float, ...]
    residuals: FloatArray
    rms_mm: float
    n_iterations: int
    converged: bool
    message: str
    warnings: tuple[str, ...] = field(default_factory=tuple)
    registered: Robot | None = None

    def delta(self) -> FloatArray:
        """(P,) identified − nominal (angles wrapped to [−π, π))."""
        d = self.robot.params - self.nominal.params
        return np.where(self.robot.is_angle(), wrap_angle(d), d)


def select_parameters(robot: Robot, parameters: str | Sequence[str]) -> tuple[str, ...]:
    """Resolve a selection: 'full', 'frames', 'compensable', 'compensable+frames', or names."""
    if isinstance(parameters, str):
        frames = robot.frame_parameter_names()
        if parameters == "full":
            return robot.model_parameter_names()
        if parameters == "frames":
            return frames
        if parameters in ("compensable", "compensable+frames"):
            if not robot.compensable:
                raise ValueError(f"{robot.name} declares no controller-compensable parameters")
            extra = frames if parameters == "compensable+frames" else ()
            return tuple(n for n in robot.param_names if n in set(robot.compensable) | set(extra))
        raise ValueError(
            f"unknown parameter selection {parameters!r}: expected 'full', 'frames', "
            f"'compensable', 'compensable+frames' or a list of names")
    names = tuple(parameters)
    robot.indices(names)  # raises on unknown names
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate names in parameter selection {names}")
    return names


def identification_order(robot: Robot, selected: Sequence[str]) -> list[int]:
    """Positions of `selected` in the order its columns are offered to the greedy
    identifiability test (`observability.analyze`): base frame, TCP offset, the compensable
    set, the other link parameters, the tool's orientation (MCPC: link parameters, then the
    frames) — so that of two redundant parameters the controller-compensable one is kept."""
    comp = set(robot.compensable)

    def rank(name: str) -> int:
        if robot.convention is Convention.MCPC:
            return 0 if robot.param_groups[robot.index(name)] == "link" else 3
        if name.startswith("base."):
            return 0
        if name in ("tool.x", "tool.y", "tool.z"):
            return 1
        if name in comp:
            return 2
        if name.startswith("tool."):
            return 4
        return 3

    return sorted(range(len(selected)), key=lambda i: (rank(selected[i]), i))


def identify(
    robot: Robot,
    data: MeasurementSet,
    *,
    parameters: str | Sequence[str] = "full",
    start: Robot | None = None,
    noise_mm: float | None = None,
    rotation_weight: float | None = None,
    loss: str = "linear",
    f_scale_mm: float = 0.1,
    warm_start: bool = True,
    max_nfev: int | None = None,
    callback: ProgressCallback | None = None,
    finite_differences: bool = False,
    solver: str = "auto",
    frames_fit_of: IdentificationResult | None = None,
) -> IdentificationResult:
    """Identify the selected parameters of `robot` from `data`.

    Args:
        robot: nominal robot (also the reference for deltas).
        data: measurements (positions, optionally orientations) with matching joint count.
        parameters: 'full' | 'frames' | 'compensable' | 'compensable+frames' | list of names.
        start: robot to start from (default: the nominal one).
        noise_mm: σ of one position residual row (default: the campaign's declared
            `meta["position_sigma_mm"]`, else 0.05 mm); sets the identifiability threshold.
        rotation_weight: ρ, mm per rad for orientation rows (default: declared noise ratio, else 1000).
        loss: 'linear' (LM) or a robust loss of `least_squares` ('soft_l1', 'huber', 'cauchy').
        f_scale_mm: inlier scale of the robust loss.
        warm_start: register the base (Kabsch) and fit the frames alone first, on every pose
            (also `IdentificationResult.registered`).
        callback: `callback(fraction, message)`; returning False cancels (raises `Cancelled`).
        finite_differences: use central differences instead of the analytic Jacobian
            (a check on custom chains, and the benchmark's baseline; ~P times slower).
        solver: "auto" (robocal's LM on the normal equations for the plain loss with the
            analytic Jacobian, else scipy's), "robocal" or "minpack" (`least_squares`: a
            cross-check; both stop on MINPACK's tests with the same tolerances).
        frames_fit_of: an identification of the same nominal robot on the same poses, with
            the same noise and loss, whose frames-only fit (step 1, its `registered`) this one
            starts from instead of solving it again — a second selection on one campaign.

    Raises:
        ValueError: bad selection or joint count mismatch.
        Cancelled: the callback asked to stop.
    """
    check_joints(robot, data)
    # the nominal TCP in the arm's root frame: the units check (a spread, which no frame
    # changes), the base registration and the lever length all read it
    nominal_points = root_points(robot, data)
    check_spread(robot, data, nominal_points)
    selected = select_parameters(robot, parameters)
    if start is not None and start.param_names != robot.param_names:
        raise ValueError("start robot must have the same structure as the nominal robot")
    declared_pos, declared_rot = declared_noise(data.meta)
    if noise_mm is None:
        noise_mm = declared_pos if declared_pos else DEFAULT_NOISE_MM
    if noise_mm <= 0 or not np.isfinite(noise_mm):
        raise ValueError(f"noise_mm must be a positive number, got {noise_mm}")
    if rotation_weight is None:
        rotation_weight = declared_pos / declared_rot if declared_pos and declared_rot else DEFAULT_ROTATION_WEIGHT
    if solver not in ("auto", "robocal", "minpack"):
        raise ValueError(f"unknown solver {solver!r}: expected 'auto', 'robocal' or 'minpack'")
    problem = Residuals(robot, data, rotation_weight, finite_differences)
    history: list[float] = []
    warnings: list[str] = []
    solve = SolveOptions(loss=loss, f_scale=f_scale_mm, max_nfev=max_nfev, callback=callback, history=history,
                          solver=solver)

    if callback is not None and callback(0.0, "registering frames") is False:
        raise Cancelled("identification cancelled")
    frames = robot.frame_parameter_names()
    only_frames = start is None and set(selected) == set(frames)
    registered: _Fit | None = None
    reused = None if only_frames else _reused_frames_fit(frames_fit_of, robot, data, nominal_points)
    if reused is not None:
        warnings += [w for w in reused.warnings if w.startswith("frames-only fit: ")]
    elif warm_start or only_frames:
        # step 1, the frames alone on every pose from the nominal model: the "registered" model
        # and the warm start; for the selection "frames" it is the answer
        frame_warnings: list[str] = []
        registered = _fit(robot, problem, data, selected if only_frames else frames, robot.params.copy(), noise_mm,
                          solve, frame_warnings, register=warm_start,
                          progress=(0.0, 0.95) if only_frames else (0.0, 0.2), points=nominal_points)
        warnings += frame_warnings if only_frames else [f"frames-only fit: {w}" for w in frame_warnings]
    if only_frames:
        assert registered is not None
        fit = registered
    else:
        x = (start or robot).params.copy()
        L: float | None = None
        selected_frames = tuple(n for n in selected if n in set(frames))
        if reused is not None and start is None and set(frames) <= set(selected):
            assert reused.registered is not None
            x, L = reused.registered.params.copy(), lever_length(robot, data, points=nominal_points)
        elif registered is not None and start is None and set(frames) <= set(selected):
            x, L = registered.x_solved, registered.L
        elif warm_start and selected_frames:
            # another start point, or only some frames selected: those frames alone first
            warm = _fit(robot, problem, data, selected_frames, x, noise_mm, solve, [], register=True,
                        progress=(0.1, 0.2))
            x, L = warm.x_solved, warm.L
        fit = _fit(robot, problem, data, selected, x, noise_mm, solve, warnings, register=False,
                   progress=(0.2, 0.95), L=L)

    sigma = _sigma(fit.normal, problem.n_poses * problem.rows, fit.fit_idx, fit.scale, robot.n_params)
    final_fit = tuple(robot.param_names[i] for i in fit.fit_idx)
    x = fit.x
    residuals, tcp = problem.evaluate(x)
    pos = tcp - data.position
    if callback is not None:
        callback(1.0, "done")
    model = robot.with_params(x)
    return IdentificationResult(
        robot=model, nominal=robot, selected=selected, fitted=final_fit,
        fixed=tuple(n for n in selected if n not in set(final_fit)), sigma=sigma,
        identifiability=fit.info_start, at_estimate=fit.at_estimate, history=tuple(history),
        residuals=residuals, rms_mm=float(np.sqrt(np.mean(np.sum(pos**2, axis=1)))),
        n_iterations=len(history), converged=bool(fit.solution is not None and fit.solution.status > 0),
        message=(fit.solution.message if fit.solution is not None else "nothing fitted"), warnings=tuple(warnings),
        registered=(reused.registered if reused is not None else None if registered is None
                    else model if only_frames else robot.with_params(registered.x)),
    )


def _reused_frames_fit(previous: IdentificationResult | None, robot: Robot, data: MeasurementSet,
                       points: FloatArray) -> IdentificationResult | None:
    """`previous` when its frames-only fit can start this identification (checked: the same
    nominal robot, as many poses, a frames fit there); None without one."""
    if previous is None:
        return None
    same_robot = (previous.nominal.param_names == robot.param_names
                  and np.array_equal(previous.nominal.params, robot.params))
    if not same_robot or previous.registered is None or previous.residuals.shape[0] != data.n_poses:
        raise ValueError("frames_fit_of: expected an identification of this nominal robot on these poses "
                         "with its frames-only fit (warm_start=True)")
    return previous


@dataclass(frozen=True, eq=False)
class _Fit:
    """One identification of a parameter set: its analyses, the solution as solved
    (`x_solved`, a start point for a larger set) and with the fitted angles wrapped near
    the nominal values (`x`, the answer), the fitted columns, L, the column scale and the
    normal equations of the fitted columns at the solution (None when nothing was fitted)."""

    info_start: Identifiability
    at_estimate: Identifiability
    x_solved: FloatArray
    x: FloatArray
    solution: OptimizeResult | None
    fit_idx: IntArray
    L: float
    scale: FloatArray
    normal: NormalEquations | None


def _fit(robot: Robot, problem: Residuals, data: MeasurementSet, names: tuple[str, ...], x_start: FloatArray,
         noise_mm: float, solve: SolveOptions, warnings: list[str], *, register: bool,
         progress: tuple[float, float], L: float | None = None, points: FloatArray | None = None) -> _Fit:
    """Identify `names` from `x_start`: the base registered first (Kabsch) when `register`
    and the set holds it, then `_choose_and_solve`; L from the registration, else given,
    else the lever length at the start. `points`: `root_points` at `x_start`, if known."""
    x = x_start
    if register and any(n.startswith("base.") for n in names) and robot.convention is not Convention.MCPC:
        x, L = register_base(robot, data, x, points=points)
    elif L is None:
        L = lever_length(robot, data, x, points=points)
    is_angle = robot.is_angle()
    scale = np.where(is_angle, 1.0 / L, 1.0)
    info_start, at_estimate, x, res, ne = _choose_and_solve(robot, problem, names, x, scale, L, noise_mm, solve,
                                                            warnings, progress)
    fit_idx = robot.indices(at_estimate.fitted) if res is not None else np.zeros(0, dtype=int)
    fit_angles = np.zeros(robot.n_params, dtype=bool)
    fit_angles[fit_idx] = True
    fit_angles &= is_angle
    wrapped = x.copy()
    wrapped[fit_angles] = _wrap_near(x, robot.params)[fit_angles]
    return _Fit(info_start=info_start, at_estimate=at_estimate, x_solved=x, x=wrapped, solution=res,
                fit_idx=fit_idx, L=L, scale=scale, normal=ne)


def _analysis(problem: Residuals, x: FloatArray, idx: IntArray, names: Sequence[str], is_angle: BoolArray,
              order: Sequence[str], L: float, noise_mm: float, normal: NormalEquations | None = None
              ) -> tuple[Identifiability, NormalEquations | None]:
    """`analyze` of columns `idx` at `x`: from the normal matrix (given, or accumulated over
    chunks) when the Jacobian is tall, from the Jacobian itself (its QR) when it is not.
    Also returns the normal equations it used (None on the QR route)."""
    position = {n: i for i, n in enumerate(names)}
    priority = [position[n] for n in order if n in position]
    M = problem.rows * problem.n_poses
    if 4 * idx.size < M:
        ne = normal or problem.normal(x, idx)
        return analyze_normal(ne.H, M, names, is_angle[idx], n_poses=problem.n_poses, length_scale_mm=L,
                              noise_mm=noise_mm, priority=priority), ne
    return analyze(problem.jacobian(x, idx), names, is_angle[idx], n_poses=problem.n_poses, length_scale_mm=L,
                   noise_mm=noise_mm, priority=priority), None


def _choose_and_solve(robot: Robot, problem: Residuals, selected: tuple[str, ...], x_start: FloatArray,
                      scale: FloatArray, L: float, noise_mm: float, solve: SolveOptions, warnings: list[str],
                      progress: tuple[float, float] = (0.2, 0.95)
                      ) -> tuple[Identifiability, Identifiability, FloatArray, OptimizeResult | None,
                                 NormalEquations | None]:
    """Identifiability at the start, LM on the identifiable set, identifiability at the
    estimate; parameters that lost observability there are fixed and the solve repeated.

    Returns (analysis at the start, analysis at the estimate, x, solver result or None,
    normal equations of the fitted columns at x or None).
    """
    is_angle = robot.is_angle()
    order = [selected[i] for i in identification_order(robot, selected)]
    fixed_extra: set[str] = set()
    info_start: Identifiability | None = None
    for _ in range(3):
        cand = [n for n in selected if n not in fixed_extra]
        cand_idx = robot.indices(cand)
        info, ne_start = _analysis(problem, x_start, cand_idx, cand, is_angle, order, L, noise_mm)
        info_start = info_start or info
        fit_idx = robot.indices(info.fitted)
        if fit_idx.size == 0:
            warnings.append("no parameter is identifiable from these measurements")
            return info_start, info, x_start.copy(), None, None
        if problem.rows * problem.n_poses <= fit_idx.size:
            warnings.append(f"{problem.rows * problem.n_poses} equations for {fit_idx.size} parameters: nothing fitted")
            return info_start, info, x_start.copy(), None, None
        # the start's normal equations, restricted to the fitted columns, are the solver's first
        pos = {int(c): i for i, c in enumerate(cand_idx)}
        first = None if ne_start is None else _restrict(ne_start, np.array([pos[int(f)] for f in fit_idx]))
        x, res, ne = solve_columns(problem, x_start, fit_idx, scale, progress=progress, first=first, **solve)
        # the last step's normal matrix is the one at the estimate: no new Jacobian for it
        at_est, _ = _analysis(problem, x, fit_idx, list(info.fitted), is_angle, order, L, noise_mm, normal=ne)
        if not at_est.fixed:
            return info_start, at_est, x, res, ne
        warnings.append(f"at the estimate {list(at_est.fixed)} lost observability; fixed and re-solved")
        fixed_extra |= set(at_est.fixed)
    warnings.append("observability kept changing at the estimate; the last solve is reported")
    assert info_start is not None  # set by the first pass of the loop
    return info_start, at_est, x, res, ne


def _restrict(ne: NormalEquations, keep: IntArray) -> NormalEquations:
    """The normal equations of a subset of the columns (positions `keep`)."""
    return NormalEquations(cost=ne.cost, g=ne.g[keep], H=ne.H[np.ix_(keep, keep)])


def _sigma(normal: NormalEquations | None, n_rows: int, fit_idx: IntArray, scale: FloatArray,
           n_params: int) -> FloatArray:
    """(P,) standard deviations from s²·(JᵀJ)⁻¹ (0 where not fitted), mm / rad, with JᵀJ and
    the cost of the fitted columns at the solution."""
    sigma = np.zeros(n_params)
    if normal is not None and fit_idx.size and fit_idx.size < n_rows:
        # the fitted set is well conditioned by construction (every singular value above the
        # noise threshold), so the scaled normal matrix is safe to invert
        s = scale[fit_idx]
        s2 = 2.0 * normal.cost / (n_rows - fit_idx.size)
        cov_s = np.linalg.pinv(normal.H * np.outer(s, s), hermitian=True) * s2
        sigma[fit_idx] = np.sqrt(np.clip(np.diag(cov_s), 0.0, None)) * s
    return sigma


def _wrap_near(x: FloatArray, ref: FloatArray) -> FloatArray:
    """Angles moved by whole turns to lie within π of the reference (angles are periodic)."""
    return ref + wrap_angle(x - ref)
