"""The route class of every router: integer path parameters match digits only.

With plain routes, `PUT /api/robots/builtin` matches `PUT /api/robots/{robot_id}` and is
answered 422 ("robot_id: not an integer"), although the path names the built-in list, which
has no PUT (405). A route whose integer parameter is not a number does not match here, so
Starlette's router goes on: to the literal route (405 for a wrong method) or to a 404.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Sequence
from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match
from starlette.types import Scope


class IdRoute(APIRoute):
    """`APIRoute` that does not match when an `int` path parameter is not a decimal number."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.int_params = tuple(p.name for p in self.dependant.path_params if p.field_info.annotation is int)

    def matches(self, scope: Scope) -> tuple[Match, Scope]:
        match, child = super().matches(scope)
        if match is not Match.NONE and self.int_params:
            given = child.get("path_params", {})
            if not all(str(given.get(name, "")).isdecimal() and str(given.get(name, "")).isascii()
                       for name in self.int_params):
                return Match.NONE, {}
        return match, child


def allowed_methods(routers: Sequence[APIRouter], scope: Scope) -> list[str]:
    """Every method some route of `routers` answers at this request's path."""
    methods: set[str] = set()
    for router in routers:
        for route in router.routes:
            if isinstance(route, APIRoute) and route.matches(scope)[0] is not Match.NONE:
                methods |= route.methods or set()
    return sorted(methods)


def method_not_allowed(routers: Sequence[APIRouter]) -> Callable[[Request, Exception], Awaitable[JSONResponse]]:
    """Handler of 405 answers whose `Allow` lists the methods of every route at the path.

    Starlette's router names only the first route that matched the path, and here GET and
    POST of one path are separate routes (`Allow: POST` for a path that also has GET)."""

    async def handle(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, StarletteHTTPException)
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            headers["Allow"] = ", ".join(allowed_methods(routers, request.scope))
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=headers)

    return handle
