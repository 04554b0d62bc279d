"""The result of an identification run: one typed object, built once, serialised at the edge.

    result = run_result(nominal, ident, valid, "t10")     # solve, validate, describe
    payload = result.as_dict()                             # RunResultDict: JSON, mm / deg
    again = RunResult.from_dict(payload)                   # == result
    robot = result.calibrated_robot()                      # the model the controller gets

The command line prints it (`robocal identify --json`), the service stores and serves it.
"""

from .build import prediction_errors, run_result, validation_stats
from .result import Combination, Fit, IdentifiabilityReport, Indices, ParameterRow, RunResult, Stats, Validation
from .wire import (
                     CombinationDict,
                     FitDict,
                     IdentifiabilityReportDict,
                     IndicesDict,
                     ParameterRowDict,
                     RunResultDict,
                     StatsDict,
                     ValidationDict,
)

__all__ = [
    "Combination", "CombinationDict", "Fit", "FitDict", "IdentifiabilityReport", "IdentifiabilityReportDict",
    "Indices", "IndicesDict", "ParameterRow", "ParameterRowDict", "RunResult", "RunResultDict", "Stats",
    "StatsDict", "Validation", "ValidationDict", "prediction_errors", "run_result", "validation_stats",
]
