"""Controller files by one name each, for the command line and the service alike.

    export_names()                     # {'ur-yaml': ('ur', 'yaml'), 'ur': ('ur', None), …}
    controller_file(nominal, calibrated, result, "ur-yaml")   # -> ControllerFile

An EXPORT name is `PROFILE-FORMAT` (`ur-yaml`, `seed002-csv`, `dh-table-csv`, `dh-table-json`)
or a profile's own name for its default format. A robot may be written by a profile other
than its own (a UR5 as a plain DH table): it then keeps the part of its compensable set
that profile can hold.
"""

from __future__ import annotations

from ..robot import Robot
from . import profile, profile_names
from .base import ControllerFile, SigmaSource


def export_names() -> dict[str, tuple[str, str | None]]:
    """EXPORT name -> (controller profile, format; None for the profile's default)."""
    out: dict[str, tuple[str, str | None]] = {}
    for name in profile_names():
        out[name] = (name, None)
        for fmt in profile(name).formats:
            out[f"{name}-{fmt}"] = (name, fmt)
    return out


def as_profile(robot: Robot, name: str) -> Robot:
    """`robot` as controller profile `name` takes it: itself when it names that profile, else
    with the part of its compensable set that profile can hold.

    Raises:
        ValueError: unknown profile, or a structure the profile has no parameters for.
    """
    if robot.controller == name:
        return robot
    try:
        held = {m.robocal for m in profile(name).parameter_map(robot)}
    except ValueError as exc:
        raise ValueError(f"{robot.name}: {exc}") from None
    return robot.replace(controller=name, compensable=tuple(c for c in robot.compensable if c in held))


def controller_file(nominal: Robot, calibrated: Robot, sigma: SigmaSource, export: str) -> ControllerFile:
    """The file EXPORT (`export_names()`) of `calibrated`, by its controller profile's writer.

    Raises:
        ValueError: an unknown EXPORT (the message lists the known ones), or what the
            profile's `write` refuses.
    """
    names = export_names()
    if export not in names:
        raise ValueError(f"export {export!r}: expected one of {', '.join(names)}")
    name, fmt = names[export]
    return profile(name).write(as_profile(nominal, name), as_profile(calibrated, name), sigma, fmt=fmt)
