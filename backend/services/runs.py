"""Identification runs: create (validate, lock the robot, enqueue), execute (in a solver
process), read and compare. The exports of a finished run live in `exports`.

A run's result is computed by the library (`robocal.report`) and written once, keyed by
the run and its job: a re-run of the same job overwrites the same row.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from sqlalchemy import func, select, update
from sqlalchemy.orm import Session, defer, selectinload

from robocal.compensate import controller_table, d10
from robocal.geometry import wrap_angle
from robocal.identify import IdentificationResult, identify
from robocal.measure.sets import MeasurementSet
from robocal.metrics import common_histograms
from robocal.report import SCHEMES, identification_report, prediction_errors, run_scheme
from robocal.robot import Robot

from ..core.config import Settings
from ..core.db import utcnow
from ..errors import BadInput, Conflict, NotFound
from ..models import CampaignRow, JobRow, JobStatus, MeasurementRow, RobotRow, RunRow
from ..schemas.common import MAX_ID
from ..schemas.runs import ComparedRun, ResultSummary, RunComparison, RunCreate, SplitSpec
from ..worker import queue
from ..worker.tasks import JobContext
from .campaigns import load_measurements
from .robots import load_robot_model, lock_robot

HISTOGRAM_BINS = 20
MAX_COMPARED = 20  # runs on one comparison page
Callback = Callable[[float, str], bool]


# --- create -------------------------------------------------------------------------------
def create_run(session: Session, *, settings: Settings, body: RunCreate) -> tuple[RunRow, JobRow]:
    """Validate `body`, lock the robot version, store the run and its `identify` job (one commit)."""
    try:
        run, job = add_run(session, settings=settings, body=body)
        session.commit()
    except Exception:
        session.rollback()
        raise
    return run, job


def add_run(session: Session, *, settings: Settings, body: RunCreate) -> tuple[RunRow, JobRow]:
    """`create_run` without the commit (the caller owns the transaction, e.g. the demo seed)."""
    if session.get(RobotRow, body.robot_id) is None:
        raise NotFound(f"robot_id: no robot with id {body.robot_id}")
    robot = load_robot_model(session, body.robot_id)
    n = _campaign_poses(session, body.campaign_id, robot, "campaign_id")
    n_valid: int | None = None
    split: SplitSpec | None = None
    if body.validation_campaign_id is not None:
        if body.split is not None:
            raise BadInput("expected either validation_campaign_id or split, got both")
        if body.validation_campaign_id == body.campaign_id:
            raise BadInput(f"validation_campaign_id: expected a campaign other than the identification "
                           f"campaign {body.campaign_id}, got the same one (use split instead)")
        n_valid = _campaign_poses(session, body.validation_campaign_id, robot, "validation_campaign_id")
    else:
        split = body.split or SplitSpec()
        n_first = int(round(split.fraction * n))   # as MeasurementSet.split counts
        if not 1 <= n_first < n:
            raise BadInput(f"split.fraction: {split.fraction} of the {n} pose(s) of campaign {body.campaign_id} "
                           f"leaves one side empty; expected a fraction giving 1..{n - 1} identification poses")
    if body.scheme not in SCHEMES:
        raise BadInput(f"scheme: expected one of {', '.join(SCHEMES)}, got {body.scheme!r}")
    if body.scheme in ("d10", "t10") and not robot.compensable:
        raise BadInput(f"scheme: {body.scheme} needs controller-compensable parameters, "
                       f"robot {body.robot_id} ({robot.name}) declares none")
    _check_parameters(robot, body)
    lock_robot(session, body.robot_id)
    run = RunRow(robot_id=body.robot_id, campaign_id=body.campaign_id,
                 validation_campaign_id=body.validation_campaign_id,
                 split_fraction=None if split is None else split.fraction,
                 split_seed=None if split is None else split.seed, scheme=body.scheme,
                 options=body.options.model_dump(), created_at=utcnow())
    session.add(run)
    session.flush()
    # the poses present now: later uploads to an open campaign do not change this run
    payload = {"run_id": run.id, "poses": n, "validation_poses": n_valid}
    job = queue.enqueue(session, kind="identify", payload=payload, max_attempts=settings.max_attempts)
    run.job = job
    session.flush()
    return run, job


def _campaign_poses(session: Session, campaign_id: int, robot: Robot, field: str) -> int:
    """Number of poses of an existing campaign whose joint count matches the robot's."""
    campaign = session.get(CampaignRow, campaign_id)
    if campaign is None:
        raise NotFound(f"{field}: no campaign with id {campaign_id}")
    where = MeasurementRow.campaign_id == campaign_id
    n = int(session.scalar(select(func.count()).select_from(MeasurementRow).where(where)) or 0)
    if n == 0:
        raise BadInput(f"{field}: campaign {campaign_id} ({campaign.name!r}) has no poses; expected at least 1")
    q = session.scalar(select(MeasurementRow.q).where(where).order_by(MeasurementRow.seq).limit(1))
    if len(q) != robot.n_joints:
        raise BadInput(f"{field}: campaign {campaign_id} has {len(q)} joint values per pose, "
                       f"robot {robot.name} has {robot.n_joints} joints")
    return n


def _check_parameters(robot: Robot, body: RunCreate) -> None:
    names = body.options.parameters
    if names is None:
        return
    if body.scheme == "t10":
        raise BadInput("options.parameters: t10 identifies the compensable parameters and the frames; "
                       "expected null")
    unknown = [n for n in names if n not in robot.param_names]
    if not names or unknown or len(set(names)) != len(names):
        raise BadInput(f"options.parameters: expected distinct names of {robot.name}'s parameters "
                       f"({', '.join(robot.param_names)}), got {names}")


# --- execute (solver process) ---------------------------------------------------------------
def execute_run(ctx: JobContext) -> None:
    """Job body of kind `identify`: solve, validate, store the result on the run row."""
    run_id = int(ctx.payload["run_id"])
    ctx.progress(0.0, "loading the robot and the measurements")
    with ctx.session_factory() as session:
        run = session.get(RunRow, run_id)
        if run is None:
            raise NotFound(f"run {run_id} does not exist")
        if run.job_id != ctx.job_id:
            raise Conflict(f"run {run_id} belongs to job {run.job_id}, not to job {ctx.job_id}")
        nominal = load_robot_model(session, run.robot_id)
        data = _first(load_measurements(session, run.campaign_id), ctx.payload.get("poses"))
        valid = (_first(load_measurements(session, run.validation_campaign_id), ctx.payload.get("validation_poses"))
                 if run.validation_campaign_id else None)
        scheme, options = run.scheme, dict(run.options or {})
        split = (run.split_fraction, run.split_seed or 0)
    ident, valid = (data, valid) if valid is not None else data.split(*split)
    result = build_result(nominal, ident, valid, scheme, options, ctx.should_continue)
    ctx.progress(0.99, "storing the result")
    # keyed by run and job, and only while this attempt owns the job (running, under its lease):
    # a re-run overwrites the same row; an attempt whose job was recovered, re-claimed or
    # cancelled meanwhile stores nothing
    with ctx.session_factory() as session:
        stored = session.execute(update(RunRow).where(RunRow.id == run_id, RunRow.job_id == ctx.job_id,
                                                      ctx.owns_job())
                                 .values(result=result, summary=ResultSummary.of_result(result).model_dump(),
                                         finished_at=utcnow())).rowcount
        session.commit()
    if not stored:
        raise Conflict(f"job {ctx.job_id} is no longer running under this attempt (recovered or cancelled): "
                       f"result of run {run_id} not stored")


def _first(data: MeasurementSet, n: int | None) -> MeasurementSet:
    """The first `n` poses (upload order): those the campaign held when the run was created."""
    return data if n is None or data.n_poses <= n else data.subset(np.arange(n))


def solve(nominal: Robot, data: MeasurementSet, scheme: str, options: Mapping[str, Any],
          callback: Callback | None = None) -> tuple[Robot, IdentificationResult]:
    """The scheme's controller model and its identification (`robocal.report.run_scheme`);
    `options["parameters"]` replaces the scheme's parameter set."""
    kw = {"loss": options.get("loss") or "linear", "noise_mm": options.get("noise_mm"), "callback": callback}
    names = options.get("parameters")
    if names is None:
        return run_scheme(nominal, data, scheme, **kw)
    res = identify(nominal, data, parameters=list(names), **kw)
    return (d10(nominal, res) if scheme == "d10" else res.robot), res


def build_result(nominal: Robot, ident: MeasurementSet, valid: MeasurementSet, scheme: str,
                 options: Mapping[str, Any], callback: Callback | None = None) -> dict[str, Any]:
    """The run result of API.md: the library's report plus per-pose errors, histograms
    and the controller table. `callback(fraction, message)` False cancels the solve."""
    staged = None if callback is None else (lambda f, m: callback(0.02 + 0.88 * f, m))
    model, res = solve(nominal, ident, scheme, options, staged)
    if callback is not None:
        callback(0.92, "validating")
    rep = identification_report(nominal, scheme, model, res, valid, ident)
    is_angle = nominal.is_angle()
    params = []
    for row in rep["parameters"]:
        d = row["identified"] - row["nominal"]
        d = float(wrap_angle(d)) if is_angle[nominal.index(row["name"])] else d
        params.append({"name": row["name"], "nominal": row["nominal"], "identified": row["identified"],
                       "delta": d, "sigma": row["sigma"], "unit": row["unit"], "status": row["status"]})
    if not np.array_equal(calibrated_model(nominal, params).params, model.params):
        raise RuntimeError(f"scheme {scheme}: the parameter table does not describe the whole model")
    before, after = prediction_errors(nominal, valid), prediction_errors(model, valid)
    v = rep["validation"]
    validation = {"n_poses": v["n_poses"], "pose_ids": [str(i) for i in valid.ids], "before": v["before"],
                  "registered": v.get("registered"), "after": v["after"],
                  "errors_before_mm": before.tolist(), "errors_after_mm": after.tolist(),
                  "histograms": histograms({"before": before, "after": after})}
    result = {"scheme": scheme, "robot": rep["robot"], "parameters": params,
              "identifiability": rep["identifiability"],
              "identifiability_at_estimate": rep["identifiability_at_estimate"],
              "fit": rep["fit"], "validation": validation,
              "controller_table": controller_table(nominal, model)}
    return _strict_json(result)


def calibrated_model(nominal: Robot, parameters: Sequence[Mapping[str, Any]]) -> Robot:
    """The run's model: the nominal robot with the result's identified values."""
    return nominal.with_params({row["name"]: float(row["identified"]) for row in parameters})


def histograms(errors: Mapping[str, np.ndarray], bins: int = HISTOGRAM_BINS) -> dict[str, dict[str, list]]:
    """Histograms of (N, 3) error sets on shared edges: the norm, and each signed axis."""
    out: dict[str, dict[str, list]] = {}
    for key, axis in (("norm", None), ("x", 0), ("y", 1), ("z", 2)):
        values = {k: (np.linalg.norm(e, axis=1) if axis is None else e[:, axis]) for k, e in errors.items()}
        hist = common_histograms(values, bins, signed=axis is not None)
        out[key] = {"edges": next(iter(hist.values())).edges.tolist()}
        out[key].update({k: h.counts.tolist() for k, h in hist.items()})
    return out


def _strict_json(value: Any) -> Any:
    """Plain JSON with non-finite floats as null (responses are strict JSON)."""
    if isinstance(value, Mapping):
        return {str(k): _strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict_json(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


# --- read -----------------------------------------------------------------------------------
def list_runs(session: Session, *, robot_id: int | None = None, campaign_id: int | None = None) -> list[RunRow]:
    """Runs, oldest first, with their jobs. The result column is not read (its size grows with
    the validation poses): a listing shows `RunRow.summary`; `run.result` loads on access."""
    stmt = select(RunRow).options(selectinload(RunRow.job), defer(RunRow.result)).order_by(RunRow.id)
    if robot_id is not None:
        stmt = stmt.where(RunRow.robot_id == robot_id)
    if campaign_id is not None:
        stmt = stmt.where(RunRow.campaign_id == campaign_id)
    return list(session.scalars(stmt))


def get_run(session: Session, *, run_id: int) -> RunRow:
    run = session.get(RunRow, run_id, options=[selectinload(RunRow.job)])
    if run is None:
        raise NotFound(f"no run with id {run_id}")
    return run


def finished_run(session: Session, *, run_id: int) -> RunRow:
    """A run whose job succeeded (409 otherwise)."""
    run = get_run(session, run_id=run_id)
    status = run.job.status if run.job is not None else None
    if status is not JobStatus.SUCCEEDED or run.result is None:
        raise Conflict(f"run {run_id} has no result: expected a succeeded run, "
                       f"its job is {status.value if status else 'missing'}")
    return run


def parse_ids(ids: str | Sequence[int]) -> list[int]:
    """Run ids from `"1,2,3"` or a sequence (duplicates dropped, order kept)."""
    items = [t.strip() for t in ids.split(",") if t.strip()] if isinstance(ids, str) else list(ids)
    try:
        out = [int(t) for t in items]
    except (TypeError, ValueError):
        raise BadInput(f"ids: expected comma-separated run ids such as 1,2,3, got {ids!r}") from None
    if not out:
        raise BadInput("ids: expected at least one run id, got none")
    wrong = [i for i in out if not 1 <= i <= MAX_ID]
    if wrong:
        raise BadInput(f"ids: run ids are 1 … {MAX_ID}, got {wrong[0]}")
    out = list(dict.fromkeys(out))
    if len(out) > MAX_COMPARED:
        raise BadInput(f"ids: at most {MAX_COMPARED} runs side by side, got {len(out)}")
    return out


def compare_runs(session: Session, *, ids: str | Sequence[int]) -> RunComparison:
    """Succeeded runs side by side; they must share their validation poses (422 otherwise)."""
    runs = [finished_run(session, run_id=i) for i in parse_ids(ids)]
    first = runs[0]

    def source(r: RunRow) -> tuple:
        if r.validation_campaign_id is not None:
            return ("validation campaign", r.validation_campaign_id)
        return ("split of campaign", r.campaign_id, r.split_fraction, r.split_seed)

    ref_ids = first.result["validation"]["pose_ids"]
    ref_before = np.array(first.result["validation"]["errors_before_mm"])
    for r in runs[1:]:
        v = r.result["validation"]
        if source(r) != source(first) or v["pose_ids"] != ref_ids:
            raise BadInput(f"ids: runs {first.id} and {r.id} do not share the same validation poses "
                           f"(run {first.id}: {source(first)}, {len(ref_ids)} poses; "
                           f"run {r.id}: {source(r)}, {len(v['pose_ids'])} poses)")
        if not np.allclose(np.array(v["errors_before_mm"]), ref_before, rtol=0.0, atol=1e-9):
            raise BadInput(f"ids: runs {first.id} and {r.id} start from different nominal robots "
                           f"(robots {first.robot_id} and {r.robot_id}); expected one 'before'")
    errors = {"before": ref_before}
    errors.update({str(r.id): np.array(r.result["validation"]["errors_after_mm"]) for r in runs})
    return RunComparison(
        runs=[ComparedRun(id=r.id, scheme=r.scheme, stats=r.result["validation"]["after"]) for r in runs],
        before=first.result["validation"]["before"], pose_ids=ref_ids,
        errors_mm={k: e.tolist() for k, e in errors.items()}, histograms=histograms(errors))
