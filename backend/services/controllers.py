"""The files of a finished run by name, and its controller table.

A run's exports are, in this order: the controller files of the run's own profile
(`robocal.controllers.export_names`, `PROFILE-FORMAT`: `ur-yaml` for a UR5, `seed002-csv`
for an RS010N), those of the other profiles (a robot written by another profile keeps the part
of its set that profile holds, `robocal.controllers.as_profile`), then `robot-file` (the
calibrated robot file, JSON), `controller-table-csv` (the result's controller table) and
`urdf` (the source URDF with the calibrated joint origins when the robot was imported from
one and kept its text, else a fresh kinematic URDF). Every file is written by the library,
as `robocal identify --export` writes it; a writer that refuses the run's model (seed 002's
controller on a model that changes more than its ten, UR on a 7-axis arm) makes the export
unavailable, with the writer's message as the reason.

The controller table is the run's profile's (`ControllerProfile.table`, frames included),
with values converted from the controller's units (m / rad for UR) to mm / deg, the
controller's names and signs kept.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass

from sqlalchemy.orm import Session

from robocal.compensate import controller_table_csv
from robocal.controllers import ControllerFile, controller_file, export_names, profile, profile_of
from robocal.controllers.base import slug
from robocal.io.urdf import calibrated_urdf, urdf_from_robot
from robocal.report import RunResult
from robocal.robot import Convention, Robot
from robocal.units import ANGLE_UNITS, angle_scale, length_scale, to_edge

from ..errors import BadInput, NotFound
from ..models import RunRow
from ..schemas.controllers import ControllerTable, ControllerTableRow, ExportList, ExportRead
from .exports import calibrated_robot_file
from .robots import load_robot_model
from .runs import finished_result, get_run

ROBOT_FILE, CONTROLLER_TABLE_CSV, URDF = "robot-file", "controller-table-csv", "urdf"
URDF_MEDIA_TYPE = "application/xml"
MEDIA_TYPES = {"yaml": "application/yaml", "csv": "text/csv", "json": "application/json"}
"""The media type of a writer's format, for an export whose writer refuses (no file to ask)."""


@dataclass(frozen=True)
class _Export:
    name: str
    title: str
    placeholder: str           # file name and media type shown when the writer refuses
    media_type: str
    write: Callable[[], ControllerFile]   # raises ValueError when the writer refuses


def controller_export_names() -> list[str]:
    """The controller files' export names, `PROFILE-FORMAT` only (not the bare aliases)."""
    return [name for name, (_, fmt) in export_names().items() if fmt is not None]


def export_catalogue() -> list[str]:
    """Every export name a run may have (the order of a run whose profile is the first)."""
    return [*controller_export_names(), ROBOT_FILE, CONTROLLER_TABLE_CSV, URDF]


def _exports(run: RunRow, result: RunResult, nominal: Robot) -> list[_Export]:
    """The exports of a finished run, in the order the list shows them."""
    calibrated = result.calibrated_robot()
    stem = slug(calibrated.name)
    names = export_names()
    controller = [n for n in controller_export_names() if names[n][0] == run.controller]
    controller += [n for n in controller_export_names() if names[n][0] != run.controller]
    out = []
    for name in controller:
        p, fmt = profile(names[name][0]), names[name][1]
        assert fmt is not None
        title = p.title if len(p.formats) == 1 else f"{p.title} ({fmt.upper()})"

        def write(name: str = name) -> ControllerFile:
            return controller_file(nominal, calibrated, result, name)

        out.append(_Export(name, title, f"{stem}_{name.replace('-', '_')}.{fmt}", MEDIA_TYPES[fmt], write))

    def robot_file() -> ControllerFile:
        text = json.dumps(calibrated_robot_file(run, result), indent=2, ensure_ascii=False) + "\n"
        return ControllerFile(f"run-{run.id}-robot-file.json", "application/json", text)

    def table_csv() -> ControllerFile:
        return ControllerFile(f"run-{run.id}-controller-table.csv", "text/csv",
                              controller_table_csv(result.controller_table))

    source = run.robot.urdf_source if nominal.convention is Convention.URDF else None

    def urdf() -> ControllerFile:
        text = urdf_from_robot(calibrated) if source is None else calibrated_urdf(calibrated, source)
        assert isinstance(text, str), "a str source gives a str URDF"
        return ControllerFile(f"{stem}_calibrated.urdf", URDF_MEDIA_TYPE, text)

    urdf_title = ("the source URDF with the calibrated joint origins (nothing else changed)" if source is not None
                  else "a fresh kinematic URDF of the calibrated model (one link per joint frame)")
    return [*out,
            _Export(ROBOT_FILE, "Calibrated robot file (robocal JSON, mm / deg)", f"run-{run.id}-robot-file.json",
                    "application/json", robot_file),
            _Export(CONTROLLER_TABLE_CSV, "Controller table (CSV, mm / deg)", f"run-{run.id}-controller-table.csv",
                    "text/csv", table_csv),
            _Export(URDF, f"URDF: {urdf_title}", f"{stem}_calibrated.urdf", URDF_MEDIA_TYPE, urdf)]


def _finished(session: Session, run_id: int) -> tuple[RunRow, RunResult, Robot]:
    run, result = finished_result(session, run_id=run_id)
    return run, result, load_robot_model(session, run.robot_id)


def list_exports(session: Session, *, run_id: int) -> ExportList:
    """Every file of a succeeded run, each written once to see whether its writer takes the
    model (NotFound, Conflict)."""
    run, result, nominal = _finished(session, run_id)
    items = []
    for e in _exports(run, result, nominal):
        url = f"/api/runs/{run.id}/exports/{e.name}"
        try:
            file = e.write()
        except ValueError as exc:
            items.append(ExportRead(name=e.name, title=e.title, filename=e.placeholder, media_type=e.media_type,
                                    url=url, available=False, reason=" ".join(str(exc).split())))
            continue
        items.append(ExportRead(name=e.name, title=e.title, filename=file.filename, media_type=file.media_type,
                                url=url, available=True, reason=None))
    return ExportList(items=items, count=len(items))


def run_export(session: Session, *, run_id: int, name: str) -> ControllerFile:
    """The export `name` of a succeeded run.

    Raises:
        NotFound: unknown run, or an unknown name (the message lists the names).
        Conflict: the run has no result. BadInput: the writer refuses the model (its message).
    """
    get_run(session, run_id=run_id)
    if name not in export_catalogue():
        raise NotFound(f"export {name[:100]!r}: expected one of {', '.join(export_catalogue())}")
    run, result, nominal = _finished(session, run_id)
    export = next(e for e in _exports(run, result, nominal) if e.name == name)
    try:
        return export.write()
    except ValueError as exc:
        raise BadInput(f"{name}: {' '.join(str(exc).split())}") from None


def _edge(value: float, unit: str) -> float:
    """A value in a controller's unit as mm or deg (mm and deg values as they are)."""
    if unit in ("mm", "deg"):
        return value
    if unit in ANGLE_UNITS:
        return to_edge(value * angle_scale(unit), "rad")
    return value * length_scale(unit)


def run_controller_table(session: Session, *, run_id: int) -> ControllerTable:
    """The controller table of a succeeded run (mm / deg), its profile's parameters then the
    base and tool frames (NotFound, Conflict)."""
    run, result, nominal = _finished(session, run_id)
    p = profile_of(nominal)
    try:
        table = p.table(nominal, result.calibrated_robot(), result, frames=True)
    except ValueError as exc:  # the stored robot was checked against its profile: a model it cannot read
        raise BadInput(f"controller table: {exc}") from None
    rows = [ControllerTableRow(name=r.name, robocal_name=r.robocal_name, nominal=_edge(r.nominal, r.unit),
                               calibrated=_edge(r.calibrated, r.unit), delta=_edge(r.delta, r.unit),
                               sigma=None if r.sigma is None else _edge(r.sigma, r.unit),
                               unit="deg" if r.unit in ANGLE_UNITS else "mm", below_3sigma=r.below_3sigma)
            for r in table]
    return ControllerTable(controller=p.name, controller_title=p.title, scheme_label=run.scheme_label, rows=rows)
