"""Robot schemas: create (built-in / robot file / DH table / URDF), update, read, list.

Edge units: robot files declare theirs; tool overrides are mm and deg; a URDF is m / rad
(its own rule); responses carry `unit` fields (mm / deg) or `_deg` suffixes.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictFloat, model_validator

from .common import REQUEST_CONFIG
from .controllers import ControllerParameter, SchemeRead
from .jobs import UtcDatetime

URDF_MAX_CHARS = 4 * 2**20
"""The longest URDF text `POST /api/robots` takes (4 Mi characters: a robot description with
its meshes referenced, not inlined, is a few hundred kB)."""


class FrameMmDeg(BaseModel):
    """A 6-parameter frame Trans(x, y, z)·Rx·Ry·Rz: x, y, z in mm, rx, ry, rz in deg."""

    model_config = REQUEST_CONFIG

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    rx: float = 0.0
    ry: float = 0.0
    rz: float = 0.0


class DhJoint(BaseModel):
    """One joint of a DH table: type and limits in the table's units (angle unit for
    revolute joints, length unit for prismatic ones)."""

    model_config = REQUEST_CONFIG

    type: Literal["revolute", "prismatic"] = "revolute"
    # a JSON array is a tuple only in lax mode (bodies arrive as Python lists); its items stay strict
    limits: Annotated[tuple[StrictFloat, StrictFloat], Field(strict=False, description="[lower, upper]")]


class DhTable(BaseModel):
    """A plain DH/MDH table, as pasted from a paper or data sheet."""

    model_config = REQUEST_CONFIG

    convention: Literal["dh", "mdh"] = "dh"
    units: dict[str, str] = Field(default_factory=lambda: {"length": "mm", "angle": "deg"},
                                  description='{"length": "mm", "angle": "deg"} of rows, limits, base and tool')
    rows: str | list[list[Any]] | list[dict[str, Any]] = Field(
        description="one row per joint [θ, d, a, α] (or objects with theta, d, a, alpha, beta), or pasted text")
    joints: list[DhJoint] | None = Field(default=None, description="default: revolute, ±180°")
    beta_joints: list[int] | None = Field(default=None, description="MDH β joints, 1-based")
    name: str = Field(default="robot", min_length=1, max_length=200)
    base: dict[str, float] | None = None
    tool: dict[str, float] | None = None
    compensable: list[str] | None = None
    source: str | None = None


class UrdfSource(BaseModel):
    """A URDF robot description (m / rad), read along its serial chain (robocal.io.urdf)."""

    model_config = REQUEST_CONFIG

    text: str = Field(min_length=1, max_length=URDF_MAX_CHARS, description="the URDF file's text (XML)")
    tcp_link: str | None = Field(default=None, min_length=1, max_length=200,
                                 description="the link the chain ends at; default the last link of the "
                                             "unbranched chain from the root")
    name: str | None = Field(default=None, min_length=1, max_length=200, description="default the <robot name>")
    as_mdh: bool = Field(default=False, description="convert to modified DH (revolute joints only); such a robot "
                                                    "exports as a fresh URDF, its text is not kept")


SOURCES = ("builtin", "robot_file", "dh_table", "urdf")


class RobotCreate(BaseModel):
    """Exactly one of `builtin`, `robot_file`, `dh_table`, `urdf`."""

    model_config = REQUEST_CONFIG

    builtin: str | None = Field(default=None, description="a name from GET /api/robots/builtin")
    name: str | None = Field(default=None, min_length=1, max_length=200, description="display name (built-in only)")
    tool: FrameMmDeg | None = Field(default=None, description="tool frame override (built-in only), mm / deg")
    robot_file: dict[str, Any] | None = Field(default=None, description="a robocal robot file (declares its units)")
    dh_table: DhTable | None = None
    urdf: UrdfSource | None = None

    @model_validator(mode="after")
    def _one_source(self) -> RobotCreate:
        given = [k for k in SOURCES if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"expected exactly one of {', '.join(repr(k) for k in SOURCES)}, got {given or 'none'}")
        if self.builtin is None and (self.name is not None or self.tool is not None):
            raise ValueError("'name' and 'tool' only go with 'builtin' (a robot file, DH table or URDF names its own)")
        return self


class RobotUpdate(BaseModel):
    """Either `robot_file` (the whole description), or `controller` and/or `compensable` (an
    edit of the stored robot file's controller profile and compensable set)."""

    model_config = REQUEST_CONFIG

    robot_file: dict[str, Any] | None = Field(default=None, description="the new robocal robot file (declares its "
                                                                        "units)")
    controller: str | None = Field(default=None, min_length=1, max_length=40,
                                   description="a controller profile name (GET /api/controllers); without "
                                               "`compensable`, the part of the set the profile holds is kept, "
                                               "else the profile's default set")
    compensable: list[Annotated[str, Field(max_length=100)]] | None = Field(
        default=None, max_length=1000, description="the new compensable set, robocal names (controller_parameters)")

    @model_validator(mode="after")
    def _one_kind(self) -> RobotUpdate:
        edit = [k for k in ("controller", "compensable") if getattr(self, k) is not None]
        if self.robot_file is not None and edit:
            raise ValueError(f"expected either 'robot_file' or 'controller' / 'compensable', got both "
                             f"('robot_file' and {', '.join(repr(k) for k in edit)})")
        if self.robot_file is None and not edit:
            raise ValueError("expected 'robot_file', or at least one of 'controller' and 'compensable', got none")
        return self


class ParameterValue(BaseModel):
    name: str
    value: float
    unit: Literal["mm", "deg"]


class RobotRead(BaseModel):
    """One robot version; `robot_file` is its robocal robot file in mm / deg."""

    model_config = ConfigDict(from_attributes=True)

    id: int
    lineage_id: int
    version: int
    name: str
    convention: str
    n_joints: int
    locked: bool = Field(description="a run used this version: edits create a new version")
    source: str = Field(description="how it was created: builtin:<name>, robot_file, dh_table, urdf, edit")
    created_at: UtcDatetime
    robot_file: dict[str, Any]
    parameters: list[ParameterValue] = Field(description="nominal parameters, mm / deg")
    compensable: list[str]
    joint_limits_deg: list[tuple[float, float]] = Field(description="deg (mm for prismatic joints)")
    controller: str = Field(description="the controller profile (GET /api/controllers) that takes its calibration")
    controller_title: str
    controller_note: str = Field(description="the robot file's controller_note, else the profile's note")
    controller_parameters: list[ControllerParameter] = Field(
        description="every parameter the profile can hold for this robot, in the controller's order and units: "
                    "the choices of `compensable`")
    schemes: list[SchemeRead] = Field(description="the schemes as this robot's profile labels them")
    urdf: bool = Field(description="imported from a URDF whose text is kept: its runs export into that file")
    warnings: list[str] = Field(description="what the URDF import decided (continuous limits, links left out); "
                                            "[] otherwise")


class RobotList(BaseModel):
    items: list[RobotRead]
    count: int
