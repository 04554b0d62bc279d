"""Uploads of measurements to an open campaign: CSV (a binary file, spooled by the route)
and robocal JSON.

Uploads are parsed by robocal's importers (the shared datasets' layouts are recognised by
their header) into a MeasurementSet, checked against the campaign's robot and against the
poses already stored, then inserted in one transaction with one bulk INSERT, under the
campaign's write lock (concurrent uploads wait for each other: see `_append`). Any refusal
leaves nothing stored. Rows hold internal units (q rad / mm, positions mm).
"""

from __future__ import annotations

import io
from typing import IO, Any

from sqlalchemy import func, insert, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from robocal.io.csvtable import read_header_fields
from robocal.io.datasets import detect_format, read_ipa_6d, read_tracker_grid
from robocal.io.measurements import ColumnMap, measurements_from_json, read_measurements_csv
from robocal.measure.sets import MeasurementSet
from robocal.measure.checks import check_campaign
from robocal.units import angle_scale, length_scale

from ..core.db import utcnow
from ..errors import BadInput, Conflict
from ..models import CampaignRow, MeasurementRow
from ..schemas.campaigns import CampaignRead, CsvUploadOptions, UploadResult
from .campaigns import lock_open_campaign, writable_campaign
from .robots import load_robot_model

POSE_ID_MAX = 100  # MeasurementRow.pose_id is String(100)


class _NamedText(io.TextIOWrapper):
    """A text view of the upload whose `name` (used in robocal's messages) is the display name."""

    @property
    def name(self) -> str:  # type: ignore[override]
        return self._display  # type: ignore[attr-defined]


def _check_units(**units: str | None) -> None:
    for field, unit in units.items():
        if unit is not None:
            try:
                (length_scale if field == "length_unit" else angle_scale)(unit)
            except ValueError as exc:
                raise BadInput(f"{field}: {exc}") from None


# the recognised layouts carry their own units; a declaration that contradicts them is refused
LAYOUT_UNITS = {"tracker-grid": {"length": "mm", "angle": "deg", "joint": "deg"},
                "ipa-6d": {"length": "mm", "angle": "deg", "joint": "rad"}}


def _check_layout_units(fmt: str, options: CsvUploadOptions) -> None:
    own = LAYOUT_UNITS[fmt]
    declared = {"length": ("length_unit", options.length_unit), "angle": ("angle_unit", options.angle_unit),
                "joint": ("joint_unit", options.joint_unit)}
    for key, (field, value) in declared.items():
        if field in options.model_fields_set and value is not None and value != own[key]:
            raise BadInput(f"{field}: this file has the {fmt} layout, whose {key} unit is {own[key]!r}, "
                           f"but {value!r} was declared; drop the declaration, or give format=default "
                           f"with a column map to read it otherwise")


def _parse_csv(text: IO[str], options: CsvUploadOptions) -> tuple[MeasurementSet, bool, dict[str, str]]:
    """(set, ids generated?, declared units) of an uploaded CSV. Raises ValueError."""
    _check_units(length_unit=options.length_unit, angle_unit=options.angle_unit, joint_unit=options.joint_unit)
    columns = None
    if options.columns is not None:
        try:
            columns = ColumnMap.from_mapping(options.columns)
        except (ValueError, TypeError) as exc:
            raise BadInput(f"columns: expected a JSON column map like {{\"q\": [...], \"x\": ..., \"y\": ..., "
                           f"\"z\": ...}}: {exc}") from None
    delimiter = options.delimiter
    fmt = options.format
    if fmt == "auto":
        _, header = read_header_fields(text, delimiter=delimiter)   # bounded like every CSV line
        text.seek(0)
        fmt = "default" if columns is not None else (detect_format(header) or "default")
    if fmt in LAYOUT_UNITS:
        _check_layout_units(fmt, options)
        reader = read_tracker_grid if fmt == "tracker-grid" else read_ipa_6d
        return reader(text), fmt == "ipa-6d", dict(LAYOUT_UNITS[fmt])
    mset = read_measurements_csv(text, columns=columns, length_unit=options.length_unit,
                                 angle_unit=options.angle_unit, joint_unit=options.joint_unit,
                                 delimiter=delimiter, decimal=options.decimal)
    return mset, mset.meta["columns"]["id"] is None, dict(mset.meta["units"])


def upload_csv(session: Session, *, campaign_id: int, file: IO[bytes], filename: str,
               options: CsvUploadOptions) -> UploadResult:
    """Append the poses of an uploaded CSV (a binary file positioned at its start).

    `filename` is for messages only. Raises NotFound, Conflict (closed / simulated
    campaign) or BadInput (the message names line and column, or the field).
    """
    campaign = writable_campaign(session, campaign_id)
    text = _NamedText(file, encoding="utf-8-sig", newline="")
    text._display = filename  # type: ignore[attr-defined]
    try:
        mset, generated, units = _parse_csv(text, options)
    except UnicodeDecodeError as exc:
        raise BadInput(f"{filename}: not UTF-8 text ({exc.reason}): expected a UTF-8 CSV") from None
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    finally:
        text.detach()
    return _append(session, campaign, mset, generated=generated, units=units, source=filename)


def upload_json(session: Session, *, campaign_id: int, payload: Any) -> UploadResult:
    """Append the poses of a robocal JSON payload `{"units": {...}, "poses": [...]}`."""
    campaign = writable_campaign(session, campaign_id)
    try:
        mset = measurements_from_json(payload)
    except (ValueError, TypeError) as exc:
        raise BadInput(str(exc)) from None
    generated = not any(isinstance(p, dict) and "id" in p for p in payload["poses"])
    return _append(session, campaign, mset, generated=generated, units=dict(payload["units"]), source="JSON body")


def _append(session: Session, campaign: CampaignRow, mset: MeasurementSet, *, generated: bool,
            units: dict[str, str], source: str) -> UploadResult:
    """Store `mset` after the campaign's poses, all or nothing.

    Everything that depends only on the upload is checked and built first. Then the write
    transaction starts with the guarded UPDATE of the campaign row: that takes the
    campaign's write lock (SQLite: the database's write lock, taken by the transaction's
    first statement, so a concurrent upload waits on the busy timeout instead of failing on
    a stale snapshot; PostgreSQL: the row lock). Under it, what concurrent uploads change is
    read fresh: the stored kind of measurement, the next sequence number (seq stays unique
    and gap-free), the generated pose ids, the campaign's upload log. A pose id already
    stored is refused by the (campaign_id, pose_id) unique constraint in the same transaction.
    """
    robot = load_robot_model(session, campaign.robot_id)
    if mset.n_joints != robot.n_joints:
        raise BadInput(f"{source}: expected {robot.n_joints} joint columns for robot {robot.name!r}, "
                       f"got {mset.n_joints}")
    try:
        check_campaign(robot, mset)
    except ValueError as exc:
        raise BadInput(f"{source}: {exc}") from None
    n = mset.n_poses
    ids = None if generated else mset.ids.tolist()
    long = [k for k, pid in enumerate(ids or ()) if len(pid) > POSE_ID_MAX]
    if long:
        raise BadInput(f"{source}: data row {long[0] + 1}: pose id {ids[long[0]][:20]!r}… is longer than "
                       f"{POSE_ID_MAX} characters")
    q, pos = mset.q.tolist(), mset.position.tolist()
    rot = mset.rotation.reshape(n, 9).tolist() if mset.rotation is not None else [None] * n
    extra = {k: (v.tolist() if v is not None else [None] * n)
             for k, v in (("weight", mset.weights), ("cycle", mset.cycle), ("target", mset.target))}
    rows = [{"campaign_id": campaign.id, "seq": None, "pose_id": None if ids is None else ids[i], "q": q[i],
             "x": pos[i][0], "y": pos[i][1], "z": pos[i][2], "rotation": rot[i], "weight": extra["weight"][i],
             "cycle": extra["cycle"][i], "target": extra["target"][i]} for i in range(n)]
    record = {"source": source, "format": mset.meta.get("format", "default"), "added": n, "units": dict(units)}
    table, M = CampaignRow.__table__, MeasurementRow
    try:
        if not lock_open_campaign(session, campaign.id):
            raise Conflict(f"campaign {campaign.id} was closed during the upload: nothing was stored")
        n_stored, has_orientation, meta = session.execute(
            select(table.c.n_poses, table.c.has_orientation, table.c.meta).where(table.c.id == campaign.id)).one()
        if n_stored and has_orientation != mset.has_orientation:
            have = "with" if has_orientation else "without"
            raise BadInput(f"{source}: campaign {campaign.id} holds poses {have} orientation; this upload has "
                           f"{'some' if mset.has_orientation else 'none'}: expected the same kind of measurement")
        last = session.scalar(select(func.max(M.seq)).where(M.campaign_id == campaign.id))
        start = 0 if last is None else last + 1
        for i, row in enumerate(rows):
            row["seq"] = start + i
            if ids is None:
                row["pose_id"] = str(start + i)
        meta = dict(meta or {})
        meta["uploads"] = [*list(meta.get("uploads", []))[-99:], {**record, "at": utcnow().isoformat()}]
        session.execute(insert(M.__table__), rows)  # one executemany, no ORM bookkeeping per row
        session.execute(update(table).where(table.c.id == campaign.id)
                        .values(n_poses=select(func.count()).where(M.campaign_id == campaign.id).scalar_subquery(),
                                has_orientation=mset.has_orientation, units=dict(units), meta=meta))
        session.commit()
    except IntegrityError:
        session.rollback()
        raise _stored_ids_refusal(session, campaign.id, [r["pose_id"] for r in rows], source) from None
    except BaseException:
        session.rollback()
        raise
    session.refresh(campaign)
    return UploadResult(campaign=CampaignRead.model_validate(campaign), added=n)


def _stored_ids_refusal(session: Session, campaign_id: int, ids: list[str], source: str) -> Exception:
    """The answer to an INSERT refused by the unique constraints (after its rollback): the
    pose ids of the upload that the campaign already holds, named with their data rows."""
    M, found = MeasurementRow, set()
    for k in range(0, len(ids), 500):
        found.update(session.scalars(select(M.pose_id).where(M.campaign_id == campaign_id,
                                                             M.pose_id.in_(ids[k:k + 500]))))
    session.rollback()
    clash = [k for k, pid in enumerate(ids) if pid in found]
    if not clash:
        return Conflict(f"campaign {campaign_id}: a concurrent change refused this upload; nothing of it was "
                        f"stored: send it again")
    shown = ", ".join(f"{ids[k]!r} (data row {k + 1})" for k in clash[:5])
    return BadInput(f"{source}: {len(clash)} pose id(s) already stored in campaign {campaign_id} by an earlier "
                    f"upload: {shown}{' …' if len(clash) > 5 else ''}; pose ids must be unique in a campaign")
