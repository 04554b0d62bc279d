"""Background jobs: read one, follow one (its event stream), ask one to stop (cooperative
cancel through the queue)."""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections.abc import AsyncIterator
from dataclasses import dataclass, field

import anyio.to_thread
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session, sessionmaker

from ..errors import Conflict, NotFound
from ..models import JobRow, JobStatus
from ..schemas.jobs import JobRead
from ..worker import notify, queue

FINISHED = frozenset({JobStatus.SUCCEEDED.value, JobStatus.FAILED.value, JobStatus.CANCELLED.value})


@dataclass(frozen=True)
class EventTiming:
    """The pace of a job's event stream, s.

    poll: the stream re-reads its job this often without a notice (a job run by a worker in
    another process sends none); keepalive: a comment line after this long without an event,
    so that proxies keep the connection open; lifetime: the stream ends after this long
    without the job finishing and the client reconnects (an `EventSource` does so after
    `retry`), so a stream never outlives a closed tab or a server shutdown by more; retry:
    the reconnection delay the stream asks for."""

    poll: float = 0.5
    keepalive: float = 10.0
    lifetime: float = 30.0
    retry: float = 1.0


EVENT_TIMING = EventTiming()


@dataclass(eq=False)
class _OpenStream:
    """An event stream in progress: what wakes it, and whether it was told to end."""

    job_id: int
    loop: asyncio.AbstractEventLoop
    changed: asyncio.Event = field(default_factory=asyncio.Event)
    ended: bool = False

    def wake(self) -> None:
        with contextlib.suppress(RuntimeError):  # the loop is closed: the stream is gone
            self.loop.call_soon_threadsafe(self.changed.set)

    def end(self) -> None:
        self.ended = True
        self.wake()


_open_streams: set[_OpenStream] = set()
_open_lock = threading.Lock()


def end_event_streams() -> int:
    """End every event stream open now (after its current event; its client reconnects, and
    finds the job's state then). For a server that shuts down: it waits for the responses in
    progress before it stops, and a stream would otherwise hold it for its whole lifetime.
    Returns how many were told to end."""
    with _open_lock:
        streams = list(_open_streams)
    for stream in streams:
        stream.end()
    return len(streams)


def get_job(session: Session, *, job_id: int) -> JobRow:
    job = session.get(JobRow, job_id)
    if job is None:
        raise NotFound(f"no job with id {job_id}")
    return job


def read_job(factory: sessionmaker[Session], *, job_id: int) -> JobRead:
    """The job as the API shows it, in a session of its own, closed before returning."""
    with factory() as session:
        return JobRead.model_validate(get_job(session, job_id=job_id))


def cancel_job(session: Session, *, job_id: int) -> JobRow:
    """Cancel a queued job at once, a running one at its next progress report.

    Cancelling a cancelled job answers it unchanged; a succeeded or failed job is a 409.
    """
    job = get_job(session, job_id=job_id)
    if job.status in (JobStatus.SUCCEEDED, JobStatus.FAILED):
        raise Conflict(f"job {job_id} already {job.status.value}: expected a queued or running job")
    try:
        queue.request_cancel(session, job_id)
        session.commit()
    except Exception:
        session.rollback()
        raise
    return job


async def job_events(factory: sessionmaker[Session], *, job_id: int,
                     timing: EventTiming | None = None) -> AsyncIterator[str]:
    """A job's Server-Sent Events: `event: job` with the `JobRead` at once and on every change
    (status, progress, message, cancel request, attempt; a heartbeat alone is no change), then
    `event: done` with its final `JobRead` (succeeded, failed or cancelled) and the end.

    The job is read here, before the stream starts (NotFound for an unknown id). The stream
    holds no database session while it waits: it wakes on this process's notice that the job
    changed (`notify`) or after `timing.poll`, and reads the row in a short session off the
    event loop."""
    first = await anyio.to_thread.run_sync(lambda: read_job(factory, job_id=job_id))
    return _stream(factory, first, timing or EVENT_TIMING)


def _event(name: str, job: JobRead) -> str:
    return f"event: {name}\ndata: {job.model_dump_json()}\n\n"


async def _stream(factory: sessionmaker[Session], first: JobRead, timing: EventTiming) -> AsyncIterator[str]:
    job: JobRead | None = first
    loop = asyncio.get_running_loop()
    me = _OpenStream(first.id, loop)

    def on_notice(changed_id: int, _claimable: bool) -> None:
        if changed_id == me.job_id:
            me.wake()

    def read_again(current: JobRead) -> JobRead | None:
        try:
            return read_job(factory, job_id=me.job_id)
        except NotFound:  # the job is gone: so is its stream
            return None
        except OperationalError:  # the database is busy: no news, the next wake reads again
            return current

    with _open_lock:
        _open_streams.add(me)
    unsubscribe = notify.subscribe(on_notice)
    try:
        yield f"retry: {round(timing.retry * 1000)}\n\n"
        start = last_write = loop.time()
        shown: dict[str, object] | None = None
        while job is not None:
            state = job.model_dump(mode="json", exclude={"heartbeat_at"})
            if state != shown:
                final = job.status in FINISHED
                yield _event("done" if final else "job", job)
                shown, last_write = state, loop.time()
                if final:
                    return
            now = loop.time()
            if now - start >= timing.lifetime:
                return  # the client reconnects and starts from the job's state then
            if now - last_write >= timing.keepalive:
                yield ": keep-alive\n\n"
                last_write = now
            wait = min(timing.poll, timing.keepalive - (now - last_write), timing.lifetime - (now - start))
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(me.changed.wait(), max(wait, 0.0))
            if me.ended:
                return
            me.changed.clear()  # before the read: a notice during it makes the next wait return at once
            job = await anyio.to_thread.run_sync(read_again, job)
    finally:
        unsubscribe()
        with _open_lock:
            _open_streams.discard(me)
