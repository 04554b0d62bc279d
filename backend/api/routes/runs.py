"""Routes for identification runs: create (enqueues the solve), re-solve, list, read, compare."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request, Response, status
from sqlalchemy.orm import Session

from ...schemas.controllers import SchemeList
from ...schemas.jobs import JobRead
from ...schemas.runs import RunComparison, RunCreate, RunCreated, RunList, RunRead, RunResolve
from ...services import runs as service
from ...services.robots import robot_schemes
from ..deps import SessionDep, SettingsDep, WriteGuard
from ..params import CampaignIdQuery, LabelRobotIdQuery, RobotIdQuery, RunIdPath
from ..routing import IdRoute
from .reads import json_read

router = APIRouter(route_class=IdRoute, tags=["runs"])


@router.get("/api/schemes", summary="List the compensation schemes", response_model=SchemeList,
            responses={404: {"description": "unknown robot id"}})
def list_schemes(session: SessionDep, robot_id: LabelRobotIdQuery = None) -> SchemeList:
    """The schemes a run takes (`scheme`), in display order, with a short label and a title;
    with `robot_id`, labelled for that robot ("T-10" on an RS010N, "re-identified (24)" on a UR5)."""
    items = robot_schemes(session, robot_id=robot_id)
    return SchemeList(items=items, count=len(items))


@router.post("/api/runs", summary="Start an identification run", status_code=status.HTTP_202_ACCEPTED,
             response_model=RunCreated, dependencies=[WriteGuard],
             responses={404: {"description": "unknown robot or campaign"},
                        422: {"description": "joint counts differ, no poses, unknown scheme, bad split/options"}})
def create_run(body: RunCreate, session: SessionDep, settings: SettingsDep) -> RunCreated:
    """Validates the robot and campaign(s), locks the robot version and queues an `identify`
    job; validation on `validation_campaign_id` or a seeded split (default 0.8, seed 0)."""
    run, job = service.create_run(session, settings=settings, body=body)
    return RunCreated(run=RunRead.from_row(run), job=JobRead.model_validate(job))


@router.get("/api/runs", summary="List runs", response_model=RunList)
async def list_runs(request: Request, robot_id: RobotIdQuery = None, campaign_id: CampaignIdQuery = None,
                    include_parameters: Annotated[bool, Query(
                        description="add each summary's parameter table (as the robot page shows it)")] = False
                    ) -> Response:
    """Runs, oldest first, optionally of one robot version and/or one identification campaign:
    summaries (validation statistics and fit, the count of excluded poses; no per-pose arrays);
    the whole result is `GET /api/runs/{id}`."""
    def read(session: Session) -> RunList:
        items = service.list_runs(session, robot_id=robot_id, campaign_id=campaign_id,
                                  include_parameters=include_parameters)
        return RunList(items=items, count=len(items))

    return await json_read(request, read)


@router.get("/api/runs/compare", summary="Compare runs on the same validation poses", response_model=RunComparison,
            responses={404: {"description": "unknown run id"}, 409: {"description": "a run has no result yet"},
                       422: {"description": "the runs do not share the same validation poses"}})
def compare_runs(session: SessionDep, ids: str = Query(description="comma-separated run ids, e.g. 1,2,3",
                                                  pattern=r"^ *[0-9]+ *(, *[0-9]+ *)*$", max_length=500)
                 ) -> RunComparison:
    """After-stats of each run, the common 'before', per-pose errors and histograms on shared edges (mm)."""
    return service.compare_runs(session, ids=ids)


@router.get("/api/runs/{run_id}", summary="Read a run", response_model=RunRead,
            responses={404: {"description": "unknown run id"}})
async def get_run(run_id: RunIdPath, request: Request) -> Response:
    """The run, its job's status, and its result once the job succeeded (mm / deg)."""
    return await json_read(request, lambda session: RunRead.from_row(service.get_run(session, run_id=run_id)),
                           large=True)


@router.post("/api/runs/{run_id}/resolve", summary="Re-solve a run without some poses",
             status_code=status.HTTP_202_ACCEPTED, response_model=RunCreated, dependencies=[WriteGuard],
             responses={404: {"description": "unknown run id"}, 409: {"description": "the run has no result"},
                        422: {"description": "unknown pose ids, no pose left on a side"}})
def resolve_run(run_id: RunIdPath, body: RunResolve, session: SessionDep, settings: SettingsDep) -> RunCreated:
    """Queues a new run with the run's robot version, campaigns (the poses it held), split,
    scheme and options, plus `exclude_pose_ids` (merged with the run's own), optionally another
    `loss`; the new run's `options.parent_run_id` is `run_id`."""
    run, job = service.resolve_run(session, settings=settings, run_id=run_id, body=body)
    return RunCreated(run=RunRead.from_row(run), job=JobRead.model_validate(job))
