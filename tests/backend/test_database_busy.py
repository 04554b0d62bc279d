"""A database that stays locked past the busy timeout is a 503 with Retry-After (the service is
unavailable for a moment), not a 500, and the refused write stores nothing."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from robocal_workbench.backend.core import db
from robocal_workbench.backend.main import create_app
from tests.backend.conftest import make_settings


def test_a_write_that_waits_out_the_busy_timeout_is_a_503(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pragmas = db._sqlite_pragmas

    def short_wait(dbapi_connection, record) -> None:
        pragmas(dbapi_connection, record)
        dbapi_connection.execute("PRAGMA busy_timeout=200")

    monkeypatch.setattr(db, "_sqlite_pragmas", short_wait)
    settings = make_settings(tmp_path)
    with TestClient(create_app(settings)) as c:
        assert c.post("/api/robots", json={"builtin": "ur5"}).status_code == 201
        holder = sqlite3.connect(settings.data_dir / "robocal.db", timeout=0.1)
        holder.execute("BEGIN EXCLUSIVE")   # another writer holds the database
        try:
            r = c.post("/api/robots", json={"builtin": "rs010n"})
        finally:
            holder.rollback()
            holder.close()
        assert r.status_code == 503, r.text
        assert r.headers["retry-after"] == "2" and "nothing of this request was stored" in r.json()["detail"]
        assert c.get("/api/robots").json()["count"] == 1
        assert c.post("/api/robots", json={"builtin": "rs010n"}).status_code == 201   # and it passes once free
