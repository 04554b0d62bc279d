"""A robot's controller profile as the API shows it, and edits of its profile and set.

No database access here (the robots, runs and controllers services use it): a robocal
`Robot` in, schemas or a new robot file out. The profile and the robot's compensable set are
robocal's (`robocal.controllers`, `Robot.controller`, `Robot.compensable`); scheme labels are
`robocal.schemes.schemes_for`'s, so no count is typed here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

from robocal.controllers import ControllerProfile, profile, profile_names, profile_of
from robocal.io.robot_file import robot_from_dict
from robocal.robot import Robot
from robocal.schemes import SCHEMES, Scheme, schemes_for

from ..errors import BadInput
from ..schemas.controllers import ControllerParameter, ControllerRead, ProfileUnits, SchemeRead

URDF_WARNINGS = "urdf_warnings"
"""The key of a robot's `meta` holding what its URDF import decided (a list of sentences)."""


def profile_exports(p: ControllerProfile) -> list[str]:
    """The export names (`robocal.controllers.export_names`) of a profile's formats, the
    default first: `PROFILE-FORMAT`, not the bare alias of its default."""
    return [f"{p.name}-{fmt}" for fmt in p.formats]


def controller_reads() -> list[ControllerRead]:
    """Every controller profile, by name."""
    out = []
    for name in profile_names():
        p = profile(name)
        length, angle = p.units
        out.append(ControllerRead(name=p.name, title=p.title, note=p.note,
                                  units=ProfileUnits(length=length, angle=angle), formats=list(p.formats),
                                  exports=profile_exports(p)))
    return out


def scheme_reads(robot: Robot | None) -> list[SchemeRead]:
    """The schemes, labelled by `robot`'s profile (robocal's own labels without a robot)."""
    schemes = SCHEMES if robot is None else _schemes(robot)
    return [SchemeRead.model_validate(asdict(s)) for s in schemes]


def _schemes(robot: Robot) -> tuple[Scheme, ...]:
    try:
        return schemes_for(robot)
    except ValueError as exc:  # a stored robot file was checked against its profile on the way in
        raise RuntimeError(f"robot {robot.name!r}: its controller profile refuses it: {exc}") from exc


def controller_fields(robot: Robot) -> dict[str, Any]:
    """The controller fields of `RobotRead` for a stored robot."""
    p = profile_of(robot)
    note = robot.meta.get("controller_note")
    warnings = robot.meta.get(URDF_WARNINGS)
    return {"controller": p.name, "controller_title": p.title,
            "controller_note": note if isinstance(note, str) and note else p.note,
            "controller_parameters": [ControllerParameter(robocal=m.robocal, controller=m.controller, unit=m.unit)
                                      for m in p.parameter_map(robot)],
            "schemes": scheme_reads(robot),
            "warnings": [str(w) for w in warnings] if isinstance(warnings, list) else []}


def run_labels(robot: Robot, scheme: str) -> tuple[str, str]:
    """(controller profile, scheme label) a run of `scheme` on `robot` records."""
    labels = {s.name: s.label for s in _schemes(robot)}
    return robot.controller, labels[scheme]


def edited_robot(spec: dict[str, Any], *, controller: str | None, compensable: Sequence[str] | None) -> Robot:
    """The robot of robot file `spec` with another controller profile and/or compensable set,
    as robocal's reader takes the edited file.

    Without `compensable`, a new `controller` keeps the part of the robot's set that the new
    profile can hold; when none of it is, the robot gets what a robot file naming no set gets
    (the profile's whole set where it fills one, as UR does, else robocal's default). Another
    profile drops the file's `controller_note` (it described the previous controller): the
    robot then shows the new profile's note.

    Raises:
        BadInput: an unknown profile or one that cannot take this arm (names `controller`), a
            name that is no parameter of the robot, repeated or has no place in the profile
            (names `compensable` and the name).
    """
    robot = _read(spec)
    out = dict(spec)
    if controller is not None:
        if controller != robot.controller:   # the file's note was about the controller it named
            out.pop("controller_note", None)
        out["controller"] = controller
        if compensable is None:
            try:
                held = {m.robocal for m in profile(controller).parameter_map(robot)}
            except ValueError as exc:
                raise BadInput(f"controller: {exc}") from None
            kept = [c for c in robot.compensable if c in held]
            if kept:
                out["compensable"] = kept
            else:
                out.pop("compensable", None)
    if compensable is not None:
        repeated = sorted({c for c in compensable if list(compensable).count(c) > 1})
        if repeated:
            raise BadInput(f"compensable: {', '.join(repeated)} given more than once; expected distinct names")
        out["compensable"] = list(compensable)
    try:
        edited = robot_from_dict(out)
    except ValueError as exc:
        message = str(exc)
        key = "controller" if message.startswith("controller") else "compensable"
        raise BadInput(message if message.startswith(key) else f"{key}: {message}") from None
    return edited


def _read(spec: dict[str, Any]) -> Robot:
    try:
        return robot_from_dict(spec)
    except ValueError as exc:  # stored specs were validated on the way in: this is a bug
        raise RuntimeError(f"stored robot file is invalid: {exc}") from exc
