"""An uploaded measurement file: its layout, its units, and the one entry point that reads it.

A measurement CSV has one of three layouts (`LAYOUTS`):

* "tracker-grid" and "ipa-6d": the shipped laser-tracker datasets (`robocal.io.datasets`),
  recognised by their header. They carry their own units (`LAYOUT_UNITS`), delimiter and
  decimal mark; a declared unit that contradicts them is refused, not silently ignored.
* "default": `robocal.io.measurements` — the default header (`DEFAULT_LAYOUT`), or any
  header read through a column map, in the units declared with it (mm / deg when none is).

`read_upload_csv` reads a text stream with the options an upload form carries (column map,
units, delimiter, decimal mark, layout or "auto") and returns a `ParsedUpload`: the
MeasurementSet (q rad, positions mm) and how the file was read — the layout and a sentence
saying what it means for the values (for "tracker-grid": position = x_t + x_dif), the
delimiter and header, the units, whether the pose ids were generated. `read_upload_json` does
the same for a robocal JSON payload. Every refusal is a `MeasurementFileError` (a ValueError)
naming the source, line and column, or the field.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import IO, Any

from robocal.io.csvtable import read_header
from robocal.io.datasets import check_layout_joints, detect_format, read_ipa_6d, read_tracker_grid
from robocal.io.measurements import ColumnMap, JointTypes, measurements_from_json, read_measurements_csv
from robocal.measure.sets import MeasurementSet
from robocal.robot import JointType
from robocal.units import angle_scale, length_scale

LAYOUTS = ("tracker-grid", "ipa-6d", "default")
#: what a client may ask for: a layout, or "auto" (recognised from the header)
FORMATS = ("auto", *LAYOUTS)
#: the layout name of a robocal JSON payload
JSON_LAYOUT = "json"
#: the recognised layouts carry their own units; a declaration that contradicts them is refused
LAYOUT_UNITS: Mapping[str, Mapping[str, str]] = {
    "tracker-grid": {"length": "mm", "angle": "deg", "joint": "deg"},
    "ipa-6d": {"length": "mm", "angle": "deg", "joint": "rad"},
}
#: (delimiter, decimal mark) the readers of the recognised layouts use, whatever was declared
LAYOUT_SEPARATORS: Mapping[str, tuple[str, str]] = {"tracker-grid": (",", "."), "ipa-6d": (";", ",")}
_UNIT_FIELDS = {"length": "length_unit", "angle": "angle_unit", "joint": "joint_unit"}


class MeasurementFileError(ValueError):
    """A refused measurement file. `header`: its header fields when that line could be read
    (so that a column map can still be chosen), else None."""

    def __init__(self, message: str, header: tuple[str, ...] | None = None) -> None:
        super().__init__(message)
        self.header = header


@dataclass(frozen=True, eq=False)
class ParsedUpload:
    """A measurement file as read, and how it was read.

    Attributes:
        measurements: the poses (q rad, mm for prismatic joints; positions mm).
        layout: one of `LAYOUTS`, or `JSON_LAYOUT`.
        description: one sentence: the layout and what it means for the values.
        units: the file's units {"length", "angle", "joint"} (a JSON payload: as it declares them).
        ids_generated: True when the file has no pose ids (the poses are numbered instead).
        delimiter, decimal: what the file was split with (None for JSON).
        header: the header fields as split (empty for JSON).
    """

    measurements: MeasurementSet
    layout: str
    description: str
    units: Mapping[str, str]
    ids_generated: bool
    delimiter: str | None
    decimal: str | None
    header: tuple[str, ...]


def check_units(*, length_unit: str | None = None, angle_unit: str | None = None,
                joint_unit: str | None = None) -> None:
    """Refuse an unknown declared unit (None: not declared), naming its field.

    Raises:
        ValueError: "length_unit: unknown length unit 'furlong': expected one of […]".
    """
    for field, unit, scale in (("length_unit", length_unit, length_scale), ("angle_unit", angle_unit, angle_scale),
                               ("joint_unit", joint_unit, angle_scale)):
        if unit is not None:
            try:
                scale(unit)
            except ValueError as exc:
                raise ValueError(f"{field}: {exc}") from None


def check_layout_units(layout: str, *, length_unit: str | None = None, angle_unit: str | None = None,
                       joint_unit: str | None = None) -> None:
    """Refuse a declared unit (None: not declared) that contradicts a recognised layout's own.

    Raises:
        ValueError: naming the field, the layout's unit and the declared one.
    """
    own = LAYOUT_UNITS[layout]
    declared = {"length": length_unit, "angle": angle_unit, "joint": joint_unit}
    for key, value in declared.items():
        if value is not None and value != own[key]:
            raise ValueError(f"{_UNIT_FIELDS[key]}: this file has the {layout} layout, whose {key} unit is "
                             f"{own[key]!r}, but {value!r} was declared; drop the declaration, or give "
                             f"format=default with a column map to read it otherwise")


def detect_layout(header_fields: list[str] | tuple[str, ...], *, column_map: bool = False) -> str:
    """The layout of a header already split into fields: a column map reads any header in
    the default layout; otherwise a shipped dataset's header is recognised, else "default"."""
    if column_map:
        return "default"
    return detect_format(list(header_fields)) or "default"


def read_upload_csv(text: IO[str], *, columns: ColumnMap | Mapping[str, Any] | None = None,
                    length_unit: str | None = None, angle_unit: str | None = None, joint_unit: str | None = None,
                    delimiter: str | None = None, decimal: str = ".", format: str = "auto",
                    joint_types: JointTypes | None = None) -> ParsedUpload:
    """Read an uploaded measurement CSV as the upload form's options say.

    Args:
        text: a seekable text stream at its start; its `name` is the source messages name
            (see `robocal.io.csvtable.named_text`).
        columns: a column map (forces the default layout); None: the header decides.
        length_unit, angle_unit, joint_unit: the declared units; None: not declared (the
            default layout then reads mm and deg; joints default to angle_unit).
        delimiter: ',', ';', tab, or None to sniff it from the header. decimal: '.' or ','.
        format: one of `FORMATS`; "auto" recognises the shipped datasets' layouts.
        joint_types: the robot's joint types (`Robot.joint_types`), one per joint column: a
            prismatic joint's column holds a length, read in the length unit (the shipped
            layouts hold revolute joints only). None: every joint is revolute.

    Returns:
        the `ParsedUpload`.

    Raises:
        MeasurementFileError: an unknown unit, a bad column map, a unit contradicting the
            layout, not one joint type per joint column, text that is not UTF-8, or any
            malformed content (naming line and column).
    """
    source = str(getattr(text, "name", "<stream>"))
    try:
        return _read_csv(text, columns=columns, length_unit=length_unit, angle_unit=angle_unit,
                         joint_unit=joint_unit, delimiter=delimiter, decimal=decimal, format=format,
                         joint_types=joint_types)
    except UnicodeDecodeError as exc:
        raise MeasurementFileError(f"{source}: not UTF-8 text ({exc.reason}): expected a UTF-8 CSV") from None
    except ValueError as exc:
        raise MeasurementFileError(str(exc), _header_or_none(text, delimiter, decimal)) from None


def _read_csv(text: IO[str], *, columns: ColumnMap | Mapping[str, Any] | None, length_unit: str | None,
              angle_unit: str | None, joint_unit: str | None, delimiter: str | None, decimal: str,
              format: str, joint_types: JointTypes | None) -> ParsedUpload:
    if format not in FORMATS:
        raise ValueError(f"format: expected one of {list(FORMATS)}, got {format!r}")
    check_units(length_unit=length_unit, angle_unit=angle_unit, joint_unit=joint_unit)
    cmap = None
    if columns is not None:
        try:
            cmap = columns if isinstance(columns, ColumnMap) else ColumnMap.from_mapping(columns)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"columns: expected a JSON column map like {{\"q\": [...], \"x\": ..., \"y\": ..., "
                             f"\"z\": ...}}: {exc}") from None
    layout = format
    if format == "auto":
        fields = read_header(text, delimiter=delimiter).fields   # bounded like every CSV line
        text.seek(0)
        layout = detect_layout(fields, column_map=cmap is not None)
    recognised = format == "auto" and cmap is None
    if layout in LAYOUT_UNITS:
        check_layout_units(layout, length_unit=length_unit, angle_unit=angle_unit, joint_unit=joint_unit)
        mset = (read_tracker_grid if layout == "tracker-grid" else read_ipa_6d)(text)
        check_layout_joints(layout, mset.n_joints, joint_types)
        units, generated = dict(LAYOUT_UNITS[layout]), layout == "ipa-6d"
        delimiter, decimal = LAYOUT_SEPARATORS[layout]
    else:
        mset = read_measurements_csv(text, columns=cmap, length_unit=length_unit or "mm",
                                     angle_unit=angle_unit or "deg", joint_unit=joint_unit,
                                     delimiter=delimiter, decimal=decimal, joint_types=joint_types)
        units, generated = dict(mset.meta["units"]), mset.meta["columns"]["id"] is None
    text.seek(0)
    header = read_header(text, delimiter=delimiter, decimal=decimal)   # what the reader split it with
    return ParsedUpload(measurements=mset, layout=layout,
                        description=describe_layout(layout, mset, units, recognised=recognised),
                        units=units, ids_generated=generated, delimiter=header.delimiter, decimal=decimal,
                        header=header.fields)


def _header_or_none(text: IO[str], delimiter: str | None, decimal: str) -> tuple[str, ...] | None:
    """The header fields of a refused file, if its header line can be read at all."""
    try:
        text.seek(0)
        return read_header(text, delimiter=delimiter, decimal=decimal).fields
    except (ValueError, OSError):
        return None


def read_upload_json(payload: Mapping[str, Any], *, joint_types: JointTypes | None = None) -> ParsedUpload:
    """Read a robocal JSON payload `{"units": {...}, "poses": [...]}` (see
    `robocal.io.measurements.measurements_from_json`).

    Args:
        payload: the parsed JSON.
        joint_types: the robot's joint types (`Robot.joint_types`), one per value of `q`: a
            prismatic joint's value is a length, in the payload's length unit. None: every
            joint is revolute.

    Raises:
        MeasurementFileError: bad structure, unknown units or keys, a bad field, or not one
            joint type per joint (naming the pose index, its id and the field).
    """
    try:
        mset = measurements_from_json(payload, joint_types=joint_types)
    except (ValueError, TypeError) as exc:
        raise MeasurementFileError(str(exc)) from None
    generated = not any(isinstance(p, Mapping) and "id" in p for p in payload["poses"])
    units = dict(payload["units"])
    prismatic = _prismatic_joints(mset)
    description = (f"robocal JSON: positions in {units['length']}, joints and rotation_rxyz in {units['angle']}"
                   + (f" (prismatic joints {', '.join(prismatic)} in {units['length']})" if prismatic else "")
                   + ("; no pose ids: they are generated" if generated else "; pose ids from the poses' 'id'"))
    return ParsedUpload(measurements=mset, layout=JSON_LAYOUT, description=description, units=units,
                        ids_generated=generated, delimiter=None, decimal=None, header=())


def describe_layout(layout: str, mset: MeasurementSet, units: Mapping[str, str], *, recognised: bool) -> str:
    """One sentence: which layout a CSV was read in and what it means for the values read."""
    how = " (recognised from the header)" if recognised else ""
    if layout == "tracker-grid":
        joints = _names(mset.meta.get("joint_names", []))
        return (f"tracker-grid layout{how}: position = x_t + x_dif (the nominal target plus the tracker's measured "
                f"deviation), in mm; joints {joints} in deg; pose ids from step_order")
    if layout == "ipa-6d":
        return (f"ipa-6d layout{how}: position and orientation = the tracker's T-Mac measurement (measurement_x… "
                f"in mm, measurement_rx… in deg, intrinsic Euler XYZ); joints in rad; the commanded Goal pose is not "
                f"used; pose ids are generated (the Timestamp column repeats)")
    cols = mset.meta["columns"]
    prismatic = _prismatic_joints(mset)
    lengths = f" (prismatic {', '.join(prismatic)} in {units['length']})" if prismatic else ""
    parts = [("default layout" + how) if recognised else "column map",
             f"joints {_names(cols['q'], numbered=recognised)} in {units['joint']}{lengths}",
             f"position = ({cols['x']}, {cols['y']}, {cols['z']}) in {units['length']}"]
    if cols["rx"] is not None:
        parts.append(f"orientation = ({cols['rx']}, {cols['ry']}, {cols['rz']}) in {units['angle']}, "
                     f"Euler {cols['euler']}")
    parts += [f"{field} from {cols[field]!r}" for field in ("weight", "cycle", "target") if cols[field] is not None]
    parts.append("no id column: pose ids are generated" if cols["id"] is None else f"pose ids from {cols['id']!r}")
    return parts[0] + ": " + "; ".join(parts[1:])


def _prismatic_joints(mset: MeasurementSet) -> list[str]:
    """Names of the joints the set was read as prismatic with: their columns (JSON: q1, q2 …)."""
    types = mset.meta.get("joint_types")
    if types is None:   # read without joint types: all revolute
        return []
    columns = mset.meta["columns"]["q"] if "columns" in mset.meta else [f"q{k + 1}" for k in range(len(types))]
    return [str(c) for c, t in zip(columns, types, strict=True) if JointType(t) is JointType.PRISMATIC]


def _names(names: list[str] | tuple[str, ...], numbered: bool = True) -> str:
    """'joint_1…joint_6' for numbered columns, else the names listed."""
    names = list(names)
    if numbered and len(names) > 3:
        return f"{names[0]}…{names[-1]}"
    return ", ".join(names)
