"""Robots: versions of a robocal robot description.

A row's `spec` is the robocal robot file of the robot in mm / deg (normalised on the way
in, whatever units the client declared). A row is edited in place until a run uses it
(`lock_robot`); after that an edit adds a new version to the same lineage, so a run always
points at exactly the description it was computed with. A robot imported from a URDF keeps
the URDF text (`urdf_source`, every version of its lineage) for its runs' URDF export, and
what the import decided in its robot file's `meta.urdf_warnings`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from robocal.io.robot_file import robot_from_dh_table, robot_from_dict, robot_to_dict
from robocal.io.urdf import robot_from_urdf
from robocal.library import builtin_robot_names, load_robot
from robocal.robot import Joint, JointType, Robot
from robocal.units import angle_scale, from_edge, length_scale, to_edge

from ..core.db import utcnow
from ..errors import BadInput, Conflict, NotFound
from ..models import CampaignRow, RobotRow
from ..schemas.controllers import SchemeRead
from ..schemas.robots import DhTable, FrameMmDeg, ParameterValue, RobotCreate, RobotRead, RobotUpdate, UrdfSource
from .profiles import URDF_WARNINGS, controller_fields, edited_robot, scheme_reads


# --- robocal <-> rows -------------------------------------------------------------------
def robot_read(row: RobotRow) -> RobotRead:
    """The API view of a robot row (parameters and limits in mm / deg)."""
    robot = _model(row)
    values = to_edge(robot.params, robot.param_units).tolist()
    parameters = [ParameterValue(name=nm, value=v, unit="deg" if u == "rad" else "mm")
                  for nm, u, v in zip(robot.param_names, robot.param_units, values, strict=True)]
    lo, hi = (to_edge(robot.joint_limits[:, k], robot.joint_units).tolist() for k in (0, 1))
    limits = list(zip(lo, hi, strict=True))
    return RobotRead(id=row.id, lineage_id=row.lineage_id or row.id, version=row.version, name=row.name,
                     convention=row.convention, n_joints=row.n_joints, locked=row.locked, source=row.source,
                     created_at=row.created_at, robot_file=row.spec, parameters=parameters,
                     compensable=list(robot.compensable), joint_limits_deg=limits,
                     urdf=row.urdf_source is not None, **controller_fields(robot))


def _model(row: RobotRow) -> Robot:
    try:
        return robot_from_dict(row.spec)
    except ValueError as exc:  # stored specs were validated on the way in: this is a bug
        raise RuntimeError(f"robot {row.id}: stored robot file is invalid: {exc}") from exc


def _fill(row: RobotRow, robot: Robot, source: str) -> None:
    row.name = robot.name[:200]
    row.convention = robot.convention.value
    row.n_joints = robot.n_joints
    row.spec = robot_to_dict(robot, length_unit="mm", angle_unit="deg")
    row.source = source


# --- building a robocal Robot from a request ------------------------------------------------
def _from_builtin(name: str, display: str | None, tool: FrameMmDeg | None) -> Robot:
    key = name.strip().lower()
    if key not in builtin_robot_names():
        raise BadInput(f"builtin: unknown built-in robot {name!r}: expected one of {list(builtin_robot_names())}")
    robot = load_robot(key)
    if tool is not None:
        t = tool.model_dump()
        robot = robot.with_frames(tool={k: from_edge(v, "deg" if k.startswith("r") else "mm") for k, v in t.items()})
    if display:
        robot = robot.replace(name=display)
    return robot


def _from_file(spec: dict[str, Any]) -> Robot:
    try:
        return robot_from_dict(spec)
    except ValueError as exc:
        raise BadInput(f"robot_file: {exc}") from None


def _unit(units: dict[str, str], key: str, scale: Callable[[str], float]) -> float:
    try:
        return scale(units.get(key, "mm" if key == "length" else "deg"))
    except ValueError as exc:
        raise ValueError(f"units.{key}: {exc}") from None


def _from_table(table: DhTable) -> Robot:
    try:
        joints = None
        if table.joints is not None:
            length, angle = _unit(table.units, "length", length_scale), _unit(table.units, "angle", angle_scale)
            joints = []
            for k, j in enumerate(table.joints):
                scale = angle if j.type == "revolute" else length
                try:
                    joints.append(Joint(JointType(j.type), j.limits[0] * scale, j.limits[1] * scale))
                except ValueError as exc:
                    raise ValueError(f"joints[{k}].limits: {exc}") from None
        return robot_from_dh_table(table.rows, convention=table.convention, units=table.units, joints=joints,
                                   beta_joints=table.beta_joints, name=table.name, base=table.base,
                                   tool=table.tool, compensable=table.compensable, source=table.source)
    except ValueError as exc:
        raise BadInput(f"dh_table: {exc}") from None


def _from_urdf(urdf: UrdfSource) -> tuple[Robot, str | None]:
    """The robot of a URDF, with the import's warnings in its meta, and the text to keep (none
    for an MDH conversion: its link frames are no longer the file's)."""
    try:
        imported = robot_from_urdf(urdf.text, tcp_link=urdf.tcp_link, name=urdf.name, as_mdh=urdf.as_mdh)
    except ValueError as exc:
        raise BadInput(f"urdf: {exc}") from None
    robot = imported.robot.replace(meta={**imported.robot.meta, URDF_WARNINGS: list(imported.warnings)})
    if urdf.name is not None:   # the name asked for (robocal's MDH conversion appends its conventions)
        robot = robot.replace(name=urdf.name)
    return robot, None if urdf.as_mdh else urdf.text


# --- service functions ---------------------------------------------------------------------
def builtin_names() -> list[str]:
    return list(builtin_robot_names())


def create_robot(session: Session, *, body: RobotCreate) -> RobotRead:
    """A new robot lineage (version 1) from a built-in, a robot file, a DH table or a URDF.

    Raises:
        BadInput: unknown built-in, or a malformed robot file / table / URDF (the message names
            the field, the joint or the link).
    """
    urdf_source: str | None = None
    if body.builtin is not None:
        robot, source = _from_builtin(body.builtin, body.name, body.tool), f"builtin:{body.builtin.strip().lower()}"
    elif body.robot_file is not None:
        robot, source = _from_file(body.robot_file), "robot_file"
    elif body.urdf is not None:
        (robot, urdf_source), source = _from_urdf(body.urdf), "urdf"
    else:
        assert body.dh_table is not None
        robot, source = _from_table(body.dh_table), "dh_table"
    row = RobotRow(version=1, locked=False, created_at=utcnow(), urdf_source=urdf_source)
    _fill(row, robot, source)
    session.add(row)
    session.flush()
    row.lineage_id = row.id
    session.commit()
    return robot_read(row)


def list_robots(session: Session) -> list[RobotRead]:
    rows = session.scalars(select(RobotRow).order_by(RobotRow.id)).all()
    return [robot_read(r) for r in rows]


def _row(session: Session, robot_id: int) -> RobotRow:
    row = session.get(RobotRow, robot_id)
    if row is None:
        raise NotFound(f"robot {robot_id} not found")
    return row


def get_robot(session: Session, *, robot_id: int) -> RobotRead:
    return robot_read(_row(session, robot_id))


def robot_schemes(session: Session, *, robot_id: int | None) -> list[SchemeRead]:
    """The compensation schemes, labelled by robot `robot_id`'s controller profile (robocal's
    own labels without a robot). Raises NotFound."""
    return scheme_reads(None if robot_id is None else _model(_row(session, robot_id)))


def update_robot(session: Session, *, robot_id: int, body: RobotUpdate) -> tuple[RobotRead, bool]:
    """Replace the robot file, or edit its controller profile and/or compensable set: in
    place while unlocked; once locked, as a new version of the lineage (which keeps the
    lineage's URDF text). Returns (robot, created) — created is True for a new version.

    Raises:
        NotFound: unknown id. BadInput: malformed robot file; an unknown profile, one that
            cannot take the arm, or a set it cannot hold (names `controller` / `compensable`).
        Conflict: an in-place edit would change the joint count of a robot with campaigns.
    """
    row = _row(session, robot_id)
    if body.robot_file is not None:
        robot = _from_file(body.robot_file)
    else:
        robot = edited_robot(row.spec, controller=body.controller, compensable=body.compensable)
    if row.locked:
        lineage = row.lineage_id or row.id
        latest = session.scalar(select(func.max(RobotRow.version)).where(RobotRow.lineage_id == lineage)) or row.version
        new = RobotRow(lineage_id=lineage, version=latest + 1, locked=False, created_at=utcnow(),
                       urdf_source=row.urdf_source)
        _fill(new, robot, "edit")
        session.add(new)
        session.commit()
        return robot_read(new), True
    if robot.n_joints != row.n_joints:
        used = session.scalar(select(func.count()).select_from(CampaignRow).where(CampaignRow.robot_id == row.id))
        if used:
            raise Conflict(f"robot {row.id} has {used} campaign(s) measured with {row.n_joints} joints; "
                           f"the new robot file has {robot.n_joints}: create a new robot instead")
    _fill(row, robot, "edit")
    session.commit()
    return robot_read(row), False


def load_robot_model(session: Session, robot_id: int) -> Robot:
    """The robocal Robot of robot version `robot_id` (mm / rad inside). Raises NotFound."""
    return _model(_row(session, robot_id))


def lock_robot(session: Session, robot_id: int) -> RobotRow:
    """Mark a version as used by a run (later edits make a new version). The caller commits,
    so the lock lands in the same transaction as the run that caused it. Raises NotFound."""
    row = _row(session, robot_id)
    row.locked = True
    session.flush()
    return row
