"""ORM tables (SQLAlchemy 2, typed). Schemas for requests/responses live in `backend.schemas`.

A robot row is one *version* of a robot description (`spec` is a robocal robot file);
once a run uses it, it is locked and edits create a new version in the same lineage.
A campaign is one instrument set-up; its measurements are rows, immutable once closed.
A run records exactly which robot version, campaigns, split and options produced it, and the
controller profile and scheme label it was made for.
A job row is the truth about background work (status, progress, heartbeat, attempts).
"""

from __future__ import annotations

import enum
from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Boolean, DateTime, Enum, Float, ForeignKey, Integer, String, Text, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column, relationship

from .core.db import Base, FloatArray, utcnow


class JobStatus(str, enum.Enum):  # noqa: UP042 — StrEnum would change str() and f-strings
    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"


class Instrument(str, enum.Enum):  # noqa: UP042 — StrEnum would change str() and f-strings
    LASER_TRACKER = "laser_tracker"
    CAMERA = "camera"
    SIMULATED = "simulated"


class CampaignStatus(str, enum.Enum):  # noqa: UP042 — StrEnum would change str() and f-strings
    OPEN = "open"
    CLOSED = "closed"


def _enum(cls: type[enum.Enum], name: str) -> Enum:
    return Enum(cls, name=name, native_enum=False, length=20, values_callable=lambda e: [m.value for m in e])


class RobotRow(Base):
    __tablename__ = "robots"
    __table_args__ = (UniqueConstraint("lineage_id", "version"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    lineage_id: Mapped[int | None] = mapped_column(Integer, index=True)
    version: Mapped[int] = mapped_column(Integer, default=1)
    name: Mapped[str] = mapped_column(String(200))
    convention: Mapped[str] = mapped_column(String(10))
    n_joints: Mapped[int] = mapped_column(Integer)
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)
    source: Mapped[str] = mapped_column(String(40), default="table")
    locked: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    # the URDF text a robot was imported from (not for an MDH conversion): its runs' `urdf`
    # export rewrites this file's joint origins; new versions of the lineage keep it
    urdf_source: Mapped[str | None] = mapped_column(Text)


class CampaignRow(Base):
    __tablename__ = "campaigns"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    robot_id: Mapped[int] = mapped_column(ForeignKey("robots.id"), index=True)
    instrument: Mapped[Instrument] = mapped_column(_enum(Instrument, "instrument"))
    frame_notes: Mapped[str] = mapped_column(Text, default="")
    status: Mapped[CampaignStatus] = mapped_column(_enum(CampaignStatus, "campaign_status"),
                                                   default=CampaignStatus.OPEN)
    n_poses: Mapped[int] = mapped_column(Integer, default=0)
    has_orientation: Mapped[bool] = mapped_column(Boolean, default=False)
    units: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    meta: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    closed_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    # a verification campaign: measured with the controller compensated by this run's result
    verifies_run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id", use_alter=True), index=True)

    robot: Mapped[RobotRow] = relationship()


class MeasurementRow(Base):
    """One measured pose, in internal units (rad / mm); the joints and the rotation matrix
    (9 values, row-major) as float64 arrays (`FloatArray`). The unique (campaign_id, …)
    indexes serve every lookup by campaign (there is no index on campaign_id alone)."""

    __tablename__ = "measurements"
    __table_args__ = (UniqueConstraint("campaign_id", "pose_id"),
                      UniqueConstraint("campaign_id", "seq", name="uq_measurements_campaign_id_seq"))

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    campaign_id: Mapped[int] = mapped_column(ForeignKey("campaigns.id", ondelete="CASCADE"))
    seq: Mapped[int] = mapped_column(Integer)
    pose_id: Mapped[str] = mapped_column(String(100))
    q: Mapped[list[float]] = mapped_column(FloatArray)
    x: Mapped[float] = mapped_column(Float)
    y: Mapped[float] = mapped_column(Float)
    z: Mapped[float] = mapped_column(Float)
    rotation: Mapped[list[float] | None] = mapped_column(FloatArray)
    weight: Mapped[float | None] = mapped_column(Float)
    cycle: Mapped[int | None] = mapped_column(Integer)
    target: Mapped[int | None] = mapped_column(Integer)


class JobRow(Base):
    __tablename__ = "jobs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    kind: Mapped[str] = mapped_column(String(40))
    payload: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    status: Mapped[JobStatus] = mapped_column(_enum(JobStatus, "job_status"), default=JobStatus.QUEUED, index=True)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    message: Mapped[str] = mapped_column(Text, default="")
    error: Mapped[str | None] = mapped_column(Text)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=3)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    worker_id: Mapped[str | None] = mapped_column(String(100))
    lease: Mapped[str | None] = mapped_column(String(32))  # token of the current attempt
    solver_pid: Mapped[int | None] = mapped_column(Integer)  # its solver process (on worker_id's host)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))


class RunRow(Base):
    __tablename__ = "runs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    robot_id: Mapped[int] = mapped_column(ForeignKey("robots.id"), index=True)
    campaign_id: Mapped[int] = mapped_column(ForeignKey("campaigns.id"), index=True)
    validation_campaign_id: Mapped[int | None] = mapped_column(ForeignKey("campaigns.id"))
    split_fraction: Mapped[float | None] = mapped_column(Float)
    split_seed: Mapped[int | None] = mapped_column(Integer)
    scheme: Mapped[str] = mapped_column(String(20))
    # from the robot version when the run is created: its controller profile, and the scheme
    # as that profile labels it for the robot's compensable set ("T-10", "re-identified (24)")
    controller: Mapped[str] = mapped_column(String(40))
    scheme_label: Mapped[str] = mapped_column(String(80))
    options: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id"))
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    # written with the result: its figures without per-pose arrays (schemas.runs.ResultSummary),
    # what a listing reads instead of the result
    summary: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))

    robot: Mapped[RobotRow] = relationship()
    job: Mapped[JobRow | None] = relationship()


class PlanRow(Base):
    """A measurement plan: the request as given (edge units: mm / deg) and, once its `plan`
    job succeeded, the planned poses with their expected σ (`schemas.plans.PlanResult`)."""

    __tablename__ = "plans"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    robot_id: Mapped[int] = mapped_column(ForeignKey("robots.id"), index=True)
    request: Mapped[dict[str, Any]] = mapped_column(JSON)
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id"))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utcnow)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))

    robot: Mapped[RobotRow] = relationship()
    job: Mapped[JobRow | None] = relationship()
