"""The job queue on a real SQLite file: concurrent claims, stale recovery, hand-back at
shutdown, cancel, final status written once; per-attempt leases (a recovered attempt's
heartbeat, final status and result write change nothing); and the jobs endpoints."""

from __future__ import annotations

import threading
from datetime import timedelta
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select, update
from sqlalchemy.orm import Session, sessionmaker

from robocal_workbench.backend.core.db import make_engine, make_session_factory, migrate, utcnow
from robocal_workbench.backend.errors import Conflict
from robocal_workbench.backend.models import CampaignRow, JobRow, JobStatus, MeasurementRow, RunRow
from robocal_workbench.backend.worker import queue
from robocal_workbench.backend.worker.tasks import JobContext


@pytest.fixture
def factory(tmp_path: Path) -> sessionmaker[Session]:
    url = f"sqlite:///{tmp_path / 'queue.db'}"
    migrate(url)
    engine = make_engine(url)
    yield make_session_factory(engine)
    engine.dispose()


def enqueue(factory: sessionmaker[Session], n: int = 1, **kw) -> list[int]:
    with factory() as s:
        ids = [queue.enqueue(s, kind="identify", payload={"k": i}, **kw).id for i in range(n)]
        s.commit()
    return ids


def job(factory: sessionmaker[Session], job_id: int) -> JobRow:
    with factory() as s:
        return s.get(JobRow, job_id)


def age_heartbeat(factory: sessionmaker[Session], job_id: int, seconds: float) -> None:
    with factory() as s:
        s.execute(update(JobRow).where(JobRow.id == job_id).values(heartbeat_at=utcnow() - timedelta(seconds=seconds)))
        s.commit()


def test_concurrent_claims_take_every_job_once(factory: sessionmaker[Session]) -> None:
    ids = enqueue(factory, 50)
    claimed: list[list[int]] = [[] for _ in range(8)]
    errors: list[BaseException] = []
    start = threading.Barrier(8)

    def worker(k: int) -> None:
        try:
            start.wait()
            while (c := queue.claim(factory, f"w{k}")) is not None:
                claimed[k].append(c.id)
        except BaseException as exc:  # noqa: BLE001 — reported below
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not errors, errors
    every = [i for c in claimed for i in c]
    assert len(every) == len(set(every)) == 50
    assert sorted(every) == ids
    with factory() as s:
        rows = s.query(JobRow).all()
        assert all(r.status is JobStatus.RUNNING and r.attempts == 1 for r in rows)
        owners = {r.id: r.worker_id for r in rows}
    assert all(owners[i] == f"w{k}" for k, c in enumerate(claimed) for i in c)


def test_claim_takes_the_oldest_and_none_when_empty(factory: sessionmaker[Session]) -> None:
    assert queue.claim(factory, "w") is None
    a, b = enqueue(factory, 2)
    first = queue.claim(factory, "w")
    assert first is not None and first.id == a and first.attempts == 1 and first.payload == {"k": 0}
    assert queue.claim(factory, "w").id == b
    assert queue.claim(factory, "w") is None


def test_stale_running_job_is_requeued_then_failed(factory: sessionmaker[Session]) -> None:
    (jid,) = enqueue(factory, 1, max_attempts=2)
    (fresh,) = enqueue(factory, 1)
    assert queue.claim(factory, "w1").id == jid
    assert queue.claim(factory, "w1").id == fresh
    age_heartbeat(factory, jid, 60)
    assert queue.recover_stale(factory, 10) == [jid]        # the fresh one keeps running
    row = job(factory, jid)
    assert row.status is JobStatus.QUEUED and row.attempts == 1 and row.worker_id is None
    assert "attempt 1 of 2" in row.message
    assert job(factory, fresh).status is JobStatus.RUNNING
    again = queue.claim(factory, "w2")
    assert again.id == jid and again.attempts == 2
    age_heartbeat(factory, jid, 60)
    assert queue.recover_stale(factory, 10) == [jid]
    row = job(factory, jid)
    assert row.status is JobStatus.FAILED and row.finished_at is not None and "2 times" in row.error
    assert queue.recover_stale(factory, 10) == []           # a failed job stays failed
    assert queue.claim(factory, "w3") is None


def test_heartbeat_keeps_a_job_alive_and_stores_progress(factory: sessionmaker[Session]) -> None:
    (jid,) = enqueue(factory)
    lease = queue.claim(factory, "w").lease
    age_heartbeat(factory, jid, 60)
    assert queue.heartbeat(factory, jid, lease=lease, progress=1.7, message="half") is False
    assert queue.recover_stale(factory, 10) == []
    row = job(factory, jid)
    assert row.progress == 1.0 and row.message == "half"    # clamped to 0..1


def test_requeue_own_hands_back_only_this_workers_jobs(factory: sessionmaker[Session]) -> None:
    a, b, c = enqueue(factory, 3)
    queue.claim(factory, "mine")
    queue.claim(factory, "other")
    c_lease = queue.claim(factory, "mine").lease
    queue.finish(factory, c, JobStatus.SUCCEEDED, lease=c_lease)
    assert queue.requeue_own(factory, "mine") == 1          # a; c already finished
    row = job(factory, a)
    assert row.status is JobStatus.QUEUED and row.worker_id is None and row.attempts == 0
    assert job(factory, b).status is JobStatus.RUNNING and job(factory, b).worker_id == "other"
    assert job(factory, c).status is JobStatus.SUCCEEDED
    assert queue.claim(factory, "next").id == a


def test_cancel_queued_and_running(factory: sessionmaker[Session]) -> None:
    a, b = enqueue(factory, 2)
    with factory() as s:
        queue.request_cancel(s, a)
        s.commit()
    row = job(factory, a)
    assert row.status is JobStatus.CANCELLED and row.finished_at is not None
    claimed = queue.claim(factory, "w")
    assert claimed.id == b                                  # the cancelled one is never claimed
    assert queue.heartbeat(factory, b, lease=claimed.lease) is False
    with factory() as s:
        queue.request_cancel(s, b)
        s.commit()
    assert job(factory, b).status is JobStatus.RUNNING and job(factory, b).cancel_requested
    assert queue.heartbeat(factory, b, lease=claimed.lease, progress=0.5) is True
    with factory() as s:
        assert queue.request_cancel(s, 999) is None


def test_finish_is_written_once(factory: sessionmaker[Session]) -> None:
    a, b = enqueue(factory, 2)
    lease = queue.claim(factory, "w").lease
    queue.finish(factory, a, JobStatus.SUCCEEDED, lease=lease, message="done")
    queue.finish(factory, a, JobStatus.FAILED, lease=lease, message="late", error="boom")
    row = job(factory, a)
    assert row.status is JobStatus.SUCCEEDED and row.error is None and row.message == "done" and row.progress == 1.0
    assert queue.finish(factory, b, JobStatus.SUCCEEDED, lease=lease) is False   # still queued: not running
    assert job(factory, b).status is JobStatus.QUEUED


def test_each_claim_gets_a_fresh_lease_and_recovery_clears_it(factory: sessionmaker[Session]) -> None:
    (jid,) = enqueue(factory)
    first = queue.claim(factory, "w1")
    assert len(first.lease) == 32 and int(first.lease, 16) >= 0        # 128 random bits, hex
    row = job(factory, jid)
    assert row.lease == first.lease and row.solver_pid is None
    assert queue.heartbeat(factory, jid, lease=first.lease, solver_pid=4321) is False
    assert job(factory, jid).solver_pid == 4321                          # the solver's first beat
    age_heartbeat(factory, jid, 60)
    assert queue.recover_stale(factory, 10) == [jid]
    row = job(factory, jid)
    assert (row.status, row.lease, row.solver_pid, row.worker_id) == (JobStatus.QUEUED, None, None, None)
    second = queue.claim(factory, "w2")
    assert second.id == jid and second.attempts == 2 and second.lease != first.lease
    assert job(factory, jid).lease == second.lease


def test_writes_of_a_wrong_or_old_lease_change_nothing(factory: sessionmaker[Session]) -> None:
    (jid,) = enqueue(factory)
    old = queue.claim(factory, "w1").lease
    wrong = "0" * 32
    age_heartbeat(factory, jid, 60)
    before = job(factory, jid)
    # a wrong lease: the beat is refused (and tells the attempt to stop), nothing moves
    assert queue.heartbeat(factory, jid, lease=wrong, progress=0.5, message="zombie") is True
    assert queue.finish(factory, jid, JobStatus.SUCCEEDED, lease=wrong, message="zombie") is False
    assert queue.recover(factory, jid, lease=wrong, why="test") is False
    queue.requeue(factory, jid, lease=wrong)
    after = job(factory, jid)
    assert (after.status, after.heartbeat_at, after.progress, after.message, after.attempts, after.lease) == \
        (JobStatus.RUNNING, before.heartbeat_at, 0.0, "started", 1, old)
    # the attempt is lost (counted), the job re-claimed: the old lease is now a wrong one
    assert queue.recover(factory, jid, lease=old, why="its solver stopped beating") is True
    row = job(factory, jid)
    assert row.status is JobStatus.QUEUED and row.lease is None and "attempt 1 of 3" in row.message
    assert "its solver stopped beating" in row.message
    new = queue.claim(factory, "w2")
    assert new.attempts == 2
    assert queue.heartbeat(factory, jid, lease=old, progress=0.9) is True
    assert queue.finish(factory, jid, JobStatus.FAILED, lease=old, error="late") is False
    queue.requeue(factory, jid, lease=old)
    row = job(factory, jid)
    assert (row.status, row.lease, row.progress, row.error, row.attempts) == (JobStatus.RUNNING, new.lease, 0.0,
                                                                            None, 2)
    assert queue.finish(factory, jid, JobStatus.SUCCEEDED, lease=new.lease, message="done") is True
    assert job(factory, jid).status is JobStatus.SUCCEEDED


def test_recover_fails_a_job_after_max_attempts(factory: sessionmaker[Session]) -> None:
    (jid,) = enqueue(factory, max_attempts=1)
    lease = queue.claim(factory, "w").lease
    assert queue.recover(factory, jid, lease=lease, why="its solver process died") is True
    row = job(factory, jid)
    assert row.status is JobStatus.FAILED and row.lease is None and row.finished_at is not None
    assert row.error == "worker lost 1 times (its solver process died)"
    assert queue.claim(factory, "w") is None


def test_an_old_attempts_late_result_write_is_refused(client: TestClient) -> None:
    """identify and simulate: the attempt that was recovered (SIGSTOP, a partition) wakes up
    after the re-run stored its result; its write raises Conflict and stores nothing."""
    from robocal_workbench.backend.services.runs import execute_run
    from robocal_workbench.backend.services.simulate import execute_simulation

    factory = client.app.state.session_factory

    def ctx(claimed: queue.ClaimedJob) -> JobContext:
        return JobContext(job_id=claimed.id, kind=claimed.kind, payload=dict(claimed.payload),
                          session_factory=factory, report=lambda f, m: False, lease=claimed.lease)

    def lose_and_reclaim(job_id: int) -> None:
        age_heartbeat(factory, job_id, 60)
        assert queue.recover_stale(factory, 10) == [job_id]

    def snapshot() -> tuple:
        with factory() as s:
            runs = [(r.id, r.result, r.finished_at) for r in s.scalars(select(RunRow).order_by(RunRow.id))]
            n_meas = s.scalar(select(func.count()).select_from(MeasurementRow))
            camps = [(c.id, c.status, c.n_poses, c.meta)
                     for c in s.scalars(select(CampaignRow).order_by(CampaignRow.id))]
        return runs, n_meas, camps

    rid = client.post("/api/robots", json={"builtin": "ur5"}).json()["id"]
    started = client.post("/api/campaigns/simulate", json={"robot_id": rid, "name": "sim", "n_poses": 40, "seed": 3})
    assert started.status_code == 202, started.text
    campaign_id = started.json()["campaign"]["id"]
    old = queue.claim(factory, "w1")
    lose_and_reclaim(old.id)
    new = queue.claim(factory, "w2")
    execute_simulation(ctx(new))
    assert queue.finish(factory, new.id, JobStatus.SUCCEEDED, lease=new.lease) is True
    before = snapshot()
    assert before[1] == 40
    with pytest.raises(Conflict, match=f"job {old.id}"):
        execute_simulation(ctx(old))
    assert snapshot() == before

    r = client.post("/api/runs", json={"robot_id": rid, "campaign_id": campaign_id, "scheme": "frames"})
    assert r.status_code == 202, r.text
    run_id = r.json()["run"]["id"]
    old = queue.claim(factory, "w1")
    lose_and_reclaim(old.id)
    new = queue.claim(factory, "w2")
    assert (new.id, new.attempts) == (old.id, 2) and new.lease != old.lease
    attempt = ctx(new)
    execute_run(attempt)
    # the result's transaction finished the job: nothing is left for the attempt to finish
    assert attempt.completed and queue.finish(factory, new.id, JobStatus.SUCCEEDED, lease=new.lease) is False
    assert job(factory, new.id).status is JobStatus.SUCCEEDED
    before = snapshot()
    (stored,) = [run for run in before[0] if run[0] == run_id]
    assert stored[1] is not None and stored[2] is not None
    with pytest.raises(Conflict, match=f"job {old.id}"):
        execute_run(ctx(old))
    assert queue.finish(factory, old.id, JobStatus.FAILED, lease=old.lease, error="late") is False
    assert snapshot() == before                    # the new attempt's result, stored once
    with factory() as s:
        assert s.scalar(select(func.count()).select_from(RunRow).where(RunRow.result.is_not(None))) == 1
        row = s.get(JobRow, new.id)
        assert (row.status, row.attempts, row.error) == (JobStatus.SUCCEEDED, 2, None)


def test_jobs_endpoints(client: TestClient) -> None:
    factory = client.app.state.session_factory
    a, b, c = enqueue(factory, 3)
    got = client.get(f"/api/jobs/{a}")
    assert got.status_code == 200
    body = got.json()
    assert body["status"] == "queued" and body["progress"] == 0.0 and body["kind"] == "identify"
    assert set(body) >= {"id", "kind", "status", "progress", "message", "error", "attempts", "created_at",
                         "started_at", "heartbeat_at", "finished_at", "cancel_requested"}
    assert client.get("/api/jobs/999").status_code == 404
    assert client.post("/api/jobs/999/cancel").status_code == 404
    r = client.post(f"/api/jobs/{a}/cancel")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    assert client.post(f"/api/jobs/{a}/cancel").json()["status"] == "cancelled"   # again: unchanged
    queue.claim(factory, "w")    # b
    r = client.post(f"/api/jobs/{b}/cancel")
    assert r.status_code == 200 and r.json()["status"] == "running" and r.json()["cancel_requested"] is True
    c_lease = queue.claim(factory, "w").lease    # c
    queue.finish(factory, c, JobStatus.SUCCEEDED, lease=c_lease)
    r = client.post(f"/api/jobs/{c}/cancel")
    assert r.status_code == 409 and "succeeded" in r.json()["detail"]


def test_cancel_needs_the_token(token_client: TestClient) -> None:
    (a,) = enqueue(token_client.app.state.session_factory)
    assert token_client.post(f"/api/jobs/{a}/cancel").status_code == 401
    assert token_client.get(f"/api/jobs/{a}").status_code == 200
    r = token_client.post(f"/api/jobs/{a}/cancel", headers={"Authorization": "Bearer s3cret"})
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
