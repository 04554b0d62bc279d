"""Compensation schemes: which model the controller gets from an identification.

One table of the schemes (name, short label, one-line title: what the dashboard and the API
show) and one dispatch, `run_scheme`, from a scheme's name to its identification and its
controller model (`robocal.compensate` holds the algorithms):

  * frames — only the instrument-to-base and tool frames fitted, kinematics nominal;
  * full — every identifiable parameter;
  * d10 — the compensable subset (and the frames) copied from a full identification;
  * t10 — only the compensable subset and the frames re-identified, absorbing the rest;
  * target — the controller keeps its nominal model and gets corrected targets: on measured
    (not commanded) data its model for validation is the full model.

`SCHEMES` names d10 and t10 as seed 002 does (D-10, T-10); `schemes_for(robot)` names them as
the robot's controller profile does, with the size of the robot's compensable set ("T-10" on
an RS010N, "re-identified (24)" on a UR5).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

from .compensate import d10, t10
from .controllers import profile_of
from .identify import IdentificationResult, ProgressCallback, identify
from .measure.sets import MeasurementSet
from .robot import Robot


@dataclass(frozen=True)
class Scheme:
    """A compensation scheme: its name (as the API takes it), label and one-line title."""

    name: str
    label: str
    title: str
    needs_compensable: bool = False


SCHEMES: tuple[Scheme, ...] = (
    Scheme("frames", "frames", "frames only: instrument-to-base and tool registered, kinematics nominal"),
    Scheme("full", "full", "full model: every identifiable parameter"),
    Scheme("d10", "D-10", "D-10: the compensable subset copied from a full identification", True),
    Scheme("t10", "T-10", "T-10: only the compensable subset (and frames) re-identified, absorbing the other errors",
           True),
    Scheme("target", "target",
           "target correction: commanded targets corrected with the full model, controller nominal"),
)
SCHEME_NAMES: tuple[str, ...] = tuple(s.name for s in SCHEMES)


def scheme(name: str) -> Scheme:
    """The scheme called `name`. Raises ValueError for an unknown name."""
    for s in SCHEMES:
        if s.name == name:
            return s
    raise ValueError(f"unknown scheme {name!r}: expected one of {', '.join(SCHEME_NAMES)}")


def schemes_for(robot: Robot) -> tuple[Scheme, ...]:
    """The schemes as `robot`'s controller profile labels them (`Robot.controller`): d10 and
    t10 get the profile's label and title with n = the size of the robot's compensable set;
    the others are `SCHEMES`' own.

    Raises:
        ValueError: the robot names an unknown profile, or a set the profile cannot hold.
    """
    controller = profile_of(robot)
    labels, titles = controller.scheme_labels(robot), controller.scheme_titles(robot)
    if not robot.compensable:
        titles = {k: f"{labels[k]}: not available, {robot.name} declares no controller-compensable parameters"
                  for k in titles}
    return tuple(replace(s, label=labels[s.name], title=titles[s.name]) if s.name in labels else s for s in SCHEMES)


def run_scheme(nominal: Robot, data: MeasurementSet, name: str, *, parameters: Sequence[str] | None = None,
               loss: str = "linear", noise_mm: float | None = None, callback: ProgressCallback | None = None
               ) -> tuple[Robot, IdentificationResult]:
    """The model scheme `name` gives the controller, and the identification behind it.

    Args:
        nominal: the controller's nominal robot.
        data: identification measurements.
        name: one of `SCHEME_NAMES`.
        parameters: explicit names to identify instead of the scheme's set (d10 then copies
            the compensable ones out of that identification; not with t10, whose set is fixed).
        loss, noise_mm, callback: as `robocal.identify.identify` takes them.

    Raises:
        ValueError: unknown scheme, t10 with explicit parameters, a d10/t10 robot without
            compensable parameters, or what `identify` refuses.
    """
    which = scheme(name)
    if which.needs_compensable and not nominal.compensable:
        raise ValueError(f"scheme {name} needs controller-compensable parameters, {nominal.name} declares none")
    if name == "t10":
        if parameters is not None:
            raise ValueError("t10 identifies the compensable parameters and the frames: expected no parameter list")
        res = t10(nominal, data, loss=loss, noise_mm=noise_mm, callback=callback)
        return res.robot, res
    selection: str | list[str] = list(parameters) if parameters is not None else (
        "frames" if name == "frames" else "full")
    res = identify(nominal, data, parameters=selection, loss=loss, noise_mm=noise_mm, callback=callback)
    return (d10(nominal, res) if name == "d10" else res.robot), res
