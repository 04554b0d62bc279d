"""Validation of identified models on held-out poses, and the identification report.

Used by the command line (and the service): statistics of the position error of each
scheme's model on validation measurements, and a JSON-ready report of an identification.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .compensate import d10, t10
from .geometry import rotation_error
from .identify import IdentificationResult, identify
from .kinematics import forward_kinematics
from .measure.sets import MeasurementSet
from .metrics import error_stats, orientation_stats
from .robot import Robot
from .typing import FloatArray

SCHEMES = ("frames", "full", "d10", "t10", "target")


def prediction_errors(robot: Robot, data: MeasurementSet) -> FloatArray:
    """(N, 3) measured − predicted TCP positions (mm)."""
    errors: FloatArray = data.position - forward_kinematics(robot, data.q)[:, :3, 3]
    return errors


def validation_stats(robot: Robot, data: MeasurementSet) -> dict[str, float]:
    """Position error statistics (mm) of `robot` on `data`; orientation stats (deg) if 6D."""
    out = error_stats(prediction_errors(robot, data)).as_dict()
    if data.rotation is not None:
        T = forward_kinematics(robot, data.q)
        rs = orientation_stats(rotation_error(data.rotation, T[:, :3, :3])).as_dict()
        out["orientation_mean_deg"] = float(np.degrees(rs["mean"]))
        out["orientation_max_deg"] = float(np.degrees(rs["max"]))
    return out


def run_scheme(nominal: Robot, data: MeasurementSet, scheme: str, **options: Any
               ) -> tuple[Robot, IdentificationResult]:
    """The model a scheme gives the controller, and the identification behind it.

    On measured (not commanded) data, target correction makes the robot land where the
    full model predicts, so its model for validation is the full model.
    """
    if scheme == "frames":
        res = identify(nominal, data, parameters="frames", **options)
        return res.robot, res
    if scheme in ("full", "target"):
        res = identify(nominal, data, parameters="full", **options)
        return res.robot, res
    if scheme == "d10":
        res = identify(nominal, data, parameters="full", **options)
        return d10(nominal, res), res
    if scheme == "t10":
        res = t10(nominal, data, **options)
        return res.robot, res
    raise ValueError(f"unknown scheme {scheme!r}: expected one of {', '.join(SCHEMES)}")


def identification_report(nominal: Robot, scheme: str, model: Robot, result: IdentificationResult,
                          validation: MeasurementSet | None,
                          identification: MeasurementSet | None = None) -> dict[str, Any]:
    """JSON-ready report: parameters (nominal, identified, σ, unit), identifiability, validation."""
    rows = []
    fitted = set(result.fitted)
    for name in result.selected:
        i = nominal.index(name)
        # D-10 keeps the identified value only for the compensable set: the other fitted
        # parameters were identified but not given to the controller
        transferred = model.params[i] == result.robot.params[i]
        status = ("fitted" if transferred else "not compensated") if name in fitted else "fixed"
        rows.append({"name": name, "nominal": float(nominal.params[i]), "identified": float(model.params[i]),
                     "sigma": float(result.sigma[i]) if status == "fitted" else 0.0,
                     "unit": nominal.param_units[i], "status": status})
    report: dict[str, Any] = {
        "robot": nominal.name, "scheme": scheme, "parameters": rows,
        "identifiability": result.identifiability.as_dict(),
        "identifiability_at_estimate": result.at_estimate.as_dict(),
        "fit": {"rms_mm": result.rms_mm, "iterations": result.n_iterations,
                "converged": result.converged, "history": list(result.history),
                "warnings": list(result.warnings)},
    }
    if validation is not None:
        # "registered": the nominal kinematics with only the instrument (base) and tool frames
        # fitted — what is left once the measurement set-up is known, i.e. the error that
        # calibration proper removes; "before" keeps the nominal frames as given
        registered = model if scheme == "frames" else identify(
            nominal, identification, parameters="frames").robot if identification is not None else None
        report["validation"] = {"n_poses": validation.n_poses,
                                "before": validation_stats(nominal, validation),
                                "after": validation_stats(model, validation)}
        if registered is not None:
            report["validation"]["registered"] = validation_stats(registered, validation)
    return report
