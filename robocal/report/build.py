"""Building the run result: solve the scheme, validate on held-out poses, fill `RunResult` once."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..compensate import controller_table
from ..geometry import rotation_error, wrap_angle
from ..identify import Cancelled, IdentificationResult, ProgressCallback, identify
from ..io.robot_file import robot_to_dict
from ..kinematics import forward_kinematics
from ..measure.sets import MeasurementSet
from ..metrics import error_stats, orientation_stats
from ..outliers import DEFAULT_THRESHOLD, METHOD, flag_outliers
from ..robot import Robot
from ..schemes import run_scheme
from ..typing import FloatArray
from .result import (
    Fit,
    FlaggedPoints,
    IdentifiabilityReport,
    OutlierReport,
    ParameterRow,
    RunResult,
    Stats,
    Status,
    Validation,
)

SOLVE_PROGRESS = (0.02, 0.90)   # the share of a run's progress the solve reports in
VALIDATE_PROGRESS = 0.92


def prediction_errors(robot: Robot, data: MeasurementSet) -> FloatArray:
    """(N, 3) measured − predicted TCP positions (mm)."""
    errors: FloatArray = data.position - forward_kinematics(robot, data.q)[:, :3, 3]
    return errors


def validation_stats(robot: Robot, data: MeasurementSet) -> Stats:
    """Position error statistics (mm) of `robot` on `data`; orientation (rad) if 6D."""
    position = error_stats(prediction_errors(robot, data))
    if data.rotation is None:
        return Stats(position)
    T = forward_kinematics(robot, data.q)
    rs = orientation_stats(rotation_error(data.rotation, T[:, :3, :3]))
    return Stats(position, orientation_mean=rs.mean, orientation_max=rs.max)


def run_result(nominal: Robot, ident: MeasurementSet, valid: MeasurementSet | None, scheme: str, *,
               parameters: Sequence[str] | None = None, loss: str = "linear", noise_mm: float | None = None,
               exclude: Sequence[str] = (), callback: ProgressCallback | None = None) -> RunResult:
    """Identify with `scheme` on `ident`, validate on `valid`, flag outliers, describe the run.

    Args:
        nominal: the controller's nominal robot.
        ident: identification poses; valid: validation poses (never the same), or None.
        scheme: a name of `robocal.schemes.SCHEME_NAMES`.
        parameters, loss, noise_mm: as `robocal.schemes.run_scheme` takes them; `noise_mm`
            (per-axis σ, mm) also floors the outlier scale (`robocal.outliers.flag_outliers`).
        exclude: pose ids left out of both `ident` and `valid` before solving (each must be
            in one of them); recorded as `excluded_pose_ids`.
        callback: `callback(fraction, message)`: the solve reports from 0.02 to 0.90,
            validation at 0.92; returning False cancels (raises `Cancelled`).

    Returns:
        The result in its stored form (read back from `as_dict()`, which changes an angle by
        at most its last bit), so that a result read from storage equals this one.

    Raises:
        ValueError: an excluded id in neither set, no pose left on a side, or what
            `run_scheme` refuses. Cancelled: the callback asked to stop.
    """
    excluded = tuple(dict.fromkeys(str(i) for i in exclude))
    ident, valid = exclude_poses(ident, valid, excluded)
    staged = None if callback is None else _in_stage(callback, *SOLVE_PROGRESS)
    model, res = run_scheme(nominal, ident, scheme, parameters=parameters, loss=loss, noise_mm=noise_mm,
                            callback=staged)
    if callback is not None and callback(VALIDATE_PROGRESS, "validating") is False:
        raise Cancelled("identification cancelled")
    result = _assemble(nominal, scheme, model, res, ident, valid, noise_mm, excluded,
                       _full_fit(nominal, ident, scheme, res, parameters=parameters, loss=loss, noise_mm=noise_mm))
    return RunResult.from_dict(result.as_dict())


def _full_fit(nominal: Robot, ident: MeasurementSet, scheme: str, res: IdentificationResult, *,
              parameters: Sequence[str] | None, loss: str, noise_mm: float | None) -> IdentificationResult:
    """The identification the outlier flags measure against: the full model's, the best description
    of the arm. A scheme whose own fit is that one (full, target correction, D-10 — which copies
    out of it) reuses it; a scheme that fits less (T-10, the frames, an explicit set) leaves
    structured model error in its residuals, which would flag good poses, so the full model is
    identified on the same poses for the flags only, from the scheme's own frames-only fit (the
    same first step on the same poses: not solved twice)."""
    if parameters is None and scheme in ("full", "target", "d10"):
        return res
    return identify(nominal, ident, parameters="full", loss=loss, noise_mm=noise_mm,
                    frames_fit_of=res if res.registered is not None else None)


def exclude_poses(ident: MeasurementSet, valid: MeasurementSet | None, exclude: Sequence[str]
                  ) -> tuple[MeasurementSet, MeasurementSet | None]:
    """`ident` and `valid` without the poses whose ids are in `exclude`.

    Raises:
        ValueError: an id in neither set; no identification (or validation) pose left.
    """
    if not exclude:
        return ident, valid
    known = set(ident.ids.tolist()) | (set() if valid is None else set(valid.ids.tolist()))
    unknown = [i for i in exclude if i not in known]
    if unknown:
        raise ValueError(f"exclude: pose id {unknown[0]!r} is in neither the identification nor the validation poses")
    drop = np.array(list(exclude), dtype=str)
    keep = ~np.isin(ident.ids, drop)
    if not keep.any():
        raise ValueError(f"exclude: {len(exclude)} pose(s) leave none of the {ident.n_poses} identification "
                         f"poses; expected at least one to remain")
    ident = ident.subset(keep)
    if valid is not None:
        keep = ~np.isin(valid.ids, drop)
        if not keep.any():
            raise ValueError(f"exclude: {len(exclude)} pose(s) leave none of the {valid.n_poses} validation "
                             f"poses; expected at least one to remain")
        valid = valid.subset(keep)
    return ident, valid


def outlier_report(res: IdentificationResult, ident: MeasurementSet, errors_after: FloatArray | None,
                   valid: MeasurementSet | None, noise_mm: float | None,
                   threshold: float = DEFAULT_THRESHOLD) -> OutlierReport:
    """Outlier flags of the identification poses (position rows of `res.residuals`) and of
    the validation poses (`errors_after`: (N, 3) mm, `res`'s model's errors there)."""

    def side(ids: Sequence[str], errors: FloatArray) -> FlaggedPoints:
        norms = np.linalg.norm(errors, axis=1)
        flags = flag_outliers(norms, noise_mm=noise_mm, threshold=threshold)
        return FlaggedPoints(pose_ids=tuple(str(i) for i in ids), residual_mm=tuple(float(r) for r in norms),
                             z=tuple(float(z) for z in flags.z), flagged=tuple(bool(f) for f in flags.flagged))

    validation = None
    if valid is not None:
        assert errors_after is not None, "validation poses come with the model's errors there"
        validation = side(valid.ids.tolist(), errors_after)
    return OutlierReport(method=METHOD, threshold=float(threshold), noise_mm=None if noise_mm is None else
                         float(noise_mm), identification=side(ident.ids.tolist(), res.residuals[:, :3]),
                         validation=validation)


def _in_stage(callback: ProgressCallback, lo: float, hi: float) -> ProgressCallback:
    """`callback` for a stage that covers the fractions [lo, hi] of the whole run's progress."""

    def staged(fraction: float, message: str) -> bool | None:
        return callback(lo + (hi - lo) * fraction, message)

    return staged


def _assemble(nominal: Robot, scheme: str, model: Robot, res: IdentificationResult, ident: MeasurementSet,
              valid: MeasurementSet | None, noise_mm: float | None, excluded: tuple[str, ...],
              full: IdentificationResult) -> RunResult:
    """The run result of a solved scheme: `model` is what the controller gets, `res` the
    identification behind it, `full` the full model's (the outlier flags' reference)."""
    fitted = set(res.fitted)
    is_angle = nominal.is_angle()
    rows = []
    for name in res.selected:
        i = nominal.index(name)
        # D-10 keeps the identified value only for the compensable set: the other fitted
        # parameters were identified but not given to the controller
        transferred = model.params[i] == res.robot.params[i]
        status: Status = ("fitted" if transferred else "not compensated") if name in fitted else "fixed"
        delta = float(model.params[i] - nominal.params[i])
        rows.append(ParameterRow(
            name=name, nominal=float(nominal.params[i]), identified=float(model.params[i]),
            delta=float(wrap_angle(delta)) if is_angle[i] else delta,
            sigma=float(res.sigma[i]) if status == "fitted" else 0.0,
            unit="rad" if is_angle[i] else "mm", status=status))
    validation, after = None, None
    if valid is not None:
        before, after = prediction_errors(nominal, valid), prediction_errors(model, valid)
        validation = Validation(
            pose_ids=tuple(str(i) for i in valid.ids), before=validation_stats(nominal, valid),
            # the nominal kinematics with only the frames fitted: what is left once the
            # measurement set-up is known, i.e. the error that calibration proper removes
            registered=None if res.registered is None else validation_stats(res.registered, valid),
            after=validation_stats(model, valid),
            errors_before_mm=tuple((float(x), float(y), float(z)) for x, y, z in before.tolist()),
            errors_after_mm=tuple((float(x), float(y), float(z)) for x, y, z in after.tolist()))
    meta: dict[str, Any] = {**model.meta, "calibration": {"scheme": scheme}}
    result = RunResult(
        scheme=scheme, robot=nominal.name, parameters=tuple(rows),
        identifiability=IdentifiabilityReport.of(res.identifiability),
        identifiability_at_estimate=IdentifiabilityReport.of(res.at_estimate),
        fit=Fit(rms_mm=res.rms_mm, iterations=res.n_iterations, converged=res.converged, history=res.history,
                warnings=res.warnings),
        validation=validation, controller_table=tuple(controller_table(nominal, model)),
        calibrated_robot_file=robot_to_dict(model.replace(meta=meta)), excluded_pose_ids=excluded,
        outliers=outlier_report(full, ident, None if valid is None else prediction_errors(full.robot, valid), valid,
                                noise_mm))
    _check_finite(result)
    return result


def _check_finite(result: RunResult) -> None:
    """Every number of the result is finite where its wire form has no null for it."""
    bad = [f"parameters[{p.name}]" for p in result.parameters
           if not all(math.isfinite(v) for v in (p.nominal, p.identified, p.delta, p.sigma))]
    if result.validation is not None:
        v = result.validation
        if not (np.isfinite(v.errors_before_mm).all() and np.isfinite(v.errors_after_mm).all()):
            bad.append("validation errors")
    if result.outliers is not None and not all(
            math.isfinite(v) for side in (result.outliers.identification, result.outliers.validation)
            if side is not None for v in (*side.residual_mm, *side.z)):
        bad.append("outliers")
    if not all(math.isfinite(c) for c in result.fit.history):
        bad.append("fit.history")
    if bad:
        raise RuntimeError(f"the run result holds non-finite values in {', '.join(bad)}")
