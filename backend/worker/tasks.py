"""What a job of each kind runs. A task body gets a `JobContext` and must be idempotent:
it writes its result keyed by its own ids, so a re-run after a crash stores it once; and
only while its attempt still owns the job (`JobContext.owns_job`), so an attempt that was
recovered meanwhile stores nothing."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from sqlalchemy import Exists, select, update
from sqlalchemy.orm import Session, sessionmaker

from robocal.identify import Cancelled

from ..core.db import rowcount
from ..errors import Conflict, NotFound
from ..models import JobRow, JobStatus, PlanRow, RunRow
from . import notify
from .queue import attempt_owns, finish_in

# the rows a job writes its result into: keyed by their id and their `job_id`
ResultRow = TypeVar("ResultRow", RunRow, PlanRow)


@dataclass
class JobContext:
    """What a task body sees: its job, a session factory, the progress reporter, and the
    lease of this attempt.

    `progress(fraction, message)` stores progress and heartbeat and raises robocal's `Cancelled`
    (the one cancel exception: a solve's callback raises it too) when the job was asked to stop
    (or is no longer this attempt's); `should_continue(fraction, message)` is the same as a
    boolean, the shape `robocal.identify(callback=…)` expects.
    """

    job_id: int
    kind: str
    payload: dict[str, Any]
    session_factory: sessionmaker[Session]
    report: Callable[[float, str], bool]
    lease: str
    completed: bool = False  # the job's success was written with its result (`complete`)

    def owns_job(self) -> Exists:
        """SQL condition, true while this attempt still owns its job (running, under this
        lease): the guard of every result write. Put it in the WHERE of the write itself
        (`UPDATE … WHERE <keys> AND <owns_job>`), or, for a write of several statements,
        check `select(ctx.owns_job())` in the same transaction after them, before the commit."""
        return select(JobRow.id).where(attempt_owns(self.job_id, self.lease)).exists()

    def result_row(self, session: Session, table: type[ResultRow], row_id: int, what: str) -> ResultRow:
        """The row `row_id` of `table` that this job computes (NotFound; Conflict when it is another job's)."""
        row = session.get(table, row_id)
        if row is None:
            raise NotFound(f"{what} {row_id} does not exist")
        if row.job_id != self.job_id:
            raise Conflict(f"{what} {row_id} belongs to job {row.job_id}, not to job {self.job_id}")
        return row

    def complete(self, table: type[ResultRow], row_id: int, stored: str, **values: Any) -> None:
        """Write `values` into row `row_id` of `table` and mark the job succeeded, in one
        transaction, keyed by the row and this job, and only while this attempt owns the job
        (running, under its lease): a re-run overwrites the same row; an attempt whose job was
        recovered, re-claimed or cancelled meanwhile stores nothing and gets Conflict (`stored`
        names what was not stored). The result and the final status become visible together (a
        reader never sees a result under a running job), with one commit. The job body's last
        write: afterwards the attempt has nothing left to finish (`completed`)."""
        with self.session_factory() as session:
            n = rowcount(session.execute(update(table).where(table.id == row_id, table.job_id == self.job_id,
                                                             self.owns_job()).values(**values)))
            if n and not finish_in(session, self.job_id, JobStatus.SUCCEEDED, lease=self.lease, message="done"):
                n = 0  # cannot happen inside the transaction that just saw the lease; store nothing
            if not n:
                session.rollback()
                raise Conflict(f"job {self.job_id} is no longer running under this attempt (recovered or "
                               f"cancelled): {stored} not stored")
            session.commit()
        self.completed = True
        notify.announce(self.job_id)

    def progress(self, fraction: float, message: str) -> None:
        if self.report(fraction, message):
            raise Cancelled(f"job {self.job_id} cancelled")

    def should_continue(self, fraction: float, message: str) -> bool:
        return not self.report(fraction, message)


# kind -> "module:function"; imported in the worker process only when a job of that kind runs
TASKS: dict[str, str] = {
    "identify": "robocal_workbench.backend.services.runs:execute_run",
    "simulate": "robocal_workbench.backend.services.simulate:execute_simulation",
    "camera_import": "robocal_workbench.backend.services.camera_import:execute_import",
    "plan": "robocal_workbench.backend.services.plans:execute_plan",
}


def resolve(kind: str) -> Callable[[JobContext], None]:
    try:
        target = TASKS[kind]
    except KeyError:
        raise ValueError(f"unknown job kind {kind!r}: expected one of {sorted(TASKS)}") from None
    module, _, name = target.partition(":")
    task: Callable[[JobContext], None] = getattr(importlib.import_module(module), name)
    return task
