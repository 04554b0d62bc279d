"""Request/response schemas of identification runs (see `backend/API.md`, "Runs").

`RunRead.result` is robocal's run result as it serialises it (`robocal.report.RunResultDict`:
lengths in mm, angles in deg); the service stores and serves it, it does not re-shape it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field, StringConstraints, field_validator

from robocal.report import ParameterRowDict, RunResultDict, StatsDict
from robocal.report import RunResult as Result

from ..models import JobStatus, RunRow
from .common import MAX_ID, REQUEST_CONFIG, RowId
from .controllers import SchemeName
from .jobs import JobRead, UtcDatetime


class SplitSpec(BaseModel):
    """Seeded random split of the identification campaign: `fraction` identifies, the rest validates."""

    model_config = REQUEST_CONFIG

    fraction: float = Field(default=0.8, gt=0.0, lt=1.0)
    seed: int = Field(default=0, ge=0, le=MAX_ID)


MAX_EXCLUDED = 100_000
"""Pose ids one run may exclude."""
PoseId = Annotated[str, StringConstraints(min_length=1, max_length=100)]
Loss = Literal["linear", "soft_l1", "huber", "cauchy"]
EXCLUDE = ("pose ids left out of both identification and validation (distinct; each an id of the "
           "identification or validation campaign). With a split, the split is drawn on the whole "
           "campaign first and the excluded poses then leave both sides")


def _distinct(ids: list[str] | None) -> list[str] | None:
    seen: set[str] = set()
    for i in ids or ():
        if i in seen:
            raise ValueError(f"expected distinct pose ids, got {i!r} more than once")
        seen.add(i)
    return ids


class RunOptions(BaseModel):
    """Solver options. `parameters`: explicit names to identify instead of the scheme's set
    (not with t10, whose set is fixed); `noise_mm`: residual σ for the identifiability test
    and the floor of the outlier scale; `exclude_pose_ids`: poses left out;
    `parent_run_id`: the run this one re-solves (set by `POST /api/runs/{id}/resolve`)."""

    model_config = REQUEST_CONFIG

    loss: Loss = "linear"
    noise_mm: float | None = Field(default=None, gt=0.0)
    parameters: list[str] | None = None
    exclude_pose_ids: list[PoseId] | None = Field(default=None, max_length=MAX_EXCLUDED, description=EXCLUDE)
    parent_run_id: RowId | None = Field(default=None, description="the run this one re-solves")

    _exclude_distinct = field_validator("exclude_pose_ids")(_distinct)


class RunResolve(BaseModel):
    """A re-solve of a finished run: its robot, campaigns, split, scheme and options, plus
    these exclusions (merged with the run's own), optionally with another robust loss."""

    model_config = REQUEST_CONFIG

    exclude_pose_ids: list[PoseId] = Field(max_length=MAX_EXCLUDED, description=EXCLUDE)
    loss: Loss | None = Field(default=None, description="null: the run's own loss")

    _exclude_distinct = field_validator("exclude_pose_ids")(_distinct)


class RunCreate(BaseModel):
    model_config = REQUEST_CONFIG

    robot_id: RowId
    campaign_id: RowId
    validation_campaign_id: RowId | None = None
    split: SplitSpec | None = None
    scheme: SchemeName = Field(description="which model the controller gets (see API.md, Runs)")
    options: RunOptions = Field(default_factory=RunOptions)


VALIDATION_KEY = ("equal for runs validated on the same poses with the same nominal predictions — exactly "
                  "the runs `GET /api/runs/compare` accepts together; null until the run succeeded")


class RunFields(BaseModel):
    """What every answer about a run carries (`RunRead` adds the result, `RunSummary` its summary)."""

    id: int
    robot_id: int
    campaign_id: int
    validation_campaign_id: int | None
    split: SplitSpec | None
    scheme: str
    controller: str = Field(description="the controller profile of the robot version when the run was created")
    scheme_label: str = Field(description="the scheme as that profile labels it (\"T-10\", \"re-identified (24)\")")
    options: dict[str, Any]
    status: JobStatus | None
    job_id: int | None
    created_at: UtcDatetime
    finished_at: UtcDatetime | None
    validation_key: str | None = Field(description=VALIDATION_KEY)

    @staticmethod
    def fields_of(run: RunRow) -> dict[str, Any]:
        """The row's fields as the API shows them (status is its job's), but the validation key."""
        columns = {name: getattr(run, name) for name in RUN_COLUMNS}
        return RunFields.columns_of(columns, run.job.status if run.job is not None else None)

    @staticmethod
    def columns_of(columns: Mapping[Any, Any], status: JobStatus | None) -> dict[str, Any]:
        """The fields of a run's `RUN_COLUMNS` (as a SELECT of them returns them) and its job's
        status, as the API shows them, but the validation key."""
        fraction = columns["split_fraction"]
        split = None if fraction is None else SplitSpec(fraction=fraction, seed=columns["split_seed"] or 0)
        return {"id": columns["id"], "robot_id": columns["robot_id"], "campaign_id": columns["campaign_id"],
                "validation_campaign_id": columns["validation_campaign_id"], "split": split,
                "scheme": columns["scheme"], "controller": columns["controller"],
                "scheme_label": columns["scheme_label"], "options": dict(columns["options"] or {}),
                "status": status, "job_id": columns["job_id"], "created_at": columns["created_at"],
                "finished_at": columns["finished_at"]}


#: the columns of a run row that every answer about a run shows (`RunFields.columns_of`)
RUN_COLUMNS = ("id", "robot_id", "campaign_id", "validation_campaign_id", "split_fraction", "split_seed", "scheme",
               "controller", "scheme_label", "options", "job_id", "created_at", "finished_at")


class RunRead(RunFields):
    result: RunResultDict | None = Field(description="null until the job succeeded: robocal's run result "
                                                     "(`RunResult` in the OpenAPI document), mm / deg")

    @classmethod
    def from_row(cls, run: RunRow) -> RunRead:
        """The run as the API shows it: the result (as stored) only once its job succeeded."""
        fields = cls.fields_of(run)
        result = run.result if fields["status"] is JobStatus.SUCCEEDED else None
        return cls(**fields, validation_key=None if result is None else _summary(run).validation_key,
                   result=result)


class ValidationSummary(BaseModel):
    n_poses: int = Field(description="validation poses")
    before: StatsDict = Field(description="nominal model (mm)")
    registered: StatsDict | None = Field(description="nominal kinematics with base and tool fitted (mm)")
    after: StatsDict = Field(description="this scheme's model (mm)")


class FitSummary(BaseModel):
    rms_mm: float | None = Field(description="residual RMS on the identification poses")
    iterations: int
    converged: bool


class ResultSummary(BaseModel):
    """The figures of a run's result that a listing shows: the validation statistics and the
    fit, no per-pose array (its size does not grow with the number of poses)."""

    validation: ValidationSummary | None
    fit: FitSummary | None
    validation_key: str | None = Field(default=None, description=VALIDATION_KEY)
    parameters: list[ParameterRowDict] | None = Field(
        default=None, description="the result's parameter table (mm / deg, `unit`); only with "
                                  "`include_parameters=true`")

    @classmethod
    def of_result(cls, result: RunResultDict, validation_key: str | None) -> ResultSummary:
        """The summary of a stored result (`RunRead.result`'s form) and its validation key."""
        v, f = result["validation"], result["fit"]
        return cls(validation=None if v is None else ValidationSummary(
                       n_poses=v["n_poses"], before=v["before"], registered=v["registered"], after=v["after"]),
                   fit=FitSummary(rms_mm=f["rms_mm"], iterations=f["iterations"], converged=f["converged"]),
                   validation_key=validation_key, parameters=result["parameters"])


    @classmethod
    def of(cls, result: Result) -> ResultSummary:
        """The summary written with a result."""
        return cls.of_result(result.as_dict(), result.validation_key())

    @classmethod
    def of_stored(cls, summary: dict[str, Any] | None, result: dict[str, Any] | None) -> ResultSummary:
        """The summary of a run with a result: the stored one (written with the result), or for a
        row stored without one, made from the stored result."""
        if summary is not None:
            return cls.model_validate(summary)
        assert result is not None, "a run with neither a summary nor a result has no summary"
        return cls.of(Result.from_dict(result))  # type: ignore[arg-type]  # a stored RunResultDict


def _summary(run: RunRow) -> ResultSummary:
    """The summary of a run with a result (`ResultSummary.of_stored`)."""
    return ResultSummary.of_stored(run.summary, run.result)


class RunSummary(RunFields):
    """A run in a listing: `RunRead`'s fields with `summary` in place of `result` (read the
    whole result with `GET /api/runs/{id}`)."""

    summary: ResultSummary | None = Field(description="null until the job succeeded")

    @classmethod
    def from_columns(cls, columns: Mapping[Any, Any], status: JobStatus | None, *, n_excluded: int,
                     summary: ResultSummary | None, include_parameters: bool = False) -> RunSummary:
        """The run as a listing shows it, from its `RUN_COLUMNS` and its job's status:
        `options.exclude_pose_ids` (already left out of `columns["options"]`, or dropped here)
        is shown as its count `n_excluded`, `options.n_excluded_poses`; `summary` (None unless
        the job succeeded) without its parameter table unless `include_parameters`."""
        fields = cls.columns_of(columns, status)
        fields["options"].pop("exclude_pose_ids", None)
        fields["options"]["n_excluded_poses"] = n_excluded
        if status is not JobStatus.SUCCEEDED:
            summary = None
        if summary is not None and not include_parameters:
            summary.parameters = None
        return cls(**fields, validation_key=None if summary is None else summary.validation_key, summary=summary)


class RunCreated(BaseModel):
    run: RunRead
    job: JobRead


class RunList(BaseModel):
    items: list[RunSummary]
    count: int


class ComparedRun(BaseModel):
    id: int
    scheme: str
    stats: StatsDict = Field(description="this run's model on the validation poses (mm)")


class RunComparison(BaseModel):
    """Schemes side by side on the same validation poses; `errors_mm` and every histogram
    carry `"before"` and one entry per run id (as a string); histogram edges are shared."""

    runs: list[ComparedRun]
    validation_key: str = Field(description="the runs' common validation key")
    before: StatsDict = Field(description="the nominal model on the validation poses (mm)")
    pose_ids: list[str]
    errors_mm: dict[str, list[list[float]]] = Field(description="per series, measured − predicted per pose (mm)")
    histograms: dict[str, dict[str, list[float] | list[int]]] = Field(
        description='"norm", "x", "y", "z": {"edges": mm, "before": counts, "<run id>": counts}')
