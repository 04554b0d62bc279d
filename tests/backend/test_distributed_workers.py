"""Several `robocal worker` processes on one PostgreSQL database, as on several machines:
separate processes and data directories, the database the only thing they share.

* every job done exactly once (one claim each: `attempts == 1`, one result per run), and the
  claims spread over the workers;
* a worker SIGKILLed (its whole process group) while it solves: another takes the job over once
  its heartbeat is older than the stale limit, and it is done once, on its second attempt;
* the database drops a worker's connections (all of them, the solver's too) mid-queue: the
  worker reconnects and goes on; no job is done twice, none is lost.
"""

from __future__ import annotations

import math
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select, text

from robocal_workbench.backend.main import create_app
from robocal_workbench.backend.models import JobRow, JobStatus, RunRow

from .conftest import Database, make_settings
from .test_runs_api import add_campaign, add_robot, nominal_robot, post_run, simulated
from .test_server import Proc, _env

pytestmark = pytest.mark.databases("postgresql")  # SQLite has no other host to share it with

STALE = 3.0  # the workers' stale limit, s
APP_NAME = "robocal-test-worker"  # the workers' connections, as pg_stat_activity names them


class Cell:
    """An API app without solvers (it enqueues and reads) and the workers started on its database."""

    def __init__(self, client: TestClient, url: str, root: Path, stack: ExitStack) -> None:
        self.client, self.url, self.root, self._stack = client, url, root, stack
        self.factory = client.app.state.session_factory
        self.workers: list[Proc] = []

    def start_workers(self, n: int) -> list[Proc]:
        for _ in range(n):
            i = len(self.workers)
            env = _env(self.root / f"worker{i}", ROBOCAL_DATABASE_URL=f"{self.url}?application_name={APP_NAME}",
                       ROBOCAL_STALE_AFTER_SECONDS=f"{STALE:g}")
            worker = Proc(["worker", "--processes", "1"], env, self.root / f"worker{i}.log")
            self._stack.callback(worker.kill_group)
            self.workers.append(worker)
        return self.workers[-n:]

    def logs(self) -> str:
        return "\n".join(f"--- worker {i}\n{w.output()[-2500:]}" for i, w in enumerate(self.workers))

    def jobs(self) -> list[JobRow]:
        with self.factory() as s:
            return list(s.scalars(select(JobRow).order_by(JobRow.id)))

    def wait(self, what: str, check: Callable[[], object], timeout: float = 180.0) -> object:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if value := check():
                return value
            time.sleep(0.1)
        raise AssertionError(f"{what}: not within {timeout:g} s\n{[(j.id, j.status, j.attempts) for j in self.jobs()]}"
                             f"\n{self.logs()}")

    def all_done(self, n: int) -> Callable[[], bool]:
        terminal = (JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED)
        return lambda: len(jobs := self.jobs()) == n and all(j.status in terminal for j in jobs)

    def results_once(self, run_ids: list[int]) -> None:
        """Every run has its result, stored on its own row (one row per run, none added)."""
        with self.factory() as s:
            stored = s.scalars(select(RunRow.id).where(RunRow.result.is_not(None))).all()
            assert sorted(stored) == sorted(run_ids)
            assert s.scalar(select(func.count()).select_from(RunRow)) == len(run_ids)


@pytest.fixture
def cell(tmp_path: Path, database: Database) -> Iterator[Cell]:
    with ExitStack() as stack:
        settings = make_settings(tmp_path / "api")
        client = stack.enter_context(TestClient(create_app(settings)))
        yield Cell(client, settings.resolved_database_url(), tmp_path, stack)


def _short_runs(cell: Cell, n: int) -> tuple[list[int], list[int]]:
    """`n` queued frames runs of a 200-pose campaign (a fraction of a second each)."""
    nominal = nominal_robot()
    robot_id = add_robot(cell.factory, nominal)
    ident, valid = simulated(nominal, 200, 40, seed=1)
    cid, vid = add_campaign(cell.factory, robot_id, ident), add_campaign(cell.factory, robot_id, valid, name="v")
    made = [post_run(cell.client, robot_id=robot_id, campaign_id=cid, validation_campaign_id=vid, scheme="frames")
            for _ in range(n)]
    return [m["run"]["id"] for m in made], [m["job"]["id"] for m in made]


def _worker_pid(job: JobRow) -> int:
    """The pid of the `robocal worker` that claimed `job` (worker ids are host:pid:nonce)."""
    assert job.worker_id is not None
    return int(job.worker_id.split(":")[1])


def test_three_workers_do_every_job_once_and_share_them(cell: Cell) -> None:
    run_ids, _ = _short_runs(cell, 24)
    workers = cell.start_workers(3)
    cell.wait("24 jobs done", cell.all_done(24))
    jobs = cell.jobs()
    assert [(j.status, j.attempts) for j in jobs] == [(JobStatus.SUCCEEDED, 1)] * 24, cell.logs()
    cell.results_once(run_ids)
    per_worker = {w.popen.pid: 0 for w in workers}
    for j in jobs:
        per_worker[_worker_pid(j)] += 1
    # one solver process each, claiming one job at a time: none is starved (a fair share is 8)
    assert min(per_worker.values()) >= 2, per_worker
    for w in workers:
        assert w.terminate(timeout=30) == 0, w.output()[-2000:]
        assert "Traceback" not in w.output()


def test_a_worker_killed_mid_solve_has_its_job_taken_over(cell: Cell) -> None:
    nominal = nominal_robot()
    robot_id = add_robot(cell.factory, nominal)
    # a long solve: many poses, large errors and a robust loss (seconds of iterations)
    ident, valid = simulated(nominal, 5000, 50, seed=3, sigma=(3.0, math.radians(0.5)))
    cid, vid = add_campaign(cell.factory, robot_id, ident), add_campaign(cell.factory, robot_id, valid, name="v")
    long = post_run(cell.client, robot_id=robot_id, campaign_id=cid, validation_campaign_id=vid, scheme="full",
                    options={"loss": "soft_l1"})
    workers = cell.start_workers(2)
    long_job = long["job"]["id"]

    def solving() -> JobRow | None:
        job = next(j for j in cell.jobs() if j.id == long_job)
        return job if job.status is JobStatus.RUNNING and job.solver_pid is not None and job.progress > 0 else None

    victim_job = cell.wait("the long job solving", solving, timeout=120)
    assert isinstance(victim_job, JobRow)
    victim = next(w for w in workers if w.popen.pid == _worker_pid(victim_job))
    survivor = next(w for w in workers if w is not victim)
    killed_at = time.monotonic()
    victim.kill_group()   # SIGKILL to the worker and its solver process: no goodbye
    cell.wait("the long job done", cell.all_done(1), timeout=240)
    (job,) = cell.jobs()
    assert (job.status, job.attempts) == (JobStatus.SUCCEEDED, 2), (job.error, cell.logs())
    assert _worker_pid(job) == survivor.popen.pid
    assert "recovered" in survivor.output() or time.monotonic() - killed_at > STALE
    cell.results_once([long["run"]["id"]])
    assert survivor.alive()


def test_a_worker_whose_connections_are_dropped_reconnects(cell: Cell) -> None:
    run_ids, _ = _short_runs(cell, 12)
    (worker,) = cell.start_workers(1)
    cell.wait("a few jobs done", lambda: sum(j.status is JobStatus.SUCCEEDED for j in cell.jobs()) >= 3)
    with cell.factory() as s:   # the database side of a network cut or a restart: every connection gone
        dropped = s.execute(text("SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE application_name = :a"),
                            {"a": APP_NAME}).scalars().all()
    assert dropped, "the worker had no connection to drop"
    cell.wait("12 jobs done", cell.all_done(12), timeout=240)
    jobs = cell.jobs()
    assert all(j.status is JobStatus.SUCCEEDED for j in jobs), [(j.id, j.status, j.error) for j in jobs]
    assert all(j.attempts <= 2 for j in jobs)   # an attempt cut off mid-write is re-run, not doubled
    cell.results_once(run_ids)
    # the same process goes on claiming: it reconnected
    more, _ = _short_runs(cell, 2)
    cell.wait("2 more jobs done", cell.all_done(14), timeout=120)
    assert worker.alive() and {_worker_pid(j) for j in cell.jobs()} == {worker.popen.pid}
    cell.results_once(run_ids + more)
    worker.popen.send_signal(signal.SIGTERM)
    assert worker.popen.wait(30) == 0, worker.output()[-3000:]


def test_a_job_enqueued_by_the_workbench_wakes_an_idle_worker_at_once(cell: Cell) -> None:
    """The workbench's enqueue reaches the worker process by the database's NOTIFY: an idle
    worker claims within a fraction of its 1 s fallback poll."""
    nominal = nominal_robot()
    robot_id = add_robot(cell.factory, nominal)
    ident, valid = simulated(nominal, 100, 20, seed=2)
    cid, vid = add_campaign(cell.factory, robot_id, ident), add_campaign(cell.factory, robot_id, valid, name="v")
    (worker,) = cell.start_workers(1)
    waits = []
    for k in range(6):
        job_id = post_run(cell.client, robot_id=robot_id, campaign_id=cid, validation_campaign_id=vid,
                          scheme="frames")["job"]["id"]
        cell.wait(f"job {job_id} done", cell.all_done(k + 1), timeout=120)
        job = next(j for j in cell.jobs() if j.id == job_id)
        waits.append((job.started_at - job.created_at).total_seconds())
        time.sleep(0.3)   # idle again: the next enqueue lands at a random point of its poll
    waits = waits[1:]   # the first waited for the worker's start-up
    # polling alone (every 1 s) would average 0.5 s
    assert sorted(waits)[len(waits) // 2] < 0.25, waits
    assert worker.alive()
