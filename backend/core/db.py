"""Engine and session factory; SQLite gets WAL, foreign keys, a busy timeout and durable commits;
PostgreSQL a lock timeout and connections checked before use.

Schema changes only through Alembic (`migrations/`), applied at start-up by
`migrate(url)`; `Base.metadata` carries a constraint naming convention so that the
migrations and the models agree on constraint names.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from datetime import UTC, datetime
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sqlalchemy import CursorResult, Dialect, LargeBinary, MetaData, Result, Table, TypeDecorator, create_engine, event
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

#: the thread pool's default size in the server (anyio's thread limiter): sync routes at once
THREADPOOL_TOKENS = 40
#: SQLite connections kept open (opened on first use), and opened beyond them for a burst
POOL_SIZE, POOL_OVERFLOW = THREADPOOL_TOKENS, 10

#: PostgreSQL connections kept open per process: a server connection is a process of its own, and
#: many workbenches and workers share one server (its max_connections, 100 by default)
PG_POOL_SIZE = 10
#: how long a PostgreSQL statement waits for a lock before it fails, ms (SQLite's busy_timeout)
PG_LOCK_TIMEOUT_MS = 10_000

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


class FloatArray(TypeDecorator[list[float]]):
    """A short list of floats (a pose's joints, a rotation matrix) stored as its float64
    values, little-endian, 8 bytes each (`LargeBinary`): no text to format or parse per value
    (a measurement row's joints were most of a large upload's encoding time as JSON).

    Binds a sequence of numbers, or `bytes` already in this form (`float_bytes`); reads back
    a list of floats. None is SQL NULL."""

    impl = LargeBinary
    cache_ok = True

    def process_bind_param(self, value: Sequence[float] | bytes | None, dialect: Dialect) -> bytes | None:
        if value is None or isinstance(value, bytes):
            return value
        return _packer(len(value)).pack(*value)

    def process_result_value(self, value: bytes | None, dialect: Dialect) -> list[float] | None:
        if value is None:
            return None
        return list(_packer(len(value) // 8).unpack(value))


@cache
def _packer(n: int) -> struct.Struct:
    return struct.Struct(f"<{n}d")


def float_bytes(values: ArrayLike) -> bytes:
    """`values` (numbers, any shape) as `FloatArray` stores them: float64, little-endian, C order."""
    return np.ascontiguousarray(values, dtype="<f8").tobytes()


def float_rows(stored: Sequence[bytes]) -> NDArray[np.float64]:
    """(N, k) float64 of N `FloatArray` values of k floats each, decoded at once (not row by row).

    Raises:
        ValueError: the values do not all hold the same number of floats.
    """
    if not stored:
        return np.zeros((0, 0))
    width = len(stored[0]) // 8
    joined = b"".join(stored)
    if width == 0 or len(joined) != 8 * width * len(stored):
        raise ValueError(f"expected {len(stored)} stored arrays of {width} floats each, got {len(joined)} bytes")
    return np.frombuffer(joined, dtype="<f8").reshape(len(stored), width).astype(float)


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
        # one pooled connection per request thread (Starlette's thread pool runs at most
        # THREADPOOL_TOKENS sync routes at once): a burst of concurrent reads reuses open
        # connections instead of opening and closing overflow ones, each with its pragmas
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 10},
                               pool_size=POOL_SIZE, max_overflow=POOL_OVERFLOW)
        event.listen(engine, "connect", _sqlite_pragmas)
        return engine
    if url.startswith("postgresql"):
        # a lock held past the limit fails the statement (a 503, as SQLite's busy timeout does)
        # instead of holding the request forever; pre-ping: a connection the server dropped (a
        # restart, a network cut) is replaced at checkout, not handed to a request
        return create_engine(url, pool_pre_ping=True, pool_size=PG_POOL_SIZE, max_overflow=POOL_OVERFLOW,
                             connect_args={"options": f"-c lock_timeout={PG_LOCK_TIMEOUT_MS}"})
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
