"""`robocal serve` and `robocal worker`: the workbench's commands, added to the `robocal`
command line through the entry-point group `robocal.commands` (the library never imports
`backend`; it only calls the `register_*` functions below).

    robocal serve  [--host H] [--port P] [--viewer-port V] [--data-dir D] [--workers N]
    robocal worker [--processes N] [--data-dir D]

Flags override the environment (`ROBOCAL_HOST`, `ROBOCAL_PORT`, `ROBOCAL_DATA_DIR`,
`ROBOCAL_WORKERS`, …, see `backend.core.config.Settings`), which overrides the defaults
(127.0.0.1:8000, the 3D viewer on 8080, SQLite in ./robocal-data, one solver process).

`serve --workers 0` plus one or more `robocal worker` processes (other machines too, on a
PostgreSQL `ROBOCAL_DATABASE_URL`) share the job queue in the database.

Importing this module is cheap and needs only the standard library: FastAPI, uvicorn and
SQLAlchemy are imported when a command runs, so `robocal --help` works without the
`service` extra.
"""

from __future__ import annotations

import argparse
import gc
import logging
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any

log = logging.getLogger("robocal.service")

#: `robocal worker --alive-file`: touched while the last database round trip is younger than this
ALIVE_WITHIN_S = 30.0

_SERVICE_HINT = "the workbench needs the service extra: pip install 'robocal[service]'"
_SERVICE_MODULES = {"fastapi", "starlette", "uvicorn", "sqlalchemy", "alembic", "pydantic", "pydantic_settings",
                    "multipart", "python_multipart"}


def _missing_extra(exc: ImportError) -> bool:
    """True when `exc` is a missing dependency of the service extra (not a bug of ours)."""
    return isinstance(exc, ModuleNotFoundError) and (exc.name or "").split(".")[0] in _SERVICE_MODULES


def register_serve(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add `robocal serve` to the `robocal` command line."""
    p = subparsers.add_parser(
        "serve", help="start the workbench (REST API + worker pool) on http://127.0.0.1:8000",
        description="Start the workbench: applies the database migrations, seeds the demo on an empty "
                    "database and serves the API with its solver processes. Flags override ROBOCAL_* "
                    "environment variables.")
    p.add_argument("--host", default=None, help="bind address (default 127.0.0.1; env ROBOCAL_HOST)")
    p.add_argument("--port", type=int, default=None, help="port (default 8000; env ROBOCAL_PORT)")
    p.add_argument("--viewer-port", type=int, default=None, metavar="PORT",
                   help="port of the 3D viewer (viser), on the same host; the next free one if taken, "
                        "as GET /api/viewer reports (default 8080; env ROBOCAL_VIEWER_PORT)")
    p.add_argument("--data-dir", default=None, help="directory of the SQLite database (default ./robocal-data; "
                                                     "env ROBOCAL_DATA_DIR)")
    p.add_argument("--workers", type=int, default=None,
                   help="solver processes started with the server (default 1; 0: run `robocal worker` "
                        "separately; env ROBOCAL_WORKERS)")
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    p.set_defaults(func=serve)


def register_worker(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add `robocal worker` to the `robocal` command line."""
    p = subparsers.add_parser(
        "worker", help="run solver processes only, on the database of a `robocal serve --workers 0`",
        description="Apply the migrations, then claim and run jobs from the database until SIGTERM or "
                    "SIGINT. Several workers (on PostgreSQL: on several machines) share one queue.")
    p.add_argument("--processes", type=int, default=None,
                   help="solver processes (default ROBOCAL_WORKERS, or 1 when that is 0)")
    p.add_argument("--data-dir", default=None, help="directory of the SQLite database (env ROBOCAL_DATA_DIR)")
    p.add_argument("--alive-file", default=os.environ.get("ROBOCAL_WORKER_ALIVE_FILE") or None, metavar="PATH",
                   help="touch PATH every few seconds while the worker is healthy (its dispatcher runs and its "
                        f"last database round trip is under {ALIVE_WITHIN_S:g} s old), for a container's "
                        "healthcheck (env ROBOCAL_WORKER_ALIVE_FILE)")
    p.set_defaults(func=worker)


def settings_from_args(args: argparse.Namespace) -> Any:
    """`Settings` from the environment with the flags that were given on top."""
    try:
        from .core.config import Settings
    except ImportError as exc:  # pragma: no cover - depends on the installed extras
        if not _missing_extra(exc):
            raise
        raise SystemExit(f"robocal: error: {_SERVICE_HINT} ({exc})") from None
    overrides: dict[str, Any] = {}
    for flag, field in (("host", "host"), ("port", "port"), ("viewer_port", "viewer_port"), ("data_dir", "data_dir"),
                        ("workers", "workers")):
        value = getattr(args, flag, None)
        if value is not None:
            overrides[field] = Path(value) if field == "data_dir" else value
    return Settings(**overrides)


def exposure_warnings(settings: Any) -> list[str]:
    """What `serve` tells the operator about a non-loopback bind: the API port and the viewer's."""
    if settings.is_loopback_bind():
        return []
    viewer = f"the 3D viewer (port {settings.viewer_port}, or the next free one)" if settings.viewer else ""
    if settings.api_token is None:
        also = f", and {viewer} is open to them too: anyone can watch it and drive it" if viewer else ""
        return [f"robocal: warning: serving on {settings.host} without ROBOCAL_API_TOKEN: anyone who reaches "
                f"port {settings.port} can write{also}"]
    if viewer:
        return [f"robocal: note: {viewer} is reachable on {settings.host} too and asks for ROBOCAL_API_TOKEN: "
                "the dashboard passes it (enter the token there); elsewhere open the viewer once with "
                "?token=<ROBOCAL_API_TOKEN>"]
    return []


def serve(args: argparse.Namespace) -> int:
    """Run uvicorn on `create_app(settings)` until SIGINT/SIGTERM (uvicorn handles both and
    runs the app's shutdown: the worker pool hands its running jobs back to the queue)."""
    settings = settings_from_args(args)
    try:
        import uvicorn

        from .main import create_app
    except ImportError as exc:
        if not _missing_extra(exc):
            raise
        print(f"robocal: error: {_SERVICE_HINT} ({exc})", file=sys.stderr)
        return 2
    for line in exposure_warnings(settings):
        print(line, file=sys.stderr)
    shown = f"[{settings.host}]" if ":" in settings.host else settings.host
    print(f"robocal workbench on http://{shown}:{settings.port} (data in {settings.data_dir.resolve()}, "
          f"{settings.workers} solver process{'es' if settings.workers != 1 else ''})", file=sys.stderr, flush=True)
    from .services.jobs import end_event_streams

    class Server(uvicorn.Server):
        """uvicorn's server, ending the open job event streams first when it shuts down: it
        waits for the responses in progress, and a page following a running job would
        otherwise hold Ctrl+C for the whole graceful timeout (the page reconnects)."""

        async def startup(self, sockets: list[Any] | None = None) -> None:
            await super().startup(sockets)
            # what start-up built (imports, the library, the demo) moves to the collector's
            # permanent generation: its full passes during requests then skip it — on a
            # 2-core cell PC those passes were the 120–150 ms tail of GET latency
            gc.freeze()

        async def shutdown(self, sockets: list[Any] | None = None) -> None:
            end_event_streams()
            await super().shutdown(sockets)

    config = uvicorn.Config(create_app(settings), host=settings.host, port=settings.port, log_level=args.log_level,
                            timeout_graceful_shutdown=10)
    Server(config).run()
    return 0


def worker(args: argparse.Namespace) -> int:
    """Migrate, then run a `WorkerPool` until SIGTERM/SIGINT; running jobs go back to the queue."""
    settings = settings_from_args(args)
    try:
        from .core.db import make_engine, make_session_factory, migrate
        from .worker.pool import WorkerPool
    except ImportError as exc:
        if not _missing_extra(exc):
            raise
        print(f"robocal: error: {_SERVICE_HINT} ({exc})", file=sys.stderr)
        return 2
    processes = args.processes if args.processes is not None else (settings.workers or 1)
    if processes < 1:
        print(f"robocal: error: --processes must be >= 1, got {processes}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("alembic").setLevel(logging.WARNING)
    url = settings.resolved_database_url()
    if url.startswith("sqlite"):
        settings.data_dir.mkdir(parents=True, exist_ok=True)
    migrate(url)
    engine = make_engine(url)
    pool = WorkerPool(settings, make_session_factory(engine), processes=processes)

    stop = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        log.info("worker: %s received, stopping", signal.Signals(signum).name)
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    alive = Path(args.alive_file) if args.alive_file else None
    try:
        pool.start()
        print(f"robocal worker {pool.worker_id}: {processes} solver process{'es' if processes != 1 else ''} "
              f"on {engine.url.render_as_string(hide_password=True)}", file=sys.stderr, flush=True)
        while not stop.wait(0.5):
            if not pool.dispatching():
                log.error("worker: the dispatcher stopped; exiting")
                return 3
            if alive is not None and pool.healthy(ALIVE_WITHIN_S):
                alive.touch()
    finally:
        pool.stop()
        engine.dispose()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0
