"""Identification runs: create (validate, lock the robot, enqueue), execute (in a solver
process), read and compare. The exports of a finished run live in `exports`.

A run's result is built by the library (`robocal.report.run_result`) and stored as it
serialises it (`RunResult.as_dict()`), written once, keyed by the run and its job: a re-run
of the same job overwrites the same row. Readers take it back with `stored_result`.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import numpy as np
from sqlalchemy import JSON, ColumnElement, Select, Text, bindparam, case, cast, func, literal, null, select
from sqlalchemy.dialects.postgresql import JSONB
from sqlalchemy.orm import Session, selectinload

from robocal.measure.sets import MeasurementSet
from robocal.metrics import error_histograms
from robocal.report import RunResult, exclude_poses
from robocal.report import run_result as build_run_result
from robocal.robot import Robot
from robocal.schemes import SCHEME_NAMES
from robocal.schemes import scheme as scheme_of

from ..core.config import Settings
from ..core.db import table_of, utcnow
from ..errors import BadInput, Conflict, NotFound
from ..models import CampaignRow, JobRow, JobStatus, MeasurementRow, RobotRow, RunRow
from ..schemas.common import MAX_ID
from ..schemas.runs import (
    MAX_EXCLUDED,
    RUN_COLUMNS,
    ComparedRun,
    ResultSummary,
    RunComparison,
    RunCreate,
    RunOptions,
    RunResolve,
    RunSummary,
    SplitSpec,
)
from ..worker import queue
from ..worker.tasks import JobContext
from .campaigns import load_measurements
from .profiles import run_labels
from .robots import load_robot_model, lock_robot

MAX_COMPARED = 20  # runs on one comparison page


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


def add_run(session: Session, *, settings: Settings, body: RunCreate,
            poses: tuple[int | None, int | None] = (None, None)) -> tuple[RunRow, JobRow]:
    """`create_run` without the commit (the caller owns the transaction, e.g. the demo seed);
    `poses`: at most this many poses (upload order) of the identification and validation
    campaigns (None: all they hold now)."""
    if session.get(RobotRow, body.robot_id) is None:
        raise NotFound(f"robot_id: no robot with id {body.robot_id}")
    robot = load_robot_model(session, body.robot_id)
    n = _at_most(_campaign_poses(session, body.campaign_id, robot, "campaign_id"), poses[0])
    n_valid: int | None = None
    split: SplitSpec | None = None
    if body.validation_campaign_id is not None:
        if body.split is not None:
            raise BadInput("expected either validation_campaign_id or split, got both")
        if body.validation_campaign_id == body.campaign_id:
            raise BadInput(f"validation_campaign_id: expected a campaign other than the identification "
                           f"campaign {body.campaign_id}, got the same one (use split instead)")
        n_valid = _at_most(_campaign_poses(session, body.validation_campaign_id, robot, "validation_campaign_id"),
                           poses[1])
        _check_same_robot(session, body.robot_id, body.validation_campaign_id, "validation_campaign_id")
    else:
        split = body.split or SplitSpec()
        n_first = round(split.fraction * n)   # as MeasurementSet.split counts
        if not 1 <= n_first < n:
            raise BadInput(f"split.fraction: {split.fraction} of the {n} pose(s) of campaign {body.campaign_id} "
                           f"leaves one side empty; expected a fraction giving 1..{n - 1} identification poses")
    if body.scheme not in SCHEME_NAMES:
        raise BadInput(f"scheme: expected one of {', '.join(SCHEME_NAMES)}, got {body.scheme!r}")
    if scheme_of(body.scheme).needs_compensable and not robot.compensable:
        raise BadInput(f"scheme: {body.scheme} needs controller-compensable parameters, "
                       f"robot {body.robot_id} ({robot.name}) declares none")
    _check_parameters(robot, body)
    _check_exclusions(session, body, n, n_valid, split)
    parent = body.options.parent_run_id
    if parent is not None and session.get(RunRow, parent) is None:
        raise NotFound(f"options.parent_run_id: no run with id {parent}")
    controller, scheme_label = run_labels(robot, body.scheme)
    lock_robot(session, body.robot_id)
    run = RunRow(robot_id=body.robot_id, campaign_id=body.campaign_id,
                 validation_campaign_id=body.validation_campaign_id,
                 split_fraction=None if split is None else split.fraction,
                 split_seed=None if split is None else split.seed, scheme=body.scheme,
                 controller=controller, scheme_label=scheme_label,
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
    q = session.execute(select(MeasurementRow.q).where(where).order_by(MeasurementRow.seq).limit(1)).scalar_one()
    if len(q) != robot.n_joints:
        raise BadInput(f"{field}: campaign {campaign_id} has {len(q)} joint values per pose, "
                       f"robot {robot.name} has {robot.n_joints} joints")
    return n


def _at_most(n: int, limit: int | None) -> int:
    return n if limit is None else min(n, limit)


def _pose_ids(session: Session, campaign_id: int, n: int) -> list[str]:
    """Pose ids of the first `n` poses (upload order) of a campaign."""
    return list(session.scalars(select(MeasurementRow.pose_id).where(MeasurementRow.campaign_id == campaign_id)
                                .order_by(MeasurementRow.seq).limit(n)))


def _check_exclusions(session: Session, body: RunCreate, n: int, n_valid: int | None,
                      split: SplitSpec | None) -> None:
    """The excluded ids name poses the run will hold, and leave poses on both sides: the
    library's own check (`robocal.report.exclude_poses`) on the sides the job will draw —
    the validation campaign's first `n_valid` poses, or the split of the first `n`."""
    exclude = body.options.exclude_pose_ids
    if not exclude:
        return

    def ids_only(ids: list[str]) -> MeasurementSet:   # the poses' ids; no measurement is needed to check them
        return MeasurementSet(q=np.zeros((len(ids), 1)), position=np.zeros((len(ids), 3)), ids=ids)

    ident = ids_only(_pose_ids(session, body.campaign_id, n))
    if body.validation_campaign_id is not None:
        assert n_valid is not None
        valid = ids_only(_pose_ids(session, body.validation_campaign_id, n_valid))
    else:
        assert split is not None, "add_run sets a split without a validation campaign"
        ident, valid = ident.split(split.fraction, split.seed)
    try:
        exclude_poses(ident, valid, exclude)
    except ValueError as exc:
        raise BadInput(f"options.exclude_pose_ids: {str(exc).removeprefix('exclude: ')}") from None


def _check_same_robot(session: Session, robot_id: int, campaign_id: int, field: str) -> None:
    """Refuse a campaign measured on another robot: its robot must be a version of the run's
    robot's lineage (the versions of one lineage are the same physical robot)."""
    run_robot = session.get(RobotRow, robot_id)
    campaign = session.get(CampaignRow, campaign_id)
    assert run_robot is not None and campaign is not None, "checked by add_run / _campaign_poses"
    measured = session.get(RobotRow, campaign.robot_id)
    assert measured is not None, f"campaign {campaign_id} names robot {campaign.robot_id}, which does not exist"
    if (measured.lineage_id or measured.id) != (run_robot.lineage_id or run_robot.id):
        raise BadInput(f"{field}: campaign {campaign_id} ({campaign.name!r}) was measured on robot "
                       f"#{measured.id} {measured.name} v{measured.version}, not on the run's robot "
                       f"#{run_robot.id} {run_robot.name} v{run_robot.version}; expected a campaign of "
                       f"{run_robot.name} (any version of robot #{run_robot.lineage_id or run_robot.id})")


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


def resolve_run(session: Session, *, settings: Settings, run_id: int, body: RunResolve) -> tuple[RunRow, JobRow]:
    """A new run re-solving a finished one: the same robot version, campaigns (the poses the
    parent held), split, scheme and options, plus `body`'s exclusions (after the parent's own)
    and `options.parent_run_id`; one commit.

    Raises:
        NotFound: no such run. Conflict: the run has no result. BadInput: unknown pose ids, no
            pose left on a side, too many exclusions.
    """
    parent = finished_run(session, run_id=run_id)
    options = dict(parent.options or {})
    merged = list(dict.fromkeys([*(options.get("exclude_pose_ids") or ()), *body.exclude_pose_ids]))
    if len(merged) > MAX_EXCLUDED:
        raise BadInput(f"exclude_pose_ids: with run {run_id}'s own, expected at most {MAX_EXCLUDED} pose ids, "
                       f"got {len(merged)}")
    options.update(exclude_pose_ids=merged or None, parent_run_id=run_id,
                   loss=body.loss or options.get("loss") or "linear")
    split = (SplitSpec(fraction=parent.split_fraction, seed=parent.split_seed or 0)
             if parent.split_fraction is not None else None)
    create = RunCreate(robot_id=parent.robot_id, campaign_id=parent.campaign_id,
                       validation_campaign_id=parent.validation_campaign_id, split=split, scheme=parent.scheme,
                       options=RunOptions.model_validate(options))
    payload = parent.job.payload if parent.job is not None else {}
    try:
        run, job = add_run(session, settings=settings, body=create,
                           poses=(payload.get("poses"), payload.get("validation_poses")))
        session.commit()
    except Exception:
        session.rollback()
        raise
    return run, job


# --- execute (solver process) ---------------------------------------------------------------
def execute_run(ctx: JobContext) -> None:
    """Job body of kind `identify`: solve, validate, store the result on the run row."""
    run_id = int(ctx.payload["run_id"])
    ctx.progress(0.0, "loading the robot and the measurements")
    with ctx.session_factory() as session:
        run = ctx.result_row(session, RunRow, run_id, "run")
        nominal = load_robot_model(session, run.robot_id)
        data = _first(load_measurements(session, run.campaign_id), ctx.payload.get("poses"))
        valid = (_first(load_measurements(session, run.validation_campaign_id), ctx.payload.get("validation_poses"))
                 if run.validation_campaign_id else None)
        scheme, options = run.scheme, dict(run.options or {})
        fraction, seed = run.split_fraction, run.split_seed or 0
    if valid is not None:
        ident = data
    else:
        assert fraction is not None, f"run {run_id} has neither a validation campaign nor a split (see add_run)"
        ident, valid = data.split(fraction, seed)
    # a split is drawn on the whole campaign first: a run that excludes poses validates on
    # the validation poses of the same run without them
    result = build_run_result(nominal, ident, valid, scheme, parameters=options.get("parameters"),
                              loss=options.get("loss") or "linear", noise_mm=options.get("noise_mm"),
                              exclude=options.get("exclude_pose_ids") or (), callback=ctx.should_continue)
    ctx.progress(0.99, "storing the result")
    ctx.complete(RunRow, run_id, f"result of run {run_id}", result=result.as_dict(),
                     summary=ResultSummary.of(result).model_dump(), finished_at=utcnow())


def _first(data: MeasurementSet, n: int | None) -> MeasurementSet:
    """The first `n` poses (upload order): those the campaign held when the run was created."""
    return data if n is None or data.n_poses <= n else data.subset(np.arange(n))


# --- read -----------------------------------------------------------------------------------
@functools.cache
def _listing(dialect: str, include_parameters: bool, by_robot: bool, by_campaign: bool) -> Select[Any]:
    """The SELECT of a run listing (built once per variant; the filters are bound parameters
    `robot_id` / `campaign_id`): the columns it shows and the job's status. On SQLite and
    PostgreSQL the database drops the excluded pose ids from the options (and counts them) and,
    without `include_parameters`, the parameter table from the summary."""
    runs, jobs = table_of(RunRow), table_of(JobRow)
    shown = [runs.c[name] for name in RUN_COLUMNS if name != "options"]
    options: ColumnElement[Any]
    n_excluded: ColumnElement[Any]
    summary: ColumnElement[Any]
    if dialect == "sqlite":
        options = func.json_remove(runs.c.options, "$.exclude_pose_ids", type_=JSON).label("options")
        n_excluded = func.coalesce(func.json_array_length(runs.c.options, "$.exclude_pose_ids"), 0)
        summary = runs.c.summary if include_parameters else func.json_remove(runs.c.summary, "$.parameters", type_=JSON)
    elif dialect == "postgresql":
        def without(column: ColumnElement[Any], key: str) -> ColumnElement[Any]:
            # jsonb's `-` drops a key of an object (a JSON null stays as it is); read back as JSON,
            # the column's own type
            value = cast(column, JSONB)
            return cast(case((func.jsonb_typeof(value) == "object", value.op("-")(literal(key, Text))),
                             else_=value), JSON)

        options = without(runs.c.options, "exclude_pose_ids").label("options")
        ids = runs.c.options["exclude_pose_ids"]   # absent, JSON null, or the array
        n_excluded = case((func.json_typeof(ids) == "array", func.json_array_length(ids)), else_=0)
        summary = runs.c.summary if include_parameters else without(runs.c.summary, "parameters")
    else:
        options, n_excluded, summary = runs.c.options, null(), runs.c.summary
    stmt = (select(*shown, options, n_excluded.label("n_excluded"), summary.label("summary"), jobs.c.status)
            .select_from(runs.outerjoin(jobs, jobs.c.id == runs.c.job_id)).order_by(runs.c.id))
    if by_robot:
        stmt = stmt.where(runs.c.robot_id == bindparam("robot_id"))
    if by_campaign:
        stmt = stmt.where(runs.c.campaign_id == bindparam("campaign_id"))
    return stmt


def list_runs(session: Session, *, robot_id: int | None = None, campaign_id: int | None = None,
              include_parameters: bool = False) -> list[RunSummary]:
    """Runs, oldest first, as a listing shows them: one SELECT of the columns it shows and of
    its job's status (`_listing`); the result column is not read (its size grows with the
    validation poses), nor, on SQLite and PostgreSQL, the excluded pose ids or, without
    `include_parameters`, the summary's parameter table (on other databases both are dropped here). A succeeded run
    stored without a summary (by an earlier version) is summarised from its result, read for
    it alone."""
    conn = session.connection()
    stmt = _listing(conn.dialect.name, include_parameters, robot_id is not None, campaign_id is not None)
    rows = conn.execute(stmt, {"robot_id": robot_id, "campaign_id": campaign_id}).all()
    unsummarised = [r.id for r in rows if r.status is JobStatus.SUCCEEDED and r.summary is None]
    results: dict[int, Any] = (dict(session.execute(select(RunRow.id, RunRow.result)
                                                    .where(RunRow.id.in_(unsummarised))).all())
                               if unsummarised else {})
    items = []
    for r in rows:
        stored = r.summary is not None or results.get(r.id) is not None
        excluded = r.n_excluded if r.n_excluded is not None else len((r.options or {}).get("exclude_pose_ids") or ())
        items.append(RunSummary.from_columns(
            r._mapping, r.status, n_excluded=excluded, include_parameters=include_parameters,
            summary=ResultSummary.of_stored(r.summary, results.get(r.id)) if stored else None))
    return items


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


def stored_result(run: RunRow) -> RunResult:
    """The result of a finished run, as robocal reads its stored form back."""
    if run.result is None:
        raise Conflict(f"run {run.id} has no result")
    try:
        return RunResult.from_dict(run.result)  # type: ignore[arg-type]  # written by RunResult.as_dict()
    except ValueError as exc:  # written by this version or migrated: a stored result that is not one is a bug
        raise RuntimeError(f"run {run.id}: the stored result is not readable: {exc}") from exc


def finished_result(session: Session, *, run_id: int) -> tuple[RunRow, RunResult]:
    """A succeeded run and its result (NotFound, Conflict)."""
    run = finished_run(session, run_id=run_id)
    return run, stored_result(run)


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
    """Succeeded runs side by side; they must share their validation key — the same poses with
    the same nominal predictions (`robocal.report.Validation.key`) — 422 otherwise."""
    pairs = [finished_result(session, run_id=i) for i in parse_ids(ids)]
    first, validations = pairs[0][0], []
    for run, result in pairs:
        if result.validation is None:
            raise BadInput(f"ids: run {run.id} has no validation poses")
        validations.append(result.validation)
    v0 = validations[0]
    for (run, _), v in zip(pairs[1:], validations[1:], strict=True):
        if v.key() == v0.key():
            continue
        if v.pose_ids != v0.pose_ids:
            raise BadInput(f"ids: runs {first.id} and {run.id} do not share the same validation poses "
                           f"(run {first.id}: {_source(first)}, {v0.n_poses} poses; "
                           f"run {run.id}: {_source(run)}, {v.n_poses} poses)")
        raise BadInput(f"ids: runs {first.id} and {run.id} start from different nominal robots "
                       f"(robots {first.robot_id} and {run.robot_id}); expected one 'before'")
    errors = {"before": np.array(v0.errors_before_mm)}
    errors.update({str(run.id): np.array(v.errors_after_mm) for (run, _), v in zip(pairs, validations, strict=True)})
    before = v0.before.as_dict()
    return RunComparison(
        runs=[ComparedRun(id=run.id, scheme=run.scheme, stats=v.after.as_dict())
              for (run, _), v in zip(pairs, validations, strict=True)],
        validation_key=v0.key(), before=before, pose_ids=list(v0.pose_ids),
        errors_mm={k: e.tolist() for k, e in errors.items()},
        histograms={k: h.as_dict() for k, h in error_histograms(errors).items()})


def _source(run: RunRow) -> str:
    if run.validation_campaign_id is not None:
        return f"validation campaign {run.validation_campaign_id}"
    return f"split {run.split_fraction} (seed {run.split_seed or 0}) of campaign {run.campaign_id}"
