"""Robot files: a JSON description of a robot with declared units.

    {"format": "robocal-robot", "version": 1, "name": "...", "convention": "dh|mdh|mcpc|urdf",
     "units": {"length": "mm", "angle": "deg"},
     "joints": [{"type": "revolute", "limits": [lo, hi]}, ...],
     "beta_joints": [2],                                   # MDH only, 1-based
     "links": [{"theta": .., "d": .., "a": .., "alpha": .., "beta": ..}, ...],
     "base": {"x", "y", "z", "rx", "ry", "rz"}, "tool": {...},
     "compensable": ["theta_off[1]", ...], "controller": "ur", "controller_note": "...",
     "source": "...", "meta": {...}}

DH/MDH link rows: `theta` (offset), `d`, `a`, `alpha` and, on β joints, `beta`. MCPC rows
0…n−1: `alpha`, `beta`, `x`, `y`; row n adds `gamma`, `z` (seed 000 Eqs. 3.1–3.2).
URDF rows, one per URDF joint from the root link to the TCP link (fixed joints included; the
movable ones are `joints`, in order): `joint` (name), `type` (revolute | continuous | prismatic |
fixed), `parent`, `child` (link names), `axis` ([x, y, z], movable joints only) and the origin
`x`, `y`, `z`, `roll`, `pitch`, `yaw` (robocal.models.urdf).
`controller` names the controller profile (`robocal.controllers`: "ur", "seed002",
"dh-table"; default "dh-table", so files without it still read); the compensable set must be
one that profile can hold, and a file naming none gets the profile's whole set where the
profile fills it (UR's 24), else robocal's default (seed 002's ten on a 6R DH/MDH arm).
Angles — link angles, base/tool rotations (R = Rx·Ry·Rz), revolute joint limits — are in
the angle unit; lengths, including prismatic limits, in the length unit. Values become mm
and rad once, here. Every malformed file raises ValueError naming the field
("links[3].alpha: expected a number, got 'x'"); nothing is half-read.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..controllers import profile as controller_profile
from ..models.builder import FRAME_COMPONENTS
from ..models.urdf import ORIGIN_ANGLES, ORIGIN_KEYS, UrdfJoint, UrdfJointType, check_structure
from ..robot import DEFAULT_CONTROLLER, Convention, Joint, JointType, Robot
from ..units import angle_scale, length_scale

FORMAT = "robocal-robot"
VERSION = 1
DH_KEYS = ("theta", "d", "a", "alpha", "beta")
MCPC_KEYS = ("alpha", "beta", "gamma", "x", "y", "z")
ANGLE_KEYS = frozenset({"theta", "alpha", "beta", "gamma", "rx", "ry", "rz"})
TOP_KEYS = ("format", "version", "name", "convention", "units", "joints", "beta_joints", "links",
            "base", "tool", "compensable", "controller", "controller_note", "source", "meta")
_META_STRINGS = ("controller_note", "source")
_LINK_NAME = re.compile(r"(?P<key>[a-z]+?)(?:_off)?\[(?P<index>\d+)\]")
URDF_KEYS = ("joint", "type", "parent", "child", "axis") + ORIGIN_KEYS


# --- field readers: each names the field it reads ------------------------------------------
def _number(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{field}: expected a number, got {value!r}")
    return float(value)


def _expected(what: str, value: Any, field: str) -> ValueError:
    return ValueError(f"{field}: expected {what}, got {value!r}")


def _mapping(value: Any, field: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise _expected("an object", value, field)
    return value


def _list(value: Any, field: str) -> list[Any]:
    # str is a Sequence too: a list field holding a string is an error, not a list of letters.
    if not isinstance(value, Sequence) or isinstance(value, (str, bytes)):
        raise _expected("a list", value, field)
    return list(value)


def _string(value: Any, field: str) -> str:
    if not isinstance(value, str):
        raise _expected("a string", value, field)
    return value


def _known_keys(obj: Mapping[str, Any], allowed: Sequence[str], field: str) -> None:
    extra = [k for k in obj if k not in allowed]
    if extra:
        raise ValueError(f"{field}: unknown key(s) {extra}, expected some of {list(allowed)}")


def _scales(units: Any) -> tuple[float, float]:
    """(mm per length unit, rad per angle unit) from a units object."""
    units = _mapping(units, "units")
    _known_keys(units, ("length", "angle"), "units")
    scales = []
    for key, to_internal in (("length", length_scale), ("angle", angle_scale)):
        unit = _string(units.get(key), f"units.{key}")
        try:
            scales.append(to_internal(unit))
        except ValueError as exc:
            raise ValueError(f"units.{key}: {exc}") from None
    return scales[0], scales[1]


def _joint(value: Any, field: str, length: float, angle: float) -> Joint:
    obj = _mapping(value, field)
    _known_keys(obj, ("type", "limits"), field)
    jtype = obj.get("type", "revolute")
    if jtype not in ("revolute", "prismatic"):
        raise ValueError(f"{field}.type: expected 'revolute' or 'prismatic', got {jtype!r}")
    if "limits" not in obj:
        raise ValueError(f"{field}.limits: missing, expected [lower, upper]")
    limits = _list(obj["limits"], f"{field}.limits")
    if len(limits) != 2:
        raise ValueError(f"{field}.limits: expected [lower, upper], got {limits!r}")
    scale = angle if jtype == "revolute" else length
    lo, hi = (_number(v, f"{field}.limits[{k}]") * scale for k, v in enumerate(limits))
    try:
        return Joint(JointType(jtype), lo, hi)
    except ValueError as exc:
        raise ValueError(f"{field}.limits: {exc}") from None


def _frame(value: Any, field: str, length: float, angle: float) -> dict[str, float]:
    obj = _mapping(value, field)
    comps = [c for c, _ in FRAME_COMPONENTS]
    _known_keys(obj, comps, field)
    return {c: _number(v, f"{field}.{c}") * (angle if c in ANGLE_KEYS else length) for c, v in obj.items()}


def _link_rows(rows: list[Any], convention: Convention, joints: Sequence[Joint], beta_joints: Sequence[int],
               length: float, angle: float, field: str = "links") -> list[dict[str, float]]:
    n = len(joints)
    expected = n + 1 if convention is Convention.MCPC else n
    if len(rows) != expected:
        what = "one per joint plus the tool link" if convention is Convention.MCPC else "one per joint"
        raise ValueError(f"{field}: expected {expected} rows ({what}) for a {n}-joint "
                         f"{convention.value} robot, got {len(rows)}")
    out = []
    for r, row in enumerate(rows):
        f = f"{field}[{r}]"
        obj = _mapping(row, f)
        if convention is Convention.MCPC:
            allowed: tuple[str, ...] = MCPC_KEYS if r == n else MCPC_KEYS[:2] + MCPC_KEYS[3:5]
        else:
            allowed = DH_KEYS if (convention is Convention.MDH and r + 1 in beta_joints) else DH_KEYS[:4]
            if "beta" in obj and "beta" not in allowed:
                raise ValueError(f"{f}.beta: joint {r + 1} carries no beta "
                                 f"(beta_joints = {list(beta_joints)}, convention {convention.value})")
        _known_keys(obj, allowed, f)
        out.append({k: _number(v, f"{f}.{k}") * (angle if k in ANGLE_KEYS else length) for k, v in obj.items()})
    return out


def _urdf_rows(rows: list[Any], joints: Sequence[Joint], length: float, angle: float,
               field: str = "links") -> tuple[tuple[UrdfJoint, ...], list[dict[str, float]]]:
    """The URDF joints and their origins (mm, rad) of a URDF robot's link rows."""
    urdf_joints, origins = [], []
    types = [t.value for t in UrdfJointType]
    for r, row in enumerate(rows):
        f = f"{field}[{r}]"
        obj = _mapping(row, f)
        _known_keys(obj, URDF_KEYS, f)
        name, parent, child = (_string(obj.get(k), f"{f}.{k}") for k in ("joint", "parent", "child"))
        jtype = obj.get("type")
        if jtype not in types:
            raise ValueError(f"{f}.type: expected one of {types}, got {jtype!r}")
        axis: tuple[float, ...] = (1.0, 0.0, 0.0)
        if jtype != "fixed":
            if "axis" not in obj:
                raise ValueError(f"{f}.axis: missing, expected [x, y, z] for a {jtype} joint")
            raw = _list(obj["axis"], f"{f}.axis")
            if len(raw) != 3:
                raise ValueError(f"{f}.axis: expected [x, y, z], got {raw!r}")
            axis = tuple(_number(v, f"{f}.axis[{k}]") for k, v in enumerate(raw))
        elif "axis" in obj:
            raise ValueError(f"{f}.axis: a fixed joint has no axis")
        try:
            urdf_joints.append(UrdfJoint(name, UrdfJointType(jtype), parent, child, (axis[0], axis[1], axis[2])))
        except ValueError as exc:
            raise ValueError(f"{f}: {exc}") from None
        origins.append({k: _number(obj[k], f"{f}.{k}") * (angle if k in ORIGIN_ANGLES else length)
                        for k in ORIGIN_KEYS if k in obj})
    try:
        check_structure(urdf_joints, [j.type.value for j in joints])
    except ValueError as exc:
        raise ValueError(f"{field}: {exc}") from None
    return tuple(urdf_joints), origins


def _urdf_link_rows(robot: Robot, length: float, angle: float) -> list[dict[str, Any]]:
    values = robot.as_dict()
    rows: list[dict[str, Any]] = []
    for uj in robot.urdf_joints:
        row: dict[str, Any] = {"joint": uj.name, "type": uj.type.value, "parent": uj.parent, "child": uj.child}
        if uj.type.is_movable:
            row["axis"] = list(uj.axis)
        for k in ORIGIN_KEYS:
            row[k] = values[f"origin[{uj.name}].{k}"] / (angle if k in ORIGIN_ANGLES else length)
        rows.append(row)
    return rows


# --- dict <-> Robot ---------------------------------------------------------------------
def robot_from_dict(d: Mapping[str, Any]) -> Robot:
    """Robot from a parsed robot file (see module docstring).

    Raises:
        ValueError: a field is missing, unknown or malformed; the message names it.
    """
    d = _mapping(d, "robot file")
    _known_keys(d, TOP_KEYS, "robot file")
    if d.get("format") != FORMAT:
        raise ValueError(f"format: expected {FORMAT!r}, got {d.get('format')!r}")
    if d.get("version") != VERSION:
        raise ValueError(f"version: expected {VERSION}, got {d.get('version')!r}")
    name = _string(d.get("name"), "name")
    try:
        convention = Convention(d.get("convention"))
    except ValueError:
        raise ValueError(f"convention: expected one of {[c.value for c in Convention]}, "
                         f"got {d.get('convention')!r}") from None
    if "units" not in d:
        raise ValueError('units: missing, expected {"length": "mm", "angle": "deg"} or similar')
    length, angle = _scales(d["units"])
    joints_raw = _list(d.get("joints"), "joints")
    if not joints_raw:
        raise ValueError("joints: expected at least one joint, got []")
    joints = [_joint(j, f"joints[{i}]", length, angle) for i, j in enumerate(joints_raw)]
    beta_joints: list[int] = []
    for k, b in enumerate(_list(d.get("beta_joints", []), "beta_joints")):
        if isinstance(b, bool) or not isinstance(b, int) or not 1 <= b <= len(joints):
            raise ValueError(f"beta_joints[{k}]: expected a joint number in 1..{len(joints)}, got {b!r}")
        beta_joints.append(b)
    if beta_joints and convention is not Convention.MDH:
        raise ValueError(f"beta_joints: only an mdh robot has beta joints, got {beta_joints} for {convention.value}")
    urdf_joints: tuple[UrdfJoint, ...] = ()
    if convention is Convention.URDF:
        urdf_joints, links = _urdf_rows(_list(d.get("links"), "links"), joints, length, angle)
    else:
        links = _link_rows(_list(d.get("links"), "links"), convention, joints, beta_joints, length, angle)
    frames = {p: _frame(d.get(p, {}), p, length, angle) for p in ("base", "tool")}
    compensable = None
    if "compensable" in d:
        compensable = [_string(c, f"compensable[{k}]") for k, c in enumerate(_list(d["compensable"], "compensable"))]
    meta = dict(_mapping(d.get("meta", {}), "meta"))
    for key in _META_STRINGS:
        if key in d:
            meta[key] = _string(d[key], key)
    robot = Robot.from_table(name, convention, joints, links, base=frames["base"], tool=frames["tool"],
                             compensable=None if compensable is None else (), beta_joints=beta_joints,
                             meta=meta, urdf_joints=urdf_joints)
    controller_name = _string(d.get("controller", DEFAULT_CONTROLLER), "controller")
    try:
        controller = controller_profile(controller_name)
        controller.parameter_map(robot)      # the profile takes this kind of arm
    except ValueError as exc:
        raise ValueError(f"controller: {exc}") from None
    if compensable is None:
        compensable = list(controller.default_compensable(robot) or robot.compensable)
    unknown = [c for c in compensable if c not in robot.param_names]
    if unknown:
        raise ValueError(f"compensable: unknown parameter(s) {unknown} for this {convention.value} "
                         f"robot; known: {', '.join(robot.param_names)}")
    robot = robot.replace(compensable=tuple(compensable), controller=controller.name)
    controller.parameters(robot)             # raises "compensable: … has no place in controller profile …"
    return robot


def _json_value(value: Any) -> Any:
    """Meta values as JSON (numpy scalars/arrays become lists/floats)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _json_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_value(v) for v in value]
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    raise ValueError(f"meta: cannot store a {type(value).__name__} in a robot file")


def robot_to_dict(robot: Robot, *, length_unit: str = "mm", angle_unit: str = "deg") -> dict[str, Any]:
    """The robot file content of `robot`, lengths in `length_unit`, angles in `angle_unit`."""
    length, angle = _scales({"length": length_unit, "angle": angle_unit})
    values = robot.as_dict()

    def ext(name: str, key: str) -> float:
        return values[name] / (angle if key in ANGLE_KEYS else length)

    n_rows = robot.n_joints + (robot.convention is Convention.MCPC)
    links: list[dict[str, float]] = [{} for _ in range(n_rows)]
    first = 0 if robot.convention is Convention.MCPC else 1   # MCPC links count from 0
    for nm in robot.param_names:
        m = _LINK_NAME.fullmatch(nm)
        if m:
            key = m["key"]   # theta_off / d_off (and a prismatic joint's theta) -> theta / d
            links[int(m["index"]) - first][key] = ext(nm, key)
    joints = [{"type": j.type.value,
               "limits": [v / (angle if j.type is JointType.REVOLUTE else length) for v in (j.lower, j.upper)]}
              for j in robot.joints]
    out: dict[str, Any] = {"format": FORMAT, "version": VERSION, "name": robot.name,
                           "convention": robot.convention.value,
                           "units": {"length": length_unit, "angle": angle_unit}, "joints": joints}
    if robot.convention is Convention.MDH:
        out["beta_joints"] = list(robot.beta_joints)
    out["links"] = _urdf_link_rows(robot, length, angle) if robot.convention is Convention.URDF else links
    for prefix in ("base", "tool"):
        out[prefix] = {c: ext(f"{prefix}.{c}", c) for c, _ in FRAME_COMPONENTS}
    out["compensable"] = list(robot.compensable)
    out["controller"] = robot.controller
    meta = dict(robot.meta)
    for key in _META_STRINGS:
        if isinstance(meta.get(key), str):
            out[key] = meta.pop(key)
    if meta:
        out["meta"] = _json_value(meta)
    return out


def read_robot_file(path: str | os.PathLike[str]) -> Robot:
    """Read a robot JSON file. Raises ValueError (with the path) on malformed content."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON: {exc}") from None
    try:
        return robot_from_dict(data)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def write_robot_file(robot: Robot, path: str | os.PathLike[str], *, length_unit: str = "mm",
                     angle_unit: str = "deg") -> None:
    """Write `robot` as a JSON robot file (floats written with full precision)."""
    text = json.dumps(robot_to_dict(robot, length_unit=length_unit, angle_unit=angle_unit), indent=2)
    Path(path).write_text(text + "\n", encoding="utf-8")


# --- a pasted DH table ------------------------------------------------------------------
_COLUMN_ALIASES = {"theta": "theta", "θ": "theta", "d": "d", "a": "a", "alpha": "alpha", "α": "alpha",
                   "beta": "beta", "β": "beta"}


def _column_key(header: str) -> str | None:
    """'θi/°', 'alpha_i (deg)', 'd' -> link key; anything else (joint number …) -> None."""
    h = re.split(r"[/(\[]", header.strip().lower(), maxsplit=1)[0].strip()
    h = re.sub(r"_?i$", "", h) if h not in _COLUMN_ALIASES else h
    return _COLUMN_ALIASES.get(h)


def _parse_table_text(text: str, columns: Sequence[str]) -> list[dict[str, Any]]:
    """Rows of a pasted table (whitespace/comma/semicolon separated, optional header line)."""
    text = text.replace("\u2212", "-").replace("\u2013", "-")
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    split = [[t for t in re.split(r"[\s,;]+", ln) if t] for ln in lines]
    if not split:
        raise ValueError("rows: the table is empty")

    def numeric(tok: str) -> bool:
        try:
            float(tok)
            return True
        except ValueError:
            return False

    keys: list[str | None] = list(columns)
    if not any(numeric(t) for t in split[0]):
        keys = [_column_key(t) for t in split[0]]
        if not any(keys):
            raise ValueError(f"rows: header {lines[0]!r} names none of theta, d, a, alpha, beta")
        split = split[1:]
    rows = []
    for r, toks in enumerate(split):
        if len(toks) != len(keys):
            raise ValueError(f"rows[{r}]: expected {len(keys)} columns ({keys}), got {len(toks)}: {toks}")
        row: dict[str, Any] = {}
        for k, tok in zip(keys, toks, strict=True):
            if k is not None and tok != "-":
                row[k] = float(tok) if numeric(tok) else tok   # non-numbers are reported below
        rows.append(row)
    return rows


def robot_from_dh_table(
    rows: str | Sequence[Mapping[str, Any] | Sequence[Any]],
    *,
    convention: str = "dh",
    units: Mapping[str, str] | None = None,
    joints: Sequence[Joint] | None = None,
    beta_joints: Sequence[int] | None = None,
    columns: Sequence[str] = ("theta", "d", "a", "alpha"),
    name: str = "robot",
    base: Mapping[str, float] | None = None,
    tool: Mapping[str, float] | None = None,
    compensable: Sequence[str] | None = None,
    source: str | None = None,
) -> Robot:
    """Robot from a plain DH/MDH table, e.g. pasted from a paper or a data sheet.

    Args:
        rows: one row per joint, each a mapping (`theta`, `d`, `a`, `alpha`, `beta`) or a
            sequence in `columns` order; or text, whitespace/comma separated, optionally with a
            header line ("Number θi/° αi/° ai/mm di/mm": unknown columns such as the joint number
            are skipped, "-" is an empty cell).
        convention: "dh" or "mdh".
        units: {"length": …, "angle": …} of the table, base and tool; default mm and deg.
        joints: joint types and limits (internal units); default revolute, ±180°.
        beta_joints: MDH β joints; default the joints whose next axis is nominally parallel.
        base, tool: 6-parameter frames in the table's units.
        compensable: controller-compensable names; default the seed-002 ten (6-joint arms).
        source: provenance, stored in `meta["source"]`.

    Raises:
        ValueError: a cell is not a number, a row has the wrong shape, unknown units …
    """
    if convention not in ("dh", "mdh"):
        raise ValueError(f"convention: expected 'dh' or 'mdh' for a DH table, got {convention!r}")
    length, angle = _scales(dict(units or {"length": "mm", "angle": "deg"}))
    if isinstance(rows, str):
        rows = _parse_table_text(rows, columns)
    parsed: list[dict[str, float]] = []
    for r, row in enumerate(_list(rows, "rows")):
        if not isinstance(row, Mapping):
            cells = _list(row, f"rows[{r}]")
            if len(cells) != len(columns):
                raise ValueError(f"rows[{r}]: expected {len(columns)} values ({list(columns)}), got {len(cells)}")
            row = dict(zip(columns, cells, strict=True))
        _known_keys(row, DH_KEYS, f"rows[{r}]")
        parsed.append({k: _number(v, f"rows[{r}].{k}") * (angle if k in ANGLE_KEYS else length)
                       for k, v in row.items()})
    if not parsed:
        raise ValueError("rows: expected at least one row")
    n = len(parsed)
    joints = list(joints) if joints is not None else [Joint(JointType.REVOLUTE, -np.pi, np.pi)] * n
    if len(joints) != n:
        raise ValueError(f"joints: expected {n} joints (one per table row), got {len(joints)}")
    if convention == "mdh" and beta_joints is None:
        beta_joints = [i for i in range(1, n) if abs(np.sin(parsed[i - 1].get("alpha", 0.0))) < 1e-9]
    beta_joints = list(beta_joints or []) if convention == "mdh" else []
    for r, row in enumerate(parsed):
        if "beta" in row and r + 1 not in beta_joints:
            if row["beta"] != 0.0:
                raise ValueError(f"rows[{r}].beta: joint {r + 1} carries no beta "
                                 f"(convention {convention}, beta_joints {beta_joints})")
            del row["beta"]
    frames = {p: _frame(f or {}, p, length, angle) for p, f in (("base", base), ("tool", tool))}
    robot = Robot.from_table(name, convention, joints, parsed, base=frames["base"], tool=frames["tool"],
                             beta_joints=beta_joints, meta={"source": source} if source else {})
    if compensable is not None:
        unknown = [c for c in compensable if c not in robot.param_names]
        if unknown:
            raise ValueError(f"compensable: unknown parameter(s) {unknown}; known: {', '.join(robot.param_names)}")
        robot = robot.replace(compensable=tuple(compensable))
    return robot
