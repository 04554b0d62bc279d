"""The job queue on the database (procrastinate's lifecycle, on plain SQLAlchemy).

* enqueue: a `queued` row, added in the caller's transaction (so a run and its job are
  created together or not at all);
* claim: one atomic `UPDATE … WHERE id = (SELECT … LIMIT 1) RETURNING` — on PostgreSQL the
  inner select takes `FOR UPDATE SKIP LOCKED`, so several workers share the queue; it gives
  the attempt a fresh random lease token;
* lease: every write of an attempt — heartbeat, progress, result, final status, hand-back —
  is guarded by `id = :id AND status = running AND lease = :lease` (`attempt_owns`), so an
  attempt that was recovered meanwhile (a stopped solver woken up, a partitioned worker)
  changes nothing: its heartbeat tells it to stop, its result write raises Conflict;
* heartbeat: the running job's row is touched every few seconds and carries progress;
  it answers whether the attempt should stop (a cancel was requested, or the job is no
  longer this attempt's);
* recovery: `running` rows whose heartbeat is older than the stale limit go back to
  `queued` (or `failed` after max attempts), their lease cleared — a crash or a SIGKILL
  loses nothing;
* finish: the final status, once; a job body writes its result idempotently (keyed by
  its own ids), so running it twice stores it once;
* notices: every committed change of a job's status or progress is announced (`notify`) —
  an enqueue or a cancel once its transaction commits — so that the dispatcher claims a new
  job at once and an event stream sends the change at once; on PostgreSQL the same notice is
  published to every process on the database, on other machines too, with the write's own
  transaction (`pg_channel`); the row stays the truth.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy import ColumnElement, and_, select, update
from sqlalchemy.orm import Session, sessionmaker

from ..core.db import utcnow
from ..models import JobRow, JobStatus
from . import notify, pg_channel


@dataclass(frozen=True)
class ClaimedJob:
    id: int
    kind: str
    payload: dict[str, Any]
    attempts: int
    lease: str  # this attempt's token: every write of the attempt names it


def attempt_owns(job_id: int, lease: str | None) -> ColumnElement[bool]:
    """SQL condition: job `job_id` is running under the attempt that holds `lease` — the
    guard of every write an attempt makes (there is no write without a lease: a job body
    runs only after a `claim`, also when a test calls it directly). `None` matches only
    a running row that has no lease, one claimed before leases existed (`IS NULL`)."""
    return and_(JobRow.id == job_id, JobRow.status == JobStatus.RUNNING, JobRow.lease.is_(None) if lease is None
                else JobRow.lease == lease)


def enqueue(session: Session, *, kind: str, payload: dict[str, Any], max_attempts: int = 3) -> JobRow:
    """Add a queued job to `session` (the caller commits; the commit wakes this process's
    dispatcher)."""
    job = JobRow(kind=kind, payload=payload, status=JobStatus.QUEUED, max_attempts=max_attempts,
                 progress=0.0, message="queued", attempts=0, cancel_requested=False, created_at=utcnow())
    session.add(job)
    session.flush()
    notify.announce_after_commit(session, job.id, claimable=True)
    pg_channel.publish(session, job.id, claimable=True)
    return job


def claim(factory: sessionmaker[Session], worker_id: str) -> ClaimedJob | None:
    """Atomically take the oldest queued job, or None."""
    with factory() as session:
        oldest = select(JobRow.id).where(JobRow.status == JobStatus.QUEUED).order_by(JobRow.id).limit(1)
        if session.get_bind().dialect.name == "postgresql":
            oldest = oldest.with_for_update(skip_locked=True)
        now = utcnow()
        stmt = (
            update(JobRow)
            .where(JobRow.id == oldest.scalar_subquery(), JobRow.status == JobStatus.QUEUED)
            .values(status=JobStatus.RUNNING, worker_id=worker_id, started_at=now, heartbeat_at=now,
                    attempts=JobRow.attempts + 1, message="started", lease=secrets.token_hex(16), solver_pid=None)
            .returning(JobRow.id, JobRow.kind, JobRow.payload, JobRow.attempts, JobRow.lease)
        )
        row = session.execute(stmt).first()
        if row is not None:
            pg_channel.publish(session, int(row.id))
        session.commit()
    if row is None:
        return None
    notify.announce(int(row.id))
    return ClaimedJob(id=int(row.id), kind=str(row.kind), payload=dict(row.payload), attempts=int(row.attempts),
                      lease=str(row.lease))


def heartbeat(factory: sessionmaker[Session], job_id: int, *, lease: str, progress: float | None = None,
              message: str | None = None, solver_pid: int | None = None) -> bool:
    """Touch the job while attempt `lease` owns it (and store progress, and the pid of the
    solver process running it). Returns True when the attempt should stop: a cancel was
    requested, or the job is no longer this attempt's (recovered, finished) — nothing was written."""
    values: dict[str, Any] = {"heartbeat_at": utcnow()}
    if progress is not None:
        values["progress"] = float(min(max(progress, 0.0), 1.0))
    if message is not None:
        values["message"] = message[:500]
    if solver_pid is not None:
        values["solver_pid"] = solver_pid
    with factory() as session:
        row = session.execute(update(JobRow).where(attempt_owns(job_id, lease)).values(**values)
                              .returning(JobRow.cancel_requested)).first()
        shown = row is not None and (progress is not None or message is not None)  # a plain beat shows nothing
        if shown:
            pg_channel.publish(session, job_id)
        session.commit()
    if shown:
        notify.announce(job_id)
    return row is None or bool(row.cancel_requested)


def finish(factory: sessionmaker[Session], job_id: int, status: JobStatus, *, lease: str,
           message: str = "", error: str | None = None) -> bool:
    """Final status of the job while attempt `lease` owns it (a job already finished, or
    recovered from this attempt, is left as it is). Returns whether it was written."""
    with factory() as session:
        written = finish_in(session, job_id, status, lease=lease, message=message, error=error)
        session.commit()
    if written:
        notify.announce(job_id)
    return written


def finish_in(session: Session, job_id: int, status: JobStatus, *, lease: str, message: str = "",
              error: str | None = None) -> bool:
    """`finish`'s write in the caller's transaction (the caller commits, then announces), so
    that a result and the final status become visible together. Returns whether it was written."""
    values: dict[str, Any] = {"status": status, "finished_at": utcnow(), "message": message[:500], "error": error}
    if status is JobStatus.SUCCEEDED:
        values["progress"] = 1.0
    written = session.execute(update(JobRow).where(attempt_owns(job_id, lease)).values(**values)
                              .returning(JobRow.id)).first()
    if written is not None:
        pg_channel.publish(session, job_id)
    return written is not None


def request_cancel(session: Session, job_id: int) -> JobRow | None:
    """Ask a job to stop: a queued job is cancelled at once, a running one at its next
    progress report. Returns the row (None if unknown); the caller commits."""
    job = session.get(JobRow, job_id)
    if job is None:
        return None
    if job.status is JobStatus.QUEUED:
        job.status = JobStatus.CANCELLED
        job.finished_at = utcnow()
        job.message = "cancelled before it started"
    elif job.status is JobStatus.RUNNING:
        job.cancel_requested = True
        job.message = "cancel requested"
    notify.announce_after_commit(session, job_id)
    pg_channel.publish(session, job_id)
    return job


def _lose_attempt(session: Session, job: JobRow, why: str) -> bool:
    """Count `job`'s current attempt as lost: back to the queue, or failed after
    `max_attempts`; its lease cleared. Guarded by the lease read with the row, so an attempt
    that was re-claimed in between is left alone. Returns whether it was written."""
    if job.attempts >= job.max_attempts:
        values: dict[str, Any] = {"status": JobStatus.FAILED, "finished_at": utcnow(),
                                  "error": f"worker lost {job.attempts} times ({why})"}
    else:
        values = {"status": JobStatus.QUEUED,
                  "message": f"recovered after a lost worker (attempt {job.attempts} of {job.max_attempts}): {why}"}
    values.update(worker_id=None, lease=None, solver_pid=None)
    written = session.execute(update(JobRow).where(attempt_owns(job.id, job.lease)).values(**values)
                              .returning(JobRow.id)).first()
    if written is not None:
        pg_channel.publish(session, job.id, claimable=True)
    return written is not None


def recover_stale(factory: sessionmaker[Session], stale_after_seconds: float) -> list[int]:
    """Re-queue running jobs whose heartbeat is older than the limit (fail them after
    `max_attempts`). Returns the ids that were re-queued or failed."""
    limit = utcnow() - timedelta(seconds=stale_after_seconds)
    with factory() as session:
        running = session.scalars(select(JobRow).where(JobRow.status == JobStatus.RUNNING)).all()
        stale = [job for job in running if (beat := as_aware(job.heartbeat_at)) is None or beat < limit]
        why = f"no heartbeat for {stale_after_seconds:g} s"
        touched = [job.id for job in stale if _lose_attempt(session, job, why)]
        session.commit()
    for job_id in touched:
        notify.announce(job_id, claimable=True)
    return touched


def recover(factory: sessionmaker[Session], job_id: int, *, lease: str, why: str) -> bool:
    """Count attempt `lease` of the job as lost, as `recover_stale` does for a stale one (its
    solver process died or was killed). Returns whether the job was re-queued or failed."""
    with factory() as session:
        job = session.scalars(select(JobRow).where(attempt_owns(job_id, lease))).one_or_none()
        lost = job is not None and _lose_attempt(session, job, why)
        session.commit()
    if lost:
        notify.announce(job_id, claimable=True)
    return lost


def requeue(factory: sessionmaker[Session], job_id: int, *, lease: str,
            message: str = "re-queued: solver pool restarted") -> None:
    """Hand attempt `lease` of the job back to the queue without counting it (its solver was
    stopped through no fault of its own)."""
    with factory() as session:
        session.execute(update(JobRow).where(attempt_owns(job_id, lease))
                        .values(status=JobStatus.QUEUED, worker_id=None, lease=None, solver_pid=None,
                                message=message[:500], attempts=JobRow.attempts - 1))
        pg_channel.publish(session, job_id, claimable=True)
        session.commit()
    notify.announce(job_id, claimable=True)


def requeue_own(factory: sessionmaker[Session], worker_id: str) -> int:
    """On a clean shutdown, hand this worker's running jobs back to the queue."""
    with factory() as session:
        handed = session.scalars(update(JobRow).where(JobRow.status == JobStatus.RUNNING,
                                                      JobRow.worker_id == worker_id)
                                 .values(status=JobStatus.QUEUED, worker_id=None, lease=None, solver_pid=None,
                                         message="re-queued at shutdown", attempts=JobRow.attempts - 1)
                                 .returning(JobRow.id)).all()
        for job_id in handed:   # another worker may take them at once
            pg_channel.publish(session, job_id, claimable=True)
        session.commit()
        return len(handed)


def as_aware(dt: datetime | None) -> datetime | None:
    """SQLite hands back naive datetimes; they are UTC."""
    if dt is not None and dt.tzinfo is None:
        return dt.replace(tzinfo=UTC)
    return dt
