"""URDF joints compiled to a chain: the kernel's own form, so import is a translation.

A URDF joint maps its parent link frame to its child link frame by

    T_parent_child(q) = Trans(x, y, z) · Rz(yaw) · Ry(pitch) · Rx(roll) · M(q)

(the URDF `<origin xyz rpy>`: R = Rz(yaw)·Ry(pitch)·Rx(roll), roll-pitch-yaw about fixed axes),
with M(q) a rotation by q about the joint's unit `axis` (revolute, continuous), a translation
q·axis (prismatic) or the identity (fixed). The six origin terms are parameters named
`origin[<joint>].x`, `.y`, `.z` (mm) and `.yaw`, `.pitch`, `.roll` (rad), in chain order.

An axis along +x, +y or +z is the joint motion itself (Rx, Ry, Rz or Tx, Ty, Tz). Any other
axis u = (sin θ cos φ, sin θ sin φ, cos θ) is written with constant rotations around a z motion:

    M(q) = Rz(φ) · Ry(θ) · Rz(q) · Ry(−θ) · Rz(−φ)        (Tz(q) for a prismatic joint)

exact because A = Rz(φ)·Ry(θ) maps z onto u, and A·Rz(q)·Aᵀ is the rotation by q about A·z
(A·Tz(q)·Aᵀ the translation q·u). θ and φ depend on the direction of u only, not on its norm.
Nothing here is fitted: the kernel differentiates through the constants analytically, like
through any other chain.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from itertools import pairwise

import numpy as np

from ..chain import Motion
from ..typing import FloatArray
from .builder import ChainBuilder

#: The origin terms in chain order: Trans(x, y, z) · Rz(yaw) · Ry(pitch) · Rx(roll).
ORIGIN_COMPONENTS: tuple[tuple[str, Motion], ...] = (
    ("x", Motion.TX), ("y", Motion.TY), ("z", Motion.TZ),
    ("yaw", Motion.RZ), ("pitch", Motion.RY), ("roll", Motion.RX),
)
ORIGIN_KEYS: tuple[str, ...] = tuple(c for c, _ in ORIGIN_COMPONENTS)
ORIGIN_ANGLES = frozenset({"roll", "pitch", "yaw"})
# |cos pitch| below which an rpy decomposition is in gimbal lock.
_GIMBAL_TOL = 1e-12


class UrdfJointType(str, Enum):  # noqa: UP042 — StrEnum would change str() and f-strings to the bare value
    REVOLUTE = "revolute"
    CONTINUOUS = "continuous"
    PRISMATIC = "prismatic"
    FIXED = "fixed"

    @property
    def is_movable(self) -> bool:
        return self is not UrdfJointType.FIXED

    @property
    def joint_type(self) -> str:
        """robocal's joint type of a movable joint: 'revolute' (also continuous) or 'prismatic'."""
        if self is UrdfJointType.FIXED:
            raise ValueError("a fixed URDF joint is not a robot joint")
        return "prismatic" if self is UrdfJointType.PRISMATIC else "revolute"


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint of a serial chain: name, type, the links it connects, its axis.

    The origin is not here: its six terms are parameters of the robot. `axis` is the
    direction of motion in the child frame (unit length by convention; only its direction
    is used); it is ignored for a fixed joint.
    """

    name: str
    type: UrdfJointType
    parent: str
    child: str
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "type", UrdfJointType(self.type))
        for attr in ("name", "parent", "child"):
            if not isinstance(getattr(self, attr), str) or not getattr(self, attr):
                raise ValueError(f"URDF joint {self.name!r}: expected a non-empty {attr} name, "
                                 f"got {getattr(self, attr)!r}")
        axis = tuple(float(v) for v in self.axis)
        if len(axis) != 3 or not np.isfinite(axis).all():
            raise ValueError(f"URDF joint {self.name!r}: expected axis as three finite numbers, got {self.axis!r}")
        if self.type.is_movable and not any(axis):
            raise ValueError(f"URDF joint {self.name!r}: the axis of a {self.type.value} joint must not be zero")
        object.__setattr__(self, "axis", axis)


def origin_parameter_names(joint_name: str) -> tuple[str, ...]:
    """`origin[<joint>].x` … `.roll` in chain order (x, y, z, yaw, pitch, roll)."""
    return tuple(f"origin[{joint_name}].{c}" for c in ORIGIN_KEYS)


def check_structure(urdf_joints: Sequence[UrdfJoint], joint_types: Sequence[str]) -> None:
    """Check that `urdf_joints` is one serial chain whose movable joints are `joint_types`.

    Raises:
        ValueError: empty, names repeated, a joint's parent is not the previous child, or the
            movable joints do not match the robot's joints in number and type.
    """
    if not urdf_joints:
        raise ValueError("a URDF robot needs at least one URDF joint")
    names = [j.name for j in urdf_joints]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"URDF joint names must be unique, got {repeated} more than once")
    for prev, nxt in pairwise(urdf_joints):
        if nxt.parent != prev.child:
            raise ValueError(f"URDF joint {nxt.name!r}: parent link {nxt.parent!r} is not the child link "
                             f"{prev.child!r} of the previous joint {prev.name!r} (expected one serial chain)")
    movable = [j.type.joint_type for j in urdf_joints if j.type.is_movable]
    if movable != list(joint_types):
        raise ValueError(f"the movable URDF joints have types {movable}, but the robot's joints are "
                         f"{list(joint_types)}")


def axis_alignment(axis: Sequence[float]) -> tuple[Motion | None, tuple[tuple[Motion, float], ...]]:
    """How a joint about/along `axis` is written: (the elementary axis, or None for the z route
    with constant rotations, and the constant rotations (motion, angle) before the joint motion).

    The rotations after the joint motion are the ones before, reversed and negated.
    """
    ux, uy, uz = (float(v) for v in axis)
    if uy == 0.0 and uz == 0.0 and ux > 0.0:
        return Motion.RX, ()
    if ux == 0.0 and uz == 0.0 and uy > 0.0:
        return Motion.RY, ()
    if ux == 0.0 and uy == 0.0 and uz > 0.0:
        return Motion.RZ, ()
    theta = float(np.arctan2(np.hypot(ux, uy), uz))
    phi = float(np.arctan2(uy, ux))
    return None, ((Motion.RZ, phi), (Motion.RY, theta))


def add_urdf_links(builder: ChainBuilder, urdf_joints: Sequence[UrdfJoint]) -> None:
    """Append the URDF joints to `builder`: origin parameters, then the joint motion.

    Movable joints are numbered in chain order; each child link frame is marked
    `link[<child>]`.
    """
    j = 0
    for uj in urdf_joints:
        for (_, motion), name in zip(ORIGIN_COMPONENTS, origin_parameter_names(uj.name), strict=True):
            builder.parametric(motion, name, "link")
        if uj.type.is_movable:
            prismatic = uj.type is UrdfJointType.PRISMATIC
            elementary, before = axis_alignment(uj.axis)
            rotation = elementary if elementary is not None else Motion.RZ
            drive = Motion(int(rotation) + 3) if prismatic else rotation   # Rx -> Tx …
            for m, c in before:
                builder.motion(m, const=c)
            builder.motion(drive, joint=j)
            for m, c in reversed(before):
                builder.motion(m, const=-c)
            j += 1
        builder.mark(f"link[{uj.child}]")


# --- roll-pitch-yaw --------------------------------------------------------------------------
def rpy_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """R = Rz(yaw)·Ry(pitch)·Rx(roll) `(3, 3)` (URDF's rpy)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def rpy_from_matrix(R: FloatArray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) rad with R = Rz(yaw)·Ry(pitch)·Rx(roll), for one rotation `(3, 3)`.

    In gimbal lock (pitch = ±90°) yaw is 0 and roll takes the whole rotation about the common axis.
    """
    pitch = float(np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0])))
    if np.hypot(R[0, 0], R[1, 0]) < _GIMBAL_TOL:
        return float(np.arctan2(-R[1, 2], R[1, 1])), pitch, 0.0
    return float(np.arctan2(R[2, 1], R[2, 2])), pitch, float(np.arctan2(R[1, 0], R[0, 0]))
