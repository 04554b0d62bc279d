"""The schema comes only from Alembic: `upgrade head` on an empty database (a SQLite file, a
PostgreSQL database) must give exactly the ORM models' schema, the downgrade to base and the
upgrade again must work on both, and every connection `make_engine` hands out carries the pragmas the
service relies on (WAL for concurrent readers during a solve, enforced foreign keys, a busy
timeout instead of 'database is locked', synchronous=FULL so that a commit is on disk when the
answer leaves)."""

from __future__ import annotations

import json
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

from robocal.io.robot_file import robot_from_dict, robot_to_dict
from robocal.library import load_robot
from robocal.schemes import schemes_for
from robocal_workbench.backend import models  # noqa: F401  (registers the tables)
from robocal_workbench.backend.core.db import MIGRATIONS_DIR, PG_LOCK_TIMEOUT_MS, Base, make_engine, migrate

from .conftest import Database

TABLES = {"robots", "campaigns", "measurements", "jobs", "runs", "plans"}


def _config(url: str) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", url)
    return cfg


def _url(tmp_path: Path, database: Database) -> str:
    """A database with no table yet: the file schema.db on SQLite, a new database on PostgreSQL."""
    return database.empty_url(tmp_path / "schema.db")


@pytest.mark.databases("sqlite")  # the scripts alone
def test_one_head_and_a_linear_history() -> None:
    script = ScriptDirectory.from_config(_config("sqlite://"))
    assert len(script.get_heads()) == 1, f"branched migrations: heads {script.get_heads()}"
    revisions = list(script.walk_revisions())
    assert revisions, "no migration found"
    assert revisions[-1].down_revision is None


def test_upgrade_head_gives_exactly_the_models_schema(tmp_path: Path, database: Database) -> None:
    url = _url(tmp_path, database)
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


def test_compare_metadata_does_see_a_difference(tmp_path: Path, database: Database) -> None:
    """The comparison above can fail: an empty database differs by every table."""
    url = _url(tmp_path, database)
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
        added = {d[1].name for d in diff if d[0] == "add_table"}
        assert added == TABLES
    finally:
        engine.dispose()


def test_downgrade_to_base_and_upgrade_again(tmp_path: Path, database: Database) -> None:
    url = _url(tmp_path, database)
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


@pytest.mark.databases("sqlite")  # SQLite's pragmas
def test_every_connection_has_wal_foreign_keys_busy_timeout_and_full_sync(tmp_path: Path, database: Database) -> None:
    url = _url(tmp_path, database)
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


def test_foreign_keys_are_enforced(tmp_path: Path, database: Database) -> None:
    url = _url(tmp_path, database)
    migrate(url)
    engine = make_engine(url)
    try:
        with pytest.raises(IntegrityError, match=r"(?i)foreign key"), engine.begin() as conn:
            conn.execute(text("INSERT INTO measurements (campaign_id, seq, pose_id, q, x, y, z) "
                              "VALUES (12345, 0, 'p0', '[0,0,0,0,0,0]', 0, 0, 0)"))
        with engine.connect() as conn:
            assert conn.execute(text("SELECT count(*) FROM measurements")).scalar() == 0
    finally:
        engine.dispose()


@pytest.mark.databases("postgresql")
def test_every_postgresql_connection_waits_for_a_lock_only_so_long(tmp_path: Path, database: Database) -> None:
    """PostgreSQL's answer to SQLite's busy timeout: a statement waiting for a lock longer than
    `PG_LOCK_TIMEOUT_MS` fails (a 503 in the service), instead of holding its request forever."""
    url = _url(tmp_path, database)
    migrate(url)
    engine = make_engine(url)
    try:
        with engine.connect() as a, engine.connect() as b:
            for conn in (a, b):
                ms = conn.execute(text("SELECT setting FROM pg_settings WHERE name = 'lock_timeout'")).scalar()
                assert int(ms) == PG_LOCK_TIMEOUT_MS
    finally:
        engine.dispose()


@pytest.mark.databases("sqlite")  # the SQLite file's directory
def test_make_engine_creates_the_data_directory(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'nested' / 'dir' / 'robocal.db'}"
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            conn.execute(text("SELECT 1"))
        assert (tmp_path / "nested" / "dir" / "robocal.db").exists()
    finally:
        engine.dispose()


BEFORE_0006 = "3f8a61c2d9e4"


@pytest.mark.databases("sqlite")  # its 0005 rows are written in SQLite's literals
def test_0006_gives_builtins_their_profile_and_runs_their_labels(tmp_path: Path, database: Database) -> None:
    """A 0005 database: built-in robots stored before robot files named a controller profile
    (a UR5, an RS010N), a robot file without one, and runs of each. After the upgrade the
    built-ins name their profiles, every run records its robot's profile and the label robocal
    gives its scheme today (`schemes_for`), and the downgrade takes the columns away again."""
    url = _url(tmp_path, database)
    cfg = _config(url)
    command.upgrade(cfg, BEFORE_0006)

    def old_spec(name: str) -> dict:
        spec = robot_to_dict(load_robot(name))
        del spec["controller"]
        return spec

    ur5, rs010n = old_spec("ur5"), old_spec("rs010n")
    eighteen = {**old_spec("ur5"), "compensable": old_spec("ur5")["compensable"][:18]}
    engine = make_engine(url)
    try:
        with engine.begin() as conn:
            def add(sql: str, **values) -> int:
                return conn.execute(text(sql + " RETURNING id"), values).scalar_one()

            robots = {}
            for key, source, spec in (("ur5", "builtin:ur5", ur5), ("rs010n", "builtin:rs010n", rs010n),
                                      ("file", "robot_file", rs010n), ("eighteen", "builtin:ur5", eighteen)):
                robots[key] = add("INSERT INTO robots (name, convention, n_joints, spec, source, locked, version, "
                                  "created_at) VALUES (:n, 'mdh', 6, :spec, :source, 1, 1, '2026-12-14 00:00:00')",
                                  n=key, spec=json.dumps(spec), source=source)
            campaign = add("INSERT INTO campaigns (name, robot_id, instrument, frame_notes, status, n_poses, "
                           "has_orientation, units, meta, created_at) VALUES ('c', :r, 'simulated', '', 'closed', 0, "
                           "0, '{}', '{}', '2026-12-14 00:00:00')", r=robots["ur5"])
            runs = {}
            for robot, scheme in (("ur5", "d10"), ("ur5", "t10"), ("ur5", "full"), ("rs010n", "t10"),
                                  ("file", "d10"), ("eighteen", "d10"), ("rs010n", "target")):
                runs[robot, scheme] = add("INSERT INTO runs (robot_id, campaign_id, scheme, options, created_at) "
                                          "VALUES (:r, :c, :s, '{}', '2026-12-14 00:00:00')",
                                          r=robots[robot], c=campaign, s=scheme)
        command.upgrade(cfg, "head")
        with engine.connect() as conn:
            columns = {t: {c["name"]: c for c in inspect(conn).get_columns(t)} for t in ("robots", "runs")}
            specs = {i: json.loads(s) for i, s in conn.execute(text("SELECT id, spec FROM robots")).all()}
            got = {i: (c, lbl) for i, c, lbl in conn.execute(text("SELECT id, controller, scheme_label FROM runs"))}
    finally:
        engine.dispose()

    assert columns["robots"]["urdf_source"]["nullable"] is True
    assert columns["runs"]["controller"]["nullable"] is False and columns["runs"]["scheme_label"]["nullable"] is False
    controllers = {k: specs[robots[k]].get("controller") for k in robots}
    assert controllers == {"ur5": "ur", "rs010n": "seed002", "file": None, "eighteen": "ur"}   # not a built-in row
    assert {k: got[i] for k, i in runs.items()} == {
        ("ur5", "d10"): ("ur", "direct (24)"), ("ur5", "t10"): ("ur", "re-identified (24)"),
        ("ur5", "full"): ("ur", "full"), ("rs010n", "t10"): ("seed002", "T-10"), ("file", "d10"): ("dh-table", "D-10"),
        ("eighteen", "d10"): ("ur", "direct (18)"), ("rs010n", "target"): ("seed002", "target")}
    for (robot, scheme), i in runs.items():   # the frozen templates say what robocal says today
        labels = {s.name: s.label for s in schemes_for(robot_from_dict(specs[robots[robot]]))}
        assert got[i] == (robot_from_dict(specs[robots[robot]]).controller, labels[scheme]), (robot, scheme)

    command.downgrade(cfg, BEFORE_0006)
    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            assert "urdf_source" not in {c["name"] for c in inspect(conn).get_columns("robots")}
            assert not {"controller", "scheme_label"} & {c["name"] for c in inspect(conn).get_columns("runs")}
            assert conn.execute(text("SELECT count(*) FROM runs")).scalar() == len(runs)
    finally:
        engine.dispose()
    command.upgrade(cfg, "head")
