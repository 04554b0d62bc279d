"""A database that stays locked past the busy timeout (SQLite) or the lock timeout (PostgreSQL)
is a 503 with Retry-After (the service is unavailable for a moment), not a 500, and the refused
write stores nothing."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import psycopg
import pytest
from fastapi.testclient import TestClient

from robocal_workbench.backend.core import db
from robocal_workbench.backend.main import create_app
from tests.backend.conftest import Database, make_settings


def test_a_write_that_waits_out_the_busy_timeout_is_a_503(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                          database: Database) -> None:
    pragmas = db._sqlite_pragmas

    def short_wait(dbapi_connection, record) -> None:
        pragmas(dbapi_connection, record)
        dbapi_connection.execute("PRAGMA busy_timeout=200")

    monkeypatch.setattr(db, "_sqlite_pragmas", short_wait)
    monkeypatch.setattr(db, "PG_LOCK_TIMEOUT_MS", 200)
    settings = make_settings(tmp_path)
    with TestClient(create_app(settings)) as c:
        assert c.post("/api/robots", json={"builtin": "ur5"}).status_code == 201
        with another_writer(settings.resolved_database_url()):
            r = c.post("/api/robots", json={"builtin": "rs010n"})
        assert r.status_code == 503, r.text
        assert r.headers["retry-after"] == "2" and "nothing of this request was stored" in r.json()["detail"]
        assert "busy" in r.json()["detail"]
        assert c.get("/api/robots").json()["count"] == 1
        assert c.post("/api/robots", json={"builtin": "rs010n"}).status_code == 201   # and it passes once free


@contextmanager
def another_writer(url: str) -> Iterator[None]:
    """Another connection holding what a new robot's INSERT needs: SQLite's whole database, or
    PostgreSQL's robots table."""
    if url.startswith("sqlite"):
        holder = sqlite3.connect(url.split("///", 1)[1], timeout=0.1)
        holder.execute("BEGIN EXCLUSIVE")
    else:
        holder = psycopg.connect(url.replace("postgresql+psycopg", "postgresql"))
        holder.execute("LOCK TABLE robots IN ACCESS EXCLUSIVE MODE")   # in the transaction psycopg began
    try:
        yield
    finally:
        holder.rollback()
        holder.close()
