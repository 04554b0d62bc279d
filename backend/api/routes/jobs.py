"""Routes for background jobs: read (status, progress, heartbeat) and cancel."""

from __future__ import annotations

from fastapi import APIRouter

from ...schemas.jobs import JobRead
from ...services import jobs as service
from ..deps import SessionDep, WriteGuard
from ..params import JobIdPath
from ..routing import IdRoute

router = APIRouter(route_class=IdRoute, tags=["jobs"])


@router.get("/api/jobs/{job_id}", summary="Read a job", response_model=JobRead,
            responses={404: {"description": "unknown job id"}})
def get_job(job_id: JobIdPath, session: SessionDep) -> JobRead:
    """Status, progress (0-1), message, error, attempts and timestamps of one job."""
    return JobRead.model_validate(service.get_job(session, job_id=job_id))


@router.post("/api/jobs/{job_id}/cancel", summary="Cancel a job", response_model=JobRead, dependencies=[WriteGuard],
             responses={404: {"description": "unknown job id"}, 409: {"description": "the job already finished"}})
def cancel_job(job_id: JobIdPath, session: SessionDep) -> JobRead:
    """A queued job is cancelled at once; a running one stops at its next progress report."""
    return JobRead.model_validate(service.cancel_job(session, job_id=job_id))
