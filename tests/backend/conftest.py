"""Fixtures for the service tests: an app on a real database — a SQLite file in a temporary
directory, and the same test again on a real PostgreSQL server.

Every test here runs once per database in `DATABASES` (the parameter `database`), unless it is
marked `@pytest.mark.databases("sqlite")` (a test about SQLite itself, or one that uses no
database). On PostgreSQL each data directory a test names gets its own database, copied from a
migrated template, as each gets its own SQLite file (`Database.url_for`); the server is one
throw-away cluster for the whole session (`tests/pg_server.py`). Without PostgreSQL's server
binaries those runs are skipped, or fail when ROBOCAL_REQUIRE_POSTGRES=1 (CI).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from robocal_workbench.backend.core.config import Settings
from robocal_workbench.backend.main import create_app
from robocal_workbench.backend.models import CampaignRow, JobRow, MeasurementRow, RobotRow, RunRow

from ..pg_server import PostgresServer, start_server

TABLES = (RobotRow, CampaignRow, MeasurementRow, JobRow, RunRow)
DATABASES = ("sqlite", "postgresql")


@dataclass
class Database:
    """The database of one test: its kind, and on PostgreSQL the databases it handed out."""

    name: str
    server: PostgresServer | None = None
    _made: dict[Path, str] = field(default_factory=dict)

    def url_for(self, data_dir: Path, *, copy_of: str | None = None) -> str:
        """The database URL of an app whose data directory is `data_dir` (the same one each time);
        on PostgreSQL a new database is made at the first call, a copy of the database named
        `copy_of` if given (its SQLite counterpart: a copied data directory)."""
        if self.server is None:
            return f"sqlite:///{(Path(data_dir) / 'robocal.db').resolve()}"
        key = Path(data_dir).resolve()
        if key not in self._made:
            self._made[key] = self.server.new_database() if copy_of is None else self.server.new_database(
                template=copy_of)
        return self.server.url(self._made[key])

    def empty_url(self, path: Path) -> str:
        """A URL of a database with no table yet (the migrations' own tests); SQLite: the file `path`."""
        if self.server is None:
            return f"sqlite:///{Path(path).resolve()}"
        name = self.server.empty_database()
        self._made[Path(path).resolve()] = name
        return self.server.url(name)

    def env_for(self, data_dir: Path) -> dict[str, str]:
        """The environment that points a `robocal` subprocess on `data_dir` at this test's database
        (nothing on SQLite: the data directory holds its file)."""
        return {} if self.server is None else {"ROBOCAL_DATABASE_URL": self.url_for(data_dir)}

    def drop(self) -> None:
        if self.server is not None:
            for name in self._made.values():
                self.server.drop_database(name)
        self._made.clear()


_current: Database | None = None  # the running test's (make_settings reads it)


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "database" in metafunc.fixturenames:
        marker = metafunc.definition.get_closest_marker("databases")
        names = marker.args if marker else DATABASES
        unknown = set(names) - set(DATABASES)
        assert not unknown, f"{metafunc.definition.nodeid}: unknown databases {sorted(unknown)}"
        metafunc.parametrize("database", names, indirect=True)


@pytest.fixture(scope="session")
def pg_server() -> Iterator[PostgresServer]:
    try:
        server = start_server()
    except RuntimeError as exc:
        if os.environ.get("ROBOCAL_REQUIRE_POSTGRES") == "1":
            pytest.fail(f"PostgreSQL is required here (ROBOCAL_REQUIRE_POSTGRES=1): {exc}")
        pytest.skip(f"no PostgreSQL server: {exc}")
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(autouse=True)
def database(request: pytest.FixtureRequest) -> Iterator[Database]:
    """This test's database (see the module docstring); `make_settings` uses it."""
    global _current
    name = getattr(request, "param", "sqlite")
    db = Database(name, request.getfixturevalue("pg_server") if name == "postgresql" else None)
    _current = db
    try:
        yield db
    finally:
        _current = None
        db.drop()


def current_database() -> Database:
    """The running test's database (SQLite outside the service tests)."""
    return _current if _current is not None else Database("sqlite")


def make_settings(tmp_path: Path, **overrides) -> Settings:
    # TestClient reaches the app as http://testserver: that is its Host name here
    base = dict(data_dir=tmp_path / "data", workers=0, seed_demo=False, heartbeat_seconds=0.2,
                stale_after_seconds=2.0, viewer=False, allowed_hosts=["testserver"])
    base.update(overrides)
    if "database_url" not in overrides and _current is not None and _current.server is not None:
        base["database_url"] = _current.url_for(Path(base["data_dir"]))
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
