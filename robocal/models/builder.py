"""Assemble a chain and its parameter names, one elementary motion at a time.

Models (DH, MDH, MCPC) and the 6-parameter frames describe themselves to a
`ChainBuilder`; the builder hands back the compiled `Chain` and the parameter table
layout. Structure only: parameter *values* live in the robot, so one chain serves every
parameter vector.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..chain import Chain, Motion

FRAME_COMPONENTS: tuple[tuple[str, Motion], ...] = (
    ("x", Motion.TX), ("y", Motion.TY), ("z", Motion.TZ),
    ("rx", Motion.RX), ("ry", Motion.RY), ("rz", Motion.RZ),
)


@dataclass(frozen=True)
class ParameterLayout:
    """Names, quantities ('length' | 'angle') and groups ('base' | 'link' | 'tool')."""

    names: tuple[str, ...]
    quantities: tuple[str, ...]
    groups: tuple[str, ...]


class ChainBuilder:
    """Collects motions and parameters; `build()` returns (layout, chain)."""

    def __init__(self, n_joints: int) -> None:
        self.n_joints = n_joints
        self._names: list[str] = []
        self._quantities: list[str] = []
        self._groups: list[str] = []
        self._motion: list[int] = []
        self._param: list[int] = []
        self._joint: list[int] = []
        self._const: list[float] = []
        self._frame_ends: list[int] = []
        self._frame_names: list[str] = []

    def parameter(self, name: str, quantity: str, group: str) -> int:
        if name in self._names:
            raise ValueError(f"duplicate parameter name {name!r}")
        self._names.append(name)
        self._quantities.append(quantity)
        self._groups.append(group)
        return len(self._names) - 1

    def motion(self, motion: Motion, *, param: int | None = None, joint: int | None = None,
               const: float = 0.0) -> None:
        self._motion.append(int(motion))
        self._param.append(-1 if param is None else param)
        self._joint.append(-1 if joint is None else joint)
        self._const.append(const)

    def parametric(self, motion: Motion, name: str, group: str, *, joint: int | None = None) -> None:
        """A motion driven by a new parameter (and optionally a joint)."""
        quantity = "angle" if motion.is_rotation else "length"
        self.motion(motion, param=self.parameter(name, quantity, group), joint=joint)

    def frame(self, prefix: str) -> None:
        """A 6-parameter frame Trans(x, y, z)·Rx(rx)·Ry(ry)·Rz(rz) named `prefix.x` …"""
        for comp, motion in FRAME_COMPONENTS:
            self.parametric(motion, f"{prefix}.{comp}", prefix)

    def mark(self, frame_name: str) -> None:
        """The frame after the last motion added is a named link frame."""
        if not self._motion:
            raise ValueError("mark() before any motion")
        self._frame_ends.append(len(self._motion) - 1)
        self._frame_names.append(frame_name)

    def build(self) -> tuple[ParameterLayout, Chain, tuple[str, ...]]:
        layout = ParameterLayout(tuple(self._names), tuple(self._quantities), tuple(self._groups))
        chain = Chain(
            motion=np.array(self._motion, dtype=int), param=np.array(self._param, dtype=int),
            joint=np.array(self._joint, dtype=int), const=np.array(self._const, dtype=float),
            n_params=len(self._names), n_joints=self.n_joints, frame_ends=tuple(self._frame_ends),
        )
        return layout, chain, tuple(self._frame_names)
