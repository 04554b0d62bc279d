"""Routes for the exports of a finished run: calibrated robot file, controller table, compensated targets."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, File, Form, UploadFile
from fastapi.responses import PlainTextResponse

from ...services import exports as service
from ..deps import SessionDep, SettingsDep, WriteGuard
from ..openapi import Responses
from ..params import RunIdPath
from ..routing import IdRoute

router = APIRouter(route_class=IdRoute, tags=["exports"])

_NOT_READY: Responses = {404: {"description": "unknown run id"}, 409: {"description": "the run has no result yet"}}


class CsvResponse(PlainTextResponse):
    """A CSV download; the class names its media type, so the OpenAPI document declares it too."""

    media_type = "text/csv"


def _csv(text: str, filename: str) -> CsvResponse:
    return CsvResponse(text, headers={"Content-Disposition": f'attachment; filename="{filename}"'})


@router.get("/api/runs/{run_id}/robot-file", summary="Calibrated robot file", responses=_NOT_READY)
def robot_file(run_id: RunIdPath, session: SessionDep) -> dict[str, Any]:
    """The robocal robot file (mm / deg) of the model the run's scheme gives the controller."""
    return service.export_robot_file(session, run_id=run_id)


@router.get("/api/runs/{run_id}/controller-table.csv", summary="Controller parameter table",
            response_class=CsvResponse, responses=_NOT_READY)
def controller_table(run_id: RunIdPath, session: SessionDep) -> CsvResponse:
    """CSV `name,nominal,compensated,delta,unit`: compensable parameters then the frames (mm / deg)."""
    return _csv(service.export_controller_table(session, run_id=run_id), f"run-{run_id}-controller-table.csv")


@router.post("/api/runs/{run_id}/compensated-targets", summary="Correct target poses",
             response_class=CsvResponse, dependencies=[WriteGuard],
             responses={**_NOT_READY, 413: {"description": "upload too large"},
                        422: {"description": "bad CSV or units (names line and column)"}})
def compensated_targets(run_id: RunIdPath, session: SessionDep, settings: SettingsDep,
                        file: Annotated[UploadFile, File(description="CSV id,x,y,z,rx,ry,rz (R = Rx·Ry·Rz)")],
                        length_unit: Annotated[str, Form()] = "mm",
                        angle_unit: Annotated[str, Form()] = "deg") -> CsvResponse:
    """Targets to command a controller running the nominal model so that the calibrated
    robot lands on them; answer CSV `id,x,y,z,rx,ry,rz,converged` in the declared units."""
    text = service.compensated_targets(session, settings=settings, run_id=run_id, file=file.file,
                                       length_unit=length_unit, angle_unit=angle_unit)
    return _csv(text, f"run-{run_id}-compensated-targets.csv")
