"""Routes for background jobs: read (status, progress, heartbeat), follow (Server-Sent
Events) and cancel."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import StreamingResponse

from ...schemas.jobs import JobRead
from ...services import jobs as service
from ..deps import SessionDep, WriteGuard
from ..params import JobIdPath
from ..routing import IdRoute

router = APIRouter(route_class=IdRoute, tags=["jobs"])


class EventStreamResponse(StreamingResponse):
    """A `text/event-stream` answer."""

    media_type = "text/event-stream"


# one event of the stream, as OpenAPI 3.1 describes an event stream's events: its name, and its
# data a JobRead as JSON
JOB_EVENT = {
    "type": "object", "required": ["event", "data"],
    "properties": {
        "event": {"type": "string", "enum": ["job", "done"],
                  "description": "job: a change; done: the final state (succeeded, failed or cancelled)"},
        "data": {"type": "string", "contentMediaType": "application/json",
                 "contentSchema": {"$ref": "#/components/schemas/JobRead"}},
    },
}

# no cache keeps an event, no proxy holds one back (X-Accel-Buffering: nginx's switch)
UNBUFFERED = {"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}


@router.get("/api/jobs/{job_id}", summary="Read a job", response_model=JobRead,
            responses={404: {"description": "unknown job id"}})
def get_job(job_id: JobIdPath, session: SessionDep) -> JobRead:
    """Status, progress (0-1), message, error, attempts and timestamps of one job."""
    return JobRead.model_validate(service.get_job(session, job_id=job_id))


@router.get("/api/jobs/{job_id}/events", summary="Follow a job (Server-Sent Events)",
            response_class=EventStreamResponse,
            responses={200: {"description": "`event: job` with the JobRead now and on every change, then "
                                            "`event: done` with the final JobRead, and the stream ends",
                             "content": {"text/event-stream": {"schema": JOB_EVENT}}},
                       404: {"description": "unknown job id"}})
async def job_events(job_id: JobIdPath, request: Request) -> EventStreamResponse:
    """The job's state pushed as it changes, instead of polling `GET /api/jobs/{id}`."""
    events = await service.job_events(request.app.state.session_factory, job_id=job_id)
    return EventStreamResponse(events, headers=UNBUFFERED)


@router.post("/api/jobs/{job_id}/cancel", summary="Cancel a job", response_model=JobRead, dependencies=[WriteGuard],
             responses={404: {"description": "unknown job id"}, 409: {"description": "the job already finished"}})
def cancel_job(job_id: JobIdPath, session: SessionDep) -> JobRead:
    """A queued job is cancelled at once; a running one stops at its next progress report."""
    return JobRead.model_validate(service.cancel_job(session, job_id=job_id))
