"""Fixtures for the service tests: an app on a real SQLite file in a temporary directory."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from robocal_workbench.backend.core.config import Settings
from robocal_workbench.backend.main import create_app
from robocal_workbench.backend.models import CampaignRow, JobRow, MeasurementRow, RobotRow, RunRow

TABLES = (RobotRow, CampaignRow, MeasurementRow, JobRow, RunRow)


def make_settings(tmp_path: Path, **overrides) -> Settings:
    # TestClient reaches the app as http://testserver: that is its Host name here
    base = dict(data_dir=tmp_path / "data", workers=0, seed_demo=False, heartbeat_seconds=0.2,
                stale_after_seconds=2.0, viewer=False, allowed_hosts=["testserver"])
    base.update(overrides)
    return Settings(**base)


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    """No solver processes (workers=0): tests that need jobs to run use `worker_client`."""
    return make_settings(tmp_path)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as c:
        yield c


@pytest.fixture
def worker_client(tmp_path: Path) -> Iterator[TestClient]:
    """An app with one solver process, for end-to-end job tests."""
    with TestClient(create_app(make_settings(tmp_path, workers=1))) as c:
        yield c


@pytest.fixture
def token_client(tmp_path: Path) -> Iterator[TestClient]:
    with TestClient(create_app(make_settings(tmp_path, api_token="s3cret"))) as c:
        yield c


def wait_for_job(client: TestClient, job_id: int, timeout: float = 60.0) -> dict:
    """Poll `GET /api/jobs/{id}` until the job is finished; returns the last JobRead."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/jobs/{job_id}").json()
        if job["status"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} did not finish in {timeout} s: {job}")


def row_counts(client: TestClient) -> dict[str, int]:
    """Rows per table of the app's database."""
    with client.app.state.session_factory() as s:
        return {t.__tablename__: s.scalar(select(func.count()).select_from(t)) for t in TABLES}


def stored_state(client: TestClient) -> tuple:
    """What a refused request must leave alone: row counts (robots, campaigns, measurements,
    jobs, runs), every campaign row, and every path under the job scratch directory."""
    with client.app.state.session_factory() as s:
        counts = tuple(s.scalar(select(func.count()).select_from(t)) for t in TABLES)
        rows = [(c.id, c.status, c.n_poses, c.has_orientation, c.units, c.meta)
                for c in s.scalars(select(CampaignRow).order_by(CampaignRow.id))]
    jobs = client.app.state.settings.data_dir / "jobs"
    return counts, rows, sorted(str(p.relative_to(jobs)) for p in jobs.rglob("*")) if jobs.exists() else []
