"""A throw-away PostgreSQL server for the tests: Debian's server binaries, a cluster made by
`initdb` in a temporary directory, listening on a free loopback port, stopped and removed at
the end. Nothing of the machine's own clusters is touched.

The server runs with fsync off (a test database need not survive a power loss; the tests of
durability are SQLite's), `max_connections` for many apps at once, and trust authentication
on loopback for the one role `robocal`. PostgreSQL refuses to run as root: under root (CI) the
cluster belongs to the `postgres` system user that Debian's package creates, and the server
commands run as that user (`runuser`).

Each test database is a copy of a template migrated once (`CREATE DATABASE … TEMPLATE`), so a
test starts on the current schema in a few milliseconds.
"""

from __future__ import annotations

import contextlib
import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

ROLE = "robocal"
TEMPLATE = "robocal_template"


def server_bindir() -> Path | None:
    """The directory of `initdb`, `pg_ctl` and `postgres` (Debian keeps them off PATH, under
    /usr/lib/postgresql/<major>/bin; the newest major wins), or None when no server is installed."""
    for name in ("initdb", "pg_ctl"):
        found = shutil.which(name)
        if found and (Path(found).parent / "postgres").exists():
            return Path(found).parent
    majors = sorted(glob.glob("/usr/lib/postgresql/*/bin/postgres"), key=lambda p: int(Path(p).parts[4]))
    return Path(majors[-1]).parent if majors else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class PostgresServer:
    """A running throw-away server; `url(name)` is the SQLAlchemy URL of database `name`."""

    bindir: Path
    root: Path
    port: int
    user: str | None  # the system user the server runs as (None: this process's user)
    _next: int = field(default=0, repr=False)

    @property
    def datadir(self) -> Path:
        return self.root / "data"

    def url(self, database: str) -> str:
        return f"postgresql+psycopg://{ROLE}@127.0.0.1:{self.port}/{database}"

    def _run(self, *argv: str) -> subprocess.CompletedProcess[str]:
        cmd = list(argv) if self.user is None else ["runuser", "-u", self.user, "--", *argv]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)

    def execute(self, sql: str, database: str = "postgres") -> None:
        """Run one statement outside a transaction (CREATE / DROP DATABASE)."""
        import psycopg

        with psycopg.connect(host="127.0.0.1", port=self.port, user=ROLE, dbname=database,
                             autocommit=True) as conn:
            conn.execute(sql)  # type: ignore[arg-type]  # a test's own literal statements

    def new_database(self, prefix: str = "t", template: str = TEMPLATE) -> str:
        """A fresh database, a copy of `template` (by default the migrated, empty schema);
        returns its name. Nobody may be connected to `template` meanwhile."""
        self._next += 1
        name = f"{prefix}_{os.getpid()}_{self._next}"
        self.execute(f'CREATE DATABASE "{name}" TEMPLATE "{template}"')
        return name

    def empty_database(self, prefix: str = "e") -> str:
        """A fresh database without any table (for the migrations' own tests)."""
        self._next += 1
        name = f"{prefix}_{os.getpid()}_{self._next}"
        self.execute(f'CREATE DATABASE "{name}" TEMPLATE template0')
        return name

    def drop_database(self, name: str) -> None:
        # WITH (FORCE): a test's engine, or a solver process it started, may still hold connections
        self.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')

    def stop(self) -> None:
        self._run(str(self.bindir / "pg_ctl"), "-D", str(self.datadir), "-m", "immediate", "-w", "stop")
        shutil.rmtree(self.root, ignore_errors=True)


def start_server() -> PostgresServer:
    """initdb, start, create the migrated template. Raises RuntimeError with the server's own
    words when any step fails."""
    bindir = server_bindir()
    if bindir is None:
        raise RuntimeError("no PostgreSQL server binaries (Debian package `postgresql`)")
    user = None
    root = Path(tempfile.mkdtemp(prefix="robocal-pg-"))
    if os.geteuid() == 0:
        user = "postgres"
        try:
            entry = pwd.getpwnam(user)
        except KeyError:
            raise RuntimeError("running as root and there is no `postgres` user to run the server as") from None
        os.chown(root, entry.pw_uid, entry.pw_gid)
    server = PostgresServer(bindir=bindir, root=root, port=_free_port(), user=user)
    steps = (
        [str(bindir / "initdb"), "-D", str(server.datadir), "-U", ROLE, "--auth=trust", "-E", "UTF8",
         "--locale=C", "--no-sync"],
        [str(bindir / "pg_ctl"), "-D", str(server.datadir), "-l", str(root / "server.log"), "-w", "-t", "60",
         "-o", " ".join((f"-p {server.port}", "-c listen_addresses=127.0.0.1",
                         f"-c unix_socket_directories={root}", "-c fsync=off", "-c synchronous_commit=off",
                         "-c full_page_writes=off", "-c max_connections=400", "-c shared_buffers=64MB")),
         "start"],
    )
    for argv in steps:
        done = server._run(*argv)
        if done.returncode != 0:
            log = (root / "server.log").read_text() if (root / "server.log").exists() else ""
            shutil.rmtree(root, ignore_errors=True)
            raise RuntimeError(f"{Path(argv[0]).name} failed ({done.returncode}): {done.stderr.strip()} {log[-2000:]}")
    try:
        _migrated_template(server)
    except Exception:
        server.stop()
        raise
    return server


def _migrated_template(server: PostgresServer) -> None:
    from robocal_workbench.backend.core.db import migrate

    deadline = time.monotonic() + 30
    while True:  # `pg_ctl -w` waits for the socket; a first connection may still race the start-up
        try:
            server.execute(f"CREATE DATABASE {TEMPLATE}")
            break
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    migrate(server.url(TEMPLATE))


@contextlib.contextmanager
def running_server() -> Iterator[PostgresServer]:
    server = start_server()
    try:
        yield server
    finally:
        server.stop()
