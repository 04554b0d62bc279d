"""Compensation: what the controller is given after an identification.

Schemes (seed 002 §2.2–§4):
  * full model — the controller runs the whole identified model (only possible on an open
    controller, or through target correction);
  * D-10 — copy the controller-compensable parameters (default θ1…θ6 offsets, d4, a1…a3)
    out of a full identification into the nominal model; the rest of the identified errors
    are lost;
  * T-10 — re-identify only the compensable parameters (with the base and tool frames,
    which every controller accepts as user/tool frames) so that they absorb the other
    errors as well as they can: directly on the measurements (seed 002), or by fitting
    the full identified model over a dense sample of the workspace;
  * target correction — the controller keeps its nominal model; for each target the
    joints that reach it on the calibrated model are found by IK and the commanded target
    becomes the nominal model's FK at those joints.

Every controller also gets the identified base and tool frames: D-10 copies them from
the full identification, T-10 fits them together with the ten parameters.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from typing_extensions import TypedDict  # a service's schemas may declare it (pydantic, Python < 3.12)

from .geometry import wrap_angle
from .identify import IdentificationResult, identify
from .ik import inverse_kinematics
from .kinematics import forward_kinematics
from .measure.sets import MeasurementSet
from .measure.virtual import measure_exact, sample_joints
from .robot import Robot
from .typing import ArrayLike, BoolArray, FloatArray
from .units import from_edge, to_edge


def d10(nominal: Robot, full: IdentificationResult, names: Sequence[str] | None = None) -> Robot:
    """Nominal model with the compensable parameters and the frames copied from `full`.

    Args:
        nominal: the controller's nominal robot.
        full: a full identification of the same robot structure.
        names: parameters to copy (default: `nominal.compensable`).
    """
    names = tuple(nominal.compensable if names is None else names)
    if not names:
        raise ValueError(f"{nominal.name} declares no controller-compensable parameters")
    if full.robot.param_names != nominal.param_names:
        raise ValueError("the full identification is of another robot structure")
    copy = set(names) | set(nominal.frame_parameter_names())
    params = nominal.params.copy()
    idx = nominal.indices(sorted(copy))
    params[idx] = full.robot.params[idx]
    return nominal.with_params(params)


def t10(nominal: Robot, data: MeasurementSet, **options: Any) -> IdentificationResult:
    """Re-identify only the compensable parameters plus the frames, on the measurements."""
    return identify(nominal, data, parameters="compensable+frames", **options)


def t10_from_model(nominal: Robot, calibrated: Robot, *, n_samples: int = 2000, seed: int = 0,
                   margin: float = 0.05, **options: Any) -> IdentificationResult:
    """T-10 fitted to a calibrated model over a dense workspace sample.

    The calibrated model's exact TCP positions at `n_samples` joint vectors drawn inside
    the limits play the measurements: the ten parameters (and frames) are chosen to
    reproduce the whole calibrated model, not only the measured poses.
    """
    q = sample_joints(calibrated, n_samples, np.random.default_rng(seed), margin=margin)
    data = measure_exact(calibrated, q).position_only()
    return identify(nominal, data, parameters="compensable+frames", **options)


@dataclass(frozen=True, eq=False)
class CorrectedTargets:
    """Targets to send to a controller that runs the nominal model.

    Attributes:
        q: (N, n) joints that reach the true targets on the calibrated model.
        T_command: (N, 4, 4) commanded targets = nominal FK at q (mm).
        converged: (N,) IK converged on the calibrated model.
    """

    q: FloatArray
    T_command: FloatArray
    converged: BoolArray


def correct_targets(nominal: Robot, calibrated: Robot, T_target: ArrayLike,
                    q_seed: ArrayLike | None = None) -> CorrectedTargets:
    """Corrected commands for target poses `T_target (N, 4, 4)` (world frame, mm).

    Args:
        nominal: the model the controller runs.
        calibrated: the identified model (best knowledge of the real robot).
        T_target: (N, 4, 4) desired TCP poses.
        q_seed: (N, n) IK seeds; default: IK of the targets on the nominal model seeded at
            the joint-range centre is *not* attempted — pass the joints the controller would
            use (e.g. nominal IK results) for a well-defined branch.
    """
    T_target = np.asarray(T_target, dtype=float)
    if T_target.ndim != 3 or T_target.shape[1:] != (4, 4):
        raise ValueError(f"expected T_target with shape (N, 4, 4), got {T_target.shape}")
    if q_seed is None:
        q_seed = np.broadcast_to(calibrated.joint_limits.mean(axis=1), (T_target.shape[0], calibrated.n_joints))
    ik = inverse_kinematics(calibrated, T_target, q_seed)
    return CorrectedTargets(q=ik.q, T_command=forward_kinematics(nominal, ik.q), converged=ik.converged)


def controller_joints(controller: Robot, T_command: ArrayLike, q_seed: ArrayLike) -> tuple[FloatArray, BoolArray]:
    """What a controller running `controller`'s model does with commanded poses: its IK.

    Returns (q (N, n), converged (N,)).
    """
    ik = inverse_kinematics(controller, T_command, q_seed)
    return ik.q, ik.converged


class ControllerRowDict(TypedDict):
    """`ControllerRow.as_dict()`: the row as a controller screen (and every payload) shows
    it, lengths in mm and angles in deg."""

    name: str
    nominal: float
    compensated: float
    delta: float
    unit: Literal["mm", "deg"]


@dataclass(frozen=True)
class ControllerRow:
    """One row of the controller parameter table, in internal units (mm / rad, `unit`);
    `delta` = compensated − nominal (angles wrapped to [−π, π))."""

    name: str
    nominal: float
    compensated: float
    delta: float
    unit: Literal["mm", "rad"]

    def as_dict(self) -> ControllerRowDict:
        """The row in edge units: mm, and deg for angles (`robocal.units.to_edge`)."""
        return {"name": self.name, "nominal": to_edge(self.nominal, self.unit),
                "compensated": to_edge(self.compensated, self.unit), "delta": to_edge(self.delta, self.unit),
                "unit": "deg" if self.unit == "rad" else "mm"}

    @classmethod
    def from_dict(cls, d: ControllerRowDict) -> ControllerRow:
        """The row of `as_dict()` read back (mm / deg -> mm / rad)."""
        unit: Literal["mm", "rad"] = "rad" if d["unit"] == "deg" else "mm"
        return cls(name=d["name"], nominal=from_edge(d["nominal"], d["unit"]),
                   compensated=from_edge(d["compensated"], d["unit"]), delta=from_edge(d["delta"], d["unit"]),
                   unit=unit)


def controller_table(nominal: Robot, compensated: Robot, names: Sequence[str] | None = None
                     ) -> list[ControllerRow]:
    """Rows of the controller parameter table: name, nominal, compensated, delta, unit.

    The compensable parameters (default `nominal.compensable`), then the frames, in
    internal units; `ControllerRow.as_dict()` and `controller_table_csv` give them in mm and
    deg (what a controller screen shows).
    """
    names = tuple(nominal.compensable if names is None else names)
    names = names + tuple(n for n in nominal.frame_parameter_names() if n not in names)
    rows: list[ControllerRow] = []
    for name in names:
        i = nominal.index(name)
        angle = nominal.param_quantities[i] == "angle"
        nom, comp = float(nominal.params[i]), float(compensated.params[i])
        delta = float(wrap_angle(comp - nom)) if angle else comp - nom
        rows.append(ControllerRow(name=name, nominal=nom, compensated=comp, delta=delta,
                                  unit="rad" if angle else "mm"))
    return rows


def controller_table_csv(rows: Sequence[ControllerRow]) -> str:
    """The controller table as CSV text (header: name,nominal,compensated,delta,unit; mm / deg)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=["name", "nominal", "compensated", "delta", "unit"],
                            lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (f"{v:.9g}" if isinstance(v, float) else v) for k, v in row.as_dict().items()})
    return buf.getvalue()
