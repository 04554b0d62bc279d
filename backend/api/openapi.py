"""The OpenAPI document, made to say what the server really answers.

FastAPI's generated document declares its own 422 body (`detail` as a list of errors),
while this workbench answers every error with `ErrorBody` (`detail` as one sentence, and
`errors` for schema violations). The guard in front of the routes (Host allow-list,
same-origin writes) and the write token add answers no route declares. This module
rewrites the generated document once: every error answer refers to `ErrorBody`, each
operation lists the statuses the guard, the token and the validation can give it, and
robocal's wire TypedDicts carry their wire names (`RunResultDict` is `RunResult`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from fastapi import APIRouter, FastAPI
from fastapi.dependencies.models import Dependant
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute

from ..schemas.common import ErrorBody
from .deps import require_token
from .security import UNSAFE_METHODS

Responses = dict[int | str, dict[str, Any]]
"""A route's `responses=`: the answers it declares besides its own, by status."""

_ERROR_REF = {"$ref": "#/components/schemas/ErrorBody"}
_GENERATED = ("HTTPValidationError", "ValidationError")

HOST_REFUSED = "the Host header is not one of this workbench's names (ROBOCAL_ALLOWED_HOSTS)"
CROSS_ORIGIN = "a write sent by another site's page (Origin / Sec-Fetch-Site), refused"
NEEDS_TOKEN = "the workbench has a token and the request did not carry it (Authorization: Bearer …)"
UNAVAILABLE = "the database stayed busy past its timeout (Retry-After); nothing was stored"
INVALID = "the request does not match its schema, or its content is refused (names the row / field)"


# where each path id comes from: (path, method, status, JSON pointer into that answer)
ID_SOURCES: dict[str, tuple[tuple[str, str, str, str], ...]] = {
    "robot_id": (("/api/robots", "post", "201", "/id"),),
    "campaign_id": (("/api/campaigns", "post", "201", "/id"),
                    ("/api/campaigns/simulate", "post", "202", "/campaign/id")),
    "run_id": (("/api/runs", "post", "202", "/run/id"),),
    "job_id": (("/api/runs", "post", "202", "/job/id"), ("/api/campaigns/simulate", "post", "202", "/job/id")),
}


def _add_links(paths: dict[str, Any]) -> None:
    """OpenAPI links from each creating operation to the operations that take its id, so a
    reader (or a client generator, or a fuzzer) knows which answer feeds which path."""
    for operations in paths.values():
        for op in operations.values():
            for param in op.get("parameters", []):
                if param.get("in") != "path" or param["name"] not in ID_SOURCES:
                    continue
                for src_path, src_method, code, pointer in ID_SOURCES[param["name"]]:
                    answer = paths.get(src_path, {}).get(src_method, {}).get("responses", {}).get(code)
                    if answer is not None:
                        answer.setdefault("links", {})[op["operationId"]] = {
                            "operationId": op["operationId"],
                            "parameters": {param["name"]: f"$response.body#{pointer}"}}


def _needs_token(dependant: Dependant) -> bool:
    return any(d.call is require_token or _needs_token(d) for d in dependant.dependencies)


def _name_wire_schemas(doc: dict[str, Any]) -> None:
    """robocal's wire TypedDicts (`RunResultDict`, `StatsDict`, …) named for what they are on
    the wire (`RunResult`, `Stats`, …): the components renamed and every `$ref` to them."""
    schemas = doc["components"]["schemas"]
    renamed = {name: name[: -len("Dict")] for name in schemas if name.endswith("Dict")}
    clash = sorted(set(renamed.values()) & (set(schemas) - set(renamed)))
    assert not clash, f"a wire TypedDict would take the name of another schema: {clash}"
    for old, new in renamed.items():
        schemas[new] = schemas.pop(old)
        if schemas[new].get("title") == old:
            schemas[new]["title"] = new
    refs = {f"#/components/schemas/{old}": f"#/components/schemas/{new}" for old, new in renamed.items()}

    def rewrite(node: Any) -> None:
        if isinstance(node, dict):
            if isinstance(node.get("$ref"), str) and node["$ref"] in refs:
                node["$ref"] = refs[node["$ref"]]
            for value in node.values():
                rewrite(value)
        elif isinstance(node, list):
            for value in node:
                rewrite(value)

    rewrite(doc)


def _error(description: str) -> dict[str, Any]:
    return {"description": description, "content": {"application/json": {"schema": _ERROR_REF}}}


def _guarded_operations(routers: Sequence[APIRouter]) -> set[tuple[str, str]]:
    """(path, method) of every operation behind the write token."""
    out: set[tuple[str, str]] = set()
    for router in routers:
        for route in router.routes:
            if isinstance(route, APIRoute) and route.include_in_schema and _needs_token(route.dependant):
                out |= {(route.path_format, m.lower()) for m in route.methods or ()}
    return out


def truthful_openapi(app: FastAPI, routers: Sequence[APIRouter]) -> Callable[[], dict[str, Any]]:
    """An `app.openapi` replacement building the corrected document once (`routers`: those
    the app includes, to see which operations need the token)."""

    def build() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        doc = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
        schemas = doc.setdefault("components", {}).setdefault("schemas", {})
        for name in _GENERATED:
            schemas.pop(name, None)
        schemas.update(ErrorBody.model_json_schema(ref_template="#/components/schemas/{model}").pop("$defs", {}))
        schemas["ErrorBody"] = ErrorBody.model_json_schema(ref_template="#/components/schemas/{model}")
        schemas["ErrorBody"].pop("$defs", None)
        guarded = _guarded_operations(routers)
        for path, operations in doc.get("paths", {}).items():
            for method, op in operations.items():
                responses = op.setdefault("responses", {})
                for code, answer in list(responses.items()):
                    if code.isdigit() and int(code) >= 400:
                        responses[code] = _error(answer.get("description", "refused"))
                responses.setdefault("400", _error(HOST_REFUSED))
                responses.setdefault("503", _error(UNAVAILABLE))
                if method.upper() in UNSAFE_METHODS:
                    responses.setdefault("403", _error(CROSS_ORIGIN))
                if (path, method) in guarded:
                    responses.setdefault("401", _error(NEEDS_TOKEN))
                if op.get("parameters") or op.get("requestBody"):
                    responses.setdefault("422", _error(INVALID))
                op["responses"] = dict(sorted(responses.items()))
        _add_links(doc.get("paths", {}))
        _name_wire_schemas(doc)
        app.openapi_schema = doc
        return doc

    return build
