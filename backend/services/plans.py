"""Measurement plans: create (validate, enqueue a `plan` job), execute (in a solver process),
read, and the downloads of a finished plan (the poses as CSV, robot programs).

The poses and their expected σ are computed by the library (`robocal.plan`); the service
turns the request (mm / deg) into its arguments (mm / rad) and the answer back, and stores
the result once, keyed by the plan and its job, while the attempt owns the job.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from robocal.controllers import profile_of
from robocal.controllers.programs import plan_csv, program_names, write_program
from robocal.identify import ProgressCallback
from robocal.plan import Box, expected_sigma, plan_poses, sigma_curve
from robocal.robot import Robot
from robocal.typing import FloatArray
from robocal.units import edge_unit, from_edge, to_edge

from ..core.config import Settings
from ..core.db import utcnow
from ..errors import BadInput, Conflict, NotFound
from ..models import JobRow, JobStatus, PlanRow, RobotRow
from ..schemas.plans import BoxMm, PlanCreate, PlanRead
from ..worker import queue
from ..worker.tasks import JobContext
from .robots import load_robot_model

CSV = "csv"
URSCRIPT = "urscript"
#: download name -> (file extension, media type)
FILE_TYPES: dict[str, tuple[str, str]] = {CSV: ("csv", "text/csv"), URSCRIPT: ("script", "text/plain"),
                                          "kawasaki-as": ("as", "text/plain")}
CURVE_POINTS = 12          # values of n on the σ-vs-poses curve
PLANNING_SHARE = 0.9       # of the job's progress bar: the rest is σ and the curve


# --- request -> library arguments -----------------------------------------------------------
def planning_robot(robot: Robot, body: PlanCreate) -> Robot:
    """The robot as planned: with the request's tool (mm / deg) when it gives one."""
    if body.tool is None:
        return robot
    return robot.with_frames(tool={k: from_edge(v, "deg" if k.startswith("r") else "mm")
                                   for k, v in body.tool.model_dump().items()})


def joint_range(robot: Robot, body: PlanCreate) -> FloatArray | None:
    """The request's joint range `(n_joints, 2)` in rad / mm, inside the robot's limits, or None.

    Raises:
        BadInput: wrong number of joints, lower ≥ upper, or a range outside the limits
            (the message names `joint_range_deg[i]`).
    """
    if body.joint_range_deg is None:
        return None
    if len(body.joint_range_deg) != robot.n_joints:
        raise BadInput(f"joint_range_deg: expected one [lower, upper] per joint of {robot.name} "
                       f"({robot.n_joints}), got {len(body.joint_range_deg)}")
    units = [edge_unit(u) for u in robot.joint_units]
    limits = robot.joint_limits
    out = np.empty((robot.n_joints, 2))
    for i, ((lo, hi), unit) in enumerate(zip(body.joint_range_deg, units, strict=True)):
        lim_lo, lim_hi = (to_edge(float(v), robot.joint_units[i]) for v in limits[i])
        if not lo < hi:
            raise BadInput(f"joint_range_deg[{i}]: expected lower < upper ({unit}), got [{lo}, {hi}]")
        tol = 1e-9 * max(1.0, abs(lim_lo), abs(lim_hi))
        if lo < lim_lo - tol or hi > lim_hi + tol:
            raise BadInput(f"joint_range_deg[{i}]: expected a range within joint {i + 1}'s limits "
                           f"[{lim_lo:g}, {lim_hi:g}] {unit}, got [{lo:g}, {hi:g}]")
        out[i] = [from_edge(lo, unit), from_edge(hi, unit)]
    return out


def _box(box: BoxMm | None, field: str) -> Box | None:
    if box is None:
        return None
    try:
        return Box.from_bounds(np.array(box.lo, dtype=float), np.array(box.hi, dtype=float))
    except ValueError as exc:
        raise BadInput(f"{field}: {exc}") from None


def plan_arguments(robot: Robot, body: PlanCreate) -> dict[str, Any]:
    """Keyword arguments of `robocal.plan.plan_poses` for `body` (all but robot and n_poses).

    Raises:
        BadInput: a joint range, box or parameter name the robot cannot take (names the field).
    """
    if body.n_poses > body.n_candidates:
        raise BadInput(f"n_poses: expected at most n_candidates ({body.n_candidates}) poses, got {body.n_poses}")
    parameters: str | tuple[str, ...] = body.parameters if isinstance(body.parameters, str) else tuple(body.parameters)
    if not isinstance(parameters, str):
        unknown = [n for n in parameters if n not in robot.param_names]
        if unknown or len(set(parameters)) != len(parameters):
            raise BadInput(f"parameters: expected distinct names of {robot.name}'s parameters "
                           f"({', '.join(robot.param_names)}), got {list(parameters)}")
    keep_out = tuple(b for i, box in enumerate(body.keep_out) if (b := _box(box, f"keep_out[{i}]")) is not None)
    return {"parameters": parameters, "n_candidates": body.n_candidates, "seed": body.seed,
            "orientation": body.orientation, "method": body.method, "criterion": body.criterion,
            "joint_range": joint_range(robot, body), "workspace": _box(body.workspace, "workspace"),
            "keep_out": keep_out}


def noise_rad(body: PlanCreate) -> float | None:
    return None if body.noise_deg is None else from_edge(body.noise_deg, "deg")


def curve_values(n_min: int, n_poses: int, points: int = CURVE_POINTS) -> list[int]:
    """About `points` pose counts from `n_min` to `n_poses`, evenly spaced on a log axis."""
    lo = max(1, min(n_min, n_poses))
    return sorted({round(float(v)) for v in np.geomspace(lo, n_poses, points)} | {n_poses})


# --- create -----------------------------------------------------------------------------------
def create_plan(session: Session, *, settings: Settings, robot_id: int, body: PlanCreate) -> tuple[PlanRow, JobRow]:
    """Validate `body` against robot version `robot_id`, store the plan and its `plan` job (one commit).

    Raises:
        NotFound: unknown robot. BadInput: what the robot cannot take (names the field).
    """
    try:
        row, job = add_plan(session, settings=settings, robot_id=robot_id, body=body)
        session.commit()
    except Exception:
        session.rollback()
        raise
    return row, job


def add_plan(session: Session, *, settings: Settings, robot_id: int, body: PlanCreate) -> tuple[PlanRow, JobRow]:
    """`create_plan` without the commit (the caller owns the transaction, e.g. the demo seed)."""
    robot = planning_robot(load_robot_model(session, robot_id), body)
    plan_arguments(robot, body)
    row = PlanRow(robot_id=robot_id, request=body.model_dump(mode="json"), created_at=utcnow())
    session.add(row)
    session.flush()
    job = queue.enqueue(session, kind="plan", payload={"plan_id": row.id}, max_attempts=settings.max_attempts)
    row.job = job
    session.flush()
    return row, job


# --- execute (solver process) -----------------------------------------------------------------
def execute_plan(ctx: JobContext) -> None:
    """Job body of kind `plan`: choose the poses, their σ and the σ-vs-poses curve; store them."""
    plan_id = int(ctx.payload["plan_id"])
    ctx.progress(0.0, "loading the robot")
    with ctx.session_factory() as session:
        row = ctx.result_row(session, PlanRow, plan_id, "plan")
        body = PlanCreate.model_validate(row.request, strict=False)
        robot = planning_robot(load_robot_model(session, row.robot_id), body)
    result = plan_result(robot, body, callback=lambda f, m: ctx.should_continue(PLANNING_SHARE * f, m))
    ctx.progress(0.99, "storing the plan")
    ctx.complete(PlanRow, plan_id, f"plan {plan_id}", result=result, finished_at=utcnow())


def plan_result(robot: Robot, body: PlanCreate, callback: ProgressCallback | None = None) -> dict[str, Any]:
    """The stored result of planning `body` on `robot` (`schemas.plans.PlanResult` but `programs`).

    σ is that of the plan's identifiable parameters (`Plan.names`); null when the planned
    poses do not determine them (too few poses for the set).
    """
    arguments = plan_arguments(robot, body)
    plan = plan_poses(robot, body.n_poses, **arguments, callback=callback)
    names = list(plan.names)
    common: dict[str, Any] = {"parameters": arguments["parameters"], "orientation": body.orientation,
                              "noise_mm": body.noise_mm, "noise_rad": noise_rad(body), "identifiable": names}
    units = ["rad" if a else "mm" for a in robot.is_angle()[robot.indices(names)]]
    try:
        sigma: list[float | None] = to_edge(expected_sigma(robot, plan.q, **common).sigma, units).tolist()
    except ValueError:   # the poses do not determine the set: no σ to promise
        sigma = [None] * len(names)
    rows = 6 if body.orientation else 3
    n, curve = sigma_curve(robot, plan.q, n_values=curve_values(len(names) // rows + 1, len(plan.q)), **common)
    curve_edge = to_edge(curve, units)
    return {
        "q_deg": to_edge(plan.q, robot.joint_units).tolist(),
        "pose_ids": pose_ids(len(plan.q)),
        "indices": {k: _finite(v) for k, v in plan.indices.items()},
        "criterion": plan.criterion, "names": names, "redundant": list(plan.redundant),
        "sigma": dict(zip(names, sigma, strict=True)),
        "units": {nm: edge_unit(u) for nm, u in zip(names, units, strict=True)},
        "noise": {"mm": body.noise_mm, "deg": body.noise_deg},
        "sigma_curve": {"n": [int(k) for k in n],
                        "sigma": {nm: [_finite(v) for v in curve_edge[:, j]]
                                  for j, nm in enumerate(names)}},
        "n_candidates": int(plan.n_candidates), "exchanges": int(plan.exchanges),
    }


def _finite(v: float) -> float | None:
    """A number as JSON holds it: NaN and ±inf (undetermined, singular) as null."""
    return float(v) if np.isfinite(v) else None


def pose_ids(n: int) -> list[str]:
    return [f"P{i + 1:03d}" for i in range(n)]


# --- read -------------------------------------------------------------------------------------
def list_plans(session: Session, *, robot_id: int) -> list[PlanRow]:
    """The plans of robot version `robot_id`, oldest first, with their jobs. Raises NotFound."""
    if session.get(RobotRow, robot_id) is None:
        raise NotFound(f"no robot with id {robot_id}")
    stmt = select(PlanRow).options(selectinload(PlanRow.job)).where(PlanRow.robot_id == robot_id).order_by(PlanRow.id)
    return list(session.scalars(stmt))


def get_plan(session: Session, *, plan_id: int) -> PlanRow:
    row = session.get(PlanRow, plan_id, options=[selectinload(PlanRow.job)])
    if row is None:
        raise NotFound(f"no plan with id {plan_id}")
    return row


def plan_read(session: Session, row: PlanRow) -> PlanRead:
    """The API view of a plan, with the downloads its robot takes."""
    return PlanRead.from_row(row, downloads(load_robot_model(session, row.robot_id)))


def runs_program(robot: Robot, name: str) -> bool:
    """Whether robocal writes program `name` for `robot` (asked with one pose at mid-range)."""
    try:
        write_program(name, robot, robot.joint_limits.mean(axis=1)[None, :])
    except ValueError:
        return False
    return True


def downloads(robot: Robot) -> list[str]:
    """What a plan of `robot` downloads as: the CSV, URScript (for 6-revolute arms), and the
    program of its controller profile (`ControllerProfile.program`) when robocal writes it for the robot."""
    names = [CSV]
    for name in (URSCRIPT, profile_of(robot).program):
        if name is not None and name not in names and runs_program(robot, name):
            names.append(name)
    return names


def plan_file(session: Session, *, plan_id: int, name: str) -> tuple[str, str, str]:
    """(filename, media type, text) of download `name` of a finished plan.

    Raises:
        NotFound: unknown plan or download name. BadInput: a program the robot cannot run.
        Conflict: the plan has no result yet.
    """
    row = get_plan(session, plan_id=plan_id)
    known = list(program_names())
    if name not in known:
        raise NotFound(f"no download {name!r}: expected one of {', '.join(known)}")
    robot = load_robot_model(session, row.robot_id)
    offered = downloads(robot)
    if name not in offered:
        raise BadInput(f"name: robot {row.robot_id} ({robot.name}, controller {robot.controller}) cannot run "
                       f"a {name} program; expected one of {', '.join(offered)}")
    status = row.job.status if row.job is not None else None
    if status is not JobStatus.SUCCEEDED or row.result is None:
        raise Conflict(f"plan {plan_id} has no result: expected a succeeded plan, "
                       f"its job is {status.value if status else 'missing'}")
    robot = planning_robot(robot, PlanCreate.model_validate(row.request, strict=False))
    q = from_edge(np.array(row.result["q_deg"], dtype=float).reshape(-1, robot.n_joints),
                  [edge_unit(u) for u in robot.joint_units])
    ids = list(row.result["pose_ids"])
    ext, media = FILE_TYPES.get(name, ("txt", "text/plain"))
    try:
        text = plan_csv(robot, q, ids=ids) if name == CSV else write_program(name, robot, q, ids=ids)
    except ValueError as exc:   # stored poses inside the limits of the robot as it was: it was edited since
        raise Conflict(f"plan {plan_id}: its poses no longer fit robot {row.robot_id}: {exc}") from None
    return f"plan-{plan_id}.{ext}", media, text
