"""Uploads of measurements to an open campaign: CSV (a binary file, spooled by the route)
and robocal JSON, and the preview of a CSV upload.

Uploads are read by robocal's entry point for an uploaded file (`robocal.io.upload`: the
shared datasets' layouts are recognised by their header) into a MeasurementSet and what was
detected (layout, delimiter, header, units, generated ids); here they are checked against the
campaign's robot and against the poses already stored, then inserted in one transaction with
one bulk statement (SQLite: the driver's executemany over plain tuples; PostgreSQL: a binary
COPY; see `_insert`), under the campaign's write lock (concurrent uploads wait for each other:
see `_append`). Any refusal leaves nothing stored. A preview runs the same reading and
checks and stores nothing. Rows hold internal units (q rad / mm, positions mm).
"""

from __future__ import annotations

import math
from typing import IO, Any

import numpy as np
from sqlalchemy import func, insert, select, update
from sqlalchemy.engine import Connection
from sqlalchemy.exc import DBAPIError, IntegrityError
from sqlalchemy.orm import Session

from robocal.io.csvtable import named_text
from robocal.io.upload import MeasurementFileError, ParsedUpload, read_upload_csv, read_upload_json
from robocal.measure.checks import check_campaign
from robocal.measure.sets import MeasurementSet
from robocal.robot import Robot
from robocal.units import to_edge

from ..core.db import float_bytes, table_of, utcnow
from ..errors import BadInput, Conflict
from ..models import CampaignRow, MeasurementRow
from ..schemas.campaigns import (
    CampaignRead,
    CsvUploadOptions,
    MeasurementPreview,
    MeasurementRead,
    UploadResult,
)
from .campaigns import lock_open_campaign, writable_campaign
from .robots import load_robot_model

POSE_ID_MAX = 100  # MeasurementRow.pose_id is String(100)
#: poses a preview shows
PREVIEW_ROWS = 20


class CsvRefused(BadInput):
    """A refused CSV upload (422); `header`: the file's header fields if they could be read."""

    def __init__(self, message: str, header: tuple[str, ...] | None = None) -> None:
        super().__init__(message)
        self.header = None if header is None else list(header)


def _csv_options(options: CsvUploadOptions) -> dict[str, Any]:
    """The keyword arguments of robocal's `read_upload_csv` for the form's options: a unit
    field the client did not send is not declared (None)."""
    sent = options.model_fields_set
    units = {f: getattr(options, f) if f in sent else None for f in ("length_unit", "angle_unit", "joint_unit")}
    return {"columns": options.columns, "delimiter": options.delimiter, "decimal": options.decimal,
            "format": options.format, **units}


def _parse_csv(file: IO[bytes], filename: str, options: CsvUploadOptions, robot: Robot) -> ParsedUpload:
    """robocal's reading of the uploaded CSV for `robot` (a prismatic joint's column is a length);
    its refusal as a `CsvRefused` (422)."""
    text = named_text(file, filename)
    try:
        return read_upload_csv(text, joint_types=robot.joint_types, **_csv_options(options))
    except MeasurementFileError as exc:
        raise CsvRefused(str(exc), header=exc.header) from None
    finally:
        text.detach()


def upload_csv(session: Session, *, campaign_id: int, file: IO[bytes], filename: str,
               options: CsvUploadOptions) -> UploadResult:
    """Append the poses of an uploaded CSV (a binary file positioned at its start).

    `filename` is for messages only. Raises NotFound, Conflict (closed / simulated
    campaign) or BadInput (the message names line and column, or the field).
    """
    campaign = writable_campaign(session, campaign_id)
    robot = load_robot_model(session, campaign.robot_id)
    return _append(session, campaign, _parse_csv(file, filename, options, robot), source=filename)


def preview_csv(session: Session, *, campaign_id: int, file: IO[bytes], filename: str,
                options: CsvUploadOptions) -> MeasurementPreview:
    """What `upload_csv` would do with this file, storing nothing: the detected layout, the
    first `PREVIEW_ROWS` poses as they would be stored (edge units), or the refusal it would
    give (the same checks against the robot and the stored poses, without the write lock: a
    concurrent upload can still change the answer). Raises NotFound, Conflict, BadInput."""
    campaign = writable_campaign(session, campaign_id)
    try:
        robot = load_robot_model(session, campaign.robot_id)
        parsed = _parse_csv(file, filename, options, robot)
        mset = _checked(robot, parsed, source=filename)
        n_stored, has_orientation = session.execute(
            select(CampaignRow.n_poses, CampaignRow.has_orientation).where(CampaignRow.id == campaign.id)).one()
        start = _next_seq(session, campaign.id)
        ids = _pose_ids(mset, parsed.ids_generated, start)
        refusal = (_kind_refusal(campaign.id, n_stored, has_orientation, mset, filename)
                   or _stored_ids_clash(session, campaign.id, ids, filename))
        if refusal is not None:
            raise refusal
    except CsvRefused:
        raise
    except BadInput as exc:   # refused by the robot or the stored poses: the header was read
        raise CsvRefused(str(exc), header=parsed.header) from None
    finally:
        session.rollback()    # end the read transaction: nothing is written
    shown = mset.subset(np.arange(min(PREVIEW_ROWS, mset.n_poses)))
    n = shown.n_poses
    q_edge = to_edge(shown.q, robot.joint_units).tolist()   # as GET …/measurements answers
    pos = shown.position.tolist()

    def column(values: np.ndarray | None) -> list[Any]:
        return [None] * n if values is None else values.tolist()

    rotation = column(None if shown.rotation is None else shown.rotation.reshape(n, 9))
    weight, cycle, target = column(shown.weights), column(shown.cycle), column(shown.target)
    items = [MeasurementRead(pose_id=ids[k], seq=start + k, q_deg=q_edge[k], x_mm=pos[k][0], y_mm=pos[k][1],
                             z_mm=pos[k][2], rotation=rotation[k], weight=weight[k], cycle=cycle[k], target=target[k])
             for k in range(n)]
    return MeasurementPreview(**_detected(parsed), n_poses=mset.n_poses, has_orientation=mset.has_orientation,
                              rows=items)


def _detected(parsed: ParsedUpload) -> dict[str, Any]:
    """The fields of `DetectedLayout` (shared by the upload's and the preview's answers)."""
    return {"layout": parsed.layout, "layout_description": parsed.description, "delimiter": parsed.delimiter,
            "decimal": parsed.decimal, "header": list(parsed.header), "units": dict(parsed.units),
            "ids_generated": parsed.ids_generated}


def upload_json(session: Session, *, campaign_id: int, payload: Any) -> UploadResult:
    """Append the poses of a robocal JSON payload `{"units": {...}, "poses": [...]}`."""
    campaign = writable_campaign(session, campaign_id)
    try:
        parsed = read_upload_json(payload, joint_types=load_robot_model(session, campaign.robot_id).joint_types)
    except MeasurementFileError as exc:
        raise BadInput(str(exc)) from None
    return _append(session, campaign, parsed, source="JSON body")


def _checked(robot: Robot, parsed: ParsedUpload, *, source: str) -> MeasurementSet:
    """The upload's poses after every check that depends only on the upload and the robot:
    joint count, joint limits and spread, id length."""
    mset = parsed.measurements
    if mset.n_joints != robot.n_joints:
        raise BadInput(f"{source}: expected {robot.n_joints} joint columns for robot {robot.name!r}, "
                       f"got {mset.n_joints}")
    try:
        check_campaign(robot, mset)
    except ValueError as exc:
        raise BadInput(f"{source}: {exc}") from None
    long = np.flatnonzero(np.char.str_len(mset.ids) > POSE_ID_MAX) if not parsed.ids_generated else np.array([])
    if long.size:
        k = int(long[0])
        raise BadInput(f"{source}: data row {k + 1}: pose id {str(mset.ids[k])[:20]!r}… is longer than "
                       f"{POSE_ID_MAX} characters")
    return mset


def _pose_ids(mset: MeasurementSet, generated: bool, start: int) -> list[str]:
    """The pose ids the upload's poses get: the file's, or (without ids in the file) their
    seq numbers from `start`."""
    return [str(seq) for seq in range(start, start + mset.n_poses)] if generated else mset.ids.tolist()


def _columns(campaign_id: int, mset: MeasurementSet, start: int, ids: list[str]) -> dict[str, list[Any]]:
    """The measurement rows to insert, column by column (`MeasurementRow`'s names; internal
    units): seq numbers from `start`, pose ids `ids`; joints and rotations as the bytes
    `FloatArray` stores, sliced from one conversion of the whole array."""
    n = mset.n_poses
    pos = mset.position.T.tolist()

    def optional(values: np.ndarray | None) -> list[Any]:
        return [None] * n if values is None else values.tolist()

    return {"campaign_id": [campaign_id] * n, "seq": list(range(start, start + n)), "pose_id": ids,
            "q": _row_bytes(mset.q), "x": pos[0], "y": pos[1], "z": pos[2],
            "rotation": [None] * n if mset.rotation is None else _row_bytes(mset.rotation.reshape(n, 9)),
            "weight": optional(mset.weights), "cycle": optional(mset.cycle), "target": optional(mset.target)}


def _row_bytes(values: np.ndarray) -> list[bytes]:
    """Each row of an (N, k) array as `FloatArray` stores it."""
    data, width = float_bytes(values), 8 * values.shape[1]
    return [data[i:i + width] for i in range(0, len(data), width)]


def _insert(session: Session, columns: dict[str, list[Any]]) -> None:
    """Insert the rows of `columns` (see `_columns`) in one bulk statement, inside the session's
    transaction. SQLite: the driver's executemany over plain tuples (SQLAlchemy's bind processing
    of a dict per row was most of a large upload's insert time). PostgreSQL: psycopg's binary
    COPY (`_copy`); other databases: a Core INSERT of a dict per row."""
    table = table_of(MeasurementRow)
    conn = session.connection()
    if conn.dialect.name == "postgresql" and conn.dialect.driver == "psycopg":
        _copy(conn, columns)
        return
    if conn.dialect.name != "sqlite":
        keys = list(columns)
        rows = [dict(zip(keys, row, strict=True)) for row in zip(*columns.values(), strict=True)]
        session.execute(insert(table), rows)
        return
    compiled = insert(table).compile(dialect=conn.dialect, column_keys=list(columns))
    assert compiled.positiontup is not None, "SQLite binds parameters by position"
    conn.exec_driver_sql(str(compiled), list(zip(*(columns[k] for k in compiled.positiontup), strict=True)))


#: the PostgreSQL type of each measurement column `_columns` fills, for a binary COPY
_COPY_TYPES = {"campaign_id": "int4", "seq": "int4", "pose_id": "varchar", "q": "bytea", "x": "float8",
               "y": "float8", "z": "float8", "rotation": "bytea", "weight": "float8", "cycle": "int4",
               "target": "int4"}


def _copy(conn: Connection, columns: dict[str, list[Any]]) -> None:
    """The rows of `columns` by `COPY … FROM STDIN (FORMAT BINARY)` on the connection's own
    driver connection, so in the session's transaction (a refused upload leaves nothing).
    Measured on 100k rows: about 3x faster than a Core INSERT of a dict per row (1.1 s against
    2.9-3.8 s, most of it the service's CPU); the binary form takes under a third of the text
    form's CPU (no float formatting) in the same wall time. A refusal by the database (the
    unique pose ids) is raised as SQLAlchemy raises it for an INSERT (`IntegrityError`, …), so
    the callers handle both paths alike."""
    import psycopg

    sql = f"COPY measurements ({', '.join(columns)}) FROM STDIN (FORMAT BINARY)"
    driver = conn.connection.driver_connection
    assert isinstance(driver, psycopg.Connection), "the psycopg dialect's driver connection"
    try:
        with driver.cursor() as cursor, cursor.copy(sql) as copy:
            copy.set_types([_COPY_TYPES[k] for k in columns])
            for row in zip(*columns.values(), strict=True):
                copy.write_row(row)
    except psycopg.Error as exc:
        raise DBAPIError.instance(sql, None, exc, psycopg.Error, dialect=conn.dialect) from exc


def _kind_refusal(campaign_id: int, n_stored: int, has_orientation: bool, mset: MeasurementSet,
                  source: str) -> BadInput | None:
    """The refusal of poses of another kind (with / without orientation) than the stored ones."""
    if n_stored and has_orientation != mset.has_orientation:
        have = "with" if has_orientation else "without"
        return BadInput(f"{source}: campaign {campaign_id} holds poses {have} orientation; this upload has "
                        f"{'some' if mset.has_orientation else 'none'}: expected the same kind of measurement")
    return None


def _next_seq(session: Session, campaign_id: int) -> int:
    last = session.scalar(select(func.max(MeasurementRow.seq)).where(MeasurementRow.campaign_id == campaign_id))
    return 0 if last is None else last + 1


def _append(session: Session, campaign: CampaignRow, parsed: ParsedUpload, *, source: str) -> UploadResult:
    """Store the upload's poses after the campaign's, all or nothing.

    Everything that depends only on the upload is checked first. Then the write
    transaction starts with the guarded UPDATE of the campaign row: that takes the
    campaign's write lock (SQLite: the database's write lock, taken by the transaction's
    first statement, so a concurrent upload waits on the busy timeout instead of failing on
    a stale snapshot; PostgreSQL: the row lock). Under it, what concurrent uploads change is
    read fresh: the stored kind of measurement, the next sequence number (seq stays unique
    and gap-free), the generated pose ids, the campaign's upload log. A pose id already
    stored is refused by the (campaign_id, pose_id) unique constraint in the same transaction.
    """
    mset = _checked(load_robot_model(session, campaign.robot_id), parsed, source=source)
    n = mset.n_poses
    record = {"source": source, "format": mset.meta.get("format", "default"), "added": n, "units": dict(parsed.units)}
    table = table_of(CampaignRow)
    ids: list[str] = []
    try:
        if not lock_open_campaign(session, campaign.id):
            raise Conflict(f"campaign {campaign.id} was closed during the upload: nothing was stored")
        n_stored, has_orientation, meta = session.execute(
            select(table.c.n_poses, table.c.has_orientation, table.c.meta).where(table.c.id == campaign.id)).one()
        refusal = _kind_refusal(campaign.id, n_stored, has_orientation, mset, source)
        if refusal is not None:
            raise refusal
        start = _next_seq(session, campaign.id)
        ids = _pose_ids(mset, parsed.ids_generated, start)
        meta = dict(meta or {})
        meta["uploads"] = [*list(meta.get("uploads", []))[-99:], {**record, "at": utcnow().isoformat()}]
        span = _temperature_span(mset.meta.get("temperature_c"), meta.get("temperature_c"))
        if span is not None:
            meta["temperature_c"] = span
        _insert(session, _columns(campaign.id, mset, start, ids))
        session.execute(update(table).where(table.c.id == campaign.id)
                        .values(n_poses=select(func.count()).where(MeasurementRow.campaign_id == campaign.id)
                                .scalar_subquery(),
                                has_orientation=mset.has_orientation, units=dict(parsed.units), meta=meta))
        session.commit()
    except IntegrityError:
        session.rollback()
        raise _stored_ids_refusal(session, campaign.id, ids, source) from None
    except BaseException:
        session.rollback()
        raise
    session.refresh(campaign)
    return UploadResult(campaign=CampaignRead.model_validate(campaign), added=n, **_detected(parsed))


def _stored_ids_clash(session: Session, campaign_id: int, ids: list[str], source: str) -> BadInput | None:
    """The refusal of the upload's pose ids that the campaign already holds, named with their
    data rows; None when it holds none of them."""
    M, found = MeasurementRow, set[str]()
    for k in range(0, len(ids), 500):
        found.update(session.scalars(select(M.pose_id).where(M.campaign_id == campaign_id,
                                                             M.pose_id.in_(ids[k:k + 500]))))
    clash = [k for k, pid in enumerate(ids) if pid in found]
    if not clash:
        return None
    shown = ", ".join(f"{ids[k]!r} (data row {k + 1})" for k in clash[:5])
    return BadInput(f"{source}: {len(clash)} pose id(s) already stored in campaign {campaign_id} by an earlier "
                    f"upload: {shown}{' …' if len(clash) > 5 else ''}; pose ids must be unique in a campaign")


def _stored_ids_refusal(session: Session, campaign_id: int, ids: list[str], source: str) -> Exception:
    """The answer to an INSERT refused by the unique constraints (after its rollback): the
    pose ids of the upload that the campaign already holds, named with their data rows."""
    refusal = _stored_ids_clash(session, campaign_id, ids, source)
    session.rollback()
    if refusal is None:
        return Conflict(f"campaign {campaign_id}: a concurrent change refused this upload; nothing of it was "
                        f"stored: send it again")
    return refusal


def _temperature_span(values: Any, stored: Any) -> dict[str, float] | None:
    """The campaign's temperature range (°C, `{"min", "max"}`) with an upload's per-pose
    temperatures (the IPA 6D layout records them) merged in; None when neither has any."""
    t = np.asarray([] if values is None else values, dtype=float).ravel()
    t = t[np.isfinite(t)]
    lo, hi = (float(t.min()), float(t.max())) if t.size else (math.inf, -math.inf)
    if isinstance(stored, dict) and {"min", "max"} <= set(stored):
        lo, hi = min(lo, float(stored["min"])), max(hi, float(stored["max"]))
    return None if lo > hi else {"min": lo, "max": hi}

