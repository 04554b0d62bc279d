"""Request/response schemas of identification runs (see `backend/API.md`, "Runs").

Numbers inside `RunRead.result` are in mm and rad unless a row says otherwise (`unit`);
the controller table is in mm / deg, as a controller screen shows it.
"""

from __future__ import annotations

from typing import Any, Literal, Mapping, get_args

from pydantic import BaseModel, Field

from robocal.report import SCHEMES

from ..models import JobStatus, RunRow
from .common import MAX_ID, REQUEST_CONFIG, RowId
from .jobs import JobRead, UtcDatetime


SchemeName = Literal["frames", "full", "d10", "t10", "target"]
assert set(get_args(SchemeName)) == set(SCHEMES), "the API's scheme names are robocal.report.SCHEMES"


class SplitSpec(BaseModel):
    """Seeded random split of the identification campaign: `fraction` identifies, the rest validates."""

    model_config = REQUEST_CONFIG

    fraction: float = Field(default=0.8, gt=0.0, lt=1.0)
    seed: int = Field(default=0, ge=0, le=MAX_ID)


class RunOptions(BaseModel):
    """Solver options. `parameters`: explicit names to identify instead of the scheme's set
    (not with t10, whose set is fixed); `noise_mm`: residual σ for the identifiability test."""

    model_config = REQUEST_CONFIG

    loss: Literal["linear", "soft_l1", "huber", "cauchy"] = "linear"
    noise_mm: float | None = Field(default=None, gt=0.0)
    parameters: list[str] | None = None


class RunCreate(BaseModel):
    model_config = REQUEST_CONFIG

    robot_id: RowId
    campaign_id: RowId
    validation_campaign_id: RowId | None = None
    split: SplitSpec | None = None
    scheme: SchemeName = Field(description="which model the controller gets (see API.md, Runs)")
    options: RunOptions = Field(default_factory=RunOptions)


class RunRead(BaseModel):
    id: int
    robot_id: int
    campaign_id: int
    validation_campaign_id: int | None
    split: SplitSpec | None
    scheme: str
    options: dict[str, Any]
    status: JobStatus | None
    job_id: int | None
    created_at: UtcDatetime
    finished_at: UtcDatetime | None
    result: dict[str, Any] | None

    @classmethod
    def from_row(cls, run: RunRow) -> "RunRead":
        """The run as the API shows it: status is its job's, the result only once succeeded."""
        status = run.job.status if run.job is not None else None
        split = (SplitSpec(fraction=run.split_fraction, seed=run.split_seed or 0)
                 if run.split_fraction is not None else None)
        return cls(id=run.id, robot_id=run.robot_id, campaign_id=run.campaign_id,
                   validation_campaign_id=run.validation_campaign_id, split=split, scheme=run.scheme,
                   options=dict(run.options or {}), status=status, job_id=run.job_id,
                   created_at=run.created_at, finished_at=run.finished_at,
                   result=run.result if status is JobStatus.SUCCEEDED else None)


Stats = dict[str, float | None]


class ValidationSummary(BaseModel):
    n_poses: int = Field(description="validation poses")
    before: Stats = Field(description="nominal model (mm)")
    registered: Stats | None = Field(description="nominal kinematics with base and tool fitted (mm)")
    after: Stats = Field(description="this scheme's model (mm)")


class FitSummary(BaseModel):
    rms_mm: float | None = Field(description="residual RMS on the identification poses")
    iterations: int
    converged: bool


class ResultSummary(BaseModel):
    """The figures of a run's result that a listing shows: the validation statistics and the
    fit, no per-pose array (its size does not grow with the number of poses)."""

    validation: ValidationSummary | None
    fit: FitSummary | None
    parameters: list[dict[str, Any]] | None = Field(
        default=None, description="the result's parameter table; only with `include_parameters=true`")

    @classmethod
    def of_result(cls, result: Mapping[str, Any]) -> "ResultSummary":
        """The summary of a result of `RunRead.result`'s form."""
        v, f = result.get("validation"), result.get("fit")
        return cls(validation=None if v is None else ValidationSummary(
                       n_poses=v["n_poses"], before=v["before"], registered=v.get("registered"), after=v["after"]),
                   fit=None if f is None else FitSummary(rms_mm=f["rms_mm"], iterations=f["iterations"],
                                                         converged=f["converged"]),
                   parameters=result.get("parameters"))


class RunSummary(BaseModel):
    """A run in a listing: the fields of `RunRead` with `summary` in place of `result`
    (read the whole result with `GET /api/runs/{id}`)."""

    id: int
    robot_id: int
    campaign_id: int
    validation_campaign_id: int | None
    split: SplitSpec | None
    scheme: str
    options: dict[str, Any]
    status: JobStatus | None
    job_id: int | None
    created_at: UtcDatetime
    finished_at: UtcDatetime | None
    summary: ResultSummary | None = Field(description="null until the job succeeded")

    @classmethod
    def from_row(cls, run: RunRow, *, include_parameters: bool = False) -> "RunSummary":
        """The run as a listing shows it, from its stored summary (a run stored without one,
        by an earlier version, is summarised from its result)."""
        status = run.job.status if run.job is not None else None
        split = (SplitSpec(fraction=run.split_fraction, seed=run.split_seed or 0)
                 if run.split_fraction is not None else None)
        summary = None
        if status is JobStatus.SUCCEEDED:
            if run.summary is not None:
                summary = ResultSummary.model_validate(run.summary)
            elif run.result is not None:
                summary = ResultSummary.of_result(run.result)
        if summary is not None and not include_parameters:
            summary.parameters = None
        return cls(id=run.id, robot_id=run.robot_id, campaign_id=run.campaign_id,
                   validation_campaign_id=run.validation_campaign_id, split=split, scheme=run.scheme,
                   options=dict(run.options or {}), status=status, job_id=run.job_id,
                   created_at=run.created_at, finished_at=run.finished_at, summary=summary)


class RunCreated(BaseModel):
    run: RunRead
    job: JobRead


class RunList(BaseModel):
    items: list[RunSummary]
    count: int


class ComparedRun(BaseModel):
    id: int
    scheme: str
    stats: dict[str, float | None]


class RunComparison(BaseModel):
    """Schemes side by side on the same validation poses; `errors_mm` and every histogram
    carry `"before"` and one entry per run id (as a string); histogram edges are shared."""

    runs: list[ComparedRun]
    before: dict[str, float | None]
    pose_ids: list[str]
    errors_mm: dict[str, list[list[float]]]
    histograms: dict[str, dict[str, list[float] | list[int]]]
