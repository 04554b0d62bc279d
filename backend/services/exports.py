"""Exports of a finished (succeeded) identification run: the calibrated robot file, the
controller-table CSV, and compensated targets (corrected commands for target poses,
for a controller running the nominal model, found by IK on the calibrated model).

Every export reads the stored run result (its calibrated robot file and controller table,
`robocal.report.RunResult`); a run without one is refused (409).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterator
from typing import Any, BinaryIO

import numpy as np
from sqlalchemy.orm import Session

from robocal.compensate import controller_table_csv, correct_targets
from robocal.geometry import frame_from_xyz_rxyz, xyz_rxyz_from_frame
from robocal.ik import inverse_kinematics
from robocal.io.csvtable import read_csv_rows
from robocal.kinematics import forward_kinematics
from robocal.plan import sample_regular_joints
from robocal.report import RunResult
from robocal.robot import Robot
from robocal.units import angle_scale, length_scale

from ..core.config import Settings
from ..errors import BadInput, TooLarge
from ..models import RunRow
from .robots import load_robot_model
from .runs import finished_result

TARGET_COLUMNS = ("id", "x", "y", "z", "rx", "ry", "rz")
MAX_TARGETS = 2_000   # IK runs in the request (4 starts per target): keep it bounded


def export_robot_file(session: Session, *, run_id: int) -> dict[str, Any]:
    """The calibrated robot file (mm / deg) of a succeeded run, as its result holds it, with
    the run and robot ids in `meta.calibration`."""
    return calibrated_robot_file(*finished_result(session, run_id=run_id))


def calibrated_robot_file(run: RunRow, result: RunResult) -> dict[str, Any]:
    """`export_robot_file` of a run and its result."""
    out = dict(result.calibrated_robot_file)
    meta = dict(out.get("meta") or {})
    meta["calibration"] = {**meta.get("calibration", {}), "run_id": run.id, "scheme": run.scheme,
                           "robot_id": run.robot_id}
    out["meta"] = meta
    return out


def export_controller_table(session: Session, *, run_id: int) -> str:
    """The controller table CSV (name,nominal,compensated,delta,unit; mm / deg)."""
    return controller_table_csv(finished_result(session, run_id=run_id)[1].controller_table)


def compensated_targets(session: Session, *, settings: Settings, run_id: int, file: BinaryIO,
                        length_unit: str = "mm", angle_unit: str = "deg") -> str:
    """Corrected commands for target poses, for a controller running the nominal model.

    Input CSV `id,x,y,z,rx,ry,rz` (R = Rx·Ry·Rz) in the declared units, optionally with
    `q1..qn` (the configuration the controller would use, angle unit; length unit for
    prismatic joints) to pin the IK branch; without them the branch is the nominal IK
    solution nearest the joint-range centre among a few nearby starts. Each target's joints
    on the calibrated model are found by IK; the command is the nominal FK there. Answer:
    CSV `id,x,y,z,rx,ry,rz,converged` in the same units.
    """
    run, result = finished_result(session, run_id=run_id)
    nominal, model = load_robot_model(session, run.robot_id), result.calibrated_robot()
    content = file.read(settings.upload_limit_bytes + 1)
    if len(content) > settings.upload_limit_bytes:
        raise TooLarge(f"file: larger than the {settings.upload_limit_mb:g} MB upload limit")
    scales = []
    for field, unit, to_internal in (("length_unit", length_unit, length_scale),
                                     ("angle_unit", angle_unit, angle_scale)):
        try:
            scales.append(to_internal(unit))
        except ValueError as exc:
            raise BadInput(f"{field}: {exc}") from None
    ls, sa = scales
    try:
        text = content.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise BadInput(f"file: expected UTF-8 text, got undecodable bytes at offset {exc.start}") from None
    ids, values, q = _read_targets(text, nominal.n_joints)
    T = frame_from_xyz_rxyz(values[:, :3] * ls, values[:, 3:] * sa)
    if q is None:
        q = _nominal_ik(nominal, T)
    else:
        q = q * np.where([t.value == "revolute" for t in nominal.joint_types], sa, ls)
    out = correct_targets(nominal, model, T, q)
    xyz, rxyz = xyz_rxyz_from_frame(out.T_command)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([*TARGET_COLUMNS, "converged"])
    for pid, p, r, ok in zip(ids, xyz / ls, rxyz / sa, out.converged, strict=True):
        writer.writerow([pid, *(repr(float(v)) for v in (*p, *r)), "true" if ok else "false"])
    return buf.getvalue()


def _read_targets(text: str, n_joints: int) -> tuple[list[str], np.ndarray, np.ndarray | None]:
    """(ids, (N, 6) x y z rx ry rz, (N, n) joints or None) from CSV with a header (or none).

    Read with robocal's bounded CSV reader (line and cell lengths; a bare CR ends a line, as
    everywhere), lazily: past `MAX_TARGETS` rows the rest is only counted."""
    lines = _target_rows(text)
    first = next(lines, None)
    expected = ",".join(TARGET_COLUMNS)
    if first is None:
        raise BadInput(f"file: no target rows; expected CSV with columns {expected}")
    header = [c.strip().lower() for c in first[1]]
    joints = [f"q{j + 1}" for j in range(n_joints)]
    rows = []
    if set(TARGET_COLUMNS) <= set(header):
        given = [c for c in joints if c in header]
        if given and len(given) != n_joints:
            raise BadInput(f"line {first[0]}: expected all of {','.join(joints)} or none, got {','.join(given)}")
        names = [*TARGET_COLUMNS, *given]
        cols = [header.index(c) for c in names]
    elif len(header) == len(TARGET_COLUMNS) and _number(header[1]) is not None:
        names, cols, rows = list(TARGET_COLUMNS), list(range(len(TARGET_COLUMNS))), [first]
    else:
        got = ",".join(first[1])[:200]
        raise BadInput(f"line {first[0]}: expected a header with columns {expected}, got {got!r}")
    for row in lines:
        rows.append(row)
        if len(rows) > MAX_TARGETS:
            raise TooLarge(f"file: {len(rows) + sum(1 for _ in lines)} targets, at most {MAX_TARGETS} per request")
    if not rows:
        raise BadInput("file: a header but no target rows")
    ids, values = [], []
    for n, r in rows:
        if len(r) <= max(cols):
            raise BadInput(f"line {n}: expected {max(cols) + 1} columns ({','.join(names)}), got {len(r)}")
        ids.append(r[cols[0]].strip())
        numbers = [_number(r[c]) for c in cols[1:]]
        for name, c, v in zip(names[1:], cols[1:], numbers, strict=True):
            if v is None:
                raise BadInput(f"line {n}, column {name}: expected a finite number, got {r[c]!r}")
        values.append(numbers)
    arr = np.array(values, dtype=float)
    return ids, arr[:, :6], (arr[:, 6:] if len(names) > len(TARGET_COLUMNS) else None)


def _target_rows(text: str) -> Iterator[tuple[int, list[str]]]:
    """(line, cells) of the non-blank lines; robocal's CSV refusals become BadInput."""
    try:
        yield from read_csv_rows(io.StringIO(text, newline=""), delimiter=",", name="file")
    except ValueError as exc:
        raise BadInput(str(exc)) from None


def _number(cell: str) -> float | None:
    try:
        v = float(cell)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def _nominal_ik(nominal: Robot, T: np.ndarray, n_candidates: int = 256, starts: int = 4) -> np.ndarray:
    """Nominal IK of the targets from the `starts` nearest of fixed regular configurations
    (position + arm length × rotation angle); of the converged solutions the one nearest
    the joint-range centre (inside the limits preferred), a deterministic branch choice."""
    cand = sample_regular_joints(nominal, n_candidates, np.random.default_rng(0))
    Tc = forward_kinematics(nominal, cand)
    dp = np.linalg.norm(T[:, None, :3, 3] - Tc[None, :, :3, 3], axis=-1)
    cos = (np.einsum("nij,mij->nm", T[:, :3, :3], Tc[:, :3, :3]) - 1.0) / 2.0
    near = np.argsort(dp + nominal.arm_length() * np.arccos(np.clip(cos, -1.0, 1.0)), axis=1)[:, :starts]
    ik = inverse_kinematics(nominal, np.repeat(T, starts, axis=0), cand[near.ravel()])
    q = ik.q.reshape(len(T), starts, -1)
    lo, hi = nominal.joint_limits.T
    z = (q - 0.5 * (lo + hi)) / (0.5 * (hi - lo))
    score = np.linalg.norm(z, axis=-1) + 1e3 * (np.abs(z) > 1).any(axis=-1) \
        + 1e6 * ~ik.converged.reshape(len(T), starts)
    best: np.ndarray = q[np.arange(len(T)), np.argmin(score, axis=1)]
    return best
