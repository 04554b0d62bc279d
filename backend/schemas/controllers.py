"""Schemas of controller profiles, compensation schemes as a robot's profile labels them, the
files of a finished run and its controller table (see `backend/API.md`, "Controllers").

Edge units: values are mm / deg with a `unit` field; a profile's own `units` and a
parameter's `unit` in `controller_parameters` say what the controller states (m / rad for UR).
"""

from __future__ import annotations

from typing import Literal, get_args

from pydantic import BaseModel, Field

from robocal.schemes import SCHEME_NAMES

SchemeName = Literal["frames", "full", "d10", "t10", "target"]
assert get_args(SchemeName) == SCHEME_NAMES, "the API's scheme names are robocal.schemes.SCHEME_NAMES"


class SchemeRead(BaseModel):
    """A compensation scheme (robocal.schemes): the name runs take, a short label, a title."""

    name: SchemeName
    label: str = Field(description="as the robot's controller profile names it (\"T-10\", \"re-identified (24)\")")
    title: str
    needs_compensable: bool = Field(description="needs the robot's controller-compensable parameters (d10, t10)")


class SchemeList(BaseModel):
    items: list[SchemeRead]
    count: int


class ControllerParameter(BaseModel):
    """One parameter a controller profile can hold for a robot: robocal's name, the controller's
    name and the unit the controller states it in."""

    robocal: str = Field(description="robocal's name (theta_off[2], d[4], …)")
    controller: str = Field(description="the controller's name (delta_d[4], theta2, …)")
    unit: str = Field(description="the controller's unit (mm, m, deg, rad)")


class ProfileUnits(BaseModel):
    length: str
    angle: str


class ControllerRead(BaseModel):
    """A controller profile (robocal.controllers)."""

    name: str = Field(description="what a robot's `controller` names")
    title: str
    note: str
    units: ProfileUnits = Field(description="the units the controller states its values in")
    formats: list[str] = Field(description="file formats its writer makes, the default first")
    exports: list[str] = Field(description="its export names (PROFILE-FORMAT) for GET /api/runs/{id}/exports/{name}")


class ControllerList(BaseModel):
    items: list[ControllerRead]
    count: int


class ExportRead(BaseModel):
    """One file of a finished run, and whether its writer takes the run's model."""

    name: str = Field(description="the {name} of GET /api/runs/{id}/exports/{name}")
    title: str
    filename: str = Field(description="the download's file name (a placeholder when not available)")
    media_type: str
    url: str = Field(description="where to download it")
    available: bool
    reason: str | None = Field(description="why the writer refuses this run's model; null when available")


class ExportList(BaseModel):
    items: list[ExportRead]
    count: int


class ControllerTableRow(BaseModel):
    """One row of a run's controller table, in mm / deg with the controller's name and sign."""

    name: str = Field(description="the controller's name of the parameter")
    robocal_name: str
    nominal: float
    calibrated: float
    delta: float = Field(description="calibrated − nominal (angles wrapped to ±180°)")
    sigma: float | None = Field(description="σ of the identified value; null when not identified")
    unit: Literal["mm", "deg"]
    below_3sigma: bool | None = Field(description="|delta| < 3σ: not significant on this campaign; null without σ")


class ControllerTable(BaseModel):
    """The parameter table a run's controller profile gives, then the base and tool frames."""

    controller: str
    controller_title: str
    scheme_label: str
    rows: list[ControllerTableRow]
