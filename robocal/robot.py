"""`Robot`: a frozen description — joints, convention, nominal parameters, compensable set.

The robot is data (pinocchio's habit): its structure compiles once to a `Chain`, its
parameter vector is a plain float64 array aligned with `param_names`. Algorithms are free
functions (`robocal.kinematics`, `robocal.identify` …) that take a robot and return new
values; `with_params` returns a new robot and never mutates this one.

Every chain is  base frame · model links · tool frame,  where the base frame maps robot
base coordinates into the world (instrument) frame and the tool frame maps flange
coordinates into TCP coordinates, 6 parameters each: `base.x … base.rz`, `tool.x … tool.rz`
(Trans(x, y, z)·Rx·Ry·Rz).
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from .chain import Chain
from .models.builder import FRAME_COMPONENTS, ChainBuilder, ParameterLayout
from .models.dh import add_dh_links
from .models.dh import link_parameter_names as dh_link_names
from .models.mcpc import add_mcpc_links
from .models.mcpc import link_parameter_names as mcpc_link_names
from .models.urdf import ORIGIN_KEYS, UrdfJoint, add_urdf_links, check_structure, origin_parameter_names
from .typing import ArrayLike, BoolArray, FloatArray, IntArray


class Convention(str, Enum):  # noqa: UP042 — StrEnum would change str() and f-strings to the bare value
    DH = "dh"
    MDH = "mdh"
    MCPC = "mcpc"
    URDF = "urdf"  # the joints of a URDF serial chain (robocal.models.urdf, robocal.io.urdf)


class JointType(str, Enum):  # noqa: UP042 — StrEnum would change str() and f-strings to the bare value
    REVOLUTE = "revolute"
    PRISMATIC = "prismatic"


@dataclass(frozen=True)
class Joint:
    """One joint: type and limits (rad for revolute, mm for prismatic)."""

    type: JointType = JointType.REVOLUTE
    lower: float = -np.pi
    upper: float = np.pi

    def __post_init__(self) -> None:
        object.__setattr__(self, "type", JointType(self.type))
        if not (np.isfinite(self.lower) and np.isfinite(self.upper)) or self.lower >= self.upper:
            raise ValueError(f"joint limits must be finite with lower < upper, got [{self.lower}, {self.upper}]")


# the controller profile of a robot that names none (`robocal.controllers`): a plain DH table
DEFAULT_CONTROLLER = "dh-table"


def seed002_compensable(n_joints: int) -> tuple[str, ...]:
    """The 10 controller-compensable parameters of seed 002: θ1…θ6 offsets, d4, a1…a3."""
    return tuple(f"theta_off[{i}]" for i in range(1, n_joints + 1)) + ("d[4]", "a[1]", "a[2]", "a[3]")


def _compile(convention: Convention, joint_types: tuple[str, ...], beta_joints: tuple[int, ...],
             urdf_joints: tuple[UrdfJoint, ...] = ()) -> tuple[ParameterLayout, Chain, tuple[str, ...]]:
    builder = ChainBuilder(len(joint_types))
    builder.frame("base")
    builder.mark("base")
    if convention is Convention.MCPC:
        add_mcpc_links(builder, joint_types)
    elif convention is Convention.URDF:
        add_urdf_links(builder, urdf_joints)
    else:
        add_dh_links(builder, joint_types, beta_joints if convention is Convention.MDH else ())
    builder.mark("flange")
    builder.frame("tool")
    builder.mark("tcp")
    return builder.build()


@functools.lru_cache(maxsize=256)
def _compile_cached(convention: Convention, joint_types: tuple[str, ...], beta_joints: tuple[int, ...],
                    urdf_joints: tuple[UrdfJoint, ...]) -> tuple[ParameterLayout, Chain, tuple[str, ...]]:
    return _compile(convention, joint_types, beta_joints, urdf_joints)


def _compiled(convention: Convention, joint_types: tuple[str, ...], beta_joints: tuple[int, ...],
              urdf_joints: tuple[UrdfJoint, ...]) -> tuple[ParameterLayout, Chain, tuple[str, ...]]:
    """`_compile`, shared between robots of one structure (the layout and chain depend on the
    structure only, not on the parameter values, and are immutable): `with_params` in a solver
    loop does not rebuild them."""
    try:
        return _compile_cached(convention, joint_types, beta_joints, urdf_joints)
    except TypeError:  # an unhashable URDF joint description: compile it
        return _compile(convention, joint_types, beta_joints, urdf_joints)


@dataclass(frozen=True, eq=False)
class Robot:
    """A robot description (immutable).

    Attributes:
        name: display name.
        convention: DH, MDH (Hayati β on `beta_joints`) or MCPC.
        joints: joint types and limits.
        params: (P,) parameter vector aligned with `param_names` (mm / rad).
        compensable: names of the parameters the controller accepts (the D-n/T-n set); the
            source of truth for the controller profile's set, which it must be able to hold.
        beta_joints: 1-based joints carrying a Hayati β (MDH only).
        meta: provenance (source, notes).
        urdf_joints: the URDF joints of the serial chain, root to TCP link, fixed ones
            included (URDF only); the movable ones are `joints`, in the same order.
        controller: name of the controller profile that takes this robot's calibration
            (`robocal.controllers`: "ur", "seed002", "dh-table", …; default "dh-table").
        chain: the compiled chain (derived from convention, joints and beta_joints).
        frame_names: names of the chain's marked frames, in `Chain.frame_ends` order.
    """

    name: str
    convention: Convention
    joints: tuple[Joint, ...]
    params: FloatArray
    compensable: tuple[str, ...] = ()
    beta_joints: tuple[int, ...] = ()
    meta: Mapping[str, Any] = field(default_factory=dict)
    urdf_joints: tuple[UrdfJoint, ...] = ()
    controller: str = DEFAULT_CONTROLLER
    chain: Chain = field(init=False, repr=False)
    frame_names: tuple[str, ...] = field(init=False, repr=False)
    _layout: ParameterLayout = field(init=False, repr=False)
    _index: dict[str, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "convention", Convention(self.convention))
        object.__setattr__(self, "joints", tuple(self.joints))
        object.__setattr__(self, "beta_joints", tuple(sorted(int(b) for b in self.beta_joints)))
        n = len(self.joints)
        if n == 0:
            raise ValueError("a robot needs at least one joint")
        if self.convention is not Convention.MDH and self.beta_joints:
            raise ValueError(f"beta joints are only valid for MDH, got {self.beta_joints} for {self.convention.value}")
        if any(b < 1 or b > n for b in self.beta_joints):
            raise ValueError(f"beta joints must lie in 1..{n}, got {self.beta_joints}")
        object.__setattr__(self, "urdf_joints", tuple(self.urdf_joints))
        if (self.convention is Convention.URDF) != bool(self.urdf_joints):
            raise ValueError(f"urdf_joints are required for a urdf robot and only valid for one, got "
                             f"{len(self.urdf_joints)} for {self.convention.value}")
        if self.convention is Convention.URDF:
            check_structure(self.urdf_joints, tuple(j.type.value for j in self.joints))
        layout, chain, frame_names = _compiled(
            self.convention, tuple(j.type.value for j in self.joints), self.beta_joints, self.urdf_joints)
        params = np.array(self.params, dtype=float)
        if params.shape != (len(layout.names),):
            raise ValueError(f"expected {len(layout.names)} parameters for this structure, got shape {params.shape}")
        if not np.isfinite(params).all():
            bad = [layout.names[i] for i in np.nonzero(~np.isfinite(params))[0]]
            raise ValueError(f"parameters must be finite: {bad}")
        params.setflags(write=False)
        object.__setattr__(self, "params", params)
        object.__setattr__(self, "_layout", layout)
        object.__setattr__(self, "chain", chain)
        object.__setattr__(self, "frame_names", frame_names)
        object.__setattr__(self, "_index", {nm: i for i, nm in enumerate(layout.names)})
        object.__setattr__(self, "compensable", tuple(self.compensable))
        unknown = [c for c in self.compensable if c not in self._index]
        if unknown:
            raise ValueError(f"unknown compensable parameter(s) {unknown}")
        object.__setattr__(self, "meta", dict(self.meta))
        if not isinstance(self.controller, str) or not self.controller:
            raise ValueError(f"controller: expected a controller profile name, got {self.controller!r}")

    # --- construction -------------------------------------------------------------------
    @classmethod
    def from_table(
        cls,
        name: str,
        convention: Convention | str,
        joints: Sequence[Joint],
        links: Sequence[Mapping[str, float]],
        *,
        base: Mapping[str, float] | None = None,
        tool: Mapping[str, float] | None = None,
        compensable: Iterable[str] | None = None,
        beta_joints: Iterable[int] = (),
        meta: Mapping[str, Any] | None = None,
        urdf_joints: Sequence[UrdfJoint] = (),
    ) -> Robot:
        """Build a robot from a link table in internal units (mm, rad).

        DH/MDH rows: `theta` (offset), `d`, `a`, `alpha`, and `beta` on MDH β joints.
        MCPC rows 0…n−1: `alpha`, `beta`, `x`, `y`; row n: `alpha`, `beta`, `gamma`, `x`, `y`, `z`.
        URDF rows, one per URDF joint of `urdf_joints`: the origin `x`, `y`, `z`, `roll`, `pitch`, `yaw`.
        Missing keys default to 0; unknown keys raise ValueError.
        """
        convention = Convention(convention)
        joints = tuple(joints)
        n = len(joints)
        beta_joints = tuple(beta_joints)
        urdf_joints = tuple(urdf_joints)
        expected_rows = n + 1 if convention is Convention.MCPC else n
        if convention is Convention.URDF:
            expected_rows = len(urdf_joints)
        if len(links) != expected_rows:
            raise ValueError(f"expected {expected_rows} link rows for a {n}-joint {convention.value} robot, "
                             f"got {len(links)}")
        values: dict[str, float] = {}
        for r, row in enumerate(links):
            if convention is Convention.MCPC:
                names = mcpc_link_names(r, n)
                keys = tuple(nm.split("[")[0] for nm in names)
            elif convention is Convention.URDF:
                names, keys = origin_parameter_names(urdf_joints[r].name), ORIGIN_KEYS
            else:
                i = r + 1
                prismatic = joints[r].type is JointType.PRISMATIC or joints[r].type == "prismatic"
                names = dh_link_names(i, prismatic, convention is Convention.MDH and i in beta_joints)
                keys = ("theta", "d", "a", "alpha", "beta")[: len(names)]
            extra = set(row) - set(keys)
            if extra:
                raise ValueError(f"link row {r}: unknown key(s) {sorted(extra)}, expected {list(keys)}")
            for key, nm in zip(keys, names, strict=True):
                values[nm] = float(row.get(key, 0.0))
        for prefix, frame in (("base", base), ("tool", tool)):
            frame = frame or {}
            comps = [c for c, _ in FRAME_COMPONENTS]
            extra = set(frame) - set(comps)
            if extra:
                raise ValueError(f"{prefix} frame: unknown key(s) {sorted(extra)}, expected {comps}")
            for comp in comps:
                values[f"{prefix}.{comp}"] = float(frame.get(comp, 0.0))
        layout, _, _ = _compile(convention, tuple(JointType(j.type).value for j in joints),
                                beta_joints if convention is Convention.MDH else (), urdf_joints)
        params = np.array([values[nm] for nm in layout.names])
        if compensable is None:
            all_revolute = all(JointType(j.type) is JointType.REVOLUTE for j in joints)
            seed002_shape = convention in (Convention.DH, Convention.MDH) and n == 6 and all_revolute
            compensable = seed002_compensable(n) if seed002_shape else ()
        return cls(name=name, convention=convention, joints=joints, params=params,
                   compensable=tuple(compensable), beta_joints=beta_joints, meta=meta or {},
                   urdf_joints=urdf_joints)

    # --- parameter table ------------------------------------------------------------------
    @property
    def param_names(self) -> tuple[str, ...]:
        return self._layout.names

    @property
    def param_quantities(self) -> tuple[str, ...]:
        return self._layout.quantities

    @property
    def param_groups(self) -> tuple[str, ...]:
        return self._layout.groups

    @property
    def param_units(self) -> tuple[str, ...]:
        return tuple("mm" if q == "length" else "rad" for q in self.param_quantities)

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def joint_types(self) -> tuple[JointType, ...]:
        return tuple(j.type for j in self.joints)

    @property
    def joint_units(self) -> tuple[str, ...]:
        """Internal unit of each joint value: 'rad' (revolute) or 'mm' (prismatic)."""
        return tuple("rad" if j.type is JointType.REVOLUTE else "mm" for j in self.joints)

    @property
    def joint_limits(self) -> FloatArray:
        """(n_joints, 2) lower/upper limits (rad / mm)."""
        return np.array([[j.lower, j.upper] for j in self.joints])

    def index(self, name: str) -> int:
        """Position of parameter `name` in the vector. Raises ValueError if unknown."""
        try:
            return self._index[name]
        except KeyError:
            raise ValueError(
                f"unknown parameter {name!r} for {self.name} ({self.convention.value}); "
                f"known: {', '.join(self.param_names)}"
            ) from None

    def indices(self, names: Iterable[str]) -> IntArray:
        return np.array([self.index(nm) for nm in names], dtype=int)

    def value(self, name: str) -> float:
        return float(self.params[self.index(name)])

    def is_angle(self) -> BoolArray:
        """(P,) boolean mask of angular parameters."""
        return np.array([q == "angle" for q in self.param_quantities])

    def frame_parameter_names(self) -> tuple[str, ...]:
        """The 'frames only' set: base and tool (MCPC: its own B_0 and B_n links)."""
        if self.convention is Convention.MCPC:
            n = self.n_joints
            return mcpc_link_names(0, n) + mcpc_link_names(n, n)
        return tuple(nm for nm, g in zip(self.param_names, self.param_groups, strict=True) if g in ("base", "tool"))

    def model_parameter_names(self) -> tuple[str, ...]:
        """All parameters of a full identification (MCPC: its links, which include base and tool)."""
        if self.convention is Convention.MCPC:
            return tuple(nm for nm, g in zip(self.param_names, self.param_groups, strict=True) if g == "link")
        return self.param_names

    def arm_length(self) -> float:
        """A characteristic size of the arm, mm: the sum of |link lengths| and |TCP offset|.

        Independent of where the arm stands (no base frame, nor MCPC's B_0, which places the
        arm in the world) and of any batch of poses; used to make 1 rad of orientation
        commensurate with mm of position. At least 1 mm.
        """
        keep = []
        for name, q, g in zip(self.param_names, self.param_quantities, self.param_groups, strict=True):
            placement = self.convention is Convention.MCPC and name in ("x[0]", "y[0]")
            keep.append(q == "length" and g in ("link", "tool") and not placement)
        return max(float(np.abs(self.params[np.array(keep)]).sum()), 1.0)

    def root_frame_name(self) -> str:
        """The frame the arm's own geometry starts from: MCPC's frame after B_0, else the base."""
        return "link0" if self.convention is Convention.MCPC else "base"

    # --- new robots -------------------------------------------------------------------------
    def with_params(self, values: ArrayLike | Mapping[str, float]) -> Robot:
        """A new robot with other parameter values (a full vector, or a name → value map)."""
        if isinstance(values, Mapping):
            params = self.params.copy()
            for nm, v in values.items():
                params[self.index(nm)] = float(v)
        else:
            params = np.array(values, dtype=float)
        return Robot(name=self.name, convention=self.convention, joints=self.joints, params=params,
                     compensable=self.compensable, beta_joints=self.beta_joints, meta=self.meta,
                     urdf_joints=self.urdf_joints, controller=self.controller)

    def with_frames(self, *, base: Mapping[str, float] | None = None,
                    tool: Mapping[str, float] | None = None) -> Robot:
        """A new robot with base and/or tool frame components replaced (mm, rad)."""
        update = {f"base.{k}": v for k, v in (base or {}).items()}
        update.update({f"tool.{k}": v for k, v in (tool or {}).items()})
        return self.with_params(update)

    def replace(self, **changes: Any) -> Robot:
        """A new robot with dataclass fields replaced (name, compensable, joints, meta …)."""
        fields: dict[str, Any] = dict(
            name=self.name, convention=self.convention, joints=self.joints, params=self.params,
            compensable=self.compensable, beta_joints=self.beta_joints, meta=self.meta,
            urdf_joints=self.urdf_joints, controller=self.controller)
        fields.update(changes)
        return Robot(**fields)

    def as_dict(self) -> dict[str, float]:
        """Parameter name → value (mm / rad)."""
        return dict(zip(self.param_names, self.params.tolist(), strict=True))
