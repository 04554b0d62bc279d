"""Jobs pushed instead of polled: the event stream of a job (`GET /api/jobs/{id}/events`), the
dispatcher woken by an enqueue, and the solver processes' lower CPU priority.

* a real `robocal serve` (uvicorn, the request guard, a solver process): a T-10 run's stream
  ends with `done` / succeeded, its progress never goes back, the run has its result; the
  solver process runs 10 nice levels below the server, in every thread;
* in-process apps: unknown job 404; a cancelled job's stream ends with `cancelled` — a queued
  one, and a running one whose progress reaches the stream from the solver process (the
  streams' poll set to 30 s, so only the notices can have carried it); no database
  connection held while a stream waits; keep-alive comments; a stream that ends early, or
  when it is told to (a server's shutdown);
* the dispatcher: an enqueue in its process is claimed far sooner than its poll (30 s here),
  and a job inserted by another process is still found by the poll.
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine, insert

from robocal_workbench.backend.core.db import make_engine, make_session_factory, migrate, utcnow
from robocal_workbench.backend.models import JobRow, JobStatus
from robocal_workbench.backend.services import jobs as jobs_service
from robocal_workbench.backend.worker import queue
from robocal_workbench.backend.worker.pool import WorkerPool, lower_priority

from .conftest import make_settings, wait_for_job
from .test_runs_api import add_campaign, add_robot, nominal_robot, post_run, simulated
from .test_server import TOOL, UR5_CSV, Server, running_server

TERMINAL = ("succeeded", "failed", "cancelled")


@dataclass
class Stream:
    """What a client read from one event stream."""

    status: int = 0
    content_type: str = ""
    events: list[tuple[str, dict]] = field(default_factory=list)
    comments: list[str] = field(default_factory=list)
    retry: list[str] = field(default_factory=list)
    ended: bool = False  # the server closed the stream

    def jobs(self) -> list[dict]:
        return [job for _, job in self.events]


def read_stream(lines: Iterator[str], out: Stream, *, until_event: str | None = None) -> Stream:
    """Parse Server-Sent Events from `lines` into `out` (until the server closes the stream,
    or after the first event named `until_event`)."""
    name, data = "message", ""
    for line in lines:
        if line.startswith(":"):
            out.comments.append(line[1:].strip())
        elif line.startswith("retry:"):
            out.retry.append(line[6:].strip())
        elif line.startswith("event:"):
            name = line[6:].strip()
        elif line.startswith("data:"):
            data += line[5:].strip()
        elif line == "" and data:
            out.events.append((name, json.loads(data)))
            if name == until_event:
                return out
            name, data = "message", ""
    out.ended = True
    return out


def follow(client: httpx.Client | TestClient, job_id: int) -> Stream:
    with client.stream("GET", f"/api/jobs/{job_id}/events") as r:
        out = Stream(status=r.status_code, content_type=r.headers.get("content-type", ""))
        if r.status_code == 200:
            read_stream(r.iter_lines(), out)
        return out


def assert_finished_stream(s: Stream, status: str) -> None:
    assert s.status == 200 and s.content_type.startswith("text/event-stream"), s
    assert s.ended and s.events, s
    names = [name for name, _ in s.events]
    assert names[:-1] == ["job"] * (len(names) - 1) and names[-1] == "done", names
    assert s.events[-1][1]["status"] == status, s.events[-1]
    assert all(job["status"] not in TERMINAL for job in s.jobs()[:-1]), s.jobs()


def when(stamp: str | None) -> datetime:
    assert stamp is not None
    return datetime.fromisoformat(stamp)


# --- a real server ---------------------------------------------------------------------------

@dataclass
class RealRun:
    """A T-10 run of the shipped UR5 grid on a real server, followed on its event stream."""

    server: Server
    db: Path
    job_id: int
    run_id: int
    stream: Stream


def ur5_grid_campaign(c: httpx.Client) -> tuple[int, int]:
    """(robot id, campaign id): a UR5 with the shipped 1000-pose grid uploaded, over HTTP."""
    robot = c.post("/api/robots", json={"builtin": "ur5", "tool": TOOL}).json()["id"]
    campaign = c.post("/api/campaigns", json={"name": "grid", "robot_id": robot,
                                              "instrument": "laser_tracker"}).json()["id"]
    with open(UR5_CSV, "rb") as fh:
        assert c.post(f"/api/campaigns/{campaign}/measurements",
                      files={"file": (UR5_CSV.name, fh, "text/csv")}).status_code == 201
    return robot, campaign


@pytest.fixture(scope="module")
def real_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RealRun]:
    tmp = tmp_path_factory.mktemp("events")
    with running_server(tmp / "data", tmp / "server.log") as server, \
            httpx.Client(base_url=server.url, timeout=120) as c:
        robot, campaign = ur5_grid_campaign(c)
        started = c.post("/api/runs", json={"robot_id": robot, "campaign_id": campaign, "scheme": "t10",
                                            "split": {"fraction": 0.8, "seed": 0}})
        assert started.status_code == 202, started.text
        job_id, run_id = started.json()["job"]["id"], started.json()["run"]["id"]
        yield RealRun(server, tmp / "data" / "robocal.db", job_id, run_id, follow(c, job_id))


def test_a_real_runs_stream_ends_with_succeeded_and_its_progress_never_goes_back(real_run: RealRun) -> None:
    s, job_id = real_run.stream, real_run.job_id
    assert_finished_stream(s, "succeeded")
    assert s.retry and all(float(r) > 0 for r in s.retry)
    progress = [job["progress"] for job in s.jobs()]
    assert progress == sorted(progress) and progress[-1] == 1.0, progress
    assert all(job["id"] == job_id and job["attempts"] == 1 for job in s.jobs())
    final = s.jobs()[-1]
    with httpx.Client(base_url=real_run.server.url, timeout=60) as c:
        assert final == c.get(f"/api/jobs/{job_id}").json()   # the last event is the row as it stays
        assert c.get(f"/api/runs/{real_run.run_id}").json()["result"] is not None
        # the stream of a finished job: its final state at once, and the end
        again = follow(c, job_id)
        assert_finished_stream(again, "succeeded")
        assert len(again.events) == 1 and again.jobs()[0] == final
        # unknown and malformed ids over HTTP, through the request guard
        missing = c.get("/api/jobs/987654/events")
        assert missing.status_code == 404 and "987654" in missing.json()["detail"]
        assert c.get("/api/jobs/abc/events").status_code == 404
        assert c.get(f"/api/jobs/{job_id}/events", headers={"Host": "evil.example"}).status_code == 400
    # the pickup: the server's dispatcher was woken by the enqueue (generous: its poll is 0.1 s and a
    # loaded machine is slow; test_an_enqueue_wakes_the_dispatcher bounds it against a 30 s poll)
    assert (when(final["started_at"]) - when(final["created_at"])).total_seconds() < 1.0, final


def test_solver_processes_run_at_a_lower_cpu_priority(real_run: RealRun) -> None:
    with sqlite3.connect(real_run.db) as db:
        (pid,) = db.execute("SELECT solver_pid FROM jobs WHERE id = ?", (real_run.job_id,)).fetchone()
    assert pid is not None and pid != real_run.server.popen.pid
    server_nice = os.getpriority(os.PRIO_PROCESS, real_run.server.popen.pid)
    expected = min(server_nice + 10, 19)
    assert WorkerPool.solver_niceness == 10
    assert os.getpriority(os.PRIO_PROCESS, pid) == expected, (pid, server_nice)
    tasks = Path(f"/proc/{pid}/task")
    if tasks.is_dir():   # Linux: a nice value per thread; the solver's helper threads are lowered too
        threads = [int(t.name) for t in tasks.iterdir()]
        assert len(threads) >= 2
        assert {os.getpriority(os.PRIO_PROCESS, t) for t in threads} == {expected}


def test_lower_priority_only_lowers() -> None:
    with pytest.raises(ValueError, match="expected a number of nice steps >= 0"):
        lower_priority(-1)


# --- in-process apps -------------------------------------------------------------------------

@pytest.fixture
def patient_streams(monkeypatch: pytest.MonkeyPatch) -> None:
    """Streams that poll every 30 s: what reaches them sooner came by a notice."""
    monkeypatch.setattr(jobs_service, "EVENT_TIMING", jobs_service.EventTiming(poll=30.0, keepalive=60.0,
                                                                                lifetime=120.0))


def queued_job(client: TestClient) -> int:
    with client.app.state.session_factory() as s:
        job_id = queue.enqueue(s, kind="identify", payload={"run_id": 0}).id
        s.commit()
    return job_id


def test_unknown_job_is_a_404(client: TestClient) -> None:
    r = client.get("/api/jobs/999/events")
    assert r.status_code == 404 and r.json() == {"detail": "no job with id 999"}
    assert client.get("/api/jobs/0/events").status_code == 422   # ids start at 1


def test_a_queued_jobs_stream_ends_with_cancelled_and_holds_no_connection(client: TestClient,
                                                                          patient_streams: None) -> None:
    job_id = queued_job(client)
    engine = client.app.state.engine
    t0 = time.monotonic()
    with client.stream("GET", f"/api/jobs/{job_id}/events") as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        assert r.headers["cache-control"] == "no-cache"
        lines = r.iter_lines()
        s = read_stream(lines, Stream(status=200, content_type=r.headers["content-type"]), until_event="job")
        assert s.jobs()[0]["status"] == "queued"
        time.sleep(0.3)   # the stream waits now
        assert engine.pool.checkedout() == 0, "a waiting stream must not hold a database connection"
        assert client.post(f"/api/jobs/{job_id}/cancel").json()["status"] == "cancelled"
        read_stream(lines, s)
    assert time.monotonic() - t0 < 10.0   # pushed: the stream's own poll is 30 s
    assert_finished_stream(s, "cancelled")
    assert [job["status"] for job in s.jobs()] == ["queued", "cancelled"]


def test_keepalive_comments_and_a_stream_that_ends_before_the_job(client: TestClient,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(jobs_service, "EVENT_TIMING", jobs_service.EventTiming(poll=0.1, keepalive=0.2,
                                                                                lifetime=0.9, retry=0.25))
    job_id = queued_job(client)
    s = follow(client, job_id)
    assert s.status == 200 and s.ended and s.retry == ["250"]
    assert [name for name, _ in s.events] == ["job"]   # one state, no change: no more events, no `done`
    assert s.comments and all(c == "keep-alive" for c in s.comments)
    with client.app.state.session_factory() as db:
        assert db.get(JobRow, job_id).status is JobStatus.QUEUED   # the job goes on; the client reconnects


def test_open_streams_can_be_ended_for_a_shutdown(client: TestClient, patient_streams: None) -> None:
    job_id = queued_job(client)
    with client.stream("GET", f"/api/jobs/{job_id}/events") as r:
        lines = r.iter_lines()
        s = read_stream(lines, Stream(status=r.status_code), until_event="job")
        assert jobs_service.end_event_streams() == 1
        t0 = time.monotonic()
        read_stream(lines, s)
    assert s.ended and time.monotonic() - t0 < 5.0   # not its 120 s lifetime
    assert [name for name, _ in s.events] == ["job"]   # no `done`: the job goes on, a client reconnects
    assert jobs_service.end_event_streams() == 0


def test_a_running_jobs_progress_is_pushed_from_the_solver_and_cancel_ends_it(worker_client: TestClient,
                                                                            patient_streams: None) -> None:
    factory = worker_client.app.state.session_factory
    nominal = nominal_robot()
    robot_id = add_robot(factory, nominal)
    # a long solve: many poses, large errors and a robust loss (seconds of iterations)
    ident, valid = simulated(nominal, 5000, 50, seed=3, sigma=(3.0, math.radians(0.5)))
    cid, vid = add_campaign(factory, robot_id, ident), add_campaign(factory, robot_id, valid)
    created = post_run(worker_client, robot_id=robot_id, campaign_id=cid, validation_campaign_id=vid,
                       scheme="full", options={"loss": "soft_l1"})
    job_id = created["job"]["id"]
    with worker_client.stream("GET", f"/api/jobs/{job_id}/events") as r:
        lines = r.iter_lines()
        s = Stream(status=r.status_code, content_type=r.headers["content-type"])
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            read_stream(lines, s, until_event="job")
            iterating = [j["progress"] for j in s.jobs() if j["status"] == "running" and 0 < j["progress"] < 1]
            if len(set(iterating)) >= 2:
                break
        assert len(set(iterating)) >= 2, s.jobs()   # progress of the solver process, as it happened
        assert worker_client.post(f"/api/jobs/{job_id}/cancel").json()["cancel_requested"] is True
        read_stream(lines, s)
    assert_finished_stream(s, "cancelled")
    assert any(j["cancel_requested"] for j in s.jobs()[:-1])   # the request itself was an event
    progress = [j["progress"] for j in s.jobs()]
    assert progress == sorted(progress), progress
    assert s.jobs()[-1] == wait_for_job(worker_client, job_id)


# --- the dispatcher ----------------------------------------------------------------------------

@pytest.fixture
def pool_polling_every(tmp_path: Path) -> Iterator[Callable[[float], WorkerPool]]:
    """A started `WorkerPool` (one solver process) whose dispatcher polls every `seconds`."""
    started: list[tuple[WorkerPool, Engine]] = []

    def start(seconds: float) -> WorkerPool:
        settings = make_settings(tmp_path, workers=1)
        url = settings.resolved_database_url()
        settings.data_dir.mkdir(parents=True)
        migrate(url)
        engine = make_engine(url)
        pool = WorkerPool(settings, make_session_factory(engine))
        pool.poll_seconds = seconds
        started.append((pool, engine))
        pool.start()
        time.sleep(0.5)   # its first look at the empty queue is done: it waits for a notice or its poll
        return pool

    yield start
    for pool, engine in started:
        pool.stop()
        engine.dispose()


def claimed_row(pool: WorkerPool, job_id: int, timeout: float) -> JobRow:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with pool.factory() as s:
            row = s.get(JobRow, job_id)
            if row is not None and row.status is not JobStatus.QUEUED:
                return row
        time.sleep(0.02)
    raise AssertionError(f"job {job_id} not claimed in {timeout} s")


def test_an_enqueue_wakes_the_dispatcher(pool_polling_every: Callable[[float], WorkerPool]) -> None:
    pool = pool_polling_every(30.0)
    with pool.factory() as s:
        job_id = queue.enqueue(s, kind="identify", payload={"run_id": 0}).id
        s.commit()
    row = claimed_row(pool, job_id, timeout=10.0)
    started_at, created_at = queue.as_aware(row.started_at), queue.as_aware(row.created_at)
    assert started_at is not None and created_at is not None
    picked_up = (started_at - created_at).total_seconds()
    assert 0 <= picked_up < 2.0, picked_up   # far less than the 30 s poll, even on a loaded machine


def test_a_job_written_by_another_process_is_found_by_the_poll(
        pool_polling_every: Callable[[float], WorkerPool]) -> None:
    pool = pool_polling_every(0.2)
    # a row written without a notice, as a `robocal serve --workers 0` elsewhere writes it
    with pool.factory() as s:
        job_id = s.execute(insert(JobRow).values(kind="identify", payload={"run_id": 0}, status=JobStatus.QUEUED,
                                                 max_attempts=1, progress=0.0, message="queued", attempts=0,
                                                 cancel_requested=False, created_at=utcnow())
                           .returning(JobRow.id)).scalar_one()
        s.commit()
    claimed_row(pool, job_id, timeout=10.0)


def test_notices_reach_subscribers_only_after_the_commit(tmp_path: Path) -> None:
    from robocal_workbench.backend.worker import notify

    url = f"sqlite:///{tmp_path / 'q.db'}"
    migrate(url)
    engine = make_engine(url)
    factory = make_session_factory(engine)
    heard: list[tuple[int, bool]] = []
    lock = threading.Lock()

    def listener(job_id: int, claimable: bool) -> None:
        with lock:
            heard.append((job_id, claimable))

    unsubscribe = notify.subscribe(listener)
    try:
        with factory() as s:
            a = queue.enqueue(s, kind="identify", payload={}).id
            assert heard == []           # flushed, not committed: nobody may claim it yet
            s.commit()
        assert heard == [(a, True)]
        with factory() as s:
            queue.enqueue(s, kind="identify", payload={})
            s.rollback()
        assert heard == [(a, True)]      # rolled back: no job, no notice
        with factory() as s:
            queue.request_cancel(s, a)
            s.commit()
        assert heard == [(a, True), (a, False)]
    finally:
        unsubscribe()
        engine.dispose()


def test_a_page_following_a_job_does_not_hold_the_server_at_shutdown(tmp_path: Path) -> None:
    """SIGTERM with an event stream open: `robocal serve` ends the streams first (the page
    reconnects later), so it stops within seconds, not after uvicorn's 10 s graceful timeout."""
    with running_server(tmp_path / "data", tmp_path / "server.log", args=("--workers", "0")) as server, \
            httpx.Client(base_url=server.url, timeout=30) as c:
        robot, campaign = ur5_grid_campaign(c)
        started = c.post("/api/runs", json={"robot_id": robot, "campaign_id": campaign, "scheme": "full"})
        assert started.status_code == 202, started.text
        job_id = started.json()["job"]["id"]  # no solver process: it stays queued, its stream open
        opened = threading.Event()
        ended: list[float] = []

        def watch() -> None:
            with httpx.Client(base_url=server.url, timeout=60) as w, \
                    w.stream("GET", f"/api/jobs/{job_id}/events") as r:
                for line in r.iter_lines():
                    if line.startswith("event:"):
                        opened.set()
            ended.append(time.monotonic())

        t = threading.Thread(target=watch, daemon=True)
        t.start()
        assert opened.wait(20), "the stream sent no event"
        t0 = time.monotonic()
        # uvicorn shuts down gracefully, then re-raises the signal it caught: −SIGTERM
        assert server.terminate(timeout=30) in (0, -15), server.output()[-2000:]
        took = time.monotonic() - t0
        assert "Application shutdown complete" in server.output()
        t.join(10)
    assert took < 5.0, f"shutdown took {took:.1f} s with a stream open"
    assert ended and ended[0] - t0 < 5.0
