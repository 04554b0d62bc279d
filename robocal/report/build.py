"""Building the run result: solve the scheme, validate on held-out poses, fill `RunResult` once."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..compensate import controller_table
from ..geometry import rotation_error, wrap_angle
from ..identify import Cancelled, IdentificationResult, ProgressCallback
from ..io.robot_file import robot_to_dict
from ..kinematics import forward_kinematics
from ..measure.sets import MeasurementSet
from ..metrics import error_stats, orientation_stats
from ..robot import Robot
from ..schemes import run_scheme
from ..typing import FloatArray
from .result import Fit, IdentifiabilityReport, ParameterRow, RunResult, Stats, Status, Validation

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
               callback: ProgressCallback | None = None) -> RunResult:
    """Identify with `scheme` on `ident`, validate on `valid`, and describe the run.

    Args:
        nominal: the controller's nominal robot.
        ident: identification poses; valid: validation poses (never the same), or None.
        scheme: a name of `robocal.schemes.SCHEME_NAMES`.
        parameters, loss, noise_mm: as `robocal.schemes.run_scheme` takes them.
        callback: `callback(fraction, message)`: the solve reports from 0.02 to 0.90,
            validation at 0.92; returning False cancels (raises `Cancelled`).

    Returns:
        The result in its stored form (read back from `as_dict()`, which changes an angle by
        at most its last bit), so that a result read from storage equals this one.

    Raises:
        ValueError: what `run_scheme` refuses. Cancelled: the callback asked to stop.
    """
    staged = None if callback is None else _in_stage(callback, *SOLVE_PROGRESS)
    model, res = run_scheme(nominal, ident, scheme, parameters=parameters, loss=loss, noise_mm=noise_mm,
                            callback=staged)
    if callback is not None and callback(VALIDATE_PROGRESS, "validating") is False:
        raise Cancelled("identification cancelled")
    result = _assemble(nominal, scheme, model, res, valid)
    return RunResult.from_dict(result.as_dict())


def _in_stage(callback: ProgressCallback, lo: float, hi: float) -> ProgressCallback:
    """`callback` for a stage that covers the fractions [lo, hi] of the whole run's progress."""

    def staged(fraction: float, message: str) -> bool | None:
        return callback(lo + (hi - lo) * fraction, message)

    return staged


def _assemble(nominal: Robot, scheme: str, model: Robot, res: IdentificationResult,
              valid: MeasurementSet | None) -> RunResult:
    """The run result of a solved scheme: `model` is what the controller gets, `res` the
    identification behind it."""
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
    validation = None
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
        calibrated_robot_file=robot_to_dict(model.replace(meta=meta)))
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
    if not all(math.isfinite(c) for c in result.fit.history):
        bad.append("fit.history")
    if bad:
        raise RuntimeError(f"the run result holds non-finite values in {', '.join(bad)}")
