"""Reads answered in one hop to a worker thread: the helper of the read routes (not a router).

A plain sync route with `SessionDep` takes three hops between the event loop and Starlette's
thread pool (the session's set-up, the route, the session's close) and FastAPI validates and
serialises its answer once more after it; with 20 clients on a 2-core machine those hops and
up to 40 threads contending for the interpreter lock were most of a listing's time and all
of its tail latency. `json_read` opens the session, runs the service function and
serialises the answer to JSON bytes (the schema's own pydantic serialiser) in one hop, on
`READ_THREADS` threads that waiting reads queue for in arrival order (a large answer on
Starlette's pool). The route keeps its `response_model`, which documents the answer in the
OpenAPI document.
"""

from __future__ import annotations

from collections.abc import Callable

import anyio.to_thread
from fastapi import FastAPI, Request, Response
from pydantic import BaseModel
from sqlalchemy.orm import Session

#: worker threads that answer the small reads at once: such a read holds the interpreter lock
#: for most of its fraction of a millisecond, so more threads only contend for it (and, with
#: more requests in flight at once, collect garbage more often; with 20 clients, 4 threads
#: collected three times as often as 2, and a full collection of the server's heap is a
#: pause of ~130 ms)
READ_THREADS = 2


def _limiter(app: FastAPI) -> anyio.CapacityLimiter:
    """The app's read threads (made on the first read: a limiter belongs to the running loop)."""
    limiter: anyio.CapacityLimiter | None = getattr(app.state, "read_limiter", None)
    if limiter is None:
        limiter = app.state.read_limiter = anyio.CapacityLimiter(READ_THREADS)
    return limiter


async def json_read(request: Request, read: Callable[[Session], BaseModel], *, large: bool = False) -> Response:
    """`read(session)` in a read thread, its session closed there, answered as JSON (200).
    `large`: an answer whose size grows with the poses (a run's whole result) is read on
    Starlette's thread pool instead, so that it never holds up the small reads.

    The service's exceptions (NotFound, BadInput, …) reach the app's handlers as they would
    from a sync route."""
    factory = request.app.state.session_factory   # set by create_app's lifespan

    def answer() -> bytes:
        with factory() as session:
            return read(session).model_dump_json().encode()

    body = await anyio.to_thread.run_sync(answer, limiter=None if large else _limiter(request.app))
    return Response(body, media_type="application/json")
