"""A job survives its solver process: the app's `WorkerPool` with one real (spawned) solver
process, on a SQLite file, heartbeat 0.2 s and stale limit 2 s (`make_settings`).

* SIGKILL of the solver in the middle of a solve: the job is re-claimed at once (the pool
  breaks, the attempt is counted), re-run on a new solver and stored once;
* SIGSTOP of the solver in the middle of a solve: its threads stop with it, so its job goes
  stale (the dispatcher no longer heartbeats for a solver that has started); the dispatcher
  kills the stopped process, the job is recovered and re-run, stored once;
* a solver stopped before it starts its job: the dispatcher covers the cold start for a
  bounded grace only, then the job is recovered likewise;
* a job that passes `job_timeout_seconds` is failed with an error that says so, not retried,
  and the next queued job runs.

The identification job is a full UR5 model on a simulated 50k-pose campaign (3-6 s on this
2-core machine, loading and validation included), long enough to interrupt; the template
database with the campaigns is built once per module and copied for each test.
"""

from __future__ import annotations

import os
import shutil
import signal
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from robocal_workbench.backend.main import create_app
from robocal_workbench.backend.models import JobRow, JobStatus, RunRow
from robocal_workbench.backend.worker import queue
from robocal_workbench.backend.worker.tasks import JobContext, resolve

from .conftest import Database, make_settings

StartApp = Callable[..., TestClient]
Template = tuple[Path, dict[str, int]]

BIG_POSES = 50_000
SMALL_POSES = 200
STALE = 2.0      # make_settings: stale_after_seconds
MARGIN = 2.0     # dispatcher polling (0.2 s) plus a loaded 2-core machine
# a robust loss: seconds of iterations on 50k poses, a window wide enough to interrupt (the plain
# loss solves them in a fraction of a second, between two progress writes on a loaded machine)
SLOW = {"loss": "cauchy"}


@pytest.fixture(scope="module")
def templates(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Template]:
    """The templates built so far, one per database kind (see `template`)."""
    return {}


@pytest.fixture
def template(templates: dict[str, Template], database: Database, tmp_path_factory: pytest.TempPathFactory) -> Template:
    """A data directory (on PostgreSQL: a database, named by the path) with a UR5, two simulated
    50k-pose tracker campaigns and a 200-pose one — built once per module and database kind."""
    if database.name in templates:
        return templates[database.name]
    root = tmp_path_factory.mktemp(f"faults-{database.name}")
    overrides = {} if database.server is None else {"database_url": database.server.url(database.server.new_database())}
    with TestClient(create_app(make_settings(root, **overrides))) as client:
        factory = client.app.state.session_factory
        robot_id = client.post("/api/robots", json={"builtin": "ur5"}).json()["id"]
        ids = {"robot": robot_id}
        for seed, (name, n) in enumerate((("big", BIG_POSES), ("big2", BIG_POSES), ("small", SMALL_POSES))):
            r = client.post("/api/campaigns/simulate", json={
                "robot_id": robot_id, "name": name, "n_poses": n, "seed": seed,
                "instrument": {"kind": "tracker", "noise": "gaussian", "position_sigma_mm": 0.02}})
            assert r.status_code == 202, r.text
            ids[name] = r.json()["campaign"]["id"]
            claimed = queue.claim(factory, "template")
            resolve(claimed.kind)(JobContext(job_id=claimed.id, kind=claimed.kind, payload=claimed.payload,
                                             session_factory=factory, report=lambda f, m: False,
                                             lease=claimed.lease))
            assert queue.finish(factory, claimed.id, JobStatus.SUCCEEDED, lease=claimed.lease)
    where = Path(overrides["database_url"]) if overrides else root / "data"
    templates[database.name] = (where, ids)
    return templates[database.name]


@pytest.fixture
def app_with(tmp_path: Path, template: Template, database: Database) -> Iterator[StartApp]:
    """Start the app (one solver process) on a copy of the template, with settings overrides."""
    clients: list[TestClient] = []

    def start(**overrides: float) -> TestClient:
        if database.server is None:
            shutil.copytree(template[0], tmp_path / "data")
        else:   # the template database, copied by the server (the template's URL ends in its name)
            database.url_for(tmp_path / "data", copy_of=template[0].name)
        client = TestClient(create_app(make_settings(tmp_path, workers=1, **overrides)))
        client.__enter__()
        clients.append(client)
        return client

    yield start
    for client in clients:
        client.__exit__(None, None, None)


def row(factory: sessionmaker[Session], job_id: int) -> JobRow:
    with factory() as s:
        return s.get(JobRow, job_id)


def wait_for(what: str, check: Callable[[], object], timeout: float) -> tuple[object, float]:
    """Poll `check` every 20 ms until it returns something true; that and the monotonic time."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = check()
        if got:
            return got, time.monotonic()
        time.sleep(0.02)
    raise AssertionError(f"{what}: not within {timeout} s")


def solving(factory: sessionmaker[Session], job_id: int, attempt: int) -> Callable[[], JobRow | None]:
    """The job's row once attempt `attempt` is iterating its solve (its solver pid recorded)."""
    def check() -> JobRow | None:
        r = row(factory, job_id)
        ok = (r.status is JobStatus.RUNNING and r.attempts == attempt and r.solver_pid is not None
              and r.message.startswith("iteration"))
        return r if ok else None
    return check


def finished(factory: sessionmaker[Session], job_id: int) -> Callable[[], JobRow | None]:
    """The job's row once it has a final status."""
    def check() -> JobRow | None:
        r = row(factory, job_id)
        return r if r.status in (JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED) else None
    return check


def our_solver(pid: int) -> bool:
    """True when `pid` is a process this test process started (a solver of its pool)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return int(stat.rsplit(")", 1)[1].split()[1]) == os.getpid()


def process_state(pid: int) -> str:
    """'gone', or the /proc state letter (R, S, T stopped, Z exited but not yet reaped)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):   # gone before the open, or between open and read
        return "gone"


def post_run(client: TestClient, campaign_id: int, robot_id: int, **body: object) -> tuple[int, int]:
    r = client.post("/api/runs", json={"robot_id": robot_id, "campaign_id": campaign_id, **body})
    assert r.status_code == 202, r.text
    return r.json()["run"]["id"], r.json()["job"]["id"]


def stored_results(factory: sessionmaker[Session]) -> int:
    with factory() as s:
        return int(s.scalar(select(func.count()).select_from(RunRow).where(RunRow.result.is_not(None))))


def assert_done_once(client: TestClient, run_id: int, job_id: int, attempts: int) -> None:
    factory = client.app.state.session_factory
    final = row(factory, job_id)
    assert (final.status, final.attempts, final.error, final.lease is not None) == \
        (JobStatus.SUCCEEDED, attempts, None, True), (final.status, final.message, final.error)
    assert stored_results(factory) == 1
    run = client.get(f"/api/runs/{run_id}").json()
    assert run["status"] == "succeeded"
    # the full model fits down to the tracker noise: RMS of the 3D error = 0.02 mm * sqrt(3);
    # over 120k residual components its relative sampling error is ~0.2 %
    assert run["result"]["fit"]["rms_mm"] == pytest.approx(0.02 * 3 ** 0.5, rel=0.02)
    with factory() as s:
        assert s.scalar(select(func.count()).select_from(JobRow)) == 4   # three simulations and this run
        assert s.scalar(select(func.count()).select_from(RunRow)) == 1


def test_sigkill_of_the_solver_mid_solve_reruns_the_job_once(app_with: StartApp, template: Template) -> None:
    ids = template[1]
    client = app_with()
    factory = client.app.state.session_factory
    run_id, job_id = post_run(client, ids["big"], ids["robot"], scheme="full", options=SLOW)
    first, _ = wait_for("attempt 1 solving", solving(factory, job_id, 1), 60)
    assert our_solver(first.solver_pid)
    os.kill(first.solver_pid, signal.SIGKILL)
    killed = time.monotonic()
    # the pool broke at once: the attempt is counted and the job re-claimed, well inside the stale limit
    _, reclaimed = wait_for("re-claimed", lambda: row(factory, job_id).attempts == 2, STALE + MARGIN)
    again, _ = wait_for("attempt 2 solving", solving(factory, job_id, 2), 60)
    assert again.solver_pid != first.solver_pid and our_solver(again.solver_pid)
    _, done = wait_for("job finished", finished(factory, job_id), 60)
    print(f"re-claimed {reclaimed - killed:.1f} s, finished {done - killed:.1f} s after the SIGKILL")
    assert_done_once(client, run_id, job_id, attempts=2)


def test_sigstop_of_the_solver_mid_solve_is_killed_and_the_job_rerun_once(app_with: StartApp,
                                                                          template: Template) -> None:
    ids = template[1]
    client = app_with()
    factory = client.app.state.session_factory
    run_id, job_id = post_run(client, ids["big"], ids["robot"], scheme="full", options=SLOW)
    first, _ = wait_for("attempt 1 solving", solving(factory, job_id, 1), 60)
    pid = first.solver_pid
    assert our_solver(pid)
    os.kill(pid, signal.SIGSTOP)
    stopped = time.monotonic()
    try:
        _, reclaimed = wait_for("re-claimed", lambda: row(factory, job_id).attempts == 2, STALE + MARGIN + 3)
        # recovered from the stale heartbeat: not before the stale limit, soon after it
        assert STALE - 0.5 <= reclaimed - stopped <= STALE + MARGIN, reclaimed - stopped
        # the stopped process was killed (SIGKILL ends a stopped process), not left to wake up
        wait_for("stopped solver killed", lambda: process_state(pid) in ("gone", "Z"), MARGIN)
        again, _ = wait_for("attempt 2 solving", solving(factory, job_id, 2), 60)
        assert again.solver_pid != pid
        _, done = wait_for("job finished", finished(factory, job_id), 60)
        print(f"re-claimed {reclaimed - stopped:.1f} s, finished {done - stopped:.1f} s after the SIGSTOP")
    finally:
        if our_solver(pid) and process_state(pid) == "T":
            os.kill(pid, signal.SIGKILL)
    assert_done_once(client, run_id, job_id, attempts=2)


def test_a_solver_stopped_before_it_starts_is_covered_only_for_a_grace(app_with: StartApp, template: Template) -> None:
    ids = template[1]
    client = app_with()
    factory = client.app.state.session_factory
    pool = client.app.state.worker_pool
    pool.start_grace_seconds = 3.0
    _, warm = post_run(client, ids["small"], ids["robot"], scheme="frames")
    wait_for("warm-up job", lambda: row(factory, warm).status is JobStatus.SUCCEEDED, 60)
    idle = row(factory, warm).solver_pid
    assert our_solver(idle)
    os.kill(idle, signal.SIGSTOP)           # the pool's idle solver: the next job is handed to it
    try:
        _, job_id = post_run(client, ids["big"], ids["robot"], scheme="full")
        _, claimed = wait_for("claimed", lambda: row(factory, job_id).status is JobStatus.RUNNING, 10)
        time.sleep(STALE + 0.5)             # past the stale limit: still covered (a cold start)
        r = row(factory, job_id)
        assert (r.status, r.attempts, r.solver_pid) == (JobStatus.RUNNING, 1, None)
        _, reclaimed = wait_for("re-claimed", lambda: row(factory, job_id).attempts == 2, 3.0 + STALE + MARGIN + 3)
        assert 3.0 + STALE - 0.5 <= reclaimed - claimed <= 3.0 + STALE + MARGIN, reclaimed - claimed
        wait_for("stopped solver killed", lambda: process_state(idle) in ("gone", "Z"), MARGIN)
        wait_for("job finished", finished(factory, job_id), 60)
    finally:
        if our_solver(idle) and process_state(idle) == "T":
            os.kill(idle, signal.SIGKILL)
    final = row(factory, job_id)
    assert (final.status, final.attempts) == (JobStatus.SUCCEEDED, 2), final.error
    assert stored_results(factory) == 2     # the warm-up run and this one, once each


def test_a_job_past_its_timeout_is_failed_and_the_next_one_runs(app_with: StartApp, template: Template) -> None:
    ids = template[1]
    timeout = 3.0
    client = app_with(job_timeout_seconds=timeout)
    factory = client.app.state.session_factory
    # the long run identifies on 50k poses with a robust loss and validates on 50k others:
    # 7-8 s of solve on an idle machine (more on a loaded one); the small run about 1 s, the
    # imports of a fresh solver process included — the timeout counts from the solver's start
    long_run, long_job = post_run(client, ids["big"], ids["robot"], validation_campaign_id=ids["big2"],
                                  scheme="full", options={"loss": "cauchy"})
    short_run, short_job = post_run(client, ids["small"], ids["robot"], scheme="frames")
    first, started = wait_for("long job started",
                              lambda: row(factory, long_job).solver_pid and row(factory, long_job), 30)
    failed, ended = wait_for("long job failed", finished(factory, long_job), timeout + MARGIN)
    assert failed.status is JobStatus.FAILED and failed.attempts == 1
    assert failed.error.startswith(f"timed out: still running {timeout:g} s after its solver process started it"), \
        failed.error
    assert timeout - 0.3 <= ended - started <= timeout + MARGIN, ended - started
    wait_for("timed-out solver killed", lambda: process_state(first.solver_pid) in ("gone", "Z"), MARGIN)
    done, _ = wait_for("short job finished", finished(factory, short_job), 60)
    assert (done.status, done.attempts, done.error) == (JobStatus.SUCCEEDED, 1, None)
    took = (queue.as_aware(done.finished_at) - queue.as_aware(done.started_at)).total_seconds()
    print(f"timed out {ended - started:.1f} s after its solver started; the next job took {took:.1f} s from its claim")
    again = row(factory, long_job)              # failed for good: not re-queued, not retried
    assert (again.status, again.attempts, again.error) == (JobStatus.FAILED, 1, failed.error)
    assert client.get(f"/api/runs/{long_run}").json()["result"] is None
    assert client.get(f"/api/runs/{short_run}").json()["result"] is not None
    assert stored_results(factory) == 1
