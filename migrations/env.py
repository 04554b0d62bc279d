"""Alembic environment: the URL comes from the caller (`backend.core.db.migrate`) or from
ROBOCAL_DATABASE_URL; SQLite uses batch mode so ALTERs work."""

from __future__ import annotations

import os

from alembic import context
from sqlalchemy import engine_from_config, pool, text

from robocal_workbench.backend import models  # noqa: F401  (registers the tables on Base.metadata)
from robocal_workbench.backend.core.db import Base

config = context.config
url = config.get_main_option("sqlalchemy.url") or os.environ.get("ROBOCAL_DATABASE_URL")
if not url:  # by hand: the workbench's own default database
    from robocal_workbench.backend.core.config import Settings

    url = Settings().resolved_database_url()
target_metadata = Base.metadata
MIGRATION_LOCK = 0x726F626F63616C  # "robocal": the advisory lock key of a migration on PostgreSQL


def run_migrations_offline() -> None:
    context.configure(url=url, target_metadata=target_metadata, literal_binds=True, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    connectable = engine_from_config({"sqlalchemy.url": url}, prefix="sqlalchemy.", poolclass=pool.NullPool)
    with connectable.connect() as connection:
        context.configure(connection=connection, target_metadata=target_metadata, render_as_batch=True)
        with context.begin_transaction():
            if connection.dialect.name == "postgresql":
                # several processes start on one database (a workbench and its workers): the
                # first migrates, the others wait here and then find the schema at head
                connection.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": MIGRATION_LOCK})
            context.run_migrations()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
