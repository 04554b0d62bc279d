"""The schema comes only from Alembic: `upgrade head` on an empty SQLite file must give exactly
the ORM models' schema, and every connection `make_engine` hands out carries the pragmas the
service relies on (WAL for concurrent readers during a solve, enforced foreign keys, a busy
timeout instead of 'database is locked', synchronous=FULL so that a commit is on disk when the
answer leaves)."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.config import Config
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import inspect, text
from sqlalchemy.exc import IntegrityError

from robocal_workbench.backend import models  # noqa: F401  (registers the tables)
from robocal_workbench.backend.core.db import MIGRATIONS_DIR, Base, make_engine, migrate

TABLES = {"robots", "campaigns", "measurements", "jobs", "runs"}


def _config(url: str) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", url)
    return cfg


def _url(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'schema.db'}"


def test_one_head_and_a_linear_history() -> None:
    script = ScriptDirectory.from_config(_config("sqlite://"))
    assert len(script.get_heads()) == 1, f"branched migrations: heads {script.get_heads()}"
    revisions = list(script.walk_revisions())
    assert revisions, "no migration found"
    assert revisions[-1].down_revision is None


def test_upgrade_head_gives_exactly_the_models_schema(tmp_path: Path) -> None:
    url = _url(tmp_path)
    command.upgrade(_config(url), "head")
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            ctx = MigrationContext.configure(conn, opts={"compare_type": True, "compare_server_default": True,
                                                         "render_as_batch": True})
            diff = compare_metadata(ctx, Base.metadata)
            tables = set(inspect(conn).get_table_names())
            head = ctx.get_current_revision()
        assert diff == [], f"migrations and models disagree: {diff}"
        assert tables == TABLES | {"alembic_version"}
        assert head == ScriptDirectory.from_config(_config(url)).get_current_head()
    finally:
        engine.dispose()


def test_compare_metadata_does_see_a_difference(tmp_path: Path) -> None:
    """The comparison above can fail: an empty database differs by every table."""
    url = _url(tmp_path)
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
        added = {d[1].name for d in diff if d[0] == "add_table"}
        assert added == TABLES
    finally:
        engine.dispose()


def test_downgrade_to_base_and_upgrade_again(tmp_path: Path) -> None:
    url = _url(tmp_path)
    cfg = _config(url)
    command.upgrade(cfg, "head")
    command.downgrade(cfg, "base")
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            assert set(inspect(conn).get_table_names()) <= {"alembic_version"}
    finally:
        engine.dispose()
    migrate(url)  # what the app runs at start-up; twice is harmless
    migrate(url)
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            assert set(inspect(conn).get_table_names()) == TABLES | {"alembic_version"}
    finally:
        engine.dispose()


def test_every_connection_has_wal_foreign_keys_busy_timeout_and_full_sync(tmp_path: Path) -> None:
    url = _url(tmp_path)
    migrate(url)
    engine = make_engine(url)
    try:
        with engine.connect() as a, engine.connect() as b:  # two pooled connections at once
            for conn in (a, b):
                assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
                assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
                assert conn.execute(text("PRAGMA busy_timeout")).scalar() == 10000
                # 2 = FULL: with WAL, the log is synced at every commit (NORMAL = 1 is not)
                assert conn.execute(text("PRAGMA synchronous")).scalar() == 2
    finally:
        engine.dispose()
    # WAL is a property of the file: a plain sqlite3 connection sees it too
    with sqlite3.connect(tmp_path / "schema.db") as raw:
        assert raw.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_foreign_keys_are_enforced(tmp_path: Path) -> None:
    url = _url(tmp_path)
    migrate(url)
    engine = make_engine(url)
    try:
        with pytest.raises(IntegrityError, match="FOREIGN KEY"), engine.begin() as conn:
            conn.execute(text("INSERT INTO measurements (campaign_id, seq, pose_id, q, x, y, z) "
                              "VALUES (12345, 0, 'p0', '[0,0,0,0,0,0]', 0, 0, 0)"))
        with engine.connect() as conn:
            assert conn.execute(text("SELECT count(*) FROM measurements")).scalar() == 0
    finally:
        engine.dispose()


def test_make_engine_creates_the_data_directory(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'nested' / 'dir' / 'robocal.db'}"
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            conn.execute(text("SELECT 1"))
        assert (tmp_path / "nested" / "dir" / "robocal.db").exists()
    finally:
        engine.dispose()
