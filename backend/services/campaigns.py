"""Campaigns: create, list, close, page through their measurements, load them as a
MeasurementSet. Uploading measurements lives in `uploads`, ISO 9283 in `iso9283`.

Rows hold internal units (q rad / mm, positions mm); pages show them in mm / deg
(`robocal.units.to_edge`). A campaign's meta is shown as stored, so it stores edge units too
(noise records: `rotation_sigma_deg`); `load_measurements` hands robocal mm / rad.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import numpy as np
from sqlalchemy import LargeBinary, Row, Select, bindparam, func, select, type_coerce, update
from sqlalchemy.orm import Session

from robocal.measure.sets import MeasurementSet
from robocal.units import from_edge, to_edge

from ..core.db import float_rows, rowcount, table_of, utcnow
from ..errors import BadInput, Conflict, NotFound
from ..models import CampaignRow, CampaignStatus, Instrument, MeasurementRow
from ..schemas.campaigns import CampaignCreate, CampaignRead, MeasurementList, MeasurementRead
from .robots import load_robot_model


# --- campaigns -----------------------------------------------------------------------------
def campaign_row(session: Session, campaign_id: int) -> CampaignRow:
    """The campaign row (NotFound when there is none)."""
    row = session.get(CampaignRow, campaign_id)
    if row is None:
        raise NotFound(f"campaign {campaign_id} not found")
    return row


def create_campaign(session: Session, *, body: CampaignCreate) -> CampaignRead:
    """An open, empty campaign of robot `body.robot_id` (NotFound if there is no such robot)."""
    load_robot_model(session, body.robot_id)
    row = CampaignRow(name=body.name, robot_id=body.robot_id, instrument=Instrument(body.instrument),
                      frame_notes=body.frame_notes, status=CampaignStatus.OPEN, n_poses=0, has_orientation=False,
                      units={}, meta={}, created_at=utcnow())
    # a verification campaign: the run it verifies is checked by `verification.create_campaign`
    row.verifies_run_id = body.verifies_run_id
    session.add(row)
    session.commit()
    return CampaignRead.model_validate(row)


@functools.cache
def _campaigns(by_robot: bool, by_id: bool) -> Select[Any]:
    """The SELECT of the columns `CampaignRead` shows (its fields are columns of the table), in
    Core, built once per variant (the filters are bound parameters `robot_id` / `campaign_id`),
    oldest first."""
    table = table_of(CampaignRow)
    stmt = select(*(table.c[name] for name in CampaignRead.model_fields)).order_by(table.c.id)
    if by_robot:
        stmt = stmt.where(table.c.robot_id == bindparam("robot_id"))
    if by_id:
        stmt = stmt.where(table.c.id == bindparam("campaign_id"))
    return stmt


def list_campaigns(session: Session, *, robot_id: int | None = None) -> list[CampaignRead]:
    rows = session.connection().execute(_campaigns(robot_id is not None, False), {"robot_id": robot_id})
    return [CampaignRead.model_validate(r._mapping) for r in rows]


def get_campaign(session: Session, *, campaign_id: int) -> CampaignRead:
    """One campaign (NotFound when there is none)."""
    row = session.connection().execute(_campaigns(False, True), {"campaign_id": campaign_id}).first()
    if row is None:
        raise NotFound(f"campaign {campaign_id} not found")
    return CampaignRead.model_validate(row._mapping)


def writable_campaign(session: Session, campaign_id: int, action: str = "upload to") -> CampaignRow:
    """The campaign, if a user may still change it. Raises NotFound or Conflict."""
    row = campaign_row(session, campaign_id)
    if row.status is CampaignStatus.CLOSED:
        raise Conflict(f"campaign {campaign_id} is closed: cannot {action} it; create a new campaign")
    sim = row.meta.get("simulated")
    if sim is not None:
        raise Conflict(f"campaign {campaign_id} is simulated: job {sim.get('job_id')} fills and closes it")
    return row


def lock_open_campaign(session: Session, campaign_id: int) -> bool:
    """Take the campaign's write lock as the transaction's first statement; True when the
    campaign exists and is open (and is then locked until the commit or rollback).

    SQLite: the first write of a transaction takes the database's write lock, so concurrent
    writers wait on the busy timeout; a transaction that read first and writes later may
    instead fail on its stale snapshot. PostgreSQL: the UPDATE locks the row. Whatever a
    concurrent writer may have changed (pose count, seq, meta) is read after this.
    """
    table = table_of(CampaignRow)
    locked = session.execute(update(table).where(table.c.id == campaign_id, table.c.status == CampaignStatus.OPEN)
                             .values(n_poses=table.c.n_poses))
    return rowcount(locked) == 1


def check_writable(session: Session, *, campaign_id: int) -> None:
    """`writable_campaign` as a pre-check (e.g. before reading an upload's body); ends its
    read so the write that follows starts from fresh rows."""
    try:
        writable_campaign(session, campaign_id)
    finally:
        session.rollback()


def close_campaign(session: Session, *, campaign_id: int) -> CampaignRead:
    """Close an open campaign; its measurements are immutable from then on."""
    row = writable_campaign(session, campaign_id, "close")
    row.status, row.closed_at = CampaignStatus.CLOSED, utcnow()
    session.commit()
    return CampaignRead.model_validate(row)


# --- reading measurements back -------------------------------------------------------------
def list_measurements(session: Session, *, campaign_id: int, offset: int = 0, limit: int = 100,
                      after_seq: int | None = None) -> MeasurementList:
    """One page of poses in seq order; q in deg (mm for prismatic joints), positions in mm.

    Either `offset` (the page starts at the offset-th pose) or `after_seq` (the page starts
    after the pose of that seq: the keyset cursor, `next_after_seq` of the previous page).
    Both are one range of the (campaign_id, seq) index: offset k is `seq >= k` when the
    campaign's seq values are 0 … n − 1 (checked in the same statement as the pose count:
    uploads keep them so), otherwise a plain OFFSET along that index.
    """
    campaign = campaign_row(session, campaign_id)
    if after_seq is not None and offset:
        raise BadInput(f"expected either offset or after_seq, got offset={offset} and after_seq={after_seq}")
    units = load_robot_model(session, campaign.robot_id).joint_units
    M = MeasurementRow
    stmt = (select(M.seq, M.pose_id, M.q, M.x, M.y, M.z, M.rotation, M.weight, M.cycle, M.target)
            .where(M.campaign_id == campaign_id).order_by(M.seq).limit(limit + 1))
    if after_seq is not None:
        stmt = stmt.where(M.seq > after_seq)
    elif offset:
        low_seq = select(func.min(M.seq)).where(M.campaign_id == campaign_id).scalar_subquery()
        high_seq = select(func.max(M.seq)).where(M.campaign_id == campaign_id).scalar_subquery()
        n, low, high = session.execute(select(CampaignRow.n_poses, low_seq, high_seq)
                                       .where(CampaignRow.id == campaign_id)).one()
        stmt = stmt.where(M.seq >= offset) if low == 0 and high == n - 1 else stmt.offset(offset)
    rows = session.execute(stmt).all()
    more = len(rows) > limit
    rows = rows[:limit]
    q_deg = to_edge(np.array([r.q for r in rows], dtype=float).reshape(len(rows), len(units)), units).tolist()
    items = [MeasurementRead(pose_id=r.pose_id, seq=r.seq, x_mm=r.x, y_mm=r.y, z_mm=r.z, rotation=r.rotation,
                             q_deg=q_deg[k], weight=r.weight, cycle=r.cycle, target=r.target)
             for k, r in enumerate(rows)]
    return MeasurementList(items=items, count=campaign.n_poses, next_after_seq=rows[-1].seq if more else None)


def load_measurements(session: Session, campaign_id: int) -> MeasurementSet:
    """The campaign as a robocal MeasurementSet (seq order; q rad / mm, positions mm).

    Weights: None when no pose has one (missing ones count 1 otherwise); cycle / target:
    None unless every pose has them. `meta` carries the campaign id, the instrument and,
    for a simulated campaign, its noise model (read by `robocal.identify`).

    Raises:
        NotFound: unknown campaign. BadInput: the campaign has no poses.
    """
    campaign = campaign_row(session, campaign_id)
    rows = _stored_poses(session, campaign_id)
    if not rows:
        raise BadInput(f"campaign {campaign_id} ({campaign.name!r}) has no measurements yet")
    meta: dict[str, Any] = {"source": f"campaign {campaign_id}", "campaign_id": campaign_id,
                            "campaign": campaign.name, "instrument": campaign.instrument.value}
    sim = campaign.meta.get("simulated")
    if sim:  # kind, noise, σ: robocal.measure.checks.declared_noise reads them in mm / rad
        meta["instrument"] = internal_noise(sim["instrument"])
    # a camera import records the PnP noise robocal estimated for its poses
    meta.update(internal_noise(campaign.meta.get("pose_noise") or {}))
    return _measurement_set(rows, meta, with_ids=True)


def _stored_poses(session: Session, campaign_id: int) -> Sequence[Row[*tuple[Any, ...]]]:
    """The campaign's poses in seq order: pose id, q, x, y, z, rotation, weight, cycle, target,
    the joints and rotations as their stored bytes (decoded by `_measurement_set` at once)."""
    M = MeasurementRow
    return session.execute(
        select(M.pose_id, type_coerce(M.q, LargeBinary), M.x, M.y, M.z, type_coerce(M.rotation, LargeBinary),
               M.weight, M.cycle, M.target).where(M.campaign_id == campaign_id).order_by(M.seq)).all()


def _measurement_set(rows: Sequence[Row[*tuple[Any, ...]]], meta: dict[str, Any], *, with_ids: bool) -> MeasurementSet:
    """The MeasurementSet of `_stored_poses` rows (at least one). Weights: None when no pose
    has one (missing ones count 1 otherwise); rotations, cycle, target: None unless every pose
    has them; the pose ids (or the set's default ids without `with_ids`)."""
    pose_id, q, x, y, z, rotation, weight, cycle, target = (list(c) for c in zip(*rows, strict=True))
    n = len(rows)
    rot = None if any(r is None for r in rotation) else float_rows(rotation).reshape(n, 3, 3)
    w = None if all(v is None for v in weight) else np.array([1.0 if v is None else v for v in weight])
    return MeasurementSet(q=float_rows(q), position=np.column_stack([x, y, z]).astype(float), rotation=rot,
                          ids=np.array(pose_id) if with_ids else None, weights=w, cycle=_whole(cycle),
                          target=_whole(target), meta=meta)


def _whole(column: Sequence[int | None]) -> np.ndarray | None:
    """An integer column (cycle, target) as an array; None unless every pose has a value."""
    return None if any(v is None for v in column) else np.array(column, dtype=int)


def internal_noise(record: dict[str, Any]) -> dict[str, Any]:
    """A stored noise record (mm / deg, as the campaign's meta shows it) as robocal reads it:
    `rotation_sigma_deg` becomes `rotation_sigma_rad`."""
    out = {k: v for k, v in record.items() if k != "rotation_sigma_deg"}
    if record.get("rotation_sigma_deg") is not None:
        out["rotation_sigma_rad"] = from_edge(float(record["rotation_sigma_deg"]), "deg")
    return out


def edge_noise(record: dict[str, Any]) -> dict[str, Any]:
    """A noise record of robocal (mm / rad) as a campaign's meta stores and shows it (mm / deg)."""
    out = {k: v for k, v in record.items() if k != "rotation_sigma_rad"}
    if record.get("rotation_sigma_rad") is not None:
        out["rotation_sigma_deg"] = to_edge(float(record["rotation_sigma_rad"]), "rad")
    return out


def cycle_measurements(session: Session, campaign: CampaignRow) -> MeasurementSet:
    """What ISO 9283 uses of the campaign's poses (seq order): joints, positions, rotations,
    weights, cycle and target (no pose ids). Raises BadInput when the campaign has no poses."""
    rows = _stored_poses(session, campaign.id)
    if not rows:
        raise BadInput(f"campaign {campaign.id} ({campaign.name!r}) has no measurements yet")
    return _measurement_set(rows, {"campaign_id": campaign.id}, with_ids=False)
