"""Controller profiles: what a controller takes from a calibration, and the file it loads.

    from robocal.controllers import profile, profile_names
    profile_names()                                  # ('dh-table', 'seed002', 'ur')
    ur = profile("ur")                               # or profile_of(robot), by robot.controller
    ur.scheme_labels(nominal)                        # {'d10': 'direct (24)', 't10': 're-identified (24)'}
    rows = ur.table(nominal, calibrated, result)     # the controller's terms, σ, below-3σ flags
    filename, media_type, text = ur.write(nominal, calibrated, result)

| name | controller | file |
|---|---|---|
| `ur` | Universal Robots: 24 DH corrections (calibration.conf) | ur_description kinematics YAML |
| `seed002` | seed 002's closed controller: θ1…θ6, d4, a1…a3 | CSV parameter table with σ |
| `dh-table` | any controller that takes a DH/MDH table | CSV or JSON DH table |

A robot names its profile (`Robot.controller`, the robot file's `controller`; default
"dh-table"). One module per profile holds its data and writer (`ControllerProfile`,
`robocal.controllers.base`).
"""

from __future__ import annotations

from ..robot import DEFAULT_CONTROLLER, Robot
from . import dh_table, seed002, ur
from .base import (
    ControllerFile,
    ControllerProfile,
    ControllerTableRow,
    ControllerTableRowDict,
    ParameterMap,
    SchemeLabels,
    SigmaSource,
    sigma_by_name,
)

__all__ = ["ControllerFile", "ControllerProfile", "ControllerTableRow", "ControllerTableRowDict", "ParameterMap",
           "SchemeLabels", "SigmaSource", "as_profile", "controller_file", "export_names", "profile", "profile_names",
           "profile_of", "sigma_by_name"]

_PROFILES: dict[str, ControllerProfile] = {p.name: p for p in (dh_table.PROFILE, seed002.PROFILE, ur.PROFILE)}
assert DEFAULT_CONTROLLER in _PROFILES, DEFAULT_CONTROLLER


def profile_names() -> tuple[str, ...]:
    """Names of the controller profiles, sorted."""
    return tuple(sorted(_PROFILES))


def profile(name: str) -> ControllerProfile:
    """The controller profile called `name`.

    Raises:
        ValueError: unknown name; the message lists the known ones.
    """
    try:
        return _PROFILES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown controller profile {name!r}: expected one of {', '.join(profile_names())}") from None


def profile_of(robot: Robot) -> ControllerProfile:
    """The profile `robot` names (`Robot.controller`)."""
    return profile(robot.controller)


from .files import as_profile, controller_file, export_names  # noqa: E402  (files uses the registry above)
