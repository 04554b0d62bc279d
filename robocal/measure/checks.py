"""Is a campaign plausible for a robot as declared: joint count, joint limits, point spread;
and the measurement noise the campaign declares.

These checks run before any solve (and before an upload is stored): a campaign in the wrong
units or of another robot is refused with a message that says what was expected.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..robot import JointType, Robot
from ..tcp_kernel import tcp_positions
from ..typing import FloatArray
from .sets import MeasurementSet


def declared_noise(meta: Mapping[str, Any]) -> tuple[float | None, float | None]:
    """Standard deviations (position mm, rotation rad) a campaign declares, if any.

    Reads `meta["position_sigma_mm"]` / `meta["rotation_sigma_rad"]`, or a virtual
    instrument record `meta["instrument"]` (uniform half-widths w become w/√3).
    """
    pos = meta.get("position_sigma_mm")
    rot = meta.get("rotation_sigma_rad")
    inst = meta.get("instrument")
    if pos is None and isinstance(inst, dict):
        f = 1.0 / np.sqrt(3.0) if inst.get("noise") == "uniform" else 1.0
        pos = inst.get("position_sigma_mm")
        pos = None if pos is None else float(pos) * f
        if inst.get("kind") == "pose" and inst.get("rotation_sigma_rad"):
            rot = float(inst["rotation_sigma_rad"]) * f
    pos = float(pos) if pos else None
    rot = float(rot) if rot else None
    return pos, rot


def _spread(p: FloatArray) -> float:
    """RMS distance of points `(N, 3)` from their centroid, mm."""
    return float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))


SPREAD_RATIO_LIMIT = 3.0  # measured vs model point spread: kinematic errors change it by ‰, not ×3


def check_campaign(robot: Robot, data: MeasurementSet) -> None:
    """Refuse campaigns that cannot belong to this robot as declared: `check_joints`, then
    `check_spread`.

    Raises:
        ValueError: saying what was expected and what arrived.
    """
    check_joints(robot, data)
    if data.n_poses >= 3:
        check_spread(robot, data, tcp_positions(robot.chain, robot.params, data.q))


def check_joints(robot: Robot, data: MeasurementSet) -> None:
    """The joint count, and every joint value within the robot's limits (a small tolerance).

    Raises:
        ValueError: naming the pose and joint, and what to check.
    """
    if not isinstance(data, MeasurementSet):
        raise ValueError(f"expected a MeasurementSet, got {type(data).__name__}")
    if data.n_joints != robot.n_joints:
        raise ValueError(
            f"{robot.name} has {robot.n_joints} joints but the measurements have "
            f"{data.n_joints} joint columns")
    lim = robot.joint_limits
    tol = np.where([t is JointType.REVOLUTE for t in robot.joint_types], 0.01, 0.1)  # rad / mm
    outside = (data.q < lim[:, 0] - tol) | (data.q > lim[:, 1] + tol)
    if outside.any():
        k, j = np.argwhere(outside)[0]
        unit = "rad" if robot.joint_types[j] is JointType.REVOLUTE else "mm"
        raise ValueError(
            f"pose {str(data.ids[k])!r}: joint {j + 1} = {data.q[k, j]:.6g} {unit} is outside the limits "
            f"[{lim[j, 0]:.4g}, {lim[j, 1]:.4g}] {unit} of {robot.name} ({int(outside.any(axis=1).sum())} "
            f"poses affected): check the declared joint units (deg vs rad)")


def check_spread(robot: Robot, data: MeasurementSet, p_model: FloatArray) -> None:
    """Compare the spread of the measured points (RMS distance from their centroid, which no
    choice of instrument frame changes) with that of the nominal model at the same joints,
    `p_model (N, 3)` mm in any fixed frame. Millimetres of kinematic error change it by a
    fraction of a percent; a factor 3 or more means wrong units (m read as mm, degrees read
    as radians) or a campaign of another robot. Fewer than 3 poses are not judged.

    Raises:
        ValueError: saying both spreads and what to check.
    """
    if data.n_poses < 3:
        return
    s_model, s_meas = _spread(p_model), _spread(data.position)
    if s_model > 1.0 and not (1.0 / SPREAD_RATIO_LIMIT < s_meas / s_model < SPREAD_RATIO_LIMIT):
        raise ValueError(
            f"the measured points spread {s_meas:.4g} mm around their centroid but {robot.name} "
            f"at the same joints spreads {s_model:.4g} mm: check the declared units "
            f"(positions in m vs mm, joints in deg vs rad) and that the data is of this robot")
