"""`create_app(settings)`: the workbench's FastAPI application.

Nothing connects, binds or builds at import time. The lifespan applies the Alembic
migrations, opens the engine, seeds the demo on an empty database, and starts the worker
pool (solver processes) unless `settings.workers == 0`.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import DataError, OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException

from robocal_workbench.frontend import STATIC_DIR  # type: ignore[import-not-found]  # editable install: mypy cannot follow its import hook

from .api.openapi import truthful_openapi
from .api.routes import (
    accuracy,
    camera,
    campaigns,
    controllers,
    exports,
    health,
    jobs,
    pages,
    plans,
    previews,
    report,
    robots,
    runs,
    viewer,
)
from .api.routing import method_not_allowed
from .api.security import RequestGuard
from .core.config import Settings
from .core.db import make_engine, make_session_factory, migrate
from .errors import BadInput, Conflict, NotFound, TooLarge
from .worker import pg_channel
from .worker.pool import WorkerPool

log = logging.getLogger("robocal.api")

ERROR_STATUS: dict[type[Exception], int] = {NotFound: 404, Conflict: 409, TooLarge: 413, BadInput: 422}

ExceptionHandler = Callable[[Request, Exception], Awaitable[Response]]
"""What Starlette calls with a request and the exception a route raised."""


def _error_handler(code: int) -> ExceptionHandler:
    async def handle(_: Request, exc: Exception) -> JSONResponse:
        return JSONResponse(status_code=code, content={"detail": str(exc)})

    return handle


async def _database_unavailable(_: Request, exc: Exception) -> JSONResponse:
    """A database that stays locked past the busy timeout (or is gone) is the service being
    unavailable, not a server bug: 503 with Retry-After, and the transaction was rolled back."""
    log.warning("database unavailable: %s", exc)
    busy = "locked" in str(exc) or "lock timeout" in str(exc)  # SQLite's busy timeout, PostgreSQL's lock_timeout
    reason = "busy (another write held it past the busy timeout)" if busy else "unavailable"
    return JSONResponse(status_code=503, headers={"Retry-After": "2"},
                        content={"detail": f"the database is {reason}: nothing of this request was stored; retry"})


async def _unstorable_value(_: Request, exc: Exception) -> JSONResponse:
    """A value the database refuses to store (a text with a NUL character or a lone surrogate,
    a number beyond its column's range, a text longer than its column on PostgreSQL) is the
    request's fault: 422, naming what the database said, and nothing was stored."""
    if isinstance(exc, DataError):
        said = str(exc.orig).splitlines()[0] if exc.orig is not None else str(exc)
    else:
        said = f"text that is not valid Unicode ({exc})"
    log.info("refused a value the database cannot store: %s", said)
    return JSONResponse(status_code=422, content={
        "detail": f"a value of this request cannot be stored: {said}; nothing of this request was stored"})


async def _validation_error(_: Request, exc: Exception) -> JSONResponse:
    """Schema errors as one readable sentence per field, like every other 422 here."""
    assert isinstance(exc, RequestValidationError), "registered for RequestValidationError only"
    parts = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err.get("loc", ()) if p != "body")
        got = err.get("input")
        shown = "" if isinstance(got, (dict, list)) or got is None else f", got {got!r}"
        parts.append(f"{where or 'body'}: {err.get('msg', 'invalid')}{shown}")
    return JSONResponse(status_code=422, content={"detail": "; ".join(parts), "errors": jsonable(exc.errors())})


def jsonable(obj: Any) -> Any:
    """`obj` as JSON values; pydantic error contexts may hold exceptions, which become their text."""
    from fastapi.encoders import jsonable_encoder

    try:
        return jsonable_encoder(obj)
    except Exception:  # noqa: BLE001 — whatever the encoder cannot take is shown as its str()
        return str(obj)


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app for `settings` (default: from the environment)."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        url = settings.resolved_database_url()
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        migrate(url)
        engine = make_engine(url)
        factory = make_session_factory(engine)
        # PostgreSQL: the job notices of the other processes on the database (remote workers'
        # progress for the event streams); nothing elsewhere
        unlisten = pg_channel.listen(url)
        app.state.settings = settings
        app.state.engine = engine
        app.state.session_factory = factory
        if settings.seed_demo:
            from .services.demo import seed_demo_if_empty

            seed_demo_if_empty(factory, settings)
        pool = WorkerPool(settings, factory)
        pool.start()
        app.state.worker_pool = pool
        app.state.viewer = None
        if settings.viewer:
            from .viewer.start import start_viewer

            # viser binds and spawns its own loop: off the event loop
            app.state.viewer = await asyncio.to_thread(start_viewer, settings=settings, factory=factory)
        try:
            yield
        finally:
            if app.state.viewer is not None:
                await asyncio.to_thread(app.state.viewer.stop)
            pool.stop()
            unlisten()
            engine.dispose()

    app = FastAPI(title="robocal workbench", version="0.1.0", lifespan=lifespan,
                  description="Robot kinematic calibration: robots, measurement campaigns, identification runs. "
                              "Lengths in mm and angles in rad inside; every payload declares its units.")
    app.state.settings = settings

    for exc_type, code in ERROR_STATUS.items():
        app.add_exception_handler(exc_type, _error_handler(code))
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(OperationalError, _database_unavailable)
    app.add_exception_handler(DataError, _unstorable_value)
    app.add_exception_handler(UnicodeEncodeError, _unstorable_value)

    routers = [m.router for m in (health, robots, campaigns, accuracy, previews, camera, runs, jobs, exports,
                                   controllers, report, viewer, plans, pages)]
    for router in routers:
        app.include_router(router)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    app.add_exception_handler(StarletteHTTPException, method_not_allowed(routers))
    app.add_middleware(RequestGuard, settings=settings)
    app.openapi = truthful_openapi(app, routers)  # type: ignore[method-assign]  # FastAPI's documented way to replace the document
    return app
