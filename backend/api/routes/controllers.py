"""Routes for controller profiles and a finished run's files and controller table."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path
from fastapi.responses import Response

from ...schemas.controllers import ControllerList, ControllerTable, ExportList
from ...services import controllers as service
from ...services.profiles import controller_reads
from ..deps import SessionDep
from ..openapi import Responses
from ..params import RunIdPath
from ..routing import IdRoute

router = APIRouter(route_class=IdRoute, tags=["controllers"])

_NOT_READY: Responses = {404: {"description": "unknown run id"},
                         409: {"description": "the run has no result: expected a succeeded run"}}

# what a download is, by media type (schemathesis and clients read YAML and JSON bodies)
_FILES: Responses = {200: {"description": "the file, as an attachment (Content-Disposition names it)", "content": {
    "application/yaml": {"schema": {"type": "object", "description": "ur-yaml: ur_description kinematics YAML"}},
    "text/csv": {"schema": {"type": "string", "description": "seed002-csv, dh-table-csv, controller-table-csv"}},
    "application/json": {"schema": {"type": "object", "description": "dh-table-json, robot-file"}},
    "application/xml": {"schema": {"description": "urdf: a URDF robot description (XML)"}}}}}

ExportName = Annotated[str, Path(max_length=100, description="an export name of GET /api/runs/{run_id}/exports")]


@router.get("/api/controllers", summary="List the controller profiles", response_model=ControllerList)
def list_controllers() -> ControllerList:
    """The controller profiles a robot may name (`controller`), with their units, file formats
    and export names."""
    items = controller_reads()
    return ControllerList(items=items, count=len(items))


@router.get("/api/runs/{run_id}/exports", summary="List a run's files", response_model=ExportList,
            responses=_NOT_READY)
def list_exports(run_id: RunIdPath, session: SessionDep) -> ExportList:
    """The run's controller files (its own profile's first), the calibrated robot file, the
    controller-table CSV and the URDF; `available: false` with the writer's reason when it
    refuses the run's model."""
    return service.list_exports(session, run_id=run_id)


@router.get("/api/runs/{run_id}/exports/{name}", summary="Download a run's file", response_class=Response,
            responses={**_FILES, 404: {"description": "unknown run id or export name (lists the names)"},
                       409: _NOT_READY[409],
                       422: {"description": "the writer refuses the run's model (its reason)"}})
def download_export(run_id: RunIdPath, name: ExportName, session: SessionDep) -> Response:
    """One file of `GET /api/runs/{run_id}/exports`, as the library writes it."""
    file = service.run_export(session, run_id=run_id, name=name)
    return Response(file.content, media_type=file.media_type,
                    headers={"Content-Disposition": f'attachment; filename="{file.filename}"'})


@router.get("/api/runs/{run_id}/controller-table", summary="A run's controller table", response_model=ControllerTable,
            responses={**_NOT_READY, 422: {"description": "the run's profile cannot read the calibrated model"}})
def controller_table(run_id: RunIdPath, session: SessionDep) -> ControllerTable:
    """The parameters the run's controller profile holds, in its names and signs, then the
    base and tool frames: nominal, calibrated, delta and σ in mm / deg, with a below-3σ flag."""
    return service.run_controller_table(session, run_id=run_id)
