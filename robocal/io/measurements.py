"""Measurement files: CSV and JSON import/export with declared units and a column mapping.

Files declare their units (`length_unit`, `angle_unit`, `joint_unit`); values are converted
once, on reading, to mm and rad. A joint's value is an angle in `joint_unit` (default: the angle
unit), or, for a prismatic joint, a length in the length unit: readers and writers that are
given the robot's `joint_types` say which is which; without them every joint is revolute.
Orientation columns hold Euler angles in the sequence of `ColumnMap.euler` (scipy notation,
default "XYZ": intrinsic x-y-z, R = Rx·Ry·Rz).

Every parse error is a `ValueError` naming the source, the 1-based file line and the column
(JSON: the pose and the field); no partial set is ever returned. The generic CSV layer
(`read_csv_table`, `CsvTable`, bounded line and cell lengths) lives in `robocal.io.csvtable`
and is shared with the dataset importers in `robocal.io.datasets`; JSON text from an
untrusted source is read by `robocal.io.bounded_json.parse_json`.
"""

from __future__ import annotations

import csv
import os
import reprlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import IO, Any, TypeAlias, TypedDict

import numpy as np
from scipy.spatial.transform import Rotation

from robocal.geometry import FRAME_EULER
from robocal.io.csvtable import CsvTable, Source, csv_error, read_csv_table
from robocal.measure.sets import MeasurementSet
from robocal.robot import JointType
from robocal.typing import ArrayLike, FloatArray, IntArray, StrArray
from robocal.units import angle_scale, length_scale

DEFAULT_LAYOUT = "id, q1..qN (or joint_1..joint_N), x, y, z[, rx, ry, rz][, weight, cycle, target]"
_SHORT = reprlib.Repr()
_SHORT.maxstring, _SHORT.maxother, _SHORT.maxlong = 60, 60, 60
#: one type per joint, as `Robot.joint_types` gives them ("revolute" and "prismatic" are taken too)
JointTypes: TypeAlias = Sequence[JointType | str]


def joint_scales(joint_types: JointTypes | None, n_joints: int, *, joint_unit: str,
                 length_unit: str) -> FloatArray:
    """(n_joints,) factors from a file's joint values to internal units: a revolute joint's value
    is an angle in `joint_unit` (to rad), a prismatic joint's a length in `length_unit` (to mm).

    Args:
        joint_types: one per joint (e.g. `Robot.joint_types`); None: every joint is revolute.

    Raises:
        ValueError: an unknown unit or joint type, or not one joint type per joint.
    """
    s_rev, s_len = angle_scale(joint_unit), length_scale(length_unit)
    if joint_types is None:
        return np.full(n_joints, s_rev)
    types = [JointType(t) for t in joint_types]
    if len(types) != n_joints:
        raise ValueError(f"expected one joint type per joint ({n_joints}), got {len(types)}")
    return np.array([s_len if t is JointType.PRISMATIC else s_rev for t in types])


def _joint_types_meta(joint_types: JointTypes | None) -> dict[str, list[str]]:
    """The set's meta entry saying how the joints were read (none when all were taken as revolute)."""
    return {} if joint_types is None else {"joint_types": [JointType(t).value for t in joint_types]}


def euler_to_matrix(seq: str, angles: ArrayLike) -> FloatArray:
    """(N, 3) Euler angles rad in scipy sequence `seq` -> (N, 3, 3) rotation matrices."""
    matrices: FloatArray = Rotation.from_euler(seq, np.asarray(angles, dtype=float).reshape(-1, 3)).as_matrix()
    return matrices


@dataclass(frozen=True)
class ColumnMap:
    """Which file column holds what. Orientation (rx, ry, rz) is all-or-none, in `euler` order."""

    q: tuple[str, ...]
    x: str
    y: str
    z: str
    rx: str | None = None
    ry: str | None = None
    rz: str | None = None
    euler: str = FRAME_EULER
    id: str | None = None
    weight: str | None = None
    cycle: str | None = None
    target: str | None = None

    def __post_init__(self) -> None:
        q = _column_names(self.q)
        if not q or not all(isinstance(c, str) and c for c in q):
            raise ValueError(f"column map 'q' must be a non-empty list of column names, got {self.q!r}")
        object.__setattr__(self, "q", q)
        rot = [self.rx, self.ry, self.rz]
        if any(r is None for r in rot) and any(r is not None for r in rot):
            raise ValueError(f"column map needs all of rx, ry, rz or none, got {rot}")
        try:
            Rotation.from_euler(self.euler, [0.0, 0.0, 0.0])
        except ValueError as exc:
            raise ValueError(f"column map 'euler' {self.euler!r} is not a scipy Euler sequence: {exc}") from None
        names = self.names()
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"column map uses column(s) {dup} for more than one field")

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any]) -> ColumnMap:
        """Build from e.g. `{"q": ["j1", ...], "x": "X", "y": "Y", "z": "Z", "id": "pose"}`."""
        known = [f.name for f in fields(cls)]
        for key in mapping:
            if key not in known:
                raise ValueError(f"unknown column-map key {key!r}: expected one of {known}")
        missing = [k for k in ("q", "x", "y", "z") if k not in mapping]
        if missing:
            raise ValueError(f"column map is missing required key(s) {missing}")
        return cls(**dict(mapping))

    def names(self) -> list[str]:
        """All mapped column names (joints first)."""
        single = [self.x, self.y, self.z, self.rx, self.ry, self.rz, self.id, self.weight,
                  self.cycle, self.target]
        return list(self.q) + [c for c in single if c is not None]


def _column_names(value: str | Iterable[str]) -> tuple[str, ...]:
    """The joint columns of a map as given: one name, or a list of them (from JSON, say)."""
    return (value,) if isinstance(value, str) else tuple(value)


def default_columns(header: list[str] | tuple[str, ...]) -> ColumnMap | None:
    """The ColumnMap of the default layout (case-insensitive), or None if `header` is not it."""
    lower = {h.lower(): h for h in header}
    if not all(k in lower for k in "xyz"):
        return None
    for prefix in ("q", "joint_"):
        nums = sorted(int(h[len(prefix):]) for h in lower
                      if h.startswith(prefix) and h[len(prefix):].isdigit())
        if nums:
            break
    if not nums or nums != list(range(1, len(nums) + 1)):
        return None
    oriented = all(k in lower for k in ("rx", "ry", "rz"))
    rx, ry, rz = (lower[k] if oriented else None for k in ("rx", "ry", "rz"))
    return ColumnMap(q=tuple(lower[f"{prefix}{n}"] for n in nums), x=lower["x"], y=lower["y"], z=lower["z"],
                     rx=rx, ry=ry, rz=rz, id=lower.get("id"), weight=lower.get("weight"),
                     cycle=lower.get("cycle"), target=lower.get("target"))


class CsvOptions(TypedDict, total=False):
    """The keyword options of `read_measurements_csv`, for callers that pass them on."""

    columns: ColumnMap | Mapping[str, Any] | None
    length_unit: str
    angle_unit: str
    joint_unit: str | None
    delimiter: str | None
    decimal: str
    n_joints: int | None
    joint_types: JointTypes | None
    meta: Mapping[str, Any] | None


def read_measurements_csv(
    source: Source, *, columns: ColumnMap | Mapping[str, Any] | None = None,
    length_unit: str = "mm", angle_unit: str = "deg", joint_unit: str | None = None,
    delimiter: str | None = None, decimal: str = ".", n_joints: int | None = None,
    joint_types: JointTypes | None = None, meta: Mapping[str, Any] | None = None,
) -> MeasurementSet:
    """Read a measurement CSV into a MeasurementSet (q rad / mm, position mm, rotation (N,3,3)).

    Args:
        source: path, CSV text, bytes or text file object.
        columns: column map; None recognises the default layout (see `DEFAULT_LAYOUT`).
        length_unit: unit of x, y, z (and of prismatic joints). angle_unit: unit of rx, ry, rz.
        joint_unit: unit of the revolute joint columns (defaults to angle_unit).
        delimiter: ',', ';', tab, or None to sniff. decimal: '.' or ','.
        n_joints: if given, the expected number of joint columns.
        joint_types: the robot's joint types (e.g. `Robot.joint_types`), one per joint column:
            a prismatic joint's column holds a length, in length_unit. None: every joint is
            revolute.
        meta: extra provenance merged into the set's meta.

    Raises:
        ValueError: unknown units, a bad column map, not one joint type per joint column, or
            any malformed content (the message names the file line and column).
    """
    s_len, s_ang = length_scale(length_unit), angle_scale(angle_unit)
    angle_scale(joint_unit or angle_unit)   # an unknown unit is refused before the file is read
    table = read_csv_table(source, delimiter=delimiter, decimal=decimal)
    cmap = _resolve_columns(table, columns)
    if n_joints is not None and len(cmap.q) != n_joints:
        raise csv_error(table.source, table.header_line, None,
                     f"expected {n_joints} joint columns, got {len(cmap.q)} ({list(cmap.q)})")
    if joint_types is not None and len(joint_types) != len(cmap.q):
        raise csv_error(table.source, table.header_line, None,
                        f"expected {len(joint_types)} joint columns, one per joint type, "
                        f"got {len(cmap.q)} ({list(cmap.q)})")
    s_q = joint_scales(joint_types, len(cmap.q), joint_unit=joint_unit or angle_unit, length_unit=length_unit)
    for col in cmap.names():
        table.index(col)

    def stack(names: Sequence[str]) -> FloatArray:
        return np.column_stack([table.numbers(c) for c in names])

    q = stack(cmap.q) * s_q
    position = stack((cmap.x, cmap.y, cmap.z)) * s_len
    rotation = None
    if cmap.rx is not None and cmap.ry is not None and cmap.rz is not None:   # all or none (ColumnMap)
        rotation = euler_to_matrix(cmap.euler, stack((cmap.rx, cmap.ry, cmap.rz)) * s_ang)
    weights = None if cmap.weight is None else _weights(table, cmap.weight)
    info = {"source": table.source, "columns": asdict(cmap),
            "units": {"length": length_unit, "angle": angle_unit, "joint": joint_unit or angle_unit},
            **_joint_types_meta(joint_types)}
    return MeasurementSet(
        q=q, position=position, rotation=rotation,
        ids=None if cmap.id is None else table.unique_ids(cmap.id), weights=weights,
        cycle=None if cmap.cycle is None else table.integers(cmap.cycle),
        target=None if cmap.target is None else table.integers(cmap.target),
        meta={**info, **dict(meta or {})},
    )


def _resolve_columns(table: CsvTable, columns: ColumnMap | Mapping[str, Any] | None) -> ColumnMap:
    if isinstance(columns, ColumnMap):
        return columns
    if columns is not None:
        return ColumnMap.from_mapping(columns)
    cmap = default_columns(table.header)
    if cmap is None:
        raise csv_error(table.source, table.header_line, None,
                     f"no column map given and the header is not the default layout "
                     f"({DEFAULT_LAYOUT}); the header has {list(table.header)}")
    return cmap


def _weights(table: CsvTable, name: str) -> FloatArray:
    w = table.numbers(name)
    bad = np.nonzero(w < 0)[0]
    if bad.size:
        raise csv_error(table.source, table.lines[bad[0]], name, f"expected a weight >= 0, got {float(w[bad[0]])!r}")
    return w


def export_columns(mset: MeasurementSet, length_unit: str = "mm", angle_unit: str = "deg", *,
                   joint_types: JointTypes | None = None) -> dict[str, FloatArray | IntArray | StrArray]:
    """Default-layout columns of `mset` in the given units: name -> (N,) array (ids as str).

    Joints are in angle_unit, prismatic ones (given `joint_types`, see `joint_scales`) in length_unit.
    """
    s_len, s_ang = length_scale(length_unit), angle_scale(angle_unit)
    q = mset.q / joint_scales(joint_types, mset.n_joints, joint_unit=angle_unit, length_unit=length_unit)
    out: dict[str, FloatArray | IntArray | StrArray] = {"id": mset.ids}
    out.update({f"q{j + 1}": q[:, j] for j in range(mset.n_joints)})
    out.update({k: mset.position[:, j] / s_len for j, k in enumerate("xyz")})
    if mset.rotation is not None:
        rxyz = Rotation.from_matrix(mset.rotation).as_euler(FRAME_EULER) / s_ang
        out.update({k: rxyz[:, j] for j, k in enumerate(("rx", "ry", "rz"))})
    for k in ("weight", "cycle", "target"):
        value = getattr(mset, "weights" if k == "weight" else k)
        if value is not None:
            out[k] = value
    return out


def write_measurements_csv(mset: MeasurementSet, target: str | os.PathLike[str] | IO[str], *,
                           length_unit: str = "mm", angle_unit: str = "deg",
                           joint_types: JointTypes | None = None) -> None:
    """Write `mset` in the default layout `id,q1..qN,x,y,z[,rx,ry,rz][,weight][,cycle][,target]`.

    Joints and rx, ry, rz (intrinsic 'XYZ' Euler) are written in `angle_unit`, positions (and
    prismatic joints, given `joint_types`) in `length_unit`; floats use Python's shortest
    round-trip repr. Read it back with `read_measurements_csv(path, length_unit=...,
    angle_unit=..., joint_types=...)`.
    """
    cols = export_columns(mset, length_unit, angle_unit, joint_types=joint_types)
    text_cols = [c.astype(str).tolist() if c.dtype.kind in "iuU" else list(map(repr, c.tolist()))
                 for c in cols.values()]
    if isinstance(target, (str, os.PathLike)):
        with open(Path(target), "w", newline="", encoding="utf-8") as handle:
            _write_rows(handle, list(cols), text_cols)
    else:
        _write_rows(target, list(cols), text_cols)


def _write_rows(handle: IO[str], header: list[str], text_cols: list[list[str]]) -> None:
    writer = csv.writer(handle, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(zip(*text_cols, strict=True))


def measurements_to_json(mset: MeasurementSet, *, length_unit: str = "mm", angle_unit: str = "deg",
                         joint_types: JointTypes | None = None) -> dict[str, Any]:
    """JSON-ready dict `{"units": {...}, "poses": [{"id", "q", "position", ...}]}`.

    `rotation_rxyz` holds intrinsic 'XYZ' Euler angles in `angle_unit`; `q` uses `angle_unit`
    (prismatic joints, given `joint_types`: `length_unit`). The set's meta is not exported (it
    may hold arrays).
    """
    cols = export_columns(mset, length_unit, angle_unit, joint_types=joint_types)
    fields_of = {"q": [f"q{j + 1}" for j in range(mset.n_joints)], "position": ["x", "y", "z"],
                 "rotation_rxyz": ["rx", "ry", "rz"]}
    arrays = {k: np.column_stack([cols[c] for c in v]).tolist()
              for k, v in fields_of.items() if v[0] in cols}
    scalars = {k: cols[k].tolist() for k in ("weight", "cycle", "target") if k in cols}
    poses = [{"id": str(pid), **{k: a[i] for k, a in arrays.items()},
              **{k: s[i] for k, s in scalars.items()}} for i, pid in enumerate(mset.ids)]
    return {"units": {"length": length_unit, "angle": angle_unit}, "poses": poses}


_POSE_KEYS = ("id", "q", "position", "rotation_rxyz", "weight", "cycle", "target")


def measurements_from_json(payload: Mapping[str, Any], *, joint_types: JointTypes | None = None) -> MeasurementSet:
    """Inverse of `measurements_to_json`; optional fields must be in all poses or none.

    Args:
        payload: `{"units": {"length", "angle"}, "poses": [...]}`.
        joint_types: the robot's joint types (e.g. `Robot.joint_types`), one per value of `q`:
            a prismatic joint's value is a length, in the payload's length unit. None: every
            joint is revolute.

    Raises:
        ValueError: bad structure, unknown units or keys, a bad field, or not one joint type
            per joint (the message names the pose index, its id and the field).
    """
    if not isinstance(payload, Mapping) or not {"units", "poses"} <= set(payload):
        raise ValueError(f"expected a mapping with 'units' and 'poses', got {type(payload).__name__}"
                         + (f" with keys {_short(sorted(payload))}" if isinstance(payload, Mapping) else ""))
    units, poses = payload["units"], payload["poses"]
    if not isinstance(units, Mapping) or not {"length", "angle"} <= set(units):
        raise ValueError(f"expected 'units' like {{'length': 'mm', 'angle': 'deg'}}, got {_short(units)}")
    s_len, s_ang = length_scale(units["length"]), angle_scale(units["angle"])
    if not isinstance(poses, list) or not poses:
        raise ValueError(f"expected 'poses' to be a non-empty list, got {type(poses).__name__}")
    records = [_pose_record(k, p) for k, p in enumerate(poses)]
    first = records[0]
    for k, rec in enumerate(records):
        where = f"pose {k} (id {rec['id']!r})"
        if set(rec) != set(first):
            raise ValueError(f"{where}: has fields {sorted(rec)} but pose 0 has {sorted(first)}")
        if len(rec["q"]) != len(first["q"]):
            raise ValueError(f"{where}: field 'q': expected {len(first['q'])} joints, got {len(rec['q'])}")
    if joint_types is not None and len(joint_types) != len(first["q"]):
        raise ValueError(f"pose 0 (id {first['id']!r}): field 'q': expected {len(joint_types)} joints, one per "
                         f"joint type, got {len(first['q'])}")
    ids = [r["id"] for r in records]
    seen: dict[str, int] = {}
    for k, pid in enumerate(ids):
        if pid in seen:
            raise ValueError(f"pose {k}: field 'id': duplicate id {pid!r} (also pose {seen[pid]})")
        seen[pid] = k

    def column(key: str) -> list[Any] | None:
        """Field `key` of every pose, or None when the poses have no such field."""
        return [r[key] for r in records] if key in first else None

    # every record has q and position (_pose_record requires them); the other fields are optional
    q = np.array([r["q"] for r in records]) * joint_scales(joint_types, len(first["q"]), joint_unit=units["angle"],
                                                            length_unit=units["length"])
    position = np.array([r["position"] for r in records]) * s_len
    rxyz = column("rotation_rxyz")
    return MeasurementSet(
        q=q, position=position,
        rotation=None if rxyz is None else euler_to_matrix(FRAME_EULER, np.array(rxyz) * s_ang),
        ids=np.array(ids), weights=column("weight"), cycle=column("cycle"), target=column("target"),
        meta={"source": "<json>", "units": dict(units), **_joint_types_meta(joint_types)},
    )


def _pose_record(k: int, pose: Any) -> dict[str, Any]:
    """Validated fields of pose `k` (numbers still in the payload's units)."""
    if not isinstance(pose, Mapping):
        raise ValueError(f"pose {k}: expected a mapping, got {type(pose).__name__}")
    pid = _pose_id(k, pose.get("id", k))
    where = f"pose {k} (id {_short(pid)})"
    unknown = sorted(map(str, set(pose) - set(_POSE_KEYS)))
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {_short(unknown)}: expected {list(_POSE_KEYS)}")
    rec: dict[str, Any] = {"id": pid}
    for key, size in (("q", None), ("position", 3), ("rotation_rxyz", 3)):
        if key in pose or key in ("q", "position"):
            rec[key] = _vector(where, key, pose.get(key), size)
    for key in ("weight", "cycle", "target"):
        if key in pose:
            value = _vector(where, key, [pose[key]], 1)[0]
            if key != "weight" and value != int(value):
                raise ValueError(f"{where}: field {key!r}: expected an integer, got {_short(pose[key])}")
            rec[key] = value if key == "weight" else int(value)
    return rec


def _pose_id(k: int, value: Any) -> str:
    """The id of pose `k` as stored: a non-empty string, or an integer's digits."""
    if (isinstance(value, str) and value != "") or (isinstance(value, int) and not isinstance(value, bool)):
        return str(value)
    got = "null" if value is None else f"{type(value).__name__} {_short(value)}"
    raise ValueError(f"pose {k}: field 'id': expected a non-empty string or an integer, got {got}")


def _short(value: Any) -> str:
    """repr of `value` cut to a few items and characters, for messages about untrusted input."""
    return _SHORT.repr(value)


def _vector(where: str, key: str, value: Any, size: int | None) -> list[float]:
    if value is None:
        raise ValueError(f"{where}: field {key!r}: missing")
    ok = isinstance(value, (list, tuple)) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    if not ok:
        raise ValueError(f"{where}: field {key!r}: expected a list of numbers, got {_short(value)}")
    if (size is not None and len(value) != size) or not value:
        raise ValueError(f"{where}: field {key!r}: expected {size or 'at least 1'} numbers, got {len(value)}")
    try:
        finite = np.isfinite(np.array(value, dtype=float)).all()
    except OverflowError:               # an int beyond any float
        finite = False
    if not finite:
        raise ValueError(f"{where}: field {key!r}: expected finite numbers, got {_short(list(value))}")
    return [float(v) for v in value]
