"""Importers for the real laser-tracker datasets shipped with robocal, recognised by header.

Formats:
    "tracker-grid": `step_order,x_t,y_t,z_t,x_dif,y_dif,z_dif,joint_1..joint_N` (UR5, WAM).
        Nominal SMR position x_t.. mm, deviation x_dif.. mm with measured = nominal + dif,
        joints in degrees.
    "ipa-6d": the `ipa-robot-accuracy` UR10 layout (';'-separated, decimal comma): commanded
        flange pose (m, rad roll/pitch/yaw extrinsic xyz), six joints rad, T-Mac pose in the
        tracker frame (mm, deg intrinsic Euler 'XYZ') with standard deviations.

`bundled_dataset_path(name)` points at the copies in `robocal/io/data/` (each with its
LICENSE and SOURCE.md).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Unpack

import numpy as np
from scipy.spatial.transform import Rotation

from robocal.geometry import make_transform
from robocal.io.csvtable import CsvTable, Source, read_csv_table, read_header_fields
from robocal.io.measurements import (
    DEFAULT_LAYOUT,
    CsvOptions,
    JointTypes,
    default_columns,
    euler_to_matrix,
    read_measurements_csv,
)
from robocal.measure.sets import MeasurementSet
from robocal.robot import JointType
from robocal.typing import FloatArray
from robocal.units import angle_scale, length_scale

TRACKER_GRID_PREFIX = ("step_order", "x_t", "y_t", "z_t", "x_dif", "y_dif", "z_dif")
IPA_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
              "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
IPA_GOAL = ("Goal x", "Goal y", "Goal z", "Goal roll", "Goal pitch", "Goal yaw")
IPA_MEASURED = ("measurement_x", "measurement_y", "measurement_z",
                "measurement_rx", "measurement_ry", "measurement_rz")
IPA_STD = tuple(m.replace("measurement_", "measurement_std_") for m in IPA_MEASURED)
IPA_COLUMNS = ("Timestamp",) + IPA_GOAL + IPA_JOINTS + ("measurement_temperature",) + IPA_MEASURED + IPA_STD
KNOWN_LAYOUTS = ("tracker-grid", "ipa-6d", f"default ({DEFAULT_LAYOUT})")

_DATA_DIR = Path(__file__).resolve().parent / "data"
BUNDLED = {
    "ur5_grid_1000": "ur5-laser-tracker/ur5_grid_1000.csv",
    "wam_grid_215": "wam-laser-tracker/wam_grid_215.csv",
    "ur10_ipa_6d": "ur10-ipa-6d/measurements_joint_configurations.csv",
}


def detect_format(header_fields: list[str]) -> str | None:
    """'tracker-grid', 'ipa-6d' or None for a header already split into fields."""
    names = [h.strip() for h in header_fields]
    prefix, rest = tuple(names[:len(TRACKER_GRID_PREFIX)]), names[len(TRACKER_GRID_PREFIX):]
    if prefix == TRACKER_GRID_PREFIX and rest and rest == [f"joint_{k + 1}" for k in range(len(rest))]:
        return "tracker-grid"
    if set(IPA_COLUMNS) <= set(names):
        return "ipa-6d"
    return None


def check_layout_joints(layout: str, n_joints: int, joint_types: JointTypes | None) -> None:
    """Refuse joint types that a shipped layout's joint columns cannot hold: one column per
    joint, an angle in each (None: nothing to check).

    Raises:
        ValueError: not one joint type per joint column, or a prismatic joint.
    """
    if joint_types is None:
        return
    types = [JointType(t) for t in joint_types]
    if len(types) != n_joints:
        raise ValueError(f"expected {len(types)} joint columns, one per joint type, got {n_joints} "
                         f"({layout} layout)")
    prismatic = [k + 1 for k, t in enumerate(types) if t is JointType.PRISMATIC]
    if prismatic:
        raise ValueError(f"the {layout} layout holds revolute joints only (angles), but joint(s) {prismatic} "
                         f"are prismatic: read the file in the default layout, with a column map")


def _require(table: CsvTable, fmt: str) -> None:
    if detect_format(list(table.header)) != fmt:
        raise ValueError(f"{table.source}: line {table.header_line}: expected the {fmt!r} header layout, "
                         f"got {list(table.header)}")


def _stack(table: CsvTable, names: tuple[str, ...] | list[str]) -> FloatArray:
    """(N, len(names)) floats of the named columns."""
    return np.column_stack([table.numbers(n) for n in names])


def read_tracker_grid(path_or_text: Source) -> MeasurementSet:
    """Read a UR5/WAM 'tracker-grid' file (any joint count).

    Returns a set with q (N, n) rad, position = nominal + dif (N, 3) mm, ids from step_order,
    meta["nominal_position"] (N, 3) mm, meta["format"] and meta["source"].
    """
    table = read_csv_table(path_or_text, delimiter=",", decimal=".")
    _require(table, "tracker-grid")
    joints = table.header[len(TRACKER_GRID_PREFIX):]
    nominal_mm = _stack(table, ("x_t", "y_t", "z_t")) * length_scale("mm")
    dif_mm = _stack(table, ("x_dif", "y_dif", "z_dif")) * length_scale("mm")
    return MeasurementSet(
        q=_stack(table, joints) * angle_scale("deg"), position=nominal_mm + dif_mm,
        ids=table.unique_ids("step_order"),
        meta={"format": "tracker-grid", "source": table.source, "nominal_position": nominal_mm,
              "joint_names": list(joints)},
    )


def read_ipa_6d(path_or_text: Source) -> MeasurementSet:
    """Read the UR10 'ipa-6d' file (';'-separated, decimal comma).

    Returns a set with q (N, 6) rad, the measured T-Mac position (N, 3) mm and rotation
    (N, 3, 3) in the tracker frame, ids = 0-based row index (the file's Timestamp is stored in
    scientific notation with 6 digits, so all rows share one value). meta holds:
    "goal_T" (N, 4, 4) commanded flange pose in the robot base, mm; "temperature_c" (N,);
    "position_std_mm" (N, 3); "rotation_std_deg" (N, 3); "timestamp" (N,) as stored;
    "repeated_measurement_rows": rows whose whole measurement equals the previous row's.
    """
    table = read_csv_table(path_or_text, delimiter=";", decimal=",")
    _require(table, "ipa-6d")
    measured = _stack(table, IPA_MEASURED)
    rotation = euler_to_matrix("XYZ", measured[:, 3:] * angle_scale("deg"))
    goal = _stack(table, IPA_GOAL)
    goal_rotation = Rotation.from_euler("xyz", goal[:, 3:] * angle_scale("rad")).as_matrix()
    goal_T = make_transform(goal_rotation, goal[:, :3] * length_scale("m"))
    std = _stack(table, IPA_STD)
    n = table.n_rows
    return MeasurementSet(
        q=_stack(table, IPA_JOINTS) * angle_scale("rad"),
        position=measured[:, :3] * length_scale("mm"), rotation=rotation,
        ids=np.arange(n).astype(str),
        meta={"format": "ipa-6d", "source": table.source, "goal_T": goal_T,
              "temperature_c": table.numbers("measurement_temperature"),
              "position_std_mm": std[:, :3], "rotation_std_deg": std[:, 3:],
              "timestamp": table.numbers("Timestamp"), "joint_names": list(IPA_JOINTS),
              "repeated_measurement_rows": _repeated_rows(np.hstack([measured, std]))},
    )


def _repeated_rows(values: FloatArray) -> list[int]:
    """0-based rows of `values` (N, k) bit-identical to the previous row (a stale reading)."""
    return (np.nonzero(np.all(values[1:] == values[:-1], axis=1))[0] + 1).tolist()


def _header_fields(path: str | os.PathLike[str]) -> list[str]:
    """First non-blank line of `path`, split at the delimiter it contains most of (bounded as
    every CSV line is: see `robocal.io.csvtable`)."""
    with open(path, newline="", encoding="utf-8-sig") as handle:
        return read_header_fields(handle, name=str(path))[1]


def load_dataset(path: str | os.PathLike[str], **csv_options: Unpack[CsvOptions]) -> MeasurementSet:
    """Load a measurement file, choosing the importer from its header.

    'tracker-grid' and 'ipa-6d' go to their readers (which take no options but the
    `joint_types` they are checked against, see `check_layout_joints`); a default-layout file
    goes to `read_measurements_csv(path, **csv_options)` (units default to mm and deg).

    Raises:
        ValueError: the header matches none of `KNOWN_LAYOUTS`; joint types a shipped layout
            cannot hold.
    """
    fields = _header_fields(path)
    fmt = detect_format(fields)
    if fmt in ("tracker-grid", "ipa-6d"):
        mset = read_tracker_grid(path) if fmt == "tracker-grid" else read_ipa_6d(path)
        check_layout_joints(fmt, mset.n_joints, csv_options.get("joint_types"))
        return mset
    if default_columns(fields) is None and "columns" not in csv_options:
        raise ValueError(f"{path}: line 1: unknown layout with header {fields}; "
                         f"known layouts: {'; '.join(KNOWN_LAYOUTS)}")
    return read_measurements_csv(path, **csv_options)


def bundled_dataset_path(name: str) -> Path:
    """Path of a dataset shipped in the package: 'ur5_grid_1000', 'wam_grid_215', 'ur10_ipa_6d'."""
    try:
        return _DATA_DIR / BUNDLED[name]
    except KeyError:
        raise ValueError(f"unknown bundled dataset {name!r}: expected one of {sorted(BUNDLED)}") from None
