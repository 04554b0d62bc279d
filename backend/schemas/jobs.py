"""Job schemas (`JobRead`) and the timezone-aware datetime type the other schemas share."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, Field


def _as_utc(value: datetime | None) -> datetime | None:
    """SQLite hands back naive datetimes; they are stored as UTC."""
    if value is not None and value.tzinfo is None:
        return value.replace(tzinfo=UTC)
    return value


UtcDatetime = Annotated[datetime, AfterValidator(_as_utc)]
"""A datetime that always leaves the API timezone-aware (naive values are UTC)."""


class JobRead(BaseModel):
    """A background job as the API shows it (the row is the truth; see `backend.worker.queue`)."""

    model_config = ConfigDict(from_attributes=True)

    id: int
    kind: str = Field(description="'identify' or 'simulate'")
    status: str = Field(description="queued | running | succeeded | failed | cancelled")
    progress: float = Field(ge=0.0, le=1.0, description="fraction done, 0-1")
    message: str
    error: str | None
    attempts: int
    created_at: UtcDatetime
    started_at: UtcDatetime | None
    heartbeat_at: UtcDatetime | None
    finished_at: UtcDatetime | None
    cancel_requested: bool
