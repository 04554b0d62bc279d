"""Engine and session factory; SQLite gets WAL, foreign keys, a busy timeout and durable commits.

Schema changes only through Alembic (`migrations/`), applied at start-up by
`migrate(url)`; `Base.metadata` carries a constraint naming convention so that the
migrations and the models agree on constraint names.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy import CursorResult, MetaData, Result, Table, create_engine, event
from sqlalchemy.engine import Engine
from sqlalchemy.engine.interfaces import DBAPIConnection
from sqlalchemy.orm import DeclarativeBase, Session, sessionmaker
from sqlalchemy.pool import ConnectionPoolEntry

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

MIGRATIONS_DIR = Path(__file__).resolve().parents[2] / "migrations"  # shipped as a package too


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


def utcnow() -> datetime:
    return datetime.now(UTC)


def table_of(row: type[Base]) -> Table:
    """The `Table` a row class is mapped to, for Core `insert` / `update` (SQLAlchemy types
    `__table__` as any `FromClause`; every class here maps one table)."""
    table = row.__table__
    assert isinstance(table, Table), f"{row.__name__} is mapped to a {type(table).__name__}, expected a Table"
    return table


def rowcount(result: Result[*tuple[Any, ...]]) -> int:
    """Rows an UPDATE or DELETE run by `Session.execute` matched (the session types its answer
    as a `Result`; for these statements it is the driver's `CursorResult`)."""
    assert isinstance(result, CursorResult), f"expected a DML statement's CursorResult, got {type(result).__name__}"
    return result.rowcount


def _sqlite_pragmas(dbapi_connection: DBAPIConnection, _record: ConnectionPoolEntry) -> None:
    cur = dbapi_connection.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=10000")
    # FULL: in WAL mode a commit returns once the WAL is synced, so a 201/202 survives a power
    # loss (NORMAL syncs only at checkpoints: the last commits may vanish with the power)
    cur.execute("PRAGMA synchronous=FULL")
    cur.close()


def make_engine(url: str) -> Engine:
    """An engine for `url`; SQLite files get their directory created and the pragmas above."""
    if url.startswith("sqlite"):
        path = url.split("///", 1)[-1]
        if path and path != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 10})
        event.listen(engine, "connect", _sqlite_pragmas)
        return engine
    return create_engine(url, pool_pre_ping=True)


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(bind=engine, expire_on_commit=False)


def migrate(url: str) -> None:
    """`alembic upgrade head` on `url` (the only way the schema is created or changed)."""
    from alembic import command
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", url)
    command.upgrade(cfg, "head")
